"""Writing frame stacks to MP4 (imageio-ffmpeg) or GIF (pillow), atomically and streamed: frames
go to the encoder a chunk at a time, so memory does not grow with the video's length."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cueball.fileio import atomic_write

if TYPE_CHECKING:
    from cueball.world import World

__all__ = ["CAPTION_PX", "VIDEO_SUFFIXES", "caption_band", "check_video", "check_video_path",
           "iter_rollout_frames", "rollout_frames", "write_video"]

VIDEO_SUFFIXES = (".mp4", ".gif")


def check_video_path(path: str | Path) -> Path:
    """The path as a ``Path``; ``ValueError`` unless it ends in .mp4 or .gif."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        want = " or ".join(VIDEO_SUFFIXES)
        raise ValueError(f"video output must end in {want}, got {path.name!r}")
    return path


def _rgb_uint8(frames) -> np.ndarray:
    """Float frames in [0, 1] ``(T, H, W, C)``, C = 1 or 3, as RGB uint8 (the renderer's
    :func:`cueball.render.to_uint8`, on frames laid out for video writers)."""
    import torch

    from cueball.render import to_uint8

    arr = np.asarray(frames, dtype=np.float32)
    if arr.ndim != 4 or arr.shape[-1] not in (1, 3):
        raise ValueError(f"frames must be (T, H, W, 1|3), got {arr.shape}")
    if arr.shape[-1] == 1:
        arr = np.repeat(arr, 3, axis=-1)
    return to_uint8(torch.from_numpy(np.ascontiguousarray(arr)).permute(0, 3, 1, 2))


def _pad_to_multiple(frames: np.ndarray, k: int) -> np.ndarray:
    t, h, w, c = frames.shape
    ph, pw = (-h) % k, (-w) % k
    if ph == 0 and pw == 0:
        return frames
    return np.pad(frames, ((0, 0), (0, ph), (0, pw), (0, 0)), constant_values=255)


def rollout_frames(world: World, positions: np.ndarray, *, trail: int = 40,
                   pixel_size: float = 1.0, color: str = "rgb", chunk: int = 16,
                   progress: Any = None) -> np.ndarray:
    """Render a simulated world at every frame with fading trails: ``(T+1, H, W, C)`` floats
    (:func:`iter_rollout_frames`, all at once)."""
    return np.concatenate(list(iter_rollout_frames(world, positions, trail=trail,
                                                   pixel_size=pixel_size, color=color,
                                                   chunk=chunk, progress=progress)), axis=0)


def iter_rollout_frames(world: World, positions: np.ndarray, *, trail: int = 40,
                        pixel_size: float = 1.0, color: str = "rgb", chunk: int = 16,
                        progress: Any = None) -> Iterator[np.ndarray]:
    """Render a simulated world at every frame with fading trails, ``chunk`` frames at a time:
    ``(t, H, W, C)`` floats per chunk.

    ``positions`` ``(T+1, N, 2)`` are the ball centres per frame (a ``Rollout`` row); each frame
    shows the last ``trail`` positions of every ball as a line fading from transparent to 0.6
    opacity. An adapter over :mod:`cueball.render`; ``progress`` (a tqdm bar) is advanced per frame.
    """
    import torch

    from cueball.render import frame_view, render_frames
    from cueball.scene import Scene

    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (world.n_balls, 2):
        raise ValueError(f"positions must be (T+1, {world.n_balls}, 2), got {pos.shape}")
    n_frames, k = len(pos), int(trail) + 1
    weights = 0.6 * (np.arange(k) + 1) / k  # trail opacity, oldest first
    origin, size = frame_view(Scene.from_worlds([world]), pixel_size)  # one view per video
    for start in range(0, n_frames, chunk):
        sl = slice(start, min(start + chunk, n_frames))
        # Trail points for frame t: positions t-trail .. t, before frame 0 hidden (alpha 0).
        idx = np.arange(sl.start, sl.stop)[:, None] + np.arange(-trail, 1)[None, :]  # (t, K)
        alpha = np.where(idx >= 0, weights, 0.0)  # (t, K)
        pts = np.transpose(pos[np.clip(idx, 0, None)], (0, 2, 1, 3))  # (t, N, K, 2)
        alpha = np.repeat(alpha[:, None, :], world.n_balls, axis=1)  # (t, N, K)
        scene = Scene.from_worlds([world] * (sl.stop - sl.start), positions=pos[sl])
        images = render_frames(scene, pixel_size, origin=origin, size=size, color=color,
                               trails=torch.as_tensor(pts), trail_alpha=torch.as_tensor(alpha))
        yield images.permute(0, 2, 3, 1).cpu().numpy()
        if progress is not None:
            progress.update(sl.stop - sl.start)
    if progress is not None:
        progress.close()


CAPTION_PX = 20
"""Height of the caption band drawn above labelled videos (:func:`caption_band`)."""


def caption_band(width: int, captions: Iterable[tuple[float, str]],
                 height: int = CAPTION_PX) -> np.ndarray:
    """A white band ``(height, width, 3)`` of floats in [0, 1] with black text: ``captions`` are
    ``(x, text)`` pairs, ``x`` the text's left edge in pixels (negative: its right edge, counted
    from the band's right end). Drawn with Pillow's built-in font, so nothing is fetched."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.new("L", (int(width), int(height)), 255)
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default()
    for x, text in captions:
        box = draw.textbbox((0, 0), text, font=font)
        left = x if x >= 0 else width + x - (box[2] - box[0])
        draw.text((left, (height - (box[3] - box[1])) // 2 - box[1]), text, fill=0, font=font)
    band = np.asarray(image, dtype=np.float32) / 255.0
    return np.repeat(band[:, :, None], 3, axis=2)


def write_video(path: str | Path, frames: Iterable[np.ndarray] | np.ndarray,
                fps: float = 30.0) -> Path:
    """Write float frames in [0, 1] to an .mp4 (H.264) or .gif, atomically. ``frames``: an array
    ``(T, H, W, C)``, or an iterable of frames ``(H, W, C)`` or chunks ``(t, H, W, C)``, drawn
    and encoded one item at a time (a generator keeps memory independent of T)."""
    import imageio.v2 as imageio

    path = check_video_path(path)
    if not (fps > 0 and np.isfinite(fps)):
        raise ValueError(f"fps must be a finite number > 0, got {fps}")
    chunks = iter([frames] if isinstance(frames, np.ndarray) else frames)
    first = next(chunks, None)
    if first is None or len(first) == 0:
        raise ValueError("no frames to write")

    def as_chunk(item) -> np.ndarray:
        a = np.asarray(item)
        return _rgb_uint8(a[None] if a.ndim == 3 else a)

    def write(tmp: Path) -> None:
        if path.suffix.lower() == ".gif":
            write_gif(tmp)
            return
        w = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                               quality=7, pixelformat="yuv420p", macro_block_size=16)
        with w:
            shape = None
            written[0] = 0
            for item in _chain(first, chunks):
                data = as_chunk(item)
                if shape is None:
                    shape = data.shape[1:]
                elif data.shape[1:] != shape:
                    raise ValueError(f"frames change size: {data.shape[1:]} after {shape}")
                if path.suffix.lower() == ".mp4":
                    data = _pad_to_multiple(data, 16)
                for frame in data:
                    w.append_data(frame)
                written[0] += len(data)

    def write_gif(tmp: Path) -> None:
        """Pillow directly (a GIF is held whole in memory by any writer): a failed write
        raises once, where imageio's GIF writer retries it when collected."""
        from PIL import Image

        images = [Image.fromarray(f) for item in _chain(first, chunks) for f in as_chunk(item)]
        if any(im.size != images[0].size for im in images):
            raise ValueError("frames change size")
        written[0] = len(images)
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=1000.0 / fps, loop=0)

    written = [0]
    return atomic_write(path, write, check=lambda tmp: check_video(tmp, written[0], path))


def check_video(path: str | Path, frames: int, name: str | Path | None = None) -> None:
    """``OSError`` unless the video file ``path`` reads back whole with ``frames`` frames: an
    encoder that ran out of disk can leave a truncated file and say nothing (ffmpeg does).
    ``name``: the file's final name, for the message."""
    path = Path(path)
    what = f"{name or path}: the video could not be written completely (is the disk full?)"
    try:
        if path.suffix.lower() == ".gif":
            from PIL import Image

            with Image.open(path) as im:
                got = im.n_frames
        else:
            import imageio.v2 as imageio

            with imageio.get_reader(path, format="FFMPEG") as r:
                got = r.count_frames()
    except Exception:  # noqa: BLE001 -- any failure to read back is an incomplete file
        raise OSError(f"{what}; it does not read back") from None
    if got != frames:
        raise OSError(f"{what}: {got} of {frames} frames read back")


def _chain(first, rest):
    yield first
    yield from rest
