"""Command-line start-up (issue 32: ``cueball --version`` and ``cueball CMD --help`` under 0.5 s):
median wall seconds of each command over ``--repeats`` runs, and its ratio to a bare
``python -c pass`` measured in the same run (the interpreter's own start-up).

    python benchmarks/cli_startup.py
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

COMMANDS = (["--version"], ["simulate", "--help"], ["train", "--help"], ["plan", "--help"],
            ["serve", "--help"])


def _seconds(argv: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    bare = _seconds([sys.executable, "-c", "pass"], args.repeats)
    print(f"python -c pass: {bare:.3f} s (the reference)")
    for cmd in COMMANDS:
        s = _seconds([sys.executable, "-m", "cueball", *cmd], args.repeats)
        print(f"cueball {' '.join(cmd)}: {s:.3f} s ({s / bare:.1f}x python's start-up; "
              f"target 0.5 s: {'met' if s <= 0.5 else 'missed'})")


if __name__ == "__main__":
    main()
