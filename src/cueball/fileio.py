"""Atomic file output: an interrupted write never leaves a file under the final name."""

from __future__ import annotations

import json
import os
import re
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["MAX_JSON_BYTES", "MAX_JSON_DEPTH", "atomic_write", "check_writable", "fsync_file",
           "locked_folder", "locked_output", "parse_json", "read_json", "remove_stale_temps",
           "save_figure", "write_json"]


def check_writable(path: str | Path, folder: bool = False) -> Path:
    """``ValueError`` unless ``path`` can be written: a file (or, with ``folder``, a folder) that
    is not the other kind, under a folder where files can be created (tried with a temporary
    file in the nearest folder that exists; nothing is created on the way). Commands call it
    before their work, so a bad ``--out`` fails at once rather than after it."""
    path = Path(path)
    kind = "folder" if folder else "file"
    if path.exists() and path.is_dir() != folder:
        raise ValueError(f"{path} exists and is not a {kind}")
    probe = path if folder and path.is_dir() else path.parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"cannot write {path}: {probe} is not a folder")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise ValueError(f"cannot write {path}: {probe} is not writable "
                         f"({exc.strerror or exc})") from None
    return path


def _temp_prefix(path: Path) -> str:
    return f".{path.name}."


def remove_stale_temps(path: str | Path) -> list[Path]:
    """Remove the temporary files that killed writes of ``path`` left beside it
    (``.NAME.*.tmp*``); one writer per path is the rule, so none of them is live."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    prefix, suffix = _temp_prefix(path), f".tmp{path.suffix}"
    stale = [p for p in path.parent.iterdir()
             if p.name.startswith(prefix) and p.name.endswith(suffix) and p.is_file()]
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


def fsync_file(path: str | Path) -> None:
    """Flush a written file's data to the disk (a full disk surfaces here as ``OSError``)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (skipped where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems do not sync folders; the file itself is synced
    finally:
        os.close(fd)


def atomic_write(path: str | Path, write: Callable[[Path], None],
                 check: Callable[[Path], None] | None = None) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path`` (same suffix), flush it to the
    disk, let ``check(tmp)`` read it back if given (it raises ``OSError`` on an incomplete file:
    a writer such as an ffmpeg subprocess may not report a full disk), then rename.

    An interrupted or failed write (a full disk included) leaves no file under the final name
    and an earlier file there intact; the temporary files of earlier writes of ``path`` that
    were killed are removed first.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(path)
    fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(path), suffix=f".tmp{path.suffix}",
                               dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        try:
            write(tmp)
        except OSError as exc:
            if exc.filename is not None or exc.errno is None:
                raise
            raise OSError(exc.errno, f"cannot write {path}: {exc.strerror}") from None
        fsync_file(tmp)
        if check is not None:
            check(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
        _fsync_folder(path.parent)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented JSON, atomically."""
    return atomic_write(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2) + "\n"))


def save_figure(fig: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Write a matplotlib figure as PNG atomically, then close it."""
    import matplotlib.pyplot as plt

    out = atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    plt.close(fig)
    return out


def _lock(fd: int, where: Path, what: str) -> None:
    import fcntl

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise FileExistsError(f"{where} is in use: another cueball {what} is writing it "
                              "now") from None


@contextmanager
def locked_output(path: str | Path, what: str) -> Iterator[Path]:
    """Hold an exclusive lock on output file ``path`` while the block runs (a lock file
    ``.NAME.lock`` beside it, removed after): a second writer of the same file gets
    ``FileExistsError`` at once; writers of other files in the folder (shards of one dataset
    from several processes) do not wait. Check whether ``path`` exists *inside* the block."""
    path = Path(path)
    made = _make_folder(path.parent)
    lock = path.parent / f".{path.name}.lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        _lock(fd, path, what)
        try:
            yield path
        finally:
            lock.unlink(missing_ok=True)
    finally:
        os.close(fd)
        _remove_if_empty(made)


@contextmanager
def locked_folder(folder: str | Path, what: str) -> Iterator[Path]:
    """Hold an exclusive lock on output folder ``folder`` (made if missing) while the block
    runs: a second writer -- another ``cueball train`` / ``generate`` / ``reproduce`` into the
    same folder -- gets ``FileExistsError`` at once instead of racing this one. The lock is the
    folder's own (``flock`` on it, no lock file), released when the block ends or the process
    dies. Check what the folder holds *inside* the block: a check before it races."""
    folder = Path(folder)
    made = _make_folder(folder)
    fd = os.open(folder, os.O_RDONLY)
    try:
        _lock(fd, folder, what)
        yield folder
    finally:
        os.close(fd)
        _remove_if_empty(made)


def _make_folder(folder: Path) -> list[Path]:
    """Make ``folder`` and its missing parents; the ones made, deepest first."""
    made = []
    probe = folder
    while not probe.exists():
        made.append(probe)
        probe = probe.parent
    folder.mkdir(parents=True, exist_ok=True)
    return made


def _remove_if_empty(made: list[Path]) -> None:
    """Remove the folders a lock made if the work under it left them empty (it failed)."""
    for folder in made:
        try:
            folder.rmdir()
        except OSError:
            return


MAX_JSON_BYTES = 64 << 20
"""The largest JSON input file read (a world, a config): far above any real one."""
MAX_JSON_DEPTH = 64
"""The deepest nesting of a JSON input (a world is 3 deep): deeper is refused before parsing,
never a ``RecursionError``."""
_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)


def parse_json(text: str | bytes, what: str = "JSON") -> Any:
    """``json.loads(text)`` with its nesting bounded first (:data:`MAX_JSON_DEPTH`): a
    ``ValueError`` naming ``what`` for bad or too deep JSON."""
    import numpy as np

    if isinstance(text, bytes):
        try:
            text = text.decode()
        except UnicodeDecodeError:
            raise ValueError(f"{what} is not UTF-8 text") from None
    bare = _JSON_STRING.sub('""', text)
    steps = np.frombuffer(bare.encode(), dtype=np.uint8)
    depth = np.cumsum(np.isin(steps, (91, 123)).astype(np.int64)
                      - np.isin(steps, (93, 125)).astype(np.int64))
    if len(depth) and depth.max() > MAX_JSON_DEPTH:
        raise ValueError(f"{what} nests deeper than {MAX_JSON_DEPTH} levels")
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"{what} is not valid JSON: {exc}") from None


def read_json(path: str | Path, what: str = "JSON file") -> Any:
    """The JSON in a regular file of at most :data:`MAX_JSON_BYTES` (not a device such as
    ``/dev/zero``, which never ends), nesting bounded (:func:`parse_json`); one-line
    ``ValueError``s otherwise."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{what} {path} does not exist")
    if not path.is_file():
        raise ValueError(f"{what} {path} is not a regular file")
    size = path.stat().st_size
    if size > MAX_JSON_BYTES:
        raise ValueError(f"{what} {path} is {size / 2**20:.0f} MB; at most "
                         f"{MAX_JSON_BYTES >> 20} MB")
    with open(path, "rb") as f:
        data = f.read(MAX_JSON_BYTES + 1)
    return parse_json(data, f"{what} {path}")
