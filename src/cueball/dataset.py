"""Reading datasets: sequences of simulated states in HDF5 shards (the format and its writing:
:mod:`cueball.dataformat`; see docs/data-format.md).

Readers check the format name and version, every field's shape, every value (finite, balls
inside their tables, events naming balls and frames that exist) and each field's checksum before
use, and a folder's shards against each other (one generation, no shard twice); a bad file raises
:class:`DataFormatError` with a clear message naming it (and the sequence), never a raw h5py
error.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cueball import __version__
from cueball.dataformat import (
    FORMAT_NAME,
    FORMAT_VERSION,
    GENERATION_ATTRS,
    LEGACY_FIELDS,
    REQUIRED_ATTRS,
    SCHEMA,
    SHARD_GLOB,
    Sequences,
    checksum,
)
from cueball.world import Table, World

__all__ = ["BilliardsData", "DataFormatError", "Shard"]


class DataFormatError(ValueError):
    """A dataset file or folder that cannot be read: truncated, wrong version, missing fields."""


def _check_shapes(path: Path, shapes: dict[str, tuple], kinds: dict[str, str]) -> None:
    """Every field has its dtype kind and a shape consistent with the symbolic SCHEMA dims."""
    dims: dict[str, int] = {}
    for name, (kind, spec) in SCHEMA.items():
        shape = shapes[name]
        if kinds[name] != kind:
            raise DataFormatError(f"{path}: field {name!r} has dtype kind {kinds[name]!r}, "
                                  f"expected {kind!r}")
        if len(shape) != len(spec):
            raise DataFormatError(f"{path}: field {name!r} has shape {shape}, expected {spec}")
        for size, sym in zip(shape, spec, strict=True):
            if isinstance(sym, int):
                ok = size == sym
            else:
                key, extra = (sym[:-2], 1) if sym.endswith("+1") else (sym, 0)
                ok = dims.setdefault(key, size - extra) == size - extra
            if not ok:
                raise DataFormatError(f"{path}: field {name!r} has shape {shape}, inconsistent "
                                      f"with the other fields (expected {spec}, with {dims})")


def _check_holds(path: Path, name: str, ds) -> None:
    """A field's declared size is what the file holds (compressed at most 100x): a dataset
    declaring 10^12 frames over unwritten chunks is refused before anything is allocated."""
    declared = int(ds.size) * ds.dtype.itemsize
    try:
        held = int(ds.id.get_storage_size())
    except (OSError, RuntimeError, ValueError):
        held = 0
    if declared > max(1 << 20, 100 * held):
        raise DataFormatError(f"{path}: field {name!r} declares shape {ds.shape} "
                              f"({declared / 2**20:.0f} MB) but the file holds "
                              f"{held / 2**20:.1f} MB of it")


class _Field:
    """A per-sequence shard array, read once when the shard opens (small)."""

    def __set_name__(self, owner, name: str) -> None:
        self.name = name

    def __get__(self, obj, objtype=None):
        return self if obj is None else obj._cache[self.name]


class Shard:
    """One dataset file. Opening checks format, version and fields.

    Per-sequence arrays are read at once. ``in_memory=True`` also reads every frame (fast random
    access); otherwise frames are read from the file per request through an h5py handle opened
    lazily and per process, so a ``Shard`` can be handed to ``DataLoader`` workers.
    """

    frame_offsets = _Field()
    table_offsets = _Field()
    radii = _Field()
    masses = _Field()
    forces = _Field()
    ball_colors = _Field()
    wall_color = _Field()
    table_vertices = _Field()
    events = _Field()
    sequence_seeds = _Field()

    def __init__(self, path: str | Path, in_memory: bool = True) -> None:
        self.path = Path(path)
        self.in_memory = in_memory
        self._file = None
        self._pid = None
        self._cache: dict[str, np.ndarray] = {}
        try:
            f = self._handle()
            self.attrs = self._read_attrs(f)
            legacy = LEGACY_FIELDS.get(self.attrs["format_version"], {})
            self._stored = {name: legacy.get(name, name) for name in SCHEMA}
            shapes, kinds = {}, {}
            for name, stored in self._stored.items():
                if stored not in f:
                    raise DataFormatError(
                        f"{self.path}: missing field {stored!r}; not a complete cueball dataset "
                        f"(format version {self.attrs['format_version']})")
                shapes[name], kinds[name] = f[stored].shape, f[stored].dtype.kind
                _check_holds(self.path, stored, f[stored])
            _check_shapes(self.path, shapes, kinds)
            self.n_sequences = shapes["frame_offsets"][0] - 1
            self.n_balls = shapes["positions"][1]
            self.n_frames_total = shapes["positions"][0]
            frames = ("positions", "velocities")
            for name in SCHEMA:
                if name not in frames or in_memory:
                    self._cache[name] = self._read(name)
            self._check_checksums()
            self._check_offsets()
            self._check_values()
        except DataFormatError:
            self.close()
            raise

    # -- file access ------------------------------------------------------------------------
    def _handle(self):
        import h5py

        if self._file is None or self._pid != os.getpid():
            if not self.path.is_file():
                raise DataFormatError(f"{self.path}: no such dataset file")
            try:
                self._file = h5py.File(self.path, "r")
            except OSError as exc:
                raise DataFormatError(f"{self.path}: not a readable HDF5 file (truncated or "
                                      f"corrupt?): {exc}") from None
            self._pid = os.getpid()
        return self._file

    def _read(self, name: str, index=slice(None)) -> np.ndarray:
        try:
            return np.asarray(self._handle()[self._stored[name]][index])
        except (OSError, KeyError, ValueError, RuntimeError) as exc:
            raise DataFormatError(f"{self.path}: cannot read field {name!r} (truncated or "
                                  f"corrupt?): {exc}") from None

    def _read_attrs(self, f) -> dict:
        try:
            attrs = dict(f.attrs)
        except (OSError, RuntimeError) as exc:
            raise DataFormatError(f"{self.path}: cannot read attributes: {exc}") from None
        if attrs.get("format") != FORMAT_NAME:
            raise DataFormatError(f"{self.path}: not a cueball dataset (format attribute "
                                  f"{attrs.get('format')!r}, expected {FORMAT_NAME!r})")
        version = attrs.get("format_version")
        if isinstance(version, np.generic):
            version = version.item()
        if version != FORMAT_VERSION and version not in LEGACY_FIELDS:
            raise DataFormatError(f"{self.path}: format version {version}, but this cueball "
                                  f"({__version__}) reads versions "
                                  f"{sorted({*LEGACY_FIELDS, FORMAT_VERSION})}; regenerate "
                                  "the data with `cueball generate`")
        missing = [k for k in REQUIRED_ATTRS if k not in attrs]
        if missing:
            raise DataFormatError(f"{self.path}: missing attributes {missing}")
        out = {}
        for k, v in attrs.items():
            if isinstance(v, bytes):
                v = v.decode()
            elif isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, np.generic):
                v = v.item()
            out[k] = v
        for key in ("physics", "config", "checksums"):
            if key not in out and key != "physics":
                continue
            try:
                out[key] = json.loads(out[key])
            except (TypeError, ValueError, RecursionError):
                raise DataFormatError(f"{self.path}: attribute {key!r} is not JSON") from None
            if key != "checksums" and not isinstance(out[key], dict):
                raise DataFormatError(f"{self.path}: attribute {key!r} is not a JSON object")
        return out

    def _check_offsets(self) -> None:
        for name, total in (("frame_offsets", self.n_frames_total),
                            ("table_offsets", len(self.table_vertices))):
            off = self._cache[name]
            if off[0] != 0 or off[-1] != total or np.any(np.diff(off) < 1):
                raise DataFormatError(f"{self.path}: {name} do not increase from 0 to {total}")
        ev = self.events
        if len(ev) and (ev[:, 0].min() < 0 or ev[:, 0].max() >= self.n_sequences):
            raise DataFormatError(f"{self.path}: events refer to sequences that do not exist")

    def _check_checksums(self) -> None:
        """Every field read so far matches the checksum recorded when it was written. The
        ``checksums`` attribute must name every field with a sha256 (an edited one cannot
        switch the check off); a shard written before checksums existed has none, and a
        warning says so. The ``n_balls`` / ``n_sequences`` attributes must match the arrays."""
        whole = {k: self.attrs.get(k) for k in ("n_balls", "n_sequences", "shard_index",
                                                  "num_shards")}
        bad = [k for k, v in whole.items() if isinstance(v, bool) or not isinstance(v, int)
               or v < 0]
        if bad or not whole["shard_index"] < whole["num_shards"]:
            raise DataFormatError(f"{self.path}: attributes {whole} are not a shard's counts")
        i, k, n = whole["shard_index"], whole["num_shards"], whole["n_sequences"]
        for key, said, have in (("n_balls", whole["n_balls"], self.n_balls),
                                ("n_sequences", (i + 1) * n // k - i * n // k, self.n_sequences)):
            if said != have:
                raise DataFormatError(f"{self.path}: the attributes say {key} = {said} for this "
                                      f"shard, but its arrays hold {have}")
        if "checksums" not in self.attrs:
            warnings.warn(f"{self.path}: no checksums recorded (written by an old cueball?); "
                          "its fields are not verified", stacklevel=3)
            return
        sums = self.attrs["checksums"]
        stored = sorted(self._stored.values())
        if not isinstance(sums, dict) or sorted(sums) != stored or not all(
                isinstance(v, str) and re.fullmatch(r"[0-9a-f]{64}", v) for v in sums.values()):
            raise DataFormatError(f"{self.path}: attribute 'checksums' must map every field "
                                  f"({', '.join(stored)}) to its sha256; the shard was altered")
        for name, values in self._cache.items():
            stored = self._stored[name]  # a checksum is recorded under the stored name
            if stored in sums and checksum(values) != sums[stored]:
                raise DataFormatError(f"{self.path}: field {name!r} does not match its recorded "
                                      "checksum (the file was altered or corrupted)")

    def _bad(self, what: str, seq_of: np.ndarray, where: np.ndarray) -> DataFormatError:
        """The error for values ``where`` (a bool mask) failing check ``what``."""
        i = int(np.flatnonzero(where.reshape(len(where), -1).any(axis=1))[0])
        return DataFormatError(f"{self.path}: sequence {int(seq_of[i])}: {what}")

    def _check_values(self) -> None:
        """Values a simulation can have: finite numbers, positive radii and masses, colours in
        [0, 1], events that name existing frames and balls, balls inside their tables."""
        s = np.arange(self.n_sequences)
        for name in ("radii", "masses", "forces", "ball_colors", "wall_color"):
            bad = ~np.isfinite(self._cache[name])
            if bad.any():
                raise self._bad(f"{name} are not finite", s, bad)
        for name in ("radii", "masses"):
            bad = self._cache[name] <= 0
            if bad.any():
                raise self._bad(f"{name} must be > 0", s, bad)
        for name in ("ball_colors", "wall_color"):
            bad = (self._cache[name] < 0) | (self._cache[name] > 1)
            if bad.any():
                raise self._bad(f"{name} lie outside [0, 1]", s, bad)
        t_seq = np.repeat(s, np.diff(self.table_offsets))
        bad = ~np.isfinite(self.table_vertices)
        if bad.any():
            raise self._bad("table vertices are not finite", t_seq, bad)
        ev = self.events
        if len(ev):
            n = self.n_balls
            length = self.lengths[ev[:, 0]]
            bad = ((ev[:, 1] < 0) | (ev[:, 1] >= length) | (ev[:, 2] < 0) | (ev[:, 2] >= n)
                   | (ev[:, 3] < -1) | (ev[:, 3] >= n) | (ev[:, 2] == ev[:, 3]))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise DataFormatError(f"{self.path}: sequence {int(ev[i, 0])}: event "
                                      f"{ev[i, 1:].tolist()} (frame, ball, ball or -1) names a "
                                      f"frame or ball that does not exist ({n} balls, "
                                      f"{int(length[i])} frames)")
        if "positions" in self._cache:
            self._check_frames(0, self.n_sequences)

    def _check_frames(self, first: int, last: int) -> None:
        """Frames of sequences ``first .. last - 1``: finite, every ball inside its table (to
        within a rounding tolerance)."""
        lo, hi = int(self.frame_offsets[first]), int(self.frame_offsets[last])
        pos, vel = self._cache["positions"][lo:hi], self._cache["velocities"][lo:hi]
        f_seq = np.repeat(np.arange(first, last), self.lengths[first:last])
        for name, values in (("positions", pos), ("velocities", vel)):
            bad = ~np.isfinite(values)
            if bad.any():
                raise self._bad(f"{name} are not finite", f_seq, bad)
        from cueball.geometry import distance_to_boundary, points_in_polygon

        for seq in range(first, last):
            a, b = (int(self.frame_offsets[seq]) - lo, int(self.frame_offsets[seq + 1]) - lo)
            table = self.table(seq)
            p = pos[a:b]  # (T, N, 2)
            tol = 1e-6 * max(1.0, float(np.abs(table).max()))
            ok = points_in_polygon(p, table) & (
                distance_to_boundary(p, table) >= self.radii[seq] - tol)
            if not ok.all():
                t, n = np.argwhere(~ok)[0]
                raise DataFormatError(f"{self.path}: sequence {seq}: ball {int(n)} at frame "
                                      f"{int(t)} ({p[t, n].tolist()}) is not inside its table")

    def close(self) -> None:
        if self._file is not None and self._pid == os.getpid():
            self._file.close()
        self._file = None

    def __getstate__(self):  # pickled into DataLoader workers: without the h5py handle
        state = self.__dict__.copy()
        state["_file"] = None
        return state

    # -- per-sequence access ----------------------------------------------------------------
    @property
    def lengths(self) -> np.ndarray:
        """Frames per sequence ``(S,)``."""
        return np.diff(self.frame_offsets)

    def frames(self, seq: int, start: int = 0, stop: int | None = None,
               field: str = "positions") -> np.ndarray:
        """``(T, N, 2)`` positions (or velocities) of frames ``start:stop`` of sequence ``seq``."""
        lo, hi = int(self.frame_offsets[seq]), int(self.frame_offsets[seq + 1])
        sl = slice(lo + start, hi if stop is None else lo + stop)
        if field in self._cache:
            return self._cache[field][sl]
        values = self._read(field, sl)  # read lazily: checked as it is read
        if not np.isfinite(values).all():
            raise DataFormatError(f"{self.path}: sequence {seq}: {field} are not finite")
        return values

    def table(self, seq: int) -> np.ndarray:
        """``(V, 2)`` table vertices of sequence ``seq``."""
        return self.table_vertices[self.table_offsets[seq] : self.table_offsets[seq + 1]]

    def seq_events(self, seq: int) -> np.ndarray:
        """``(E, 3)`` rows ``(frame, ball_i, ball_j)`` of sequence ``seq``."""
        ev = self.events
        return ev[ev[:, 0] == seq, 1:]

    def world(self, seq: int) -> World:
        """Sequence ``seq``'s world at frame 0, forces included: simulating it gives the data."""
        v0 = self.frames(seq, 0, 1, "velocities")[0]
        masses = self.masses[seq]
        return World(
            Table(self.table(seq)), self.frames(seq, 0, 1)[0], radii=self.radii[seq],
            masses=masses, velocities=v0 - self.forces[seq] / masses[:, None],
            forces=self.forces[seq], ball_colors=self.ball_colors[seq],
            wall_color=self.wall_color[seq],
        )

    def load(self) -> Sequences:
        """Every array of the shard as a :class:`Sequences`."""
        return Sequences(**{name: self._cache[name] if name in self._cache else self._read(name)
                            for name in SCHEMA})


class BilliardsData:
    """A dataset: one shard file, a folder of shards, or a list of files, as one sequence list.

    A folder is one generation: its shards must agree on :data:`GENERATION_ATTRS` and hold every
    shard their names announce (``shard-i-of-k``, unless ``allow_partial``). A list of files and
    folders may join several generations (and ball counts: e.g. training on 1-, 2- and 3-ball
    worlds at once), each folder still one generation, but no sequence -- ``(generator seed,
    index)`` -- may appear twice, whatever the files are called.
    """

    def __init__(self, path: str | os.PathLike | Sequence[str | os.PathLike],
                 in_memory: bool = True, allow_partial: bool = False) -> None:
        entries = [path] if isinstance(path, str | os.PathLike) else list(path)
        if not entries:
            raise DataFormatError("no dataset files given")
        self.shards = []
        for entry in entries:
            shards = [Shard(p, in_memory=in_memory) for p in _resolve(entry, allow_partial)]
            if Path(entry).is_dir():
                _check_one_generation(Path(entry), shards)
            self.shards += shards
        _check_no_repeats(self.shards)
        counts = [s.n_sequences for s in self.shards]
        self.offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    @property
    def n_sequences(self) -> int:
        return int(self.offsets[-1])

    @property
    def attrs(self) -> dict:
        """The first shard's attributes (family, physics, seeds, ...)."""
        return self.shards[0].attrs

    def locate(self, seq: int) -> tuple[Shard, int]:
        """The shard holding global sequence ``seq``, and its index there."""
        if not 0 <= seq < self.n_sequences:
            raise IndexError(f"sequence {seq} out of range [0, {self.n_sequences})")
        k = int(np.searchsorted(self.offsets, seq, side="right") - 1)
        return self.shards[k], seq - int(self.offsets[k])

    def world(self, seq: int) -> World:
        shard, i = self.locate(seq)
        return shard.world(i)


def _resolve(path: str | os.PathLike, allow_partial: bool) -> list[Path]:
    """The shard files of one dataset file or folder."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise DataFormatError(f"{p}: no such dataset file or folder")
    files = sorted(f for f in p.glob(SHARD_GLOB) if not f.name.startswith("."))
    if not files:
        raise DataFormatError(f"{p}: no dataset shards ({SHARD_GLOB}) in this folder; make "
                              "one with `cueball generate`")
    if not allow_partial:
        _check_complete(p, files)
    return files


def _check_one_generation(folder: Path, shards: list[Shard]) -> None:
    """Every shard of ``folder`` comes from one generation (same config, same shard count,
    each index once), and holds the sequences its index says."""
    first = shards[0]
    for s in shards[1:]:
        diff = [k for k in GENERATION_ATTRS if s.attrs.get(k) != first.attrs.get(k)]
        if diff:
            raise DataFormatError(
                f"{folder}: {s.path.name} and {first.path.name} come from different generations "
                f"(their {', '.join(diff)} differ); keep one dataset per folder")
    seen: dict[int, Path] = {}
    for s in shards:
        i = int(s.attrs["shard_index"])
        if i in seen:
            raise DataFormatError(f"{folder}: {s.path.name} and {seen[i].name} are both shard "
                                  f"{i} of the same generation")
        seen[i] = s.path


def _check_no_repeats(shards: list[Shard]) -> None:
    """No ``(generator seed, sequence index)`` appears twice: each names one world."""
    keys = np.concatenate([s.sequence_seeds for s in shards])
    uniq, first, counts = np.unique(keys, axis=0, return_index=True, return_counts=True)
    if (counts > 1).any():
        key = uniq[np.flatnonzero(counts > 1)[0]]
        owners = [s.path.name for s in shards
                  if (s.sequence_seeds == key).all(axis=1).any()]
        raise DataFormatError(f"sequence {int(key[1])} of generator seed {int(key[0])} appears "
                              f"more than once (in {', '.join(owners)}): a shard given twice?")


def _check_complete(folder: Path, files: list[Path]) -> None:
    """Every shard ``i`` of the ``k`` that the file names announce is present."""
    announced, present = set(), set()
    for f in files:
        m = re.fullmatch(r"shard-(\d+)-of-(\d+)\.h5", f.name)
        if m:
            present.add(int(m.group(1)))
            announced.add(int(m.group(2)))
    if len(announced) > 1:
        raise DataFormatError(f"{folder}: shards of different splits {sorted(announced)} mixed")
    if announced:
        k = announced.pop()
        beyond = sorted(i for i in present if i >= k)
        if beyond:
            raise DataFormatError(f"{folder}: shard {beyond[0]} of {k} cannot exist")
        if len(present) < k:  # which ones: the first few, never a set of all k (k may be huge)
            missing = list(itertools.islice((i for i in range(k) if i not in present), 5))
            more = " ..." if k - len(present) > len(missing) else ""
            raise DataFormatError(
                f"{folder}: {k - len(present)} of {k} shards are missing ({missing}{more}; still "
                "being generated?); pass allow_partial=True to read the others")
