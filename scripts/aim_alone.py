"""The planner's aimed start executed alone, with no model and no search: per task, the share
of trials within 10 / 25 / 50 px (docs/planning.md, "What the aimed start already knows").

    python scripts/aim_alone.py [--trials 100] [--seeds 0,77]

It is the reference for every planning figure at an aimed start (``PlanConfig.start = "aim"``):
a learned model planned from there can only add to or take from this geometry.
"""

from __future__ import annotations

import argparse

import numpy as np

from cueball.plan import PlanConfig, force_of
from cueball.tasks import TASKS, aim_direction, execute, make_trial


def aim_alone(task: str, seed: int, trials: int) -> np.ndarray:
    """% of ``trials`` of ``seed`` within 10 / 25 / 50 px, each pushed once along the task's
    aim at half the force range (the aimed start's mean)."""
    cfg = PlanConfig.for_task(task)
    hits = np.zeros(3)
    for i in range(trials):
        trial = make_trial(cfg, seed, i)
        aim = aim_direction(cfg, trial)
        out = execute(cfg, trial, force_of(np.array([np.arctan2(aim[1], aim[0]) / np.pi, 0.5]),
                                           cfg))
        hits += [out["hit_10"], out["hit_25"], out["hit_50"]]
    return 100 * hits / trials


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seeds", default="0,77")
    args = ap.parse_args()
    for task in TASKS:
        for seed in (int(s) for s in args.seeds.split(",")):
            rates = " / ".join(f"{h:.0f}" for h in aim_alone(task, seed, args.trials))
            print(f"{task} seed {seed}: the aim alone {rates} %")


if __name__ == "__main__":
    main()
