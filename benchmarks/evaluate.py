"""Evaluation throughput: sequences/s of the shipped cpu-preset OC model under the protocol.

Workload: a 1-ball and a 3-ball rect test set (generated into a temporary folder), scored by
:func:`cueball.evaluate.evaluate` with the shipped OC checkpoint: the default teacher-forced fast
path (``fast=True``: whole sequences of many balls rendered and run in large batches), and CV.

References, measured in the same run on the same sequences: the step-by-step path through the
predictor interface (``fast=False``: one rendered image per ball and frame, one LSTM step per
frame, batched over sequences and balls -- what imagination uses), and the unbatched path (every
(sequence, ball) on its own as one whole-sequence window, the provisional evaluation's way).
Printed: sequences/s and ball-sequences/s of each, the ratios, and the projected time of the
whole ``--suite paper`` (from its ball-sequence count and the measured fast rate).

    python benchmarks/evaluate.py            # 200 sequences per set
    python benchmarks/evaluate.py --quick    # 40
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from cueball.checkpoint import shipped_checkpoint
from cueball.dataset import BilliardsData
from cueball.evaluate import TEST_SETS, evaluate
from cueball.generate import GenerateConfig, generate
from cueball.predictors import ConstantVelocity, ModelPredictor
from cueball.suite import paper_entries
from cueball.windows import WindowDataset


def unbatched(pred: ModelPredictor, data: BilliardsData, n: int) -> None:
    ds = WindowDataset(data, pred.window, samples=1, render=True)
    with torch.no_grad():
        for seq in range(n):
            shard, j = data.locate(seq)
            for ball in range(shard.n_balls):
                item = ds.window(seq, ball, 0, length=int(shard.lengths[j]))
                pred.model(item["inputs"][None], item["forces"][None])


def suite_ball_sequences() -> int:
    """Ball-sequences the learned models score in ``--suite paper``."""
    total = 0
    for e in paper_entries():
        if e.model != "cv":
            ts = TEST_SETS[e.test]
            total += ts.sequences * ts.balls
    return total


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    n = 40 if args.quick else 200
    pred = ModelPredictor.load(shipped_checkpoint())
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; OC = shipped "
          f"{shipped_checkpoint().name}; {n} sequences per set")
    rates = []
    with tempfile.TemporaryDirectory() as tmp:
        for balls in (1, 3):
            out = Path(tmp) / f"{balls}b"
            generate(GenerateConfig(family="rect", balls=balls, sequences=n, seed=99), out,
                     workers=1)
            data = BilliardsData(out)
            frames = int(sum(s.lengths.sum() for s in data.shards))
            t = time.perf_counter()
            evaluate(pred, data)
            t_b = time.perf_counter() - t
            t = time.perf_counter()
            evaluate(pred, data, fast=False)
            t_s = time.perf_counter() - t
            t = time.perf_counter()
            evaluate(ConstantVelocity(), data)
            t_cv = time.perf_counter() - t
            m = max(4, n // 10)
            t = time.perf_counter()
            unbatched(pred, data, m)
            t_u = (time.perf_counter() - t) * n / m
            rates.append(n * balls / t_b)
            print(f"rect {balls}b: {frames} frames; OC fast {n / t_b:.1f} seq/s "
                  f"({n * balls / t_b:.1f} ball-seq/s); step-by-step {n / t_s:.1f} seq/s "
                  f"(fast is {t_s / t_b:.2f}x); unbatched {n / t_u:.1f} seq/s (measured on {m}; "
                  f"fast is {t_u / t_b:.2f}x); CV {n / t_cv:.0f} seq/s")
    total = suite_ball_sequences()
    rate = min(rates)
    print(f"--suite paper: {total} learned ball-sequences; at {rate:.1f} ball-seq/s "
          f"= {total / rate / 60:.1f} min (+ CV and test-set generation)")


if __name__ == "__main__":
    main()
