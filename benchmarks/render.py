"""Glimpses per second of cueball's renderer, against one training step of the `cpu` OC model.

Workload: grey and RGB glimpses (600 world px; 64 px in the table, the `cpu` preset's 32 px for
the training-step share) of 8-wall polygon tables (U, T and notched shapes, whose walls are
axis-aligned; convex 8-gons for oblique walls) with 3 balls, each glimpse fixating one ball,
rendered in torch on this machine's CPU, for a few batch sizes and dtypes. Reference, measured in
the same run: one real training step (forward, loss, backward, clipping, AdamW; bf16 autocast and
channels_last as the preset trains) of the `cpu` preset's OC model (benchmarks/_step.py) on a
batch of its input shape. The rendering cost of that step is the time to draw the distinct
glimpses its batch needs (each (ball, frame) once: W frames plus K - 1 earlier ones to fill the
first stacks). Target: render time < 20 % of step time.

    python benchmarks/render.py            # the full table
    python benchmarks/render.py --quick    # fewer rows and repeats, for a smoke run
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from _step import preset_step, timings
from cueball.families import sample_world
from cueball.render import render_glimpses
from cueball.scene import Scene


def polygon_worlds(n: int, rng: np.random.Generator, shapes=("U", "T", "notch")) -> list:
    """n worlds of 3 balls on 8-vertex polygon tables of the given shapes."""
    worlds = []
    while len(worlds) < n:
        shape = shapes[len(worlds) % len(shapes)]
        w = sample_world("polygon", 3, rng, shape=shape)
        if w.table.n_vertices == 8:
            worlds.append(w)
    return worlds


def glimpse_batch(worlds: list, n: int, rng: np.random.Generator, dtype=torch.float32):
    """A scene of n items (worlds repeated, balls jittered) and each item's fixated centre."""
    base = Scene.from_worlds(worlds, dtype=dtype)
    sc = base.take(np.arange(n) % len(worlds))
    jitter = torch.from_numpy(rng.uniform(-20, 20, (n, 3, 2))).to(dtype)
    sc = sc.with_positions(sc.positions + jitter)
    return sc, sc.positions[torch.arange(n), torch.from_numpy(rng.integers(0, 3, n))]


def best_time(fn, repeats: int) -> float:
    return min(timings(fn, repeats))


def step_render(worlds: list, rng: np.random.Generator, run):
    """Drawing the B x (W + K - 1) distinct glimpses of one training batch of ``run`` (grey,
    float32), a closure."""
    win, n_w = run.window, run.train.batch
    n_t = win.window + win.history - 1
    picked = [worlds[i % len(worlds)] for i in range(n_w)]
    base = Scene.from_worlds(picked)
    vel = torch.from_numpy(np.stack([w.initial_velocities() for w in picked]))
    t = torch.arange(n_t, dtype=torch.float64)[None, :, None, None]
    pos = base.positions[:, None].double() + t * vel[:, None]  # (B, W+K-1, 3, 2), straight lines
    frames = base.frames(pos)  # B * (W + K - 1) items
    ball = torch.from_numpy(rng.integers(0, 3, n_w)).repeat_interleave(n_t)
    centers = frames.positions[torch.arange(len(ball)), ball]
    return lambda: render_glimpses(frames, centers, win.glimpse_world, win.glimpse_px,
                                   color="grey")


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rows and repeats")
    args = parser.parse_args()
    repeats = 2 if args.quick else 5
    sizes = (256, 1024) if args.quick else (256, 1024, 4096)
    rng = np.random.default_rng(0)
    worlds = polygon_worlds(64, rng)
    tables = {"axis": worlds, "oblique": polygon_worlds(64, rng, ("convex",))}
    print(f"cueball renderer, torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"CPU; 64 px glimpses of 600 px, 3 balls, 8-wall polygon tables; best of {repeats}")
    print("tables: axis = U, T, notched (axis-aligned walls, the separable fast path); "
          "oblique = convex 8-gons")
    print(f"{'tables':>7} {'batch':>6} {'color':>5} {'dtype':>9} {'ms':>9} {'glimpses/s':>11}")
    rows = [("axis", b, c, torch.float32) for b in sizes for c in ("grey", "rgb")]
    rows += [("oblique", 1024, c, torch.float32) for c in ("grey", "rgb")]
    rows += [("axis", 1024, "grey", torch.float64), ("axis", 1024, "grey", torch.bfloat16)]
    for kind, n, color, dtype in rows:
        sc, centers = glimpse_batch(tables[kind], n, rng, dtype)
        sec = best_time(lambda sc=sc, c=centers, col=color: render_glimpses(
            sc, c, 600.0, 64, color=col), repeats)
        name = str(dtype).removeprefix("torch.")
        print(f"{kind:>7} {n:6d} {color:>5} {name:>9} {sec * 1e3:9.1f} {n / sec:11,.0f}",
              flush=True)
    print("(bfloat16 is shown for speed only: it cannot place balls to sub-pixel precision)")

    step, run = preset_step("cpu", "oc")
    render = step_render(worlds, rng, run)
    fresh = best_time(render, repeats)
    step()  # warm-up
    # Interleaved as in training; on a shared or throttled CPU this is the sustained figure.
    pairs = [(timed(render), timed(step)) for _ in range(2 if args.quick else 4)]
    r_med, s_med = (float(np.median(x)) for x in zip(*pairs, strict=True))
    win = run.window
    n_g = run.train.batch * (win.window + win.history - 1)
    print(f"\n`cpu` preset OC training step, batch {run.train.batch} windows x {win.window} "
          f"frames of {win.input_shape()[1:]} inputs, medians:")
    print(f"  step (forward, loss, backward, AdamW)     {s_med * 1e3:9.1f} ms")
    print(f"  render {n_g} glimpses, interleaved        {r_med * 1e3:9.1f} ms")
    print(f"  render {n_g} glimpses, alone (best)       {fresh * 1e3:9.1f} ms")
    ratio = r_med / s_med
    verdict = "meets" if ratio < 0.2 else "MISSES"
    print(f"  render / step = {ratio:.1%} (alone: {fresh / s_med:.1%}): {verdict} the target "
          f"(< 20 %)")


if __name__ == "__main__":
    main()
