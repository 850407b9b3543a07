"""Would a forecast built from the model's own rollout do better at long horizons than its direct
20-frame forecast (docs/multiball.md, "What t+20 asks for")?

    python scripts/rollout_forecast.py shipped:ioc-rect-3b data/test/rect-3b [--sequences 100]

At every frame t the protocol scores the displacements a predictor forecasts for t+1 .. t+h. The
*direct* forecast is the model's own (one look at frame t). The *rollout* forecast observes frame
t as the direct one does, then imagines: it moves the balls by its first predicted step, observes
the imagined frame (new glimpses, new messages), and so on, h - 1 times; its forecast for t+k is
the first step predicted at imagined frame t+k-1. Both are scored by ``cueball.evaluate``'s
protocol on the same sequences (its reference path, frame by frame through the predictor
interface). Printed: angle error (degrees) at t+1 / t+5 / t+10 / t+20, overall | near
collisions, and the seconds each took. The rollout is ``cueball.predictors.RolloutForecast``
(``cueball evaluate --model rollout:SPEC``).
"""

from __future__ import annotations

import argparse
import time

from cueball.dataset import BilliardsData
from cueball.evaluate import evaluate
from cueball.predictors import RolloutForecast, get

HORIZONS = (1, 5, 10, 20)


def _row(r: dict) -> str:
    h = r["horizons"]
    cells = [" / ".join(f"{r[g]['angle_deg'][h.index(k)]:.1f}" for k in HORIZONS)
             for g in ("overall", "near_collision")]
    return " | ".join(cells)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", help="a model spec, e.g. shipped:ioc-rect-3b or a run's file")
    ap.add_argument("data", help="a test set folder")
    ap.add_argument("--sequences", type=int, default=100, help="the first N sequences")
    args = ap.parse_args()
    data = BilliardsData(args.data)
    model = get(args.model)
    seqs = range(min(args.sequences, data.n_sequences))
    for name, pred in (("direct", model), ("rollout", RolloutForecast(model, model.horizon))):
        t0 = time.perf_counter()
        r = evaluate(pred, data, sequences=seqs, fast=False)
        print(f"{name:8s} {_row(r)}   ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
