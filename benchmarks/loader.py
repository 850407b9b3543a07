"""Training windows per second through a DataLoader, against one `cpu`-preset OC training step.

Workload: OC windows of the `cpu` preset (20 frames, stacks of 4 grey 32 px glimpses of 600 world
px, horizon 20, a quarter starting at the push) of a 1-ball and a 3-ball rect dataset generated
into a temporary folder, in batches of the preset's size (50), through
``torch.utils.data.DataLoader`` with 0 and 2 workers, by three paths:

- ``item``:   ``render=True, render_batches=False``: each item draws its 23 glimpses (one call);
- ``batch``:  ``render=True`` (default): a DataLoader batch draws its 50 x 23 glimpses in one call
              in the worker (``WindowDataset.__getitems__``);
- ``main``:   ``render=False``: items carry states; ``render_inputs`` draws the collated batch in
              the main process in one call (the path for rendering on the model's device).

Reference, measured in the same run: one real training step of the `cpu` preset's OC model
(benchmarks/_step.py: forward, loss, backward, clipping, AdamW, bf16 autocast) on a batch of it.
Printed: windows/s, loader time per batch, its ratio to the step time, and (train-like) the time
per batch of loading + stepping together, which shows how much of the loading the workers hide.

    python benchmarks/loader.py            # 300 sequences per dataset, more batches
    python benchmarks/loader.py --quick    # a short smoke run
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, default_collate

from _step import preset_step, timings
from cueball.dataset import BilliardsData
from cueball.generate import GenerateConfig, generate
from cueball.inputs import render_inputs
from cueball.windows import WindowDataset

STEP, RUN = preset_step("cpu", "oc")
BATCH = RUN.train.batch
CFG = RUN.window
PATHS = {  # name -> WindowDataset keyword arguments
    "item": {"render": True, "render_batches": False},
    "batch": {"render": True, "render_batches": True},
    "main": {"render": False},
}


def median_time(fn, repeats: int) -> float:
    return float(np.median(timings(fn, repeats)))


def render_alone(data: BilliardsData, repeats: int) -> tuple[float, float]:
    """Seconds to draw one batch's inputs: per-item calls vs one batched call (states ready)."""
    per_item = WindowDataset(data, CFG, samples=BATCH, seed=1, render=False)
    items = [per_item[i] for i in range(BATCH)]
    states = [it["states"] for it in items]
    singles = [{k: v[None] for k, v in s.items()} for s in states]
    batch = default_collate(states)

    def item_calls():
        for s in singles:
            render_inputs(s, CFG, device="cpu")

    return (median_time(item_calls, repeats),
            median_time(lambda: render_inputs(batch, CFG, device="cpu"), repeats))


def loader(data: BilliardsData, path: str, workers: int, batches: int, seed: int = 0):
    ds = WindowDataset(data, CFG, samples=BATCH * (batches + 1), seed=seed, **PATHS[path])
    return DataLoader(ds, batch_size=BATCH, num_workers=workers,
                      prefetch_factor=2 if workers else None)


def inputs_of(batch: dict) -> torch.Tensor:
    return batch["inputs"] if "inputs" in batch else render_inputs(batch, CFG, device="cpu")


def time_loader(data, path: str, workers: int, batches: int, step=None):
    """Seconds per batch after the first (worker start-up excluded): total, and the part spent
    waiting for the loader's inputs (with ``step``, a training step runs on every batch)."""
    it = iter(loader(data, path, workers, batches))
    first = next(it)
    if step is not None:
        step(inputs_of(first), first["forces"])
    wait = 0.0
    t0 = time.perf_counter()
    for _ in range(batches):
        t1 = time.perf_counter()
        batch = next(it)
        x = inputs_of(batch)
        wait += time.perf_counter() - t1
        if step is not None:
            step(x, batch["forces"])
    return (time.perf_counter() - t0) / batches, wait / batches


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sequences and batches")
    parser.add_argument("--sequences", type=int, default=None, help="per dataset (300)")
    args = parser.parse_args()
    sequences = args.sequences or (100 if args.quick else 300)
    batches, repeats = (3, 2) if args.quick else (8, 3)
    train_batches = 2 if args.quick else 4
    print(f"cueball training windows, torch {torch.__version__}, {torch.get_num_threads()} "
          f"threads (workers use 1 each), CPU; OC windows of {CFG.window} frames, stacks of "
          f"{CFG.history} grey {CFG.glimpse_px} px glimpses, horizon {CFG.horizon}; batch {BATCH}")
    with tempfile.TemporaryDirectory() as tmp:
        datasets = {}
        for balls in (1, 3):
            t0 = time.perf_counter()
            out = Path(tmp) / f"rect-{balls}"
            generate(GenerateConfig(family="rect", balls=balls, sequences=sequences, seed=0),
                     out, workers=1)
            datasets[balls] = BilliardsData(out)
            print(f"generated rect, {balls} ball(s), {sequences} sequences in "
                  f"{time.perf_counter() - t0:.1f} s")

        step = STEP
        step_s = median_time(step, repeats + 2)
        print(f"\n`cpu` OC training step on ({BATCH}, {CFG.window}, *{CFG.input_shape()[1:]}): "
              f"{step_s * 1e3:.0f} ms (median of {repeats + 2})")

        n_g = BATCH * (CFG.window + CFG.history - 1)
        print(f"\nRendering one batch's inputs alone ({n_g} glimpses; median of "
              f"{repeats}):")
        print(f"{'balls':>5} {'threads':>7} {f'{BATCH} item calls':>14} {'1 batched call':>15} "
              f"{'item/batched':>13}")
        findings, rows = [], {}
        main_threads = torch.get_num_threads()
        for threads in sorted({1, main_threads}):
            torch.set_num_threads(threads)
            for balls, data in datasets.items():
                item_s, batch_s = render_alone(data, repeats)
                findings.append(item_s / batch_s)
                print(f"{balls:5d} {threads:7d} {item_s * 1e3:11.0f} ms {batch_s * 1e3:12.0f} ms "
                      f"{item_s / batch_s:12.2f}x", flush=True)
        torch.set_num_threads(main_threads)

        print(f"\nThrough a DataLoader (batch {BATCH}; {batches} timed batches after the first):")
        print(f"{'balls':>5} {'path':>6} {'workers':>7} {'windows/s':>10} {'ms/batch':>9} "
              f"{'load/step':>10}")
        for balls, data in datasets.items():
            for path in PATHS:
                for workers in (0, 2):
                    sec, _ = time_loader(data, path, workers, batches)
                    rows[balls, path, workers] = BATCH / sec
                    print(f"{balls:5d} {path:>6} {workers:7d} {BATCH / sec:10.0f} "
                          f"{sec * 1e3:9.0f} {sec / step_s:10.1%}", flush=True)

        step_s = median_time(step, repeats)  # again, just before: the CPU's speed drifts
        print(f"\nTrain-like: load + training step per batch, 3 balls, {train_batches} timed "
              "batches; "
              f"step alone now {step_s * 1e3:.0f} ms; wait = time blocked on the loader "
              "(+ render_inputs for main); overhead = total / step alone - 1:")
        print(f"{'path':>6} {'workers':>7} {'ms/batch':>9} {'wait ms':>8} {'overhead':>9}")
        for path in PATHS:
            for workers in (0, 2):
                sec, wait = time_loader(datasets[3], path, workers, train_batches, step)
                print(f"{path:>6} {workers:7d} {sec * 1e3:9.0f} {wait * 1e3:8.0f} "
                      f"{sec / step_s - 1:9.1%}", flush=True)

    speed = float(np.median(findings))
    n_g = BATCH * (CFG.window + CFG.history - 1)
    faster = "one batched call is" if speed > 1 else "per-item calls are"
    print(f"\nFinding: {faster} faster on this CPU: {BATCH} per-item calls take "
          f"{speed:.2f}x the time of one batched call of {n_g} glimpses (median over datasets "
          "and thread counts).")
    for balls in datasets:
        (_, path, workers), best = max(((k, v) for k, v in rows.items() if k[0] == balls),
                                       key=lambda kv: kv[1])
        print(f"Fastest loader, {balls} ball(s): {path} with {workers} workers, {best:.0f} "
              "windows/s.")


if __name__ == "__main__":
    main()
