"""Where a learned predictor's imagination step spends its time, at the batch sizes planning uses.

One ``ModelPredictor.step`` of the shipped 1-ball OC model (what imagination and the planner call
once per frame) for B candidate worlds, and its parts measured alone: drawing the new glimpses
(the step's prepared ``StepInputs``; and ``render_inputs``, which draws the same bits from
scratch, as its reference), the network (and its convolutions alone), the rest. Reference,
measured in the same run: the same step at 16 candidates (one CMA-ES population, a shot
planned alone); printed as the cost per candidate and its ratio to the reference.

    python benchmarks/predict_step.py                 # B = 16 and 1600, torch's threads
    python benchmarks/predict_step.py --sizes 16,400,1600 --threads 1
    python benchmarks/predict_step.py --sizes 16 --compile   # torch.compile of the network too
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from cueball.checkpoint import shipped_checkpoint
from cueball.inputs import render_inputs
from cueball.plan import PlanConfig
from cueball.predictors import ModelPredictor
from cueball.tasks import force_of, make_trial


def _time(fn, repeats: int) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t) / repeats


def measure(oc: ModelPredictor, b: int, repeats: int, compiled: bool = False) -> dict:
    cfg = PlanConfig()
    worlds = [make_trial(cfg, 0, i % 100).start for i in range(b)]
    pos = np.stack([w.positions for w in worlds])  # (B, 1, 2)
    forces = np.zeros_like(pos)
    forces[:, 0] = force_of(np.random.default_rng(0).uniform([-1, 0], [1, 1], (b, 2)), cfg)
    state = oc.reset(worlds)
    u, state = oc.step(state, pos, forces)
    box = {"state": state, "u": u}

    def step():
        box["u"], box["state"] = oc.step(box["state"], pos + box["u"][:, :, 0], None)

    total = _time(step, repeats)
    st = box["state"]
    b_idx, _ = st["pairs"]
    states = {**st["static"], "positions": torch.from_numpy(pos[b_idx][:, None])}
    p = torch.from_numpy(pos[b_idx])
    render = _time(lambda: st["inputs"](p), repeats)
    scratch = _time(lambda: render_inputs(states, oc.one, device=oc.device), repeats)
    new = render_inputs(states, oc.one, device=oc.device)[:, 0]
    x = torch.cat([new] * oc.window.history, 1)[:, None]  # (M, 1, K * C, P, P)
    if oc.channels_last:
        x = x.flatten(0, 1).contiguous(memory_format=torch.channels_last).view(x.shape)
    f = torch.zeros(len(b_idx), 1, 2)
    with torch.no_grad():
        net = _time(lambda: oc.model(x, f, st["lstm"]), repeats)
        conv = _time(lambda: oc.model.backbone(x.flatten(0, 1)), repeats)
        out = {"step": total, "render": render, "scratch": scratch, "network": net,
               "convs": conv}
        if compiled:  # torch.compile (inductor) of the network, static shapes
            t = time.perf_counter()
            fast = torch.compile(oc.model, dynamic=False)
            fast(x, f, st["lstm"])
            out["compile_s"] = time.perf_counter() - t
            out["network_compiled"] = _time(lambda: fast(x, f, st["lstm"]), repeats)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="16,1600")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--compile", action="store_true",
                    help="also time the network under torch.compile (needs a C++ compiler)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    oc = ModelPredictor.load(shipped_checkpoint())
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; shipped oc-rect-1b")
    ref = measure(oc, 16, args.repeats, args.compile)
    for b in [int(x) for x in args.sizes.split(",")]:
        m = ref if b == 16 else measure(oc, b, args.repeats, args.compile)
        rest = m["step"] - m["render"] - m["network"]
        per = m["step"] / b
        print(f"B={b}: step {1e3 * m['step']:.2f} ms = {1e6 * per:.1f} us per candidate "
              f"({per / (ref['step'] / 16):.2f}x the B=16 reference); glimpses "
              f"{1e3 * m['render']:.2f} ms (from scratch {1e3 * m['scratch']:.2f} ms, "
              f"{m['render'] / m['scratch']:.2f}x), network {1e3 * m['network']:.2f} ms "
              f"(convolutions {1e3 * m['convs']:.2f}), rest {1e3 * rest:.2f} ms")
        if "network_compiled" in m:
            print(f"  torch.compile: network {1e3 * m['network_compiled']:.2f} ms "
                  f"({m['network_compiled'] / m['network']:.2f}x eager; compiled in "
                  f"{m['compile_s']:.1f} s)")


if __name__ == "__main__":
    main()
