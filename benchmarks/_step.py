"""One real training step of a model preset, shared by the render and loader benchmarks.

The model, precision (bf16 autocast) and memory format (channels_last) are those of
``cueball.train`` for the preset; one step is forward, the paper's loss, backward, gradient
clipping and AdamW, on a batch of the preset's input shape ``(batch, W, C, P, P)``.
"""

from __future__ import annotations

import time

import torch

import cueball.train as T
from cueball.models import DisplacementNet


def preset_step(preset: str = "cpu", kind: str = "oc"):
    """``(step, run)``: ``step(x=None, forces=None)`` runs one training step of ``preset``'s
    ``kind`` model on the given inputs, or on a fixed random batch; ``run`` is its RunConfig."""
    run = T.resolve(kind, preset, data="")
    cfg, b = run.train, run.train.batch
    torch.manual_seed(0)
    model = DisplacementNet(run.model)
    if cfg.channels_last:
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    w, h = run.window.length, run.window.horizon
    x0 = torch.rand(b, w, *run.window.input_shape()[1:])  # (B, W, C, P, P)
    f0 = torch.zeros(b, w, 2)  # (B, W, 2)
    f0[:, 0] = torch.randn(b, 2) * 50_000.0
    target = torch.randn(b, w, h, 2)  # (B, W, h, 2)
    mask = torch.ones(b, w, h, dtype=torch.bool)

    def step(x=None, forces=None):
        x = x0 if x is None else x
        if cfg.channels_last:
            x = x.flatten(0, 1).contiguous(memory_format=torch.channels_last).view(x.shape)
        opt.zero_grad(set_to_none=True)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
            pred, _ = model(x, f0 if forces is None else forces)
        num, den = T.prediction_error(pred, target, mask, run.model.velocity_scale)
        (num / den).backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
        opt.step()

    return step, run


def timings(fn, repeats: int) -> list[float]:
    """Seconds of ``repeats`` calls of ``fn`` after one warm-up call."""
    fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out
