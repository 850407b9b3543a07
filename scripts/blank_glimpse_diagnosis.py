"""What an OC model predicts on rectangular tables, by what its glimpse shows.

See docs/generalisation.md.

Runs a model along every sequence of a 1-ball rect dataset (teacher-forced, as ``cueball
evaluate`` does) and sorts each scored frame (t >= 1, with 20 future frames) by the walls within
the glimpse (an x-wall and a y-wall, one axis only, none) and by the frames since a wall was last
in view; prints the angle error at t+1 and t+20 and the predicted / true speed.

    python scripts/blank_glimpse_diagnosis.py shipped:oc-rect-1b data/test/rect-large-1b
"""

from __future__ import annotations

import argparse

import numpy as np

from cueball.dataset import BilliardsData
from cueball.evaluate import _teacher_forced, angle_error_deg
from cueball.predictors import ModelPredictor, get
from cueball.windows import is_rectangle

BINS = ((0, 1), (1, 5), (5, 10), (10, 20), (20, 40), (40, 80), (80, 1000), (1000, 10**9))
NEVER = 10**6
"""'Frames since a wall was in view' of frames before any wall was in view."""


def rows(pred: ModelPredictor, data: BilliardsData, batch: int = 64) -> np.ndarray:
    """``(R, 5)``: (walls-in-view axes, frames since a wall was in view, t+1 angle, t+20 angle,
    predicted / true speed at t+1) per scored frame."""
    half = pred.window.glimpse_world / 2
    h = pred.horizon
    out = []
    for shard in data.shards:
        if shard.n_balls != 1:
            raise SystemExit("a 1-ball dataset is needed")
        for a in range(0, shard.n_sequences, batch):
            js = list(range(a, min(shard.n_sequences, a + batch)))
            n_t = int(max(shard.lengths[j] for j in js))
            pos = np.stack([shard.frames(j)[np.minimum(np.arange(n_t), shard.lengths[j] - 1)]
                            for j in js])
            u = _teacher_forced(pred, shard, js, pos)[:, :, 0]  # (B, T, h, 2)
            for b, j in enumerate(js):
                table = shard.table(j)
                if not is_rectangle(table):
                    raise SystemExit("rectangular tables only")
                length = int(shard.lengths[j])
                p = pos[b, :length, 0]
                lo, hi = table.min(0), table.max(0)
                near_x = np.minimum(p[:, 0] - lo[0], hi[0] - p[:, 0]) < half
                near_y = np.minimum(p[:, 1] - lo[1], hi[1] - p[:, 1]) < half
                axes = near_x.astype(int) + near_y.astype(int)
                since, last = np.zeros(length, int), None
                for t in range(length):
                    if axes[t]:
                        last = t
                    since[t] = NEVER if last is None else t - last
                disp = np.diff(p, axis=0)  # disp[t] = u_{t+1}
                for t in range(1, length - h):
                    true1, true_h = disp[t], disp[t + h - 1]
                    if np.linalg.norm(true1) < 1e-9:
                        continue
                    out.append((axes[t], since[t], angle_error_deg(u[b, t, 0], true1),
                                angle_error_deg(u[b, t, h - 1], true_h),
                                np.linalg.norm(u[b, t, 0]) / np.linalg.norm(true1)))
    return np.array(out, dtype=np.float64)


def table(r: np.ndarray, h: int) -> list[str]:
    head = f"| share | t+1 angle | t+{h} angle | predicted / true speed (t+1, median) |"
    lines = ["| walls in view " + head, "|---|---|---|---|---|"]

    def line(name: str, m: np.ndarray) -> str:
        return (f"| {name} | {m.mean():.1%} | {r[m, 2].mean():.1f} | {r[m, 3].mean():.1f} | "
                f"{np.median(r[m, 4]):.2f} |")

    for axes, name in ((2, "an x-wall and a y-wall"), (1, "walls of one axis only"), (0, "none")):
        if (r[:, 0] == axes).any():
            lines.append(line(name, r[:, 0] == axes))
    lines += ["", "| frames since a wall was in view " + head, "|---|---|---|---|---|"]
    for lo, hi in BINS:
        m = (r[:, 1] >= lo) & (r[:, 1] < hi)
        if m.any():
            name = ("none yet (since the push)" if lo >= 1000 else
                    str(lo) if hi == lo + 1 else f"{lo}-{hi - 1}")
            lines.append(line(name, m))
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", help="a checkpoint or shipped:NAME")
    ap.add_argument("data", help="a 1-ball dataset of rectangular tables")
    args = ap.parse_args()
    try:
        pred, data = get(args.model), BilliardsData(args.data)
    except ValueError as exc:  # a missing or unreadable checkpoint or dataset
        raise SystemExit(f"blank_glimpse_diagnosis: {exc}") from None
    if not isinstance(pred, ModelPredictor) or pred.window.kind != "oc":
        raise SystemExit("an object-centric checkpoint is needed")
    r = rows(pred, data)
    print(f"{args.model} on {args.data}: {len(r)} scored frames")
    print("\n".join(table(r, pred.horizon)))


if __name__ == "__main__":
    main()
