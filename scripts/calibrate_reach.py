"""Choose the reach task's horizon: the Random baseline's accuracy per horizon, against the
paper's Random (3 / 14 / 23 % within 10 / 25 / 50 px): python scripts/calibrate_reach.py [TRIALS]"""

from __future__ import annotations

import sys

import numpy as np

from cueball.plan import PlanConfig, run_plan
from cueball.tasks import THRESHOLDS

PAPER = {10: 0.03, 25: 0.14, 50: 0.23}


def main() -> None:
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    print(f"{trials} trials per horizon; paper Random: 3 / 14 / 23 %")
    for horizon in (10, 20, 30, 40, 50, 60, 65, 70, 80):
        s = run_plan("random", PlanConfig(task="reach", horizon=horizon), trials, seed=0)["summary"]
        acc = [s[f"hit_{p}"] for p in THRESHOLDS]
        gap = float(np.sum([(a - PAPER[p]) ** 2 for a, p in zip(acc, THRESHOLDS, strict=True)]))
        print(f"horizon {horizon:3d}: " + " / ".join(f"{100 * a:4.1f}" for a in acc)
              + f" %   (squared gap to the paper {gap:.4f})")


if __name__ == "__main__":
    main()
