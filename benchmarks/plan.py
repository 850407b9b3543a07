"""Planning speed: a whole table of trials in lockstep, and one shot alone, for the shipped OC
model against the Oracle measured in the same run.

Workload: ``reach`` (and ``bank``, ``intercept``) trials of seed 0 with the default CMA-ES budget
(population 16, 10 generations). Two figures per method:

- **lockstep**: ``--trials`` trials planned side by side (``run_plan``'s default: every trial's
  population of a generation imagined in one batch), wall seconds for all of them;
- **alone**: the first ``--alone`` trials planned one by one (``lockstep=1``), median seconds per
  shot.

Reference: the Oracle (CMA-ES on the simulator itself, through the same imagination loop) on the
same trials and in the same mode; printed as OC / Oracle ratios. Targets (issue 14, this 2-core
CPU): 100 reach trials in <= 60 s; one shot <= 1 s, i.e. <= 4x the Oracle's.

A third figure bounds the single shot from below: the **network floor**, the OC network's
forward pass alone (no glimpse drawn, no planner) at one population (16 candidates times the
balls of a trial's world, one frame, with an LSTM state), times the predictor steps a shot took
(the alone trials' median ``imagined_frames``, plus the observed frames before the push each
generation steps through, for intercept): what one shot would cost if drawing the glimpses and
everything else were free. It is an upper estimate of that ideal only in that later steps of
a generation have fewer live candidates.

    python benchmarks/plan.py                  # reach: 100 trials in lockstep, 5 alone
    python benchmarks/plan.py --tasks reach,bank,intercept --trials 20 --alone 3
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from cueball.checkpoint import shipped_checkpoint
from cueball.plan import PlanConfig, run_plan
from cueball.predictors import ModelPredictor, Oracle
from cueball.tasks import make_trial


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", default="reach")
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--alone", type=int, default=5)
    ap.add_argument("--threads", type=int, default=None,
                    help="torch threads (default: torch's own)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    oc = ModelPredictor.load(shipped_checkpoint())
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; shipped oc-rect-1b")
    for task in args.tasks.split(","):
        cfg = PlanConfig(task=task)
        row = {}
        for name, pred in (("oracle", Oracle(1)), ("oc", oc)):
            t = time.perf_counter()
            many = run_plan(name, cfg, args.trials, seed=0, predictor=pred)
            wall = time.perf_counter() - t
            alone = run_plan(name, cfg, args.alone, seed=0, predictor=pred, lockstep=1)
            same = sum(a == b for a, b in zip(alone["trials"], many["trials"][: args.alone],
                                               strict=True))
            row[name] = (wall, alone["summary"]["median_seconds_per_trial"], same,
                         many["summary"], alone["trials"])
        (ow, oa, osame, _, _), (cw, ca, csame, csum, ctrials) = row["oracle"], row["oc"]
        # A step runs the network on every (candidate, ball) pair, over the observed frames
        # before the push too (intercept).
        trial = make_trial(cfg.resolve(oc), 0, 0)
        steps = float(np.median([t["imagined_frames"] for t in ctrials])) + (
            cfg.generations * (len(trial.past) - 1))
        rows = cfg.population * trial.world.n_balls
        net = network_time(oc, rows)
        print(f"{task}: {args.trials} trials in lockstep: oracle {ow:.1f} s, oc {cw:.1f} s "
              f"(oc / oracle {cw / ow:.2f}x; oc hits {100 * csum['hit_10']:.0f} / "
              f"{100 * csum['hit_25']:.0f} / {100 * csum['hit_50']:.0f} %); one shot alone "
              f"(median of {args.alone}): oracle {oa:.2f} s, oc {ca:.2f} s (oc / oracle "
              f"{ca / oa:.2f}x); records equal alone and in lockstep: oracle {osame}/"
              f"{args.alone}, oc {csame}/{args.alone}")
        print(f"{task}: network floor of one shot: {steps:.0f} steps x {1e3 * net:.2f} ms (the "
              f"OC network alone at {rows} rows: {cfg.population} candidates x "
              f"{trial.world.n_balls} balls) = {steps * net:.2f} s = "
              f"{steps * net / oa:.2f}x the oracle's shot (the shot itself: {ca / oa:.2f}x)")


def network_time(oc: ModelPredictor, rows: int, repeats: int = 200) -> float:
    """Seconds of one forward pass of ``oc``'s network for ``rows`` candidates, one frame, with
    an LSTM state: what a predictor step costs beside drawing its inputs."""
    cfg = oc.model.config
    x = torch.rand(rows, cfg.in_channels, cfg.image_px, cfg.image_px)
    if oc.channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    x, f = x[:, None], torch.zeros(rows, 1, 2)
    with torch.no_grad():
        _, state = oc.model(x, f)
        for _ in range(5):
            oc.model(x, f, state)
        t = time.perf_counter()
        for _ in range(repeats):
            oc.model(x, f, state)
    return (time.perf_counter() - t) / repeats


if __name__ == "__main__":
    main()
