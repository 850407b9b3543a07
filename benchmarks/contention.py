"""Training speed alone and beside one busy CPU process (issue 32, item 5: honest timings).

A 2-core machine running one other CPU-bound job leaves training one core. If training then
runs at much less than half its speed alone, its threads are fighting (OpenMP workers spinning
while they wait, two pools of 2 threads on 2 cores). This times the real entry point,
``cueball train --kind oc --preset cpu`` on a small generated 1-ball dataset, for a few steps:
alone, and beside a spinning Python process, under each thread setting -- libgomp's default
(workers spin a while before they sleep), the passive wait policy the CLI sets since
(``OMP_WAIT_POLICY=PASSIVE``), and one thread -- and prints steps/s and the ratio busy / alone.

    python benchmarks/contention.py [--steps 40]

Run it alone: nothing else may use the CPU while it measures.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

VARIANTS = {
    "spin (libgomp)": {"GOMP_SPINCOUNT": "300000"},  # libgomp's default: spin, then sleep
    "passive": {},  # cueball's default (the CLI sets OMP_WAIT_POLICY=PASSIVE)
    "1 thread": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
}
"""Thread settings tried: name -> environment variables for the training process."""


def timed_train(data: Path, out: Path, steps: int, env: dict) -> float:
    """Wall seconds of ``cueball train`` for ``steps`` steps (its start-up included)."""
    cmd = [sys.executable, "-m", "cueball", "--quiet", "train", "--kind", "oc", "--preset",
           "cpu", "--data", str(data), "--out", str(out), "--steps", str(steps)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env={**os.environ, **env})
    return time.perf_counter() - t0


def rate(data: Path, tmp: Path, name: str, steps: int, env: dict) -> float:
    """Steps/s of training itself: the time of ``steps`` steps less that of 2 (start-up and
    the first steps' warm-up cancel)."""
    long = timed_train(data, tmp / f"{name}-long", steps, env)
    short = timed_train(data, tmp / f"{name}-short", 2, env)
    return (steps - 2) / (long - short)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=40)
    args = parser.parse_args()
    print(f"{os.cpu_count()} CPUs; cueball train --kind oc --preset cpu, {args.steps} steps")
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        data = tmp / "data"
        subprocess.run([sys.executable, "-m", "cueball", "--quiet", "generate", "--family",
                        "rect", "--balls", "1", "--sequences", "200", "--seed", "0", "--out",
                        str(data)], check=True)
        print(f"{'threads':14} {'alone steps/s':>14} {'busy steps/s':>13} {'busy / alone':>13}")
        for name, env in VARIANTS.items():
            alone = rate(data, tmp, f"{name}-alone".replace(" ", "_"), args.steps, env)
            spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
            try:
                busy = rate(data, tmp, f"{name}-busy".replace(" ", "_"), args.steps, env)
            finally:
                spinner.kill()
                spinner.wait()
            print(f"{name:14} {alone:14.2f} {busy:13.2f} {busy / alone:13.2f}", flush=True)


if __name__ == "__main__":
    main()
