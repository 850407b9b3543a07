"""Planning speed: seconds per planned shot for the shipped OC model, against the Oracle.

Workload: ``reach`` and ``hit`` trials (seed 0) planned with the default CMA-ES budget
(population 16, 10 generations: 160 imagined rollouts of the task's horizon per shot, one
batched imagination per generation). Reference, measured in the same run on the same trials:
the Oracle (CMA-ES on the simulator itself, through the same imagination loop), and CV.
Printed: median seconds per shot and the OC / Oracle ratio (target for OC: under 5 s).

    python benchmarks/plan.py            # 10 trials per task
    python benchmarks/plan.py --quick    # 3
"""

from __future__ import annotations

import argparse

import torch

from cueball.plan import PlanConfig, run_plan
from cueball.predictors import ConstantVelocity, ModelPredictor, Oracle
from cueball.train import shipped_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    n = 3 if args.quick else 10
    oc = ModelPredictor.load(shipped_checkpoint())
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; {n} trials per task")
    for task in ("reach", "hit"):
        cfg = PlanConfig(task=task)
        times = {}
        for name, pred in (("oracle", Oracle(1)), ("cv", ConstantVelocity(1)),
                           ("oc", oc)):
            s = run_plan(name, cfg, n, seed=0, predictor=pred)["summary"]
            times[name] = s["median_seconds_per_trial"]
        print(f"{task} (horizon {cfg.horizon}, population {cfg.population} x "
              f"{cfg.generations} generations): median s/shot oracle {times['oracle']:.2f}, "
              f"cv {times['cv']:.2f}, oc {times['oc']:.2f}; oc / oracle "
              f"{times['oc'] / times['oracle']:.2f}x")


if __name__ == "__main__":
    main()
