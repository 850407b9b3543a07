"""Dataset generation: sample worlds, simulate them exactly, write HDF5 shards.

Every sequence draws from its own generator ``np.random.default_rng([seed, index])``: the world
(table, ball positions, shades, forces) and then its length. Sequences are simulated in batches,
and a batched simulation is bit-identical to one world at a time, so the output depends on
``(seed, index)`` alone, never on ``--workers``, the batch size or the sharding.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cueball.checks import check_int
from cueball.dataformat import Sequences, shard_name, write_shard
from cueball.families import FAMILIES, FORCE_RANGE, sample_world
from cueball.fileio import locked_output
from cueball.physics import MAX_FRAMES, PhysicsConfig, check_force_range, pack, simulate_packed
from cueball.world import DEFAULT_RADIUS, MAX_BALLS

__all__ = ["CHUNK", "GOLDEN", "SEEDING", "GenerateConfig", "generate", "generate_golden",
           "generate_sequences", "iter_chunks", "shard_range", "simulate_sequences"]

CHUNK = 200
"""Sequences per simulation batch (and per unit of work for a process)."""
SEEDING = "numpy.random.default_rng([generator_seed, sequence_index])"


@dataclass(frozen=True)
class GenerateConfig:
    """What a dataset is made of; recorded in every shard."""

    family: str = "rect"
    balls: int = 1
    sequences: int = 10_000
    seed: int = 0
    min_frames: int = 20
    """Shortest sequence, in frames (states t = 0 .. length-1)."""
    max_frames: int = 200
    radius: float = DEFAULT_RADIUS
    force_range: tuple[float, float] = FORCE_RANGE
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"unknown world family {self.family!r}; choose from "
                             f"{', '.join(FAMILIES)}")
        check_int("balls", self.balls, 1, MAX_BALLS)
        check_int("sequences", self.sequences, 1, 10**9)
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        check_int("max_frames", self.max_frames, 2, MAX_FRAMES)
        if not 2 <= self.min_frames <= self.max_frames:
            raise ValueError(f"need 2 <= min_frames <= max_frames, got {self.min_frames}, "
                             f"{self.max_frames}")
        check_force_range(self.force_range)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["force_range"] = list(self.force_range)
        return d


def shard_range(n: int, shard: int, shards: int) -> tuple[int, int]:
    """Sequence indices ``[start, stop)`` of shard ``shard`` of ``shards`` (contiguous blocks)."""
    if not 0 <= shard < shards:
        raise ValueError(f"shard index must lie in [0, {shards}), got {shard}")
    return shard * n // shards, (shard + 1) * n // shards


def generate_sequences(cfg: GenerateConfig, indices: np.ndarray) -> Sequences:
    """Sample and simulate the sequences with these global indices (deterministic per index)."""
    worlds, lengths = [], []
    for i in indices:
        rng = np.random.default_rng([cfg.seed, int(i)])
        worlds.append(sample_world(cfg.family, cfg.balls, rng, radius=cfg.radius,
                                   force_range=cfg.force_range))
        lengths.append(int(rng.integers(cfg.min_frames, cfg.max_frames + 1)))
    seeds = np.stack([np.full(len(indices), cfg.seed), indices], 1)
    return simulate_sequences(worlds, lengths, seeds, cfg.physics)


def simulate_sequences(worlds: list, lengths: Sequence[int] | np.ndarray, seeds: np.ndarray,
                       physics: PhysicsConfig | None = None) -> Sequences:
    """Simulate ``worlds`` (pushed by their own forces) for ``lengths`` frames each and lay them
    out as :class:`Sequences`, ``seeds`` ``(S, 2)`` their ``(generator seed, index)``."""
    lengths = np.asarray(lengths, dtype=np.int64)
    rollout = simulate_packed(pack(worlds), int(lengths.max()) - 1, physics)
    keep = np.arange(rollout.positions.shape[1])[None, :] < lengths[:, None]  # (S, T)
    ev = rollout.events
    ev = ev[ev[:, 1] < lengths[ev[:, 0]]]
    tables = [w.table.vertices for w in worlds]
    return Sequences(
        positions=rollout.positions[keep],
        velocities=rollout.velocities[keep],
        frame_offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        radii=np.stack([w.radii for w in worlds]),
        masses=np.stack([w.masses for w in worlds]),
        forces=np.stack([w.forces for w in worlds]),
        ball_colors=np.stack([w.ball_colors for w in worlds]),
        wall_color=np.stack([w.wall_color for w in worlds]),
        table_vertices=np.concatenate(tables),
        table_offsets=np.concatenate([[0], np.cumsum([len(t) for t in tables])]).astype(np.int64),
        events=ev.astype(np.int64),
        sequence_seeds=np.asarray(seeds, dtype=np.int64).reshape(len(worlds), 2),
    )


def _work(args: tuple[GenerateConfig, np.ndarray]) -> Sequences:
    return generate_sequences(*args)


def iter_chunks(cfg: GenerateConfig, start: int, stop: int, workers: int = 1,
                chunk: int = CHUNK) -> Iterator[Sequences]:
    """Generate sequences ``start..stop-1`` in order, ``chunk`` at a time, on ``workers``."""
    bounds = range(start, stop, chunk)
    jobs = [(cfg, np.arange(b, min(b + chunk, stop))) for b in bounds]
    if workers <= 1 or len(jobs) <= 1:
        yield from map(_work, jobs)
        return
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    try:
        with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=mp.get_context(method)
                                 ) as pool:
            yield from pool.map(_work, jobs)
    except BrokenProcessPool as exc:
        raise ValueError(f"a generate worker process died ({exc}); out of memory? Try fewer "
                         "--workers") from None


def generate(cfg: GenerateConfig, out: str | Path, workers: int | None = None,
             shard: tuple[int, int] = (0, 1), overwrite: bool = False,
             progress: Any = None, chunk: int = CHUNK) -> Path:
    """Write shard ``shard = (i, k)`` of the dataset ``cfg`` into folder ``out``; its path.

    Refuses to replace an existing shard unless ``overwrite``. ``progress`` (a tqdm bar) is
    advanced by sequences; ``chunk`` sequences make one unit of work.
    """
    index, count = shard
    start, stop = shard_range(cfg.sequences, index, count)
    path = Path(out) / shard_name(index, count)
    if Path(out).exists() and not Path(out).is_dir():
        raise ValueError(f"{out} exists and is not a folder")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} already exists; pass --overwrite to replace it")
    if stop <= start:
        raise ValueError(f"shard {index} of {count} of {cfg.sequences} sequences is empty")
    with locked_output(path, "generate"):
        if path.exists() and not overwrite:  # written beside this one since the check above
            raise FileExistsError(f"{path} already exists; pass --overwrite to replace it")
        return _write(cfg, path, (index, count, start, stop), workers, progress, chunk)


def _write(cfg: GenerateConfig, path: Path, where: tuple[int, int, int, int],
           workers: int | None, progress, chunk: int) -> Path:
    """Simulate shard ``where = (index, count, start, stop)`` and write it to ``path``."""
    index, count, start, stop = where
    if workers is None:
        workers = os.cpu_count() or 1
    parts = []
    for part in iter_chunks(cfg, start, stop, workers, chunk):
        parts.append(part)
        if progress is not None:
            progress.update(part.n_sequences)
    seqs = Sequences.concatenate(parts)
    attrs = {
        "family": cfg.family,
        "n_balls": cfg.balls,
        "physics": cfg.physics.to_dict(),
        "generator_seed": cfg.seed,
        "n_sequences": cfg.sequences,
        "shard_index": index,
        "num_shards": count,
        "sequence_start": start,
        "frames_range": [cfg.min_frames, cfg.max_frames],
        "force_range": list(cfg.force_range),
        "radius": cfg.radius,
        "seeding": SEEDING,
        "config": cfg.to_dict(),
    }
    return write_shard(path, seqs, attrs)


GOLDEN = {"sequences": 20, "balls": 3, "seed": 12345,
          "families": ("rect", "rect-large", "polygon")}
"""The golden datasets: 20 sequences of 3 balls per base family (tests/golden/datasets.json);
the mixtures only recombine these families' tables."""


def generate_golden() -> dict[str, Sequences]:
    """The golden datasets, one per family, in memory."""
    out = {}
    for family in GOLDEN["families"]:
        cfg = GenerateConfig(family=family, balls=GOLDEN["balls"], sequences=GOLDEN["sequences"],
                             seed=GOLDEN["seed"])
        out[family] = generate_sequences(cfg, np.arange(cfg.sequences))
    return out
