"""The dataset format: what a shard file of simulated states holds and how one is written (see
docs/data-format.md).

States are stored, not pixels: per sequence the table, balls, colours, forces, every frame's
positions and velocities, and the collision events. Sequences are concatenated with offset
indices, one file per shard with a fixed ball count; every field's checksum is recorded.
Reading, checked, is :mod:`cueball.dataset`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from cueball import __version__
from cueball.fileio import atomic_write

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "GENERATION_ATTRS", "LEGACY_FIELDS", "REQUIRED_ATTRS",
           "SCHEMA", "SHARD_GLOB", "Sequences", "checksum", "fingerprint", "shard_name",
           "write_shard"]

FORMAT_NAME = "cueball-billiards"
FORMAT_VERSION = 2
LEGACY_FIELDS: dict[int, dict[str, str]] = {1: {"wall_color": "wall_colors"}}
"""Older format versions that are still read, and the stored names of their renamed fields
(version 1 called ``wall_color`` ``wall_colors``)."""
SHARD_GLOB = "shard-*.h5"


@dataclass
class Sequences:
    """A set of S sequences of N balls as concatenated arrays (the on-disk layout, in memory).

    Sequence ``s`` owns frames ``frame_offsets[s]:frame_offsets[s+1]`` of ``positions`` and
    ``velocities`` and table vertices ``table_offsets[s]:table_offsets[s+1]``; ``events`` rows are
    ``(sequence, frame, ball_i, ball_j)`` with ``frame`` counted within the sequence and
    ``ball_j = -1`` for a wall.
    """

    positions: np.ndarray  # (F, N, 2) float64 px
    velocities: np.ndarray  # (F, N, 2) float64 px/frame, instantaneous
    frame_offsets: np.ndarray  # (S+1,) int64
    radii: np.ndarray  # (S, N) float64
    masses: np.ndarray  # (S, N) float64
    forces: np.ndarray  # (S, N, 2) float64 newtons, applied at frame 0
    ball_colors: np.ndarray  # (S, N, 3) float64 RGB in [0, 1]
    wall_color: np.ndarray  # (S, 3) float64 RGB in [0, 1]
    table_vertices: np.ndarray  # (V, 2) float64
    table_offsets: np.ndarray  # (S+1,) int64
    events: np.ndarray  # (E, 4) int64
    sequence_seeds: np.ndarray  # (S, 2) int64: (generator seed, sequence index)

    @property
    def n_sequences(self) -> int:
        return len(self.frame_offsets) - 1

    @property
    def n_balls(self) -> int:
        return self.positions.shape[1]

    @property
    def lengths(self) -> np.ndarray:
        """Frames per sequence ``(S,)``."""
        return np.diff(self.frame_offsets)

    @classmethod
    def concatenate(cls, parts: Sequence[Sequences]) -> Sequences:
        """Join parts in order (offsets and event sequence ids are shifted)."""
        parts = list(parts)
        if not parts:
            raise ValueError("nothing to concatenate")

        def offsets(name: str) -> np.ndarray:
            shift = np.cumsum([0] + [getattr(p, name)[-1] for p in parts[:-1]])
            tails = [getattr(p, name)[1:] + d for p, d in zip(parts, shift, strict=True)]
            return np.concatenate([[0], *tails]).astype(np.int64)

        s_shift = np.cumsum([0] + [p.n_sequences for p in parts[:-1]])
        events = [p.events + np.array([ds, 0, 0, 0]) for p, ds in zip(parts, s_shift, strict=True)]
        joined = {f.name: np.concatenate([getattr(p, f.name) for p in parts])
                  for f in fields(cls) if f.name not in ("frame_offsets", "table_offsets")}
        joined["events"] = np.concatenate(events).astype(np.int64)
        return cls(frame_offsets=offsets("frame_offsets"), table_offsets=offsets("table_offsets"),
                   **{k: v for k, v in joined.items()})


# Field -> (dtype kind, shape with symbolic dims). Checked on every read.
SCHEMA: dict[str, tuple[str, tuple]] = {
    "positions": ("f", ("F", "N", 2)),
    "velocities": ("f", ("F", "N", 2)),
    "frame_offsets": ("i", ("S+1",)),
    "radii": ("f", ("S", "N")),
    "masses": ("f", ("S", "N")),
    "forces": ("f", ("S", "N", 2)),
    "ball_colors": ("f", ("S", "N", 3)),
    "wall_color": ("f", ("S", 3)),
    "table_vertices": ("f", ("V", 2)),
    "table_offsets": ("i", ("S+1",)),
    "events": ("i", ("E", 4)),
    "sequence_seeds": ("i", ("S", 2)),
}
REQUIRED_ATTRS = ("format", "format_version", "cueball_version", "family", "n_balls", "physics",
                  "generator_seed", "n_sequences", "shard_index", "num_shards", "frames_range",
                  "force_range", "seeding")
assert set(SCHEMA) == {f.name for f in fields(Sequences)}


def shard_name(index: int, count: int) -> str:
    """File name of shard ``index`` of ``count``."""
    return f"shard-{index:05d}-of-{count:05d}.h5"


def checksum(values: np.ndarray) -> str:
    """sha256 of an array's values (little-endian, C order) and shape: what a shard's
    ``checksums`` attribute records per field."""
    a = np.ascontiguousarray(values)
    a = a.astype(a.dtype.newbyteorder("<"), copy=False)
    h = hashlib.sha256(repr((a.dtype.str, a.shape)).encode())
    h.update(a.tobytes())
    return h.hexdigest()


def write_shard(path: str | Path, seqs: Sequences, attrs: dict) -> Path:
    """Write one shard atomically (temporary name, then rename), with every field's checksum.
    Dict attributes become JSON."""
    import h5py

    sums = {name: checksum(getattr(seqs, name)) for name in SCHEMA}

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            for name in SCHEMA:
                f.create_dataset(name, data=getattr(seqs, name))
            f.attrs["format"] = FORMAT_NAME
            f.attrs["format_version"] = FORMAT_VERSION
            f.attrs["cueball_version"] = __version__
            for key, value in attrs.items():
                f.attrs[key] = json.dumps(value) if isinstance(value, dict) else value
            f.attrs["checksums"] = json.dumps(sums)

    return atomic_write(path, write)


GENERATION_ATTRS = ("family", "n_balls", "physics", "generator_seed", "n_sequences",
                    "num_shards", "frames_range", "force_range", "seeding", "config")
"""What every shard of one dataset (a folder) shares: the generation config and shard count."""


def fingerprint(seqs: Sequences) -> dict:
    """A small summary that changes whenever sampling or physics changes (golden tests).

    Integer fields (offsets, events, seeds) are hashed exactly; float fields are summarised by
    one sum per sequence, compared with a tolerance so harmless rounding does not fail a test.
    """
    import hashlib

    h = hashlib.sha256()
    for name in ("frame_offsets", "table_offsets", "events", "sequence_seeds"):
        h.update(np.ascontiguousarray(getattr(seqs, name), dtype="<i8").tobytes())
    f_seq = np.repeat(np.arange(seqs.n_sequences), seqs.lengths)
    t_seq = np.repeat(np.arange(seqs.n_sequences), np.diff(seqs.table_offsets))

    def per_sequence(values: np.ndarray, owner: np.ndarray | None = None) -> list[float]:
        flat = values.reshape(len(values), -1).sum(axis=1)
        if owner is None:
            return flat.tolist()
        return np.bincount(owner, weights=flat, minlength=seqs.n_sequences).tolist()

    return {
        "n_sequences": seqs.n_sequences,
        "n_balls": seqs.n_balls,
        "integers_sha256": h.hexdigest(),
        "sums": {
            "positions": per_sequence(seqs.positions, f_seq),
            "velocities": per_sequence(np.abs(seqs.velocities), f_seq),
            "table_vertices": per_sequence(seqs.table_vertices, t_seq),
            "radii": per_sequence(seqs.radii),
            "masses": per_sequence(seqs.masses),
            "forces": per_sequence(seqs.forces),
            "ball_colors": per_sequence(seqs.ball_colors),
            "wall_color": per_sequence(seqs.wall_color),
        },
    }
