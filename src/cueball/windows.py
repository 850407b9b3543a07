"""Training windows rendered on the fly from stored states (paper, section 3.1).

A *window* is W consecutive frames ``t = t0 .. t0+W-1`` of one ball of one sequence. Training
minibatches are 50 windows of 20 frames drawn uniformly over all (sequence, ball, start) triples
of a dataset. Pixels are never stored: each window's states (table, every ball's positions,
radii and shades) are read from the HDF5 shards and drawn by :mod:`cueball.render`, either in
the dataset item (``render=True``, e.g. in ``DataLoader`` workers) or batched on the model's
device by :func:`render_inputs` (``render=False``). Both give identical inputs.

Item shapes (W = ``window``, K = ``history``, h = ``horizon``, C = 1 grey or 3 rgb,
G = ``glimpse_px``, P = ``frame_px``; a DataLoader adds a leading batch dimension B):

``inputs``
    OC ``(W, K*C, G, G)`` float32: step w holds the glimpses of frames ``t-K+1 .. t`` (oldest
    first along channels; frames before 0 repeat frame 0), each a ``glimpse_world`` px square
    centred exactly on the ball's position in its own frame (the agent tracks the ball). The
    ``W + K - 1`` distinct glimpses of a window are drawn once each and gathered into stacks.
    FC ``(W, K*C + 1, P, P)`` float32: whole frames (a fixed ``frame_world`` px square centred
    on the table's bounding-box centre) of frames ``t-K+1 .. t``, then one channel: the
    queried ball's disc coverage at frame t (1 inside, 0 outside, antialiased rim).
``forces``
    ``(W, 2)`` float32 newtons: the force on the ball at frame 0, zero at every other frame.
``targets``
    ``(W, h, 2)`` float32: displacements ``u_{t+k} = p_{t+k} - p_{t+k-1}``, k = 1..h, from the
    stored positions (float64 differences, then rounded), zero where masked.
``target_mask``
    ``(W, h)`` bool: False where ``t+k`` runs past the sequence's last frame ``L-1``.
``velocities``
    ``(W, 2)`` float32: the stored instantaneous velocity at frame t.
``index``
    ``(3,)`` int64: (global sequence, ball, t0).
``states`` (only with ``render=False``, instead of ``inputs``)
    A dict, padded to the dataset's largest vertex and ball counts so that ``default_collate``
    stacks it: ``vertices (V, 2)``, ``vertex_mask (V,)``, ``positions (W+K-1, N, 2)`` every
    ball at frames ``t0-K+1 .. t0+W-1`` (frames before 0 clipped to frame 0),
    ``radii (N,)``, ``ball_mask (N,)``, ``ball_colors (N, 3)``, ``wall_color (3,)`` (float64)
    and ``ball ()`` int64, ``frame_center (2,)`` float64 (the table's bounding-box centre).

Sampling: windows are uniform over (sequence, ball, start) triples, except that a share
``first_frame_share`` of them (default 0) starts at frame 0, uniform over (sequence, ball), and a
share ``contact_share`` of the rest (default 0) holds a ball-ball contact of its ball, uniform
over the contacts. ``hide_share`` hides walls from the glimpses of a share of windows
(:func:`hidden_walls`) from a stream of its own, ``[seed, epoch, index, 1]``.
Item i draws from ``np.random.default_rng([seed, epoch, i])``, so a batch depends only
on (seed, epoch, indices) -- never on the number of workers, their order or torch's per-worker
seeds (which are therefore irrelevant; no ``worker_init_fn`` is needed). Shards open their HDF5
handle lazily per process, so the dataset pickles into workers as it is. Call
:meth:`WindowDataset.set_epoch` before iterating an epoch; with ``persistent_workers=True`` the
workers keep the epoch they were started with.

Example::

    from torch.utils.data import DataLoader
    from cueball.inputs import WindowConfig, render_inputs
    from cueball.windows import WindowDataset

    cfg = WindowConfig(kind="oc")
    ds = WindowDataset("data/rect-1", cfg, samples=50 * 1000, seed=0, render=False)
    loader = DataLoader(ds, batch_size=50, shuffle=False, num_workers=2)
    for epoch in range(epochs):
        ds.set_epoch(epoch)
        for batch in loader:
            x = render_inputs(batch, cfg, device="cuda")   # (50, 20, 4, 64, 64)
            y, m = batch["targets"].cuda(), batch["target_mask"].cuda()

Which path is faster (``python benchmarks/loader.py``, this 2-core CPU, torch 2.13, OC, 64 px
grey glimpses, batch 50 = 1150 glimpses, rect tables with 1 and 3 balls): one batched renderer
call is faster than 50 per-item calls of 23 glimpses -- 83-140 ms against 160-290 ms (1.5-2.1x:
at 23 glimpses the fixed cost of the renderer's many small torch ops per call weighs). Hence,
under a DataLoader, ``render=True`` items are drawn a whole batch per call in the worker
(:meth:`WindowDataset.__getitems__`, ``render_batches=True``, the default): 280-293 windows/s with
2 workers (~175 ms a batch, ~6 % of the 3.0-3.7 s proxy OC step), against 210-241 windows/s
item by item with 2 workers, 90-104 with none; ``render=False`` + :func:`render_inputs` in the
main process gives 263-293 windows/s with 0 workers. On this CPU loading is thus < 10 % of a
step either way (and workers compete with the step for the two cores). On a GPU, use
``render=False`` and :func:`render_inputs` on the model's device (not measured here).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence

import numpy as np
import torch

from cueball.checks import check_int
from cueball.dataset import BilliardsData, Shard
from cueball.inputs import WindowConfig, render_inputs

__all__ = ["HIDE_FAR", "HIDE_SCALE", "N_WALL_GROUPS", "WindowDataset", "hidden_walls",
           "is_rectangle", "view_tables", "wall_contacts", "window_states"]


class WindowDataset(torch.utils.data.Dataset):
    """``samples`` random training windows of a dataset; item i is fixed by (seed, epoch, i).

    ``data`` is a :class:`BilliardsData` or a path it opens (in memory). Windows are uniform over
    all (sequence, ball, start) triples with ``0 <= t0 <= L - window``; sequences shorter than
    the window have none; ``sequences`` (global ids) restricts the draw, e.g. to a train or
    validation split. ``render=True`` items hold ``inputs`` (drawn on the CPU), ``False``
    items their ``states`` for :func:`render_inputs`. With ``render_batches`` a DataLoader's
    batch is drawn in one renderer call (:meth:`__getitems__`), else item by item; the values
    are the same. See the module docstring for the item layout.
    """

    def __init__(self, data: BilliardsData | str | os.PathLike, config: WindowConfig,
                 samples: int, seed: int = 0, render: bool = True,
                 render_batches: bool = True,
                 sequences: Sequence[int] | np.ndarray | None = None) -> None:
        if not isinstance(config, WindowConfig):
            raise TypeError(f"config must be a WindowConfig, got {type(config).__name__}")
        check_int("samples", samples, 1)
        check_int("seed", seed, 0)
        self.data = data if isinstance(data, BilliardsData) else BilliardsData(data)
        self.config = config
        self.samples = int(samples)
        self.seed = int(seed)
        self.render = bool(render)
        self.render_batches = bool(render_batches)
        self.epoch = 0
        shards = self.data.shards
        self.lengths = np.concatenate([s.lengths for s in shards]).astype(np.int64)
        self.n_balls = np.concatenate([np.full(s.n_sequences, s.n_balls) for s in shards])
        self.starts = np.maximum(self.lengths - config.length + 1, 0)  # valid t0 per sequence
        counts = self.starts * self.n_balls
        if sequences is not None:  # draw from these global sequence ids only (e.g. a split)
            keep = np.zeros(len(counts), bool)
            keep[np.asarray(sequences, dtype=np.int64)] = True
            counts = np.where(keep, counts, 0)
        self.cumulative = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        pairs = np.where(counts > 0, self.n_balls, 0)  # (sequence, ball) pairs with a window
        self.pair_cumulative = np.concatenate([[0], np.cumsum(pairs)]).astype(np.int64)
        if self.cumulative[-1] == 0:
            raise ValueError(f"no sequence of this dataset is long enough for a window of "
                             f"{config.length} frames (longest: {int(self.lengths.max())} "
                             "frames); use a shorter window or longer sequences")
        self.contacts = self._contacts(counts > 0)
        self.max_vertices = max(int(np.diff(s.table_offsets).max()) for s in shards)
        self.max_balls = max(s.n_balls for s in shards)

    def _contacts(self, drawn: np.ndarray) -> np.ndarray:
        """``(C, 3)`` (global sequence, ball, frame) of every ball-ball contact, once per ball,
        in the sequences windows are drawn from (``drawn``, per global sequence)."""
        rows = []
        for shard, offset in zip(self.data.shards, self.data.offsets[:-1], strict=True):
            ev = shard.events
            ev = ev[ev[:, 3] >= 0]  # (sequence, frame, i, j), ball-ball only
            for col in (2, 3):
                rows.append(np.stack([ev[:, 0] + offset, ev[:, col], ev[:, 1]], 1))
        out = np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 3), np.int64)
        out = out[drawn[out[:, 0]]]
        return out[np.lexsort((out[:, 2], out[:, 1], out[:, 0]))]

    @property
    def n_windows(self) -> int:
        """Number of distinct (sequence, ball, start) triples the items are drawn from."""
        return int(self.cumulative[-1])

    def set_epoch(self, epoch: int) -> None:
        """Draw a fresh set of windows (items depend on (seed, epoch, index))."""
        check_int("epoch", epoch, 0)
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.samples

    def draw(self, index: int) -> tuple[int, int, int]:
        """The window (global sequence, ball, t0) of item ``index`` in the current epoch."""
        rng = np.random.default_rng([self.seed, self.epoch, index])
        share = self.config.first_frame_share
        if share > 0 and rng.random() < share:  # a window at the push: uniform (sequence, ball)
            u = int(rng.integers(self.pair_cumulative[-1]))
            seq = int(np.searchsorted(self.pair_cumulative, u, side="right") - 1)
            return seq, u - int(self.pair_cumulative[seq]), 0
        contact = self.config.contact_share
        if contact > 0 and len(self.contacts) and rng.random() < contact:  # around a contact
            seq, ball, frame = (int(v) for v in self.contacts[rng.integers(len(self.contacts))])
            t0 = frame - int(rng.integers(self.config.length))  # the contact at a uniform step
            return seq, ball, int(np.clip(t0, 0, self.starts[seq] - 1))
        u = int(rng.integers(self.n_windows))
        seq = int(np.searchsorted(self.cumulative, u, side="right") - 1)
        local = u - int(self.cumulative[seq])
        n_starts = int(self.starts[seq])
        return seq, local // n_starts, local % n_starts

    def draw_hide(self, index: int) -> np.ndarray | None:
        """Item ``index``'s hiding draw (None without ``hide_share``): per wall group (a
        rectangle's left, right, top, bottom side; one group for other tables) the window step
        from which it may leave the view, -1 for never. A stream of its own
        (``[seed, epoch, index, 1]``), so the windows drawn do not depend on ``hide_share``."""
        cfg = self.config
        if cfg.hide_share == 0:
            return None
        rng = np.random.default_rng([self.seed, self.epoch, index, 1])
        on = rng.random() < cfg.hide_share
        picked = rng.random(N_WALL_GROUPS) < 0.5
        starts = rng.integers(0, cfg.length, N_WALL_GROUPS)
        return np.where(on & picked, starts, -1).astype(np.int64)

    def __getitem__(self, index: int) -> dict:
        index = int(index)
        if not 0 <= index < self.samples:
            raise IndexError(f"item {index} out of range [0, {self.samples})")
        return self._item(index, None)

    def _item(self, index: int, render: bool | None) -> dict:
        """Item ``index``: one ball's window, or with world windows (``ioc``) every ball's."""
        seq, ball, t0 = self.draw(index)
        if self.config.world_windows:
            return self.world_window(seq, t0, render, hide=self.draw_hide(index))
        return self.window(seq, ball, t0, render, hide=self.draw_hide(index))

    def __getitems__(self, indices) -> list[dict]:
        """A DataLoader batch's items; with ``render`` and ``render_batches`` their inputs are
        drawn in one renderer call (same values as item by item, less time)."""
        if not (self.render and self.render_batches):
            return [self[i] for i in indices]
        for i in indices:
            if not 0 <= int(i) < self.samples:
                raise IndexError(f"item {int(i)} out of range [0, {self.samples})")
        items = [self._item(int(i), render=False) for i in indices]
        states = torch.utils.data.default_collate([it.pop("states") for it in items])
        lead = states["radii"].shape[:-1]  # (B,) or (B, N) for world windows
        inputs = render_inputs({k: v.flatten(0, len(lead) - 1) for k, v in states.items()},
                               self.config, device="cpu")
        for it, x in zip(items, inputs.view(*lead, *inputs.shape[1:]), strict=True):
            it["inputs"] = x
        return items

    def world_window(self, seq: int, t0: int, render: bool | None = None,
                     hide: np.ndarray | None = None) -> dict:
        """A world window: the items :meth:`window` gives for each ball of sequence ``seq``
        from ``t0``, stacked along a new first dimension of the dataset's largest ball count
        N, plus ``ball_mask`` ``(N,)``. A slot past the world's balls copies ball 0's item
        with its targets masked out, no force, and its states naming the (padded) slot's
        ball, so that it is drawn and carried but neither scored nor related to."""
        n = int(self.n_balls[seq])
        items = [self.window(seq, b, t0, render, hide=hide) for b in range(n)]
        for b in range(n, self.max_balls):
            pad = {k: (dict(v) if k == "states" else v.clone()) for k, v in items[0].items()}
            pad["target_mask"][:] = False
            pad["forces"][:] = 0
            pad["index"][1] = b
            if "states" in pad:
                pad["states"]["ball"] = torch.full_like(pad["states"]["ball"], b)
            items.append(pad)
        out = {k: torch.stack([it[k] for it in items]) for k in items[0] if k != "states"}
        if "states" in items[0]:
            out["states"] = {k: torch.stack([it["states"][k] for it in items])
                             for k in items[0]["states"]}
        out["ball_mask"] = torch.arange(self.max_balls) < n
        return out

    def window(self, seq: int, ball: int, t0: int, render: bool | None = None,
               length: int | None = None, hide: np.ndarray | None = None) -> dict:
        """The item for window (global sequence ``seq``, ``ball``, start ``t0``); ``render``
        (default: the dataset's) chooses ``inputs`` or ``states``; ``length`` overrides the
        config's window length (e.g. a whole sequence, for evaluation); ``hide`` is a
        :meth:`draw_hide` draw (walls that leave the view; None: all stay)."""
        cfg = self.config if length is None else dataclasses.replace(self.config, length=length)
        n_w, n_k, n_h = cfg.length, cfg.history, cfg.horizon
        length = int(self.lengths[seq])
        if not (0 <= ball < self.n_balls[seq] and 0 <= t0 <= length - n_w):
            raise IndexError(f"no window (sequence {seq}, ball {ball}, t0 {t0}): the sequence "
                             f"has {self.n_balls[seq]} balls and {length} frames")
        shard, j = self.data.locate(seq)
        frames = np.maximum(t0 - (n_k - 1) + np.arange(cfg.n_frames), 0)  # (F,)
        lo, hi = int(frames[0]), min(length, t0 + n_w + n_h)
        pos = shard.frames(j, lo, hi)  # (T, n, 2) float64, frames lo .. hi-1
        # Targets: disp[m] = u_{lo+m+1}; one zero row past the end for masked look-ups.
        disp = np.concatenate([np.diff(pos[:, ball], axis=0), np.zeros((1, 2))])
        tk = t0 + np.arange(n_w)[:, None] + np.arange(1, n_h + 1)[None, :]  # (W, h) = t + k
        valid = tk <= length - 1
        targets = np.where(valid[..., None], disp[np.where(valid, tk - lo - 1, -1)], 0.0)
        forces = np.zeros((n_w, 2))
        if t0 == 0:
            forces[0] = shard.forces[j, ball]
        vel = shard.frames(j, t0, t0 + n_w, "velocities")[:, ball]
        item = {
            "forces": torch.from_numpy(forces.astype(np.float32)),
            "targets": torch.from_numpy(targets.astype(np.float32)),
            "target_mask": torch.from_numpy(valid),
            "velocities": torch.from_numpy(vel.astype(np.float32)),
            "index": torch.tensor([seq, ball, t0], dtype=torch.int64),
        }
        tables = None
        if cfg.hide_share > 0:  # per-frame tables for every item, so that items collate
            table = shard.table(j)
            hidden = np.zeros((len(frames), N_WALL_GROUPS), bool)
            if hide is not None and (np.asarray(hide) >= 0).any():
                track = shard.frames(j)[:, ball]  # (L, 2) the ball's whole trajectory
                contacts = wall_contacts(table, shard.seq_events(j), ball, track,
                                         float(shard.radii[j][ball]))
                starts = np.where(np.asarray(hide) >= 0, t0 + np.asarray(hide), -1)
                hidden = hidden_walls(frames, starts, contacts, cfg.hide_margin)
            tables = view_tables(table, hidden, pos[frames - lo, ball])
        states = self.states(shard, j, ball, pos[frames - lo], tables)
        if self.render if render is None else render:
            one = {k: v[None] for k, v in states.items()}
            item["inputs"] = render_inputs(one, cfg, device="cpu")[0]
        else:
            item["states"] = states
        return item

    def states(self, shard: Shard, j: int, ball: int, pos: np.ndarray,
               tables: np.ndarray | None = None) -> dict:
        """:func:`window_states` padded to this dataset's vertex and ball counts."""
        return window_states(shard, j, ball, pos, self.max_vertices, self.max_balls, tables)


# -- walls that leave the view (WindowConfig.hide_share) ------------------------------------------
N_WALL_GROUPS = 4
"""Walls that leave the view together: a rectangle's left, right, top and bottom side; every
other table has one group (column 0: all its walls), the rest unused."""
HIDE_FAR = 10_000.0
"""World px a hidden side of a rectangle is moved out by (far beyond any glimpse)."""
HIDE_SCALE = 100.0
"""Another table leaves the view scaled by this about the ball (which stays inside it)."""


def is_rectangle(table: np.ndarray) -> bool:
    """An axis-aligned rectangle: 4 vertices, each at the bounding box's corners."""
    t = np.asarray(table)
    lo, hi = t.min(0), t.max(0)
    return len(t) == 4 and bool(np.all((t == lo) | (t == hi))) and bool(np.all(hi > lo))


def wall_contacts(table: np.ndarray, events: np.ndarray, ball: int, track: np.ndarray,
                  radius: float) -> list[np.ndarray]:
    """Frames of ``ball``'s wall contacts per wall group (see :data:`N_WALL_GROUPS`), from a
    sequence's events ``(E, 3)`` and the ball's trajectory ``track`` ``(L, 2)``: a contact in
    frame c goes to every side of a rectangle within ``radius`` plus one frame's travel of the
    ball at frame c (a corner touches two)."""
    ev = np.asarray(events, dtype=np.int64).reshape(-1, 3)
    frames = ev[(ev[:, 1] == ball) & (ev[:, 2] == -1), 0]
    groups = [np.zeros(0, np.int64) for _ in range(N_WALL_GROUPS)]
    if not is_rectangle(table):
        groups[0] = frames
        return groups
    lo, hi = table.min(0), table.max(0)
    p = track[frames]  # (C, 2)
    before = track[np.maximum(frames - 1, 0)]
    after = track[np.minimum(frames + 1, len(track) - 1)]
    travel = np.maximum(np.linalg.norm(p - before, axis=-1), np.linalg.norm(after - p, axis=-1))
    reach = radius + travel + 1e-6
    sides = np.stack([p[:, 0] - lo[0], hi[0] - p[:, 0], p[:, 1] - lo[1], hi[1] - p[:, 1]], 1)
    for g in range(4):
        groups[g] = frames[sides[:, g] <= reach]
    return groups


def hidden_walls(frames: np.ndarray, starts: np.ndarray, contacts: list[np.ndarray],
                 margin: int) -> np.ndarray:
    """``(F, N_WALL_GROUPS)`` bool: wall group g is out of view at frame ``frames[i]`` if it
    hides from frame ``starts[g]`` on (-1 or less: never) and the ball meets none of its walls
    within ``margin`` frames either side."""
    f = np.asarray(frames, dtype=np.int64)[:, None]
    out = np.zeros((len(f), N_WALL_GROUPS), bool)
    for g, (start, c) in enumerate(zip(np.asarray(starts), contacts, strict=True)):
        if start < 0:
            continue
        near = (np.abs(f - np.asarray(c)[None]) <= margin).any(1) if len(c) else False
        out[:, g] = (f[:, 0] >= start) & ~near
    return out


def view_tables(table: np.ndarray, hidden: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """``(F, V, 2)``: the table as the glimpse of each frame sees it -- a rectangle with its
    hidden sides moved out by :data:`HIDE_FAR` (a bigger table), another table scaled by
    :data:`HIDE_SCALE` about the ball (``centers`` ``(F, 2)``) while its group 0 is hidden."""
    t = np.asarray(table, dtype=np.float64)
    out = np.repeat(t[None], len(hidden), 0)
    if is_rectangle(t):
        lo, hi = t.min(0), t.max(0)
        for g, (axis, side, sign) in enumerate(((0, lo, -1), (0, hi, 1), (1, lo, -1),
                                                (1, hi, 1))):
            on = t[:, axis] == side[axis]  # the vertices on that side
            out[:, on, axis] += np.where(hidden[:, g], sign * HIDE_FAR, 0.0)[:, None]
        return out
    c = np.asarray(centers, dtype=np.float64)[:, None]  # (F, 1, 2)
    scaled = c + (t[None] - c) * HIDE_SCALE
    return np.where(hidden[:, :1, None], scaled, out)


def window_states(shard: Shard, j: int, ball: int, pos: np.ndarray, n_v: int, n_n: int,
                  tables: np.ndarray | None = None) -> dict:
    """What drawing a window of ball ``ball`` of sequence ``j`` of ``shard`` needs, with the
    frames' positions ``pos`` ``(F, n, 2)``, padded to ``n_v`` vertices and ``n_n`` balls (the
    ``states`` of a ``render=False`` item). ``tables`` ``(F, V, 2)``, if given, are the table
    as each frame's glimpse sees it (:func:`view_tables`): ``vertices`` is then per frame, and
    ``table`` the true table."""
    table = shard.table(j)
    nv, nn = len(table), shard.n_balls
    vmask = np.zeros(n_v, bool)
    vmask[:nv] = True
    if tables is None:
        verts = np.zeros((n_v, 2))
        verts[:nv] = table
    else:
        verts = np.zeros((len(tables), n_v, 2))
        verts[:, :nv] = tables
    positions = np.zeros((len(pos), n_n, 2))
    positions[:, :nn] = pos
    radii, bmask = np.ones(n_n), np.zeros(n_n, bool)
    radii[:nn], bmask[:nn] = shard.radii[j], True
    colors = np.ones((n_n, 3))
    colors[:nn] = shard.ball_colors[j]
    center = (table.min(axis=0) + table.max(axis=0)) / 2
    out = {"vertices": verts, "vertex_mask": vmask, "positions": positions, "radii": radii,
           "ball_mask": bmask, "ball_colors": colors,
           "wall_color": np.array(shard.wall_color[j], dtype=np.float64),
           "ball": np.array(ball, dtype=np.int64), "frame_center": center}
    if tables is not None:  # the true table beside the views (what IOC's messages read)
        out["table"] = np.zeros((n_v, 2))
        out["table"][:nv] = table
    return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in out.items()}
