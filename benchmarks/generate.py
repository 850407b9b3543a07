"""Sequences per second of `cueball generate`, 1 and 2 worker processes, 1, 3 and 6 balls.

Each row generates a `rect` dataset (paper defaults: lengths U[20, 200], forces U[30k, 80k] N)
into a temporary folder, end to end (sampling, simulation, HDF5 writing). Reference, measured in
the same run: the 1-worker time, so the 2-worker column is a ratio (parallel speed-up). The last
line runs the paper's full 10 000-sequence 1-ball set with all cores, against the 2-minute target.

    python benchmarks/generate.py            # full table and the 10 000-sequence run
    python benchmarks/generate.py --quick    # small sets only
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from cueball.generate import GenerateConfig, generate


def timed(cfg: GenerateConfig, workers: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        generate(cfg, tmp, workers=workers)
        return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    n = 400 if args.quick else 2000
    cores = os.cpu_count() or 1
    print(f"{'balls':>5} {'sequences':>9} {'1 worker seq/s':>15} {'2 workers seq/s':>16} "
          f"{'speed-up':>9}")
    for balls in (1, 3, 6):
        cfg = GenerateConfig(family="rect", balls=balls, sequences=n, seed=0)
        one, two = timed(cfg, 1), timed(cfg, 2)
        print(f"{balls:5d} {n:9d} {n / one:15.0f} {n / two:16.0f} {one / two:8.2f}x", flush=True)
    if not args.quick:
        cfg = GenerateConfig(family="rect", balls=1, sequences=10_000, seed=0)
        t = timed(cfg, cores)
        print(f"\npaper-size 1-ball rect set, 10 000 sequences, {cores} workers: {t:.1f} s "
              f"(target < 120 s: {'MET' if t < 120 else 'NOT MET'}, {120 / t:.1f}x margin)")


if __name__ == "__main__":
    main()
