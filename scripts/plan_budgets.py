"""Planning quality and effort of several CMA-ES budgets on one task (issue 31's table in
docs/planning.md): hit rates, the mean network steps of a shot and wall seconds per budget.

    python scripts/plan_budgets.py reach shipped:oc-rect-1b 40 1 \\
        base= aim3=start:aim,generations:3 aim32g4=start:aim,population:32,generations:4

Each budget is NAME=FIELD:VALUE,... over PlanConfig's fields (empty: the defaults). Tune on
seed 1, never on seed 0 (the reported one).
"""

from __future__ import annotations

import sys
import time

from cueball.plan import PlanConfig, run_plan
from cueball.predictors import get


def _value(key: str, text: str):
    if key == "start":
        return text
    return float(text) if "." in text else int(text)


def main(argv: list[str]) -> None:
    task, spec, n, seed = argv[0], argv[1], int(argv[2]), int(argv[3])
    pred = get(spec, horizon=1)
    for item in argv[4:]:
        name, _, fields = item.partition("=")
        kw = {k: _value(k, v) for k, v in (f.split(":") for f in fields.split(",") if f)}
        t = time.perf_counter()
        res = run_plan(spec, PlanConfig(task=task, **kw), n, seed, pred)
        s = res["summary"]
        steps = sum(r["imagined_frames"] for r in res["trials"]) / n
        rates = " / ".join(f"{100 * s[f'hit_{p}']:.0f}" for p in (10, 25, 50))
        extra = "".join(f", {k} {100 * s[k]:.0f} %" for k in ("collided", "contact",
                                                              "wall_contact") if k in s)
        print(f"{task} seed {seed} {name}: {rates} %{extra}; {steps:.0f} steps a shot; "
              f"{time.perf_counter() - t:.1f} s", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
