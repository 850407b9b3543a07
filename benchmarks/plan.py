"""Planning speed: seconds per planned shot for the shipped OC model, against the Oracle.

Workload: ``reach`` and ``hit`` trials (seed 0) planned with the default CMA-ES budget
(population 16, 10 generations: 160 imagined rollouts of the task's horizon per shot, one
batched imagination per generation). Reference, measured in the same run on the same trials:
the Oracle (CMA-ES on the simulator itself, through the same imagination loop), and CV.
Planning runs with one torch thread (``run_plan``'s default); ``--threads-too`` also plans OC
with torch's own thread count, as a second reference. Printed: median seconds per shot and the
OC / Oracle ratio (target for OC: under 5 s), with the frames imagined per shot (fewer than
generations x horizon when the rollouts stop early).

    python benchmarks/plan.py            # 10 trials per task
    python benchmarks/plan.py --quick    # 3
"""

from __future__ import annotations

import argparse

import torch

from cueball.plan import PlanConfig, run_plan
from cueball.predictors import ConstantVelocity, ModelPredictor, Oracle
from cueball.checkpoint import shipped_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--threads-too", action="store_true",
                    help="also plan OC with torch's thread count")
    args = ap.parse_args()
    n = 3 if args.quick else 10
    oc = ModelPredictor.load(shipped_checkpoint())
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; {n} trials per task")
    for task in ("reach", "hit"):
        cfg = PlanConfig(task=task)
        times, frames = {}, {}
        runs = [("oracle", Oracle(1), 1), ("cv", ConstantVelocity(1), 1), ("oc", oc, 1)]
        if args.threads_too:
            runs.append(("oc", oc, None))
        for name, pred, threads in runs:
            res = run_plan(name, cfg, n, seed=0, predictor=pred, threads=threads)
            key = name if threads == 1 else f"{name} ({res['summary']['threads']} threads)"
            times[key] = res["summary"]["median_seconds_per_trial"]
            frames[key] = sum(r["imagined_frames"] for r in res["trials"]) / n
        print(f"{task} (horizon {cfg.horizon}, population {cfg.population} x "
              f"{cfg.generations} generations, OC time weight {cfg.resolve(oc).time_weight}): "
              "median s/shot "
              + ", ".join(f"{k} {v:.2f}" for k, v in times.items())
              + f"; oc / oracle {times['oc'] / times['oracle']:.2f}x; frames imagined per shot "
              + ", ".join(f"{k} {v:.0f}" for k, v in frames.items())
              + f" (of {cfg.generations * cfg.horizon})")


if __name__ == "__main__":
    main()
