"""Writing frame stacks to MP4 (imageio-ffmpeg) or GIF (pillow), atomically."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from cueball.fileio import atomic_write

VIDEO_SUFFIXES = (".mp4", ".gif")


def check_video_path(path: str | Path) -> Path:
    """The path as a ``Path``; ``ValueError`` unless it ends in .mp4 or .gif."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        want = " or ".join(VIDEO_SUFFIXES)
        raise ValueError(f"video output must end in {want}, got {path.name!r}")
    return path


def to_uint8(frames) -> np.ndarray:
    """Float images in [0, 1] (``(T, H, W, C)``, C = 1 or 3) to RGB uint8."""
    arr = np.asarray(frames, dtype=np.float32)
    if arr.ndim != 4 or arr.shape[-1] not in (1, 3):
        raise ValueError(f"frames must be (T, H, W, 1|3), got {arr.shape}")
    if arr.shape[-1] == 1:
        arr = np.repeat(arr, 3, axis=-1)
    return np.round(np.clip(arr, 0.0, 1.0) * 255.0).astype(np.uint8)


def _pad_to_multiple(frames: np.ndarray, k: int) -> np.ndarray:
    t, h, w, c = frames.shape
    ph, pw = (-h) % k, (-w) % k
    if ph == 0 and pw == 0:
        return frames
    return np.pad(frames, ((0, 0), (0, ph), (0, pw), (0, 0)), constant_values=255)


def rollout_frames(world, positions, *, trail: int = 40, pixel_size: float = 1.0,
                   color: str = "rgb", chunk: int = 16, progress=None) -> np.ndarray:
    """Render a simulated world at every frame with fading trails: ``(T+1, H, W, C)`` floats.

    ``positions`` ``(T+1, N, 2)`` are the ball centres per frame (a ``Rollout`` row); each frame
    shows the last ``trail`` positions of every ball as a line fading from transparent to 0.6
    opacity. An adapter over :mod:`cueball.render`; ``progress`` (a tqdm bar) is advanced per frame.
    """
    import torch

    from cueball.render import Scene, frame_window, render_frames

    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (world.n_balls, 2):
        raise ValueError(f"positions must be (T+1, {world.n_balls}, 2), got {pos.shape}")
    n_frames, k = len(pos), int(trail) + 1
    # Trail points for frame t: positions t-trail .. t, padding before frame 0 hidden (alpha 0).
    idx = np.arange(n_frames)[:, None] + np.arange(-trail, 1)[None, :]  # (T+1, K)
    alpha = np.where(idx >= 0, 0.6 * (np.arange(k) + 1) / k, 0.0)  # (T+1, K)
    pts = pos[np.clip(idx, 0, None)]  # (T+1, K, N, 2)
    pts = np.transpose(pts, (0, 2, 1, 3))  # (T+1, N, K, 2)
    alpha = np.repeat(alpha[:, None, :], world.n_balls, axis=1)  # (T+1, N, K)
    origin, size = frame_window(Scene.from_worlds([world]), pixel_size)  # one window per video
    out = []
    for start in range(0, n_frames, chunk):
        sl = slice(start, min(start + chunk, n_frames))
        scene = Scene.from_worlds([world] * (sl.stop - sl.start), positions=pos[sl])
        images = render_frames(scene, pixel_size, origin=origin, size=size, color=color,
                               trails=torch.as_tensor(pts[sl]),
                               trail_alpha=torch.as_tensor(alpha[sl]))
        out.append(images.permute(0, 2, 3, 1).cpu().numpy())
        if progress is not None:
            progress.update(sl.stop - sl.start)
    if progress is not None:
        progress.close()
    return np.concatenate(out, axis=0)


def write_video(path: str | Path, frames: Iterable[np.ndarray] | np.ndarray,
                fps: float = 30.0) -> Path:
    """Write float frames in [0, 1] (``(T, H, W, C)``) to an .mp4 (H.264) or .gif, atomically."""
    import imageio.v2 as imageio

    path = check_video_path(path)
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    data = to_uint8(np.asarray(list(frames) if not isinstance(frames, np.ndarray) else frames))
    if len(data) == 0:
        raise ValueError("no frames to write")

    def write(tmp: Path) -> None:
        if path.suffix.lower() == ".mp4":
            padded = _pad_to_multiple(data, 16)
            with imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                    quality=7, pixelformat="yuv420p", macro_block_size=16) as w:
                for frame in padded:
                    w.append_data(frame)
        else:
            imageio.mimsave(tmp, list(data), format="GIF", duration=1000.0 / fps, loop=0)

    return atomic_write(path, write)
