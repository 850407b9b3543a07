"""Planning budgets (issue 31): each task's default budget (``PlanConfig.for_task``) against the
old one (a broad start, 16 x 10, frame by frame),
for the shipped 1-ball OC model, with the Oracle at the old budget as the reference measured in
the same run.

Figures, each printed as a ratio to the Oracle's in the same mode:

- **alone**: ``--alone`` reach trials of seed 0 planned one by one (``lockstep=1``), median
  seconds per shot (target: the default <= 4x the Oracle's shot);
- **lockstep**: ``--trials`` trials of seed 0 side by side, per task (target: <= 6x the
  Oracle's lockstep time), with the hit rates of every budget.

    python benchmarks/plan_budget.py                      # reach and bank, 100 trials, 20 alone
    python benchmarks/plan_budget.py --tasks reach --trials 20 --alone 5 \
        --budget start:aim,population:32,generations:4 --budget chunk:1
                                                          # candidates instead of the default
    python benchmarks/plan_budget.py --model runs/small   # another 1-ball model at the new
                                                          # budget (the old one stays shipped's)
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import torch

from cueball.checkpoint import shipped_checkpoint
from cueball.plan import PlanConfig, run_plan
from cueball.predictors import ModelPredictor, Oracle, get

OLD = {"start": "broad", "population": 16, "generations": 10, "patience": 0, "chunk": 1}
"""The budget before issue 31 (still reachable: ``cueball plan --start broad --population 16
--generations 10 --patience 0 --chunk 1``)."""


def _budget(cfg: PlanConfig) -> str:
    return (f"{cfg.start} {cfg.population} x {cfg.generations}"
            + (f", patience {cfg.patience}" if cfg.patience else "")
            + (f", chunk {cfg.chunk}" if cfg.chunk > 1 else ""))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", default="reach,bank")
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--alone", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0, help="the lockstep trials' seed")
    ap.add_argument("--budget", action="append", default=None,
                    help="FIELD:VALUE,... over PlanConfig: a budget to compare, over the task's "
                         "default (repeatable: each is measured in the same run; default: the "
                         "default itself)")
    ap.add_argument("--model", default=None,
                    help="the model planned at the new budget (default: the shipped 1-ball OC; "
                         "the old budget always plans with that)")
    args = ap.parse_args()
    candidates = [{k: (v if k == "start" else int(v)) for k, v in
                   (f.split(":") for f in text.split(",") if f)} for text in args.budget or [""]]
    oc = ModelPredictor.load(shipped_checkpoint())
    new_model = oc if args.model is None else get(args.model, horizon=1)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; shipped oc-rect-1b"
          + ("" if args.model is None else f"; new budget with {args.model}"))
    for task in args.tasks.split(","):
        news = [dataclasses.replace(PlanConfig.for_task(task), **c) for c in candidates]
        old = dataclasses.replace(news[0], **OLD)
        print(f"{task}: old budget {_budget(old)}; "
              + "; ".join(f"budget {i}: {_budget(c)}" for i, c in enumerate(news)))
        runs = [("oracle", Oracle(1), old), ("oc-old", oc, old)]
        runs += [(f"budget {i}", new_model, c) for i, c in enumerate(news)]
        if task == "reach":
            times = {}
            for name, pred, cfg in runs:
                res = run_plan(name, cfg, args.alone, seed=0, predictor=pred, lockstep=1)
                times[name] = res["summary"]["median_seconds_per_trial"]
            o = times["oracle"]
            print(f"  one shot alone (median of {args.alone}): oracle {o:.2f} s; oc old budget "
                  f"{times['oc-old']:.2f} s ({times['oc-old'] / o:.2f}x the oracle)")
            for name, _, _ in runs[2:]:
                print(f"    {name}: {times[name]:.2f} s ({times[name] / o:.2f}x the oracle; "
                      f"{times['oc-old'] / times[name]:.1f}x faster than the old budget)")
        walls, hits = {}, {}
        for name, pred, cfg in runs:
            t = time.perf_counter()
            res = run_plan(name, cfg, args.trials, seed=args.seed, predictor=pred)
            walls[name] = time.perf_counter() - t
            s = res["summary"]
            hits[name] = " / ".join(f"{100 * s[f'hit_{p}']:.0f}" for p in (10, 25, 50))
        o = walls["oracle"]
        print(f"  {args.trials} trials of seed {args.seed} in lockstep: oracle {o:.1f} s; oc old "
              f"budget {walls['oc-old']:.1f} s ({walls['oc-old'] / o:.2f}x), "
              f"hits {hits['oc-old']} %")
        for name, _, _ in runs[2:]:
            print(f"    {name}: {walls[name]:.1f} s ({walls[name] / o:.2f}x the oracle), hits "
                  f"{hits[name]} %")


if __name__ == "__main__":
    main()
