"""How many of the ball-ball contacts that the near-collision scores count could IOC's locality
hear when the prediction is made (docs/multiball.md, "What t+20 asks for").

    python scripts/heard_contacts.py data/test/rect-3b [--sequences 300] [--horizons 1,5,20]
        [--reach-frames 20] [--model shipped:ioc-rect-3b]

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
  line before the meeting (what such a locality could hear at most if no third event intervenes);
- *also after one ball-ball impact*: heard through one cushion (bounce first), or one of the
  pair is first struck by a third ball on straight courses, and its course after that elastic
  impact (masses as the discs' areas) meets the other within the reach, counted from now (what
  a locality that follows a chain of two ball-ball contacts could hear at most).

``--reach-frames`` replaces ``REACH_FRAMES`` (how far ahead a straight or mirrored course is
heard), to measure what a longer horizon of the locality would hear. ``--model`` also prints,
per class (heard on straight courses, through one cushion, after one impact, unheard; the first
that hears a target) and per target frame from the contact (-4 .. 4), a model's mean angle error
at the target, forecast ``H`` frames before it
from the true frames (as ``cueball evaluate`` scores the near-collision group, ball-ball
contacts only). ``--course`` (with ``--model``) compares, on the targets heard on straight
courses, the model with the course's own outcome (:func:`course_errors`).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from cueball.dataset import BilliardsData
from cueball.models import REACH_FRAMES, REACH_PX, contact_frames, impact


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


def _chained(p: np.ndarray, u: np.ndarray, r: np.ndarray, i: int, k: int,
             reach_frames: float) -> bool:
    """Whether ball ``i`` or ``k`` is struck first by a third ball on straight courses, and then
    goes on to meet the other of the two within ``reach_frames`` of now (``p``, ``u``: every
    ball's centre and motion now)."""
    for a, b in ((i, k), (k, i)):  # a is struck, then meets b
        for j in range(len(r)):
            if j in (a, b):
                continue
            t1 = _frames(p[j] - p[a], u[j] - u[a], r[a] + r[j])
            if t1 >= reach_frames:
                continue
            change = impact(torch.tensor(p[j] - p[a])[None], torch.tensor(u[j] - u[a])[None],
                            torch.tensor([[t1]]), r[j], r[a], 1.0)[0, 2:].numpy()
            pa, ua = p[a] + u[a] * t1, u[a] + change  # a just after it is struck
            t2 = _frames(p[b] + u[b] * t1 - pa, u[b] - ua, r[a] + r[b])
            if t1 + t2 < reach_frames:
                return True
    return False


CLASSES = ("straight", "one cushion", "after an impact", "unheard")
"""What first hears a target, in the order tried: straight courses, one cushion (the bounce
first), one ball-ball impact first; ``unheard`` if none does."""


def classify(shard, j: int, horizon: int, reach_frames: float = REACH_FRAMES
             ) -> list[tuple[int, int, int, int, str, bool]]:
    """Every target of sequence ``j`` at ``horizon``: ``(frame t of the prediction, ball,
    target frame, the contact's frame, class in CLASSES, heard by an unchecked mirror
    image)``."""
    p, r = shard.frames(j), shard.radii[j]
    verts = shard.table(j)
    lo, hi = verts.min(0), verts.max(0)
    u = np.diff(p, axis=0, prepend=p[:1])
    out = []
    for f, a, b in shard.seq_events(j).astype(int):
        if b < 0:  # a wall
            continue
        for i, k in ((a, b), (b, a)):
            for target in range(f - 4, f + 5):
                t = target - horizon
                if t < 1 or target >= len(p):
                    continue
                reach = r[i] + r[k]
                now = (_frames(p[t, k] - p[t, i], u[t, k] - u[t, i], reach) < reach_frames
                       or np.linalg.norm(p[t, k] - p[t, i]) - reach < REACH_PX)
                images = [(_frames(q - p[t, i], w - u[t, i], reach), hit)
                          for q, w, hit in _mirrors(p[t, k], u[t, k], lo, hi, r[k])]
                images += [(_frames(p[t, k] - q, u[t, k] - w, reach), hit)
                           for q, w, hit in _mirrors(p[t, i], u[t, i], lo, hi, r[i])]
                mirror = now or min(m for m, _ in images) < reach_frames
                if now:
                    cls = CLASSES[0]
                elif any(m < reach_frames and hit < m for m, hit in images):
                    cls = CLASSES[1]
                elif _chained(p[t], u[t], r, i, k, reach_frames):
                    cls = CLASSES[2]
                else:
                    cls = CLASSES[3]
                out.append((t, i, target, f, cls, mirror))
    return out


def _sequences(data: BilliardsData, sequences: int):
    for shard in data.shards:
        for j in range(min(sequences, len(shard.radii))):
            yield shard, j
        sequences -= len(shard.radii)
        if sequences <= 0:
            break


def heard(data: BilliardsData, horizon: int, sequences: int, reach_frames: float = REACH_FRAMES
          ) -> tuple[int, float, float, float, float]:
    """(targets, share heard, share heard through one cushion, the same with the bounce before
    the meeting, that or after one ball-ball impact) at ``horizon``."""
    rows = [x for shard, j in _sequences(data, sequences)
            for x in classify(shard, j, horizon, reach_frames)]
    n = max(len(rows), 1)
    cls = [c for *_, c, _ in rows]
    shares = [sum(c in CLASSES[: k + 1] for c in cls) / n for k in range(3)]
    return len(rows), shares[0], sum(m for *_, m in rows) / n, shares[1], shares[2]


def _forecasts(data: BilliardsData, model: str, horizon: int, sequences: int,
               reach_frames: float):
    """The targets of :func:`classify` that move, each with the model's ``horizon``-frame
    forecast for it, teacher-forced along the true sequence as the protocol scores it: yields
    (shard, sequence, its frames, the forecast ``(2,)``, classify's row)."""
    from cueball.evaluate import _teacher_forced
    from cueball.predictors import get

    pred_of = get(model)
    if horizon > pred_of.horizon:
        raise SystemExit(f"{model} forecasts {pred_of.horizon} frames, not {horizon}")
    for shard, j in _sequences(data, sequences):
        pos = shard.frames(j)
        u_hat = _teacher_forced(pred_of, shard, [j], pos[None])[0]  # (T, N, h, 2)
        speed = np.linalg.norm(shard.frames(j, field="velocities"), axis=-1)  # (T, N)
        for row in classify(shard, j, horizon, reach_frames):
            t, ball, target = row[:3]
            if speed[target, ball] > 1e-9:
                yield shard, j, pos, u_hat[t, ball, horizon - 1], row


def errors(data: BilliardsData, model: str, horizon: int, sequences: int,
           reach_frames: float = REACH_FRAMES) -> dict[str | int, tuple[int, float]]:
    """Per class of :data:`CLASSES`, and per offset of the target from its contact's frame
    (-4 .. 4): (moving targets, the model's mean angle error, degrees) of its ``horizon``-frame
    forecast (:func:`_forecasts`)."""
    from cueball.evaluate import angle_error_deg

    sums: dict[str | int, list] = {c: [0, 0.0] for c in (*CLASSES, *range(-4, 5))}
    for _, _, pos, forecast, (_, ball, target, f, cls, _) in _forecasts(
            data, model, horizon, sequences, reach_frames):
        err = float(angle_error_deg(forecast, pos[target, ball] - pos[target - 1, ball]))
        for key in (cls, target - f):
            sums[key][0] += 1
            sums[key][1] += err
    return {c: (n, e / max(n, 1)) for c, (n, e) in sums.items()}


def _fold(x: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The motion at ``x`` of a ball that went straight with motion ``v`` in the box
    ``lo``-``hi`` (its centre's), folded in the walls: each axis flips with every bounce."""
    span = hi - lo
    return np.where((x - lo) % (2 * span) > span, -v, v)


def course_errors(data: BilliardsData, model: str, horizon: int, sequences: int,
                  reach_frames: float = REACH_FRAMES) -> dict[tuple, tuple[int, float, float]]:
    """The targets heard on straight courses (``classify``), grouped by whether the straight
    course's contact frame is within 1.5 of the true one (``timed``), whether the pair met
    another ball or a wall before it (``first``), and whether the target lies after it: per
    group (targets, the model's mean angle error, that of the course's own outcome -- the motion
    at the forecast plus the elastic change at the predicted contact, then folded in the walls),
    degrees. Where the course is timed and nothing comes first, the course's outcome is what
    the simulator does, but for walls met after the contact (not folded in for the other)."""
    from cueball.evaluate import angle_error_deg

    sums: dict[tuple, list] = {}
    seen = None
    for shard, j, p, forecast, (t, i, target, f, cls, _) in _forecasts(
            data, model, horizon, sequences, reach_frames):
        if cls != CLASSES[0]:
            continue
        if seen != (id(shard), j):  # the sequence's motions, tables and events, once
            seen, r, verts = (id(shard), j), shard.radii[j], shard.table(j)
            u = np.diff(p, axis=0, prepend=p[:1])
            events = shard.seq_events(j).astype(int)
        k = next(e[1] if e[2] == i else e[2] for e in events if e[0] == f and i in e[1:])
        d, du = p[t, k] - p[t, i], u[t, k] - u[t, i]
        c = _frames(d, du, r[i] + r[k])
        v, at = u[t, i], p[t, i] + u[t, i] * horizon
        if c < horizon:
            change = impact(torch.tensor(d)[None], torch.tensor(du)[None],
                            torch.tensor([[c]]), r[k], r[i], 1.0)[0, 2:].numpy()
            v = u[t, i] + change
            at = p[t, i] + u[t, i] * c + v * (horizon - c)
        v = _fold(at, v, verts.min(0) + r[i], verts.max(0) - r[i])
        first = any(t < e[0] < f and ({e[1], e[2]} & {i, k}) for e in events)
        key = ("timed" if abs(t + c - f) <= 1.5 else "mistimed",
               "something first" if first else "nothing first",
               "after" if target > f else "before or at")
        row = sums.setdefault(key, [0, 0.0, 0.0])
        row[0] += 1
        row[1] += float(angle_error_deg(forecast, u[target, i]))
        row[2] += float(angle_error_deg(v, u[target, i]))
    return {key: (n, a / n, b / n) for key, (n, a, b) in sorted(sums.items())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data")
    ap.add_argument("--sequences", type=int, default=300)
    ap.add_argument("--horizons", default="1,5,20")
    ap.add_argument("--reach-frames", type=float, default=REACH_FRAMES)
    ap.add_argument("--model", help="also the mean angle error of this model's forecast per "
                    "class, e.g. shipped:ioc-rect-3b")
    ap.add_argument("--course", action="store_true", help="with --model: on the targets heard "
                    "on straight courses, the model against the course's own outcome")
    args = ap.parse_args()
    data = BilliardsData(args.data)
    for h in (int(x) for x in args.horizons.split(",")):
        total, now, cushion, strict, chain = heard(data, h, args.sequences, args.reach_frames)
        print(f"{args.data} t+{h}: {total} targets near a ball-ball contact; heard {now:.2f}, "
              f"heard through one cushion {cushion:.2f} (the bounce first: {strict:.2f}; "
              f"also after one ball-ball impact: {chain:.2f})")
        if args.model:
            for key, (n, err) in errors(data, args.model, h, args.sequences,
                                        args.reach_frames).items():
                what = key if isinstance(key, str) else f"{key:+d} frames from the contact"
                print(f"  {args.model} t+{h}, {what}: {n} moving targets, {err:.1f} degrees")
        if args.model and args.course:
            for key, (n, err, course) in course_errors(data, args.model, h, args.sequences,
                                                       args.reach_frames).items():
                print(f"  heard straight, {', '.join(key)}: {n} targets, {args.model} "
                      f"{err:.1f} degrees, the course's outcome {course:.1f}")


if __name__ == "__main__":
    main()
