"""Training throughput per preset on this machine, and the share of a step spent rendering.

For each preset a real training step (``cueball.train``: draw the windows, render the inputs,
forward, loss, backward, clip, AdamW) is timed on a small generated 1-ball `rect` dataset, with
the time of the rendering inside it measured separately in the same steps. Printed: windows/s,
ms per step, and render time / step time as a ratio. The `paper` preset (227-px AlexNet layout)
is meant for a GPU; on this CPU it is timed over fewer steps.

    python benchmarks/train.py            # debug, cpu, paper
    python benchmarks/train.py --quick    # debug and cpu, fewer steps
    python benchmarks/train.py --precision  # cpu OC with and without bf16 autocast, the ratio
    python benchmarks/train.py --cushion    # cpu IOC on 3 balls with and without the locality
                                            # through one cushion, the ratio
    python benchmarks/train.py --outcome    # the same with and without the preset's outcome
                                            # head (trusting, since 2026-12-24)
    python benchmarks/train.py --own        # the same with and without each ball's own
                                            # course (and `push`, which needs it)
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

import cueball.train as T
from cueball.generate import GenerateConfig, generate


def measure(preset: str, kind: str, data: Path, steps: int, out: Path, sets: dict | None = None,
            **train) -> tuple[float, float]:
    """Median step time and median render time (s) over ``steps`` steps after one warm-up;
    ``train``: ``TrainConfig`` overrides (e.g. ``bf16=False``), ``sets``: ``--set`` ones."""
    run = T.resolve(kind, preset, data, sets=sets, steps=steps + 1, workers=0, **train)
    r = T._Run(run, out, resume=False)
    render_times, step_times = [], []
    original = T.render_inputs

    def timed_render(*args, **kwargs):
        t0 = time.perf_counter()
        x = original(*args, **kwargs)
        render_times.append(time.perf_counter() - t0)
        return x

    T.render_inputs = timed_render
    try:
        it = r.batches(r.train_set, 0, steps + 1)
        for i in range(steps + 1):
            t0 = time.perf_counter()
            batch = next(it)
            loss, _ = r.forward(batch)
            r.opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(r.model.parameters(), run.train.clip)
            r.opt.step()
            if i:  # the first step warms up
                step_times.append(time.perf_counter() - t0)
    finally:
        T.render_inputs = original
    return float(np.median(step_times)), float(np.median(render_times[1:]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--precision", action="store_true",
                        help="only the cpu preset's OC step with bf16 autocast and in float32")
    parser.add_argument("--cushion", action="store_true",
                        help="only the cpu preset's IOC step with and without courses through "
                             "one cushion")
    parser.add_argument("--outcome", action="store_true",
                        help="only the cpu preset's IOC step with and without the per-horizon "
                             "contact head")
    parser.add_argument("--own", action="store_true",
                        help="only the cpu preset's IOC step with and without each ball's own "
                             "course")
    parser.add_argument("--rules", action="store_true",
                        help="only the cpu preset's IOC step with and without rest, steady, "
                        "exact and recover")
    args = parser.parse_args()
    if args.rules:
        rules()
        return
    if args.precision:
        precision()
        return
    if args.cushion:
        cushion()
        return
    if args.outcome:
        outcome()
        return
    if args.own:
        own()
        return
    plan = [("debug", 10), ("cpu", 5 if args.quick else 12)]
    if not args.quick:
        plan.append(("paper", 2))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"{'preset':7} {'model':5} {'batch':>5} {'ms/step':>9} {'windows/s':>10} "
          f"{'render ms':>10} {'render/step':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        generate(GenerateConfig(family="rect", balls=1, sequences=200, seed=0), data, workers=1)
        for preset, steps in plan:
            for kind in ("oc", "fc"):
                step, render = measure(preset, kind, data, steps, Path(tmp) / f"{preset}-{kind}")
                batch = T.PRESETS[preset].train.batch
                print(f"{preset:7} {kind:5} {batch:5d} {step * 1e3:9.0f} {batch / step:10.1f} "
                      f"{render * 1e3:10.1f} {render / step:11.1%}", flush=True)


def precision(steps: int = 12) -> None:
    """The ``cpu`` preset's OC step with bf16 autocast against float32, in the same run; the
    preset itself picks bf16 only where :func:`cueball.train.native_bf16` says the device has
    it."""
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; native bf16 on this "
          f"CPU: {T.native_bf16('cpu')} (the cpu preset resolves OC to bf16="
          f"{T.resolve('oc', 'cpu', 'x').train.bf16})")
    batch = T.PRESETS["cpu"].train.batch
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        generate(GenerateConfig(family="rect", balls=1, sequences=200, seed=0), data, workers=1)
        rate = {}
        for bf16 in (True, False):
            step, _ = measure("cpu", "oc", data, steps, Path(tmp) / f"bf16-{bf16}", bf16=bf16)
            rate[bf16] = batch / step
            print(f"cpu oc, bf16 autocast {bf16!s:5}: {step * 1e3:6.0f} ms/step, "
                  f"{rate[bf16]:6.1f} windows/s", flush=True)
    print(f"float32 / bf16 windows/s: {rate[False] / rate[True]:.2f}x")


def cushion(steps: int = 10) -> None:
    """The ``cpu`` preset's IOC step on 3-ball worlds with its locality (courses through one
    cushion, 24 frames ahead) against the locality of before (straight courses, 20 frames)."""
    _ioc_ratio("through one cushion", None,
               {"model": {"relation": {"cushion": False, "reach_frames": 20.0}}}, steps)


def outcome(steps: int = 10) -> None:
    """The ``cpu`` preset's IOC step on 3-ball worlds with its per-horizon contact head
    (``relation.outcome``, and ``trust`` as the preset has it) against the preset's IOC without
    it (``"outcome": false`` turns ``trust`` off too)."""
    # A --set of the relation keeps the preset's fields it does not name.
    _ioc_ratio("with the outcome head", {"model": {"relation": {"outcome": True}}},
               {"model": {"relation": {"outcome": False}}}, steps)


def own(steps: int = 10) -> None:
    """The ``cpu`` preset's IOC step on 3-ball worlds with each ball's own course and ``push``
    (as the preset has them) against the preset's IOC without them (``"own": false`` turns
    ``push`` off too)."""
    _ioc_ratio("with the own course", None, {"model": {"relation": {"own": False}}}, steps)


def rules(steps: int = 10) -> None:
    """The ``cpu`` preset's IOC step on 3-ball worlds with ``rest``, ``steady``, ``exact`` and
    ``recover`` (as the preset has them; no weights) against the preset's IOC without them."""
    _ioc_ratio("the rules", None, {"model": {"relation": {
        "rest": False, "steady": False, "exact": False, "recover": False}}}, steps)


def _ioc_ratio(what: str, with_sets: dict | None, without_sets: dict | None,
               steps: int) -> None:
    """The ``cpu`` IOC step on 3-ball worlds configured by ``with_sets`` and ``without_sets``
    (None: the preset as it is), in the same run, alternating so that a drift of the machine's
    speed falls on both; the ratio of their median step times."""
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    batch = T.PRESETS["cpu"].kind_train["ioc"]["batch"]
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        generate(GenerateConfig(family="rect", balls=3, sequences=200, seed=0), data, workers=1)
        times = {True: [], False: []}
        for rep in range(2):
            for on in (True, False):
                step, _ = measure("cpu", "ioc", data, steps, Path(tmp) / f"{on}-{rep}",
                                  with_sets if on else without_sets)
                times[on].append(step)
        for on in (True, False):
            step = float(np.median(times[on]))
            print(f"cpu ioc, 3 balls, {what} {on!s:5}: {step * 1e3:6.0f} ms/step, "
                  f"{batch / step:6.1f} world windows/s", flush=True)
    ratio = np.median(times[True]) / np.median(times[False])
    print(f"step time with / without ({what}): {ratio:.3f}x")


if __name__ == "__main__":
    main()
