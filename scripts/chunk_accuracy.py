"""Chunked imagination's accuracy (docs/planning.md, "Budgets"): mean position error (px) at frames
5 / 20 / 60 of 100 fresh worlds imagined with chunks of k = 1, 2, 4, 8 frames, per shipped model.

    python scripts/chunk_accuracy.py
"""

from __future__ import annotations

import time

import numpy as np

from cueball.families import sample_world
from cueball.imagination import imagine, position_error
from cueball.physics import simulate
from cueball.predictors import get


def main() -> None:
    for spec, balls in (("shipped:oc-rect-1b", 1), ("shipped:ioc-rect-3b", 3)):
        pred = get(spec)
        rng = np.random.default_rng(424242)
        worlds = [sample_world("rect", balls, rng) for _ in range(100)]
        true = np.stack([simulate(w, 60).positions[0] for w in worlds])
        for k in (1, 2, 4, 8):
            t = time.perf_counter()
            err = position_error(imagine(pred, worlds, 60, chunk=k), true)
            print(f"{spec} chunk {k}: " + ", ".join(f"frame {f} {v:.1f} px" for f, v in err.items())
                  + f" ({time.perf_counter() - t:.1f} s)", flush=True)


if __name__ == "__main__":
    main()
