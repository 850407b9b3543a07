"""Choose the planner's time weight on a tuning seed (1, not the reported 0): hit rates of a
predictor per weight, the trials identical for every weight.

    python scripts/tune_time_weight.py reach shipped:oc-rect-1b 60 0 0.25 0.5 1 2 3
    python scripts/tune_time_weight.py intercept repro/runs/oc-2b/model.safetensors 60 0 0.5 1 2
"""

from __future__ import annotations

import argparse

from cueball.plan import PlanConfig, run_plan
from cueball.predictors import get
from cueball.tasks import THRESHOLDS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("task", choices=("reach", "intercept"))
    ap.add_argument("model", help="checkpoint, shipped:NAME, oracle or cv")
    ap.add_argument("trials", type=int)
    ap.add_argument("weights", type=float, nargs="+", help="time weights (px per frame)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    pred = get(args.model, horizon=1)
    for w in args.weights:
        cfg = PlanConfig(task=args.task, time_weight=w)
        s = run_plan(pred.kind, cfg, args.trials, args.seed, pred, workers=args.workers)["summary"]
        hits = " / ".join(f"{100 * s[f'hit_{p}']:.0f}" for p in THRESHOLDS)
        coll = f", collided {100 * s['collided']:.0f} %" if "collided" in s else ""
        print(f"{args.task} {args.model} w {w:g}: within 10 / 25 / 50 px {hits} %{coll}, mean "
              f"closest {s['mean_min_distance']:.1f} px, median {s['median_seconds_per_trial']:.2f}"
              " s per shot", flush=True)


if __name__ == "__main__":
    main()
