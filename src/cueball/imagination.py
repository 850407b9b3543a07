"""Visual imagination (paper, section 5, figures 5-7): a predictor rolled forward on its own
predictions.

At each frame every ball is moved by its predicted displacement for t+1; the next observation is
rendered from that imagined state (inside the learned predictors) and fed back. One call rolls
out B worlds together -- B different worlds, or one world under B candidate pushes, which is how
the planner uses it (DreamerV3's ``imagine`` is the model). Optionally the first frames are
observed from the truth before imagination takes over.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cueball.batch import WorldBatch
from cueball.figures import trajectory_figure
from cueball.predictors import Predictor
from cueball.progress import progress_bar
from cueball.world import World

if TYPE_CHECKING:
    from cueball.dataset import BilliardsData

__all__ = ["imagination_error", "imagine", "position_error", "PREVIEW_PIXEL_SIZE", "REPORT_FRAMES",
           "side_by_side", "write_imagination", "write_side_by_side"]

REPORT_FRAMES = (5, 20, 60)
"""Frames at which imagination's position error is reported."""


def imagine(predictor: Predictor, worlds: Sequence[World], frames: int,
            forces: np.ndarray | None = None, observed: np.ndarray | None = None,
            progress: Any = None,
            until: Callable[[np.ndarray], bool | np.ndarray] | None = None,
            chunk: int = 1) -> np.ndarray:
    """Imagined positions ``(B, frames + 1, N, 2)`` of ``worlds`` (frame 0 = their positions).

    ``forces`` ``(B, N, 2)`` newtons replace the worlds' own (so one world can be tried under
    many pushes without building new worlds). ``observed`` ``(B, K, N, 2)``: true positions of
    frames 0 .. K-1, fed instead of the imagined ones for those frames. The push comes at the
    last observed frame (frame 0 without ``observed``); a ball at rest through all the observed
    frames is restarted there (:meth:`~cueball.predictors.Predictor.restart`). ``progress``
    (a tqdm bar) is advanced per frame. ``until(so_far)``, given the frames so far
    ``(B, t + 1, N, 2)`` after each new frame ``t``, may end the rollout early by returning
    True: then only those frames are returned (the planner stops once no candidate's cost can
    change). It may also return a ``(B,)`` bool array, True for the worlds it no longer needs:
    those stop being stepped (when the predictor can
    :meth:`~cueball.predictors.Predictor.select`; their later frames are then NaN); the
    rollout ends once every world is done. Worlds never interact, so stopping some changes
    nothing of the others.

    ``chunk`` (issue 31, chunked imagination): after the push, the next ``chunk`` frames are
    placed from the ``chunk`` displacements predicted at one frame (the model predicts
    ``horizon`` of them), and the predictor then sees those frames at once
    (:meth:`~cueball.predictors.Predictor.step_frames`: a learned one draws and encodes them in
    one batch; its LSTM still goes frame by frame): ``chunk`` times fewer sequential steps, at
    the accuracy of its longer-range predictions. ``chunk=1`` (the default) is frame-by-frame
    imagination, bit for bit.

    A world under its own push, imagined by the shipped 1-ball OC model and by the Oracle:

    >>> import numpy as np
    >>> from cueball.families import sample_world
    >>> from cueball.imagination import imagine
    >>> from cueball.physics import simulate
    >>> from cueball.predictors import get
    >>> world = sample_world("rect", 1, np.random.default_rng(3))
    >>> imagined = imagine(get("shipped:oc-rect-1b"), [world], 10)
    >>> imagined.shape  # (worlds, frames + 1, balls, xy), world px
    (1, 11, 1, 2)
    >>> error = np.linalg.norm(imagined - simulate(world, 10).positions, axis=-1)  # px
    >>> bool(error[0, 0, 0] == 0), bool(0 < error.max() < 10)  # frame 0 is the world's
    (True, True)
    >>> exact = imagine(get("oracle"), [world], 10)  # the Oracle steps the simulator
    >>> bool(np.allclose(exact, simulate(world, 10).positions))
    True
    """
    worlds = list(worlds)
    if int(frames) != frames or frames < 0:
        raise ValueError(f"frames must be a non-negative integer, got {frames!r}")
    if not worlds:
        raise ValueError("imagine needs at least one world")
    batch = WorldBatch.of(worlds)
    pos = batch.positions
    f0 = batch.forces if forces is None else np.asarray(forces, dtype=np.float64)
    if f0.shape != pos.shape:
        raise ValueError(f"forces must have shape {pos.shape}, got {f0.shape}")
    obs = None if observed is None else np.asarray(observed, dtype=np.float64)
    if obs is not None and (obs.ndim != 4 or obs.shape[0] != len(worlds) or
                            obs.shape[2:] != pos.shape[1:]):
        raise ValueError(f"observed must have shape (B, K, {pos.shape[1]}, 2), got {obs.shape}")
    out = np.empty((len(worlds), int(frames) + 1, *pos.shape[1:]))
    out[:, 0] = pos if obs is None else obs[:, 0]
    push = 0 if obs is None else obs.shape[1] - 1
    # Balls at rest through every observed frame start afresh at the push: their past holds
    # nothing to remember, and a learned model met every push of its training from a fresh
    # state (Predictor.restart).
    resting = None if obs is None or push == 0 else (obs == obs[:, :1]).all(axis=(1, 3))
    state = predictor.reset(worlds)
    rows = np.arange(len(worlds))  # the worlds the predictor steps (its state's, in order)
    done = np.zeros(len(worlds), bool)
    chunk = check_chunk(chunk, predictor)
    t, k = 0, 1  # the newest frame, and how many frames up to it the predictor has not seen
    while t < int(frames):
        every = len(rows) == len(worlds)
        if t == push and resting is not None and resting.any():
            state = predictor.restart(state, resting[rows])
        if k == 1:
            u, state = predictor.step(state, out[:, t] if every else out[rows, t],
                                      (f0 if every else f0[rows]) if t == push else None)
        else:  # a chunk of frames after the push, drawn and encoded at once
            u, state = predictor.step_frames(state, out[:, t - k + 1: t + 1] if every else
                                             out[rows, t - k + 1: t + 1])
        observing = obs is not None and t + 1 < obs.shape[1]
        k = 1 if t < push or observing else min(chunk, int(frames) - t)
        # (B', k, N, 2): frames t + 1 .. t + k from the displacements predicted at frame t
        nxt = out[rows, t][:, None] + np.cumsum(u[:, :, :k], axis=2).transpose(0, 2, 1, 3)
        if observing:
            nxt = obs[rows, t + 1][:, None]
        if not every:
            out[:, t + 1: t + k + 1] = np.nan  # worlds no longer stepped
        out[rows, t + 1: t + k + 1] = nxt
        t += k
        if progress is not None:
            progress.update(k)
        if until is None:
            continue
        finished = until(out[:, : t + 1])
        if np.ndim(finished) == 0:
            finished = np.full(len(worlds), bool(finished))
        done |= np.asarray(finished, bool)
        if done.all():
            return out[:, : t + 1]
        keep = ~done[rows]
        if not keep.all():
            narrowed = predictor.select(state, keep)
            if narrowed is not None:
                state, rows = narrowed, rows[keep]
    return out


def check_chunk(chunk: int, predictor: Predictor) -> int:
    """``chunk`` (frames imagined per step of the predictor) as an int in [1, its horizon]."""
    if isinstance(chunk, bool) or int(chunk) != chunk or not 1 <= chunk <= predictor.horizon:
        raise ValueError(f"chunk must be an integer from 1 to the predictor's horizon "
                         f"({predictor.horizon}), got {chunk!r}")
    return int(chunk)


def position_error(imagined: np.ndarray, true: np.ndarray, ball_mask: np.ndarray | None = None,
                   at: Sequence[int] = REPORT_FRAMES) -> dict[int, float]:
    """Mean distance (px) between imagined and true balls at the frames ``at`` that exist."""
    err = np.linalg.norm(imagined - true, axis=-1)  # (B, T+1, N)
    mask = np.ones(err.shape[::2], bool) if ball_mask is None else np.asarray(ball_mask, bool)
    return {int(k): float(err[:, k][mask].mean()) for k in at if k < err.shape[1]}


def imagination_error(predictor: Predictor, data: BilliardsData,
                      frames: int = max(REPORT_FRAMES),
                      sequences: Sequence[int] | None = None, batch: int = 128) -> dict:
    """Mean position error (px) at :data:`REPORT_FRAMES` of ``predictor`` imagining the test
    sequences of ``data`` (a :class:`~cueball.dataset.BilliardsData`) from frame 0, over the
    sequences at least ``frames + 1`` frames long; with their count."""
    seqs = range(data.n_sequences) if sequences is None else sequences
    chosen = [(s, *data.locate(int(s))) for s in seqs]
    chosen = [(s, sh, j) for s, sh, j in chosen if sh.lengths[j] > frames]
    if not chosen:
        raise ValueError(f"no sequence has more than {frames} frames")
    sums: dict[int, float] = {}
    count = balls = 0
    for start in range(0, len(chosen), batch):
        part = chosen[start: start + batch]
        by_shard: dict[int, list] = {}
        for _, sh, j in part:
            by_shard.setdefault(id(sh), []).append((sh, j))
        for items in by_shard.values():
            worlds = [sh.world(j) for sh, j in items]
            true = np.stack([sh.frames(j, 0, frames + 1) for sh, j in items])
            im = imagine(predictor, worlds, frames)
            n = im.shape[0] * im.shape[2]  # balls of this batch (no padding within a shard)
            for k, v in position_error(im, true).items():
                sums[k] = sums.get(k, 0.0) + v * n
            balls += n
            count += len(items)
    return {"frames": {str(k): v / balls for k, v in sums.items()}, "sequences": count}


def side_by_side(world: World, imagined: np.ndarray, true: np.ndarray, trail: int = 30,
                 progress: Any = None, label: str = "imagined",
                 pixel_size: float = 1.0) -> Iterator[np.ndarray]:
    """Video frames, a chunk ``(t, CAPTION_PX + H, 2W + gap, 3)`` at a time (a generator, so a
    long video never sits in memory): the imagination (left) beside the truth (right), drawn by
    the one renderer with fading trails, under a caption band that names each half (``label``
    over the imagination, "truth (simulator)" over the truth) and gives the frame number."""
    from cueball.video import caption_band, iter_rollout_frames

    left = iter_rollout_frames(world, imagined, trail=trail, pixel_size=pixel_size,
                               progress=progress)
    right = iter_rollout_frames(world, true, trail=trail, pixel_size=pixel_size)
    frame = 0
    for a, b in zip(left, right, strict=True):
        gap = np.ones((*a.shape[:2], 12, a.shape[3]), dtype=a.dtype)
        body = np.concatenate([a, gap, b], axis=2)  # (t, H, 2W + gap, 3)
        width, right_x = body.shape[2], a.shape[2] + gap.shape[2]
        bands = [caption_band(width, [(4, label), (right_x + 4, "truth (simulator)"),
                                      (-4, f"frame {frame + i}")]) for i in range(len(body))]
        frame += len(body)
        yield np.concatenate([np.stack(bands).astype(body.dtype), body], axis=1)


PREVIEW_PIXEL_SIZE = 2.0
"""World px per image pixel of the small preview GIF (half the video's resolution)."""


def write_side_by_side(path: str | Path, world: World, imagined: np.ndarray, true: np.ndarray,
                       label: str = "imagined", pixel_size: float = 1.0, fps: float = 15,
                       progress: Any = None) -> Path:
    """Write :func:`side_by_side`'s labelled frames to ``path`` (.mp4 or .gif), atomically."""
    from cueball.video import write_video

    return write_video(path, side_by_side(world, imagined, true, progress=progress, label=label,
                                          pixel_size=pixel_size), fps=fps)


def write_imagination(predictor: Predictor, world: World, frames: int, out: str | Path,
                      gif: bool = False,
                      title: str = "", progress: bool = False, config: dict | None = None,
                      preview: bool = False) -> dict:
    """Imagine ``world`` (pushed by its own forces) for ``frames`` frames beside the simulated
    truth and write folder ``out``: ``imagination.mp4`` (or ``.gif``; imagination | truth under
    a caption band with the frame number), ``trajectories.png`` and ``imagine.json`` (world,
    both trajectories, errors at frames 5, 20, 60). ``preview`` also writes
    ``imagination.gif`` at half resolution, small enough to publish beside a report. Returns
    the JSON record plus the written ``paths``."""
    from cueball import __version__
    from cueball.fileio import write_json
    from cueball.physics import simulate

    out = Path(out)
    true = simulate(world, frames).positions[0]  # (T+1, N, 2)
    with progress_bar(frames, f"imagine {predictor.kind}", "frame", enabled=progress) as bar:
        imagined = imagine(predictor, [world], frames, progress=bar)[0]
    out.mkdir(parents=True, exist_ok=True)
    label = f"imagined ({predictor.kind.upper()})"
    video = out / ("imagination.gif" if gif else "imagination.mp4")
    bar = progress_bar(frames + 1, "render", "frame", enabled=progress)
    paths = [write_side_by_side(video, world, imagined, true, label=label, progress=bar)]
    if preview and not gif:
        paths.append(write_side_by_side(out / "imagination.gif", world, imagined, true,
                                        label=label, pixel_size=PREVIEW_PIXEL_SIZE))
    figure = out / "trajectories.png"
    trajectory_figure(world, imagined, true, figure, title=title)
    errors = position_error(imagined[None], true[None])
    record = {"cueball_version": __version__, "command": "imagine", "config": config or {},
              "world": world.to_dict(),
              "position_error_px": {str(k): v for k, v in errors.items()},
              "imagined": imagined.tolist(), "true": true.tolist()}
    write_json(out / "imagine.json", record)
    return {**record, "paths": [*paths, figure, out / "imagine.json"]}
