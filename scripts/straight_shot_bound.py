"""How close a straight shot (no bounce) can bring the ball to each reach target.

    python scripts/straight_shot_bound.py docs/results/plan/reach-cv.json

Reads the trials of a reach plan JSON (rectangular tables) and, per trial, finds the closest the
ball's centre can come to the target along a straight line before touching a wall, within the
horizon at the largest force (plan JSONs are made without friction). Where that is within p px,
a constant-velocity model that adds the push's F / m imagines a winning shot exactly, so with a
good enough optimiser it can plan like the Oracle; what CV imagines wrongly is every candidate
that bounces.
"""

from __future__ import annotations

import json
import sys

import numpy as np


def straight_best(trial: dict, horizon: int, f_max: float) -> float:
    """Closest approach (px) of a bounce-free straight shot to the target."""
    verts = np.array(trial["table"])
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    i = trial["ball"]
    r, m = trial["radii"][i], trial["masses"][i]
    p, g = np.array(trial["positions"][i]), np.array(trial["target"])
    reachable = np.clip(g, lo + r, hi - r)  # the nearest point the centre can occupy
    dist, travel = float(np.linalg.norm(reachable - p)), horizon * f_max / m
    end = reachable if dist <= travel else p + (reachable - p) / dist * travel
    return float(np.linalg.norm(g - end))


def main() -> None:
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    doc = json.loads(open(sys.argv[1]).read())
    if doc["task"] != "reach":
        raise SystemExit("needs a reach plan JSON")
    if doc["config"].get("family", "rect") not in ("rect", "rect-large"):
        raise SystemExit("this bound is for the axis-aligned rectangles of rect and rect-large")
    f_max = doc["config"]["force_range"][1]
    best = np.array([straight_best(t, doc["horizon"], f_max) for t in doc["trials"]])
    got = np.array([t["min_distance"] for t in doc["trials"]])
    print(f"{len(best)} trials, horizon {doc['horizon']}, method {doc['method']}")
    for p in (10, 25, 50):
        print(f"  within {p:2d} px: a straight shot can {np.mean(best <= p):6.1%}, "
              f"{doc['method']} got {np.mean(got <= p):6.1%}")


if __name__ == "__main__":
    main()
