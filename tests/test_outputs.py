"""Outputs on a full disk (issue 30, item 1): a failed write is a one-line error, leaves no file
under the final name and keeps an earlier file there intact -- whether the writer reports the
error (Python, Pillow) or not (an ffmpeg subprocess leaves a truncated MP4 and exits quietly)."""

import errno
import os
import subprocess
import uuid
from pathlib import Path

import numpy as np
import pytest

from cueball.cli import main
from cueball.video import check_video, write_video


def _frames(n: int = 12) -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.uniform(0, 1, (n, 32, 48, 3)).astype(np.float32)


def _enospc(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _listing(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_enospc_in_the_writer_keeps_the_earlier_file(tmp_path, monkeypatch, suffix):
    out = tmp_path / f"v{suffix}"
    write_video(out, _frames(), fps=10)
    before = _listing(tmp_path)
    if suffix == ".mp4":
        import imageio_ffmpeg

        real = imageio_ffmpeg.write_frames

        def failing(*args, **kwargs):  # the encoder's pipe breaks a few frames in
            gen = real(*args, **kwargs)
            gen.send(None)
            for i in range(10**6):
                frame = yield
                if i == 3:
                    gen.close()
                    _enospc()
                gen.send(frame)

        monkeypatch.setattr(imageio_ffmpeg, "write_frames", failing)
    else:
        from PIL import Image

        monkeypatch.setattr(Image.Image, "save", _enospc)
    with pytest.raises(OSError) as exc:
        write_video(out, _frames(20), fps=10)
    assert exc.value.errno == errno.ENOSPC or "disk" in str(exc.value)
    assert _listing(tmp_path) == before  # the earlier video, byte for byte, and no temporary


def test_a_truncated_video_does_not_pass_the_read_back(tmp_path):
    for suffix in (".mp4", ".gif"):
        out = write_video(tmp_path / f"v{suffix}", _frames(), fps=10)
        check_video(out, 12)  # whole: passes
        with pytest.raises(OSError, match="12 of 13 frames"):
            check_video(out, 13)
        data = out.read_bytes()
        out.write_bytes(data[: len(data) // 2])
        with pytest.raises(OSError, match="could not be written completely"):
            check_video(out, 12)


def test_a_silently_truncating_encoder_is_caught(tmp_path, monkeypatch):
    """The real failure: ffmpeg on a full disk drops the file's end and says nothing."""
    import imageio_ffmpeg

    real = imageio_ffmpeg.write_frames

    def quiet(path, *args, **kwargs):
        gen = real(path, *args, **kwargs)
        gen.send(None)
        try:
            while True:
                frame = yield
                gen.send(frame)
        finally:
            gen.close()
            data = Path(path).read_bytes()
            Path(path).write_bytes(data[: len(data) // 2])  # the disk filled; no error

    monkeypatch.setattr(imageio_ffmpeg, "write_frames", quiet)
    with pytest.raises(OSError, match="could not be written completely"):
        write_video(tmp_path / "v.mp4", _frames(), fps=10)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def tiny_disk(tmp_path):
    """Mounts a tmpfs of a given size (skipped where this process cannot mount one)."""
    mounted = []

    def mount(size: str) -> Path:
        where = tmp_path / f"disk-{uuid.uuid4().hex[:6]}"
        where.mkdir()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                              capture_output=True)
        if done.returncode != 0:
            pytest.skip("cannot mount a tmpfs here")
        mounted.append(where)
        return where

    yield mount
    for where in mounted:
        subprocess.run(["umount", str(where)], capture_output=True)


@pytest.mark.parametrize(("suffix", "size"), [(".mp4", "16k"), (".gif", "64k")])
def test_simulate_on_a_full_disk(tiny_disk, capsys, suffix, size):
    disk = tiny_disk(size)  # room for a short video and its JSON, not for a long one
    out = disk / f"sim{suffix}"
    assert main(["simulate", "--frames", "5", "--out", str(out)]) == 0
    good = out.read_bytes()
    capsys.readouterr()
    assert main(["simulate", "--frames", "60", "--balls", "4", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("cueball simulate: error:") and "Traceback" not in "\n".join(err)
    assert out.read_bytes() == good  # the earlier video is kept
    assert sorted(p.name for p in disk.iterdir()) == sorted(["sim.json", out.name])
