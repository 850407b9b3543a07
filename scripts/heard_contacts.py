"""How many of the ball-ball contacts that the near-collision scores count could IOC's locality
hear when the prediction is made (docs/multiball.md, "What t+20 asks for").

    python scripts/heard_contacts.py data/test/rect-3b [--sequences 300] [--horizons 1,5,20]
        [--reach-frames 20]

For every target frame within 4 frames of a ball-ball contact of its ball (the protocol's
near-collision group, ``evaluate.near_collision``, ball-ball contacts only) and each horizon H,
the prediction is made at frame ``target - H`` from the glimpse centres and their step from the
frame before. Printed, per horizon, the share of such targets whose pair was then

- *heard*: ``models.Interaction``'s locality weight above 0 (on straight courses to meet within
  ``REACH_FRAMES``, or rims within ``REACH_PX``);
- *heard through one cushion*: heard, or either ball's mirror image in a line a radius inside one
  of the 4 walls of a rectangular table on course to meet the other within ``REACH_FRAMES`` (an
  upper bound of what a locality that follows one cushion could hear: the bounce is not checked
  to come before the meeting);
- *through one cushion, bounce first*: as the last, but only where the mirrored ball reaches its
  line before the meeting (what such a locality could hear at most if no third event intervenes).

``--reach-frames`` replaces ``REACH_FRAMES`` (how far ahead a straight or mirrored course is
heard), to measure what a longer horizon of the locality would hear.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from cueball.dataset import BilliardsData
from cueball.models import REACH_FRAMES, REACH_PX, contact_frames


def _frames(d: np.ndarray, du: np.ndarray, reach: float) -> float:
    return float(contact_frames(torch.tensor(d)[None], torch.tensor(du)[None],
                                torch.tensor([[reach]])))


def _mirrors(p: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray, r: float):
    """Images of a ball at ``p`` moving ``u`` in the 4 lines a radius inside an axis-aligned
    table ``lo``-``hi``, each with the frames until the ball reaches that line (inf if it
    moves away from it)."""
    for ax in (0, 1):
        for line in (lo[ax] + r, hi[ax] - r):
            q, w = p.copy(), u.copy()
            q[ax], w[ax] = 2 * line - q[ax], -w[ax]
            t = (line - p[ax]) / u[ax] if u[ax] != 0 else np.inf
            yield q, w, t if t >= 0 else np.inf


def heard(data: BilliardsData, horizon: int, sequences: int, reach_frames: float = REACH_FRAMES
          ) -> tuple[int, float, float, float]:
    """(targets, share heard, share heard through one cushion, the same with the bounce before
    the meeting) at ``horizon``."""
    total = straight = cushion = strict = 0
    for shard in data.shards:
        for j in range(min(sequences, len(shard.radii))):
            p, r = shard.frames(j), shard.radii[j]
            verts = shard.table(j)
            lo, hi = verts.min(0), verts.max(0)
            u = np.diff(p, axis=0, prepend=p[:1])
            for f, a, b in shard.seq_events(j).astype(int):
                if b < 0:  # a wall
                    continue
                for i, k in ((a, b), (b, a)):
                    for target in range(f - 4, f + 5):
                        t = target - horizon
                        if t < 1 or target >= len(p):
                            continue
                        total += 1
                        reach = r[i] + r[k]
                        now = (_frames(p[t, k] - p[t, i], u[t, k] - u[t, i], reach) < reach_frames
                               or np.linalg.norm(p[t, k] - p[t, i]) - reach < REACH_PX)
                        straight += now
                        images = [(_frames(q - p[t, i], w - u[t, i], reach), hit)
                                  for q, w, hit in _mirrors(p[t, k], u[t, k], lo, hi, r[k])]
                        images += [(_frames(p[t, k] - q, u[t, k] - w, reach), hit)
                                   for q, w, hit in _mirrors(p[t, i], u[t, i], lo, hi, r[i])]
                        cushion += now or min(m for m, _ in images) < reach_frames
                        strict += now or any(m < reach_frames and hit < m for m, hit in images)
        sequences -= len(shard.radii)
        if sequences <= 0:
            break
    n = max(total, 1)
    return total, straight / n, cushion / n, strict / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data")
    ap.add_argument("--sequences", type=int, default=300)
    ap.add_argument("--horizons", default="1,5,20")
    ap.add_argument("--reach-frames", type=float, default=REACH_FRAMES)
    args = ap.parse_args()
    data = BilliardsData(args.data)
    for h in (int(x) for x in args.horizons.split(",")):
        total, now, cushion, strict = heard(data, h, args.sequences, args.reach_frames)
        print(f"{args.data} t+{h}: {total} targets near a ball-ball contact; heard {now:.2f}, "
              f"heard through one cushion {cushion:.2f} (the bounce first: {strict:.2f})")


if __name__ == "__main__":
    main()
