"""One predictor interface over OC, FC, CV and the Oracle (docs/design.md, "Contracts").

A predictor is a batched forward model of B worlds. :meth:`Predictor.reset` takes the worlds
(tables, balls, appearance) and returns a fresh state; :meth:`Predictor.step` takes what is
observed at frame ``t`` -- every ball's position ``(B, N, 2)`` and the force applied at ``t``
``(B, N, 2)`` newtons -- and returns each ball's displacements ``u_{t+1} .. u_{t+h}``
``(B, N, h, 2)`` px/frame and the state to carry on. Evaluation feeds it the true positions,
imagination its own predictions, planning many candidate pushes at once; all three use this
interface only, so every comparison is one loop over predictors.

- :class:`ModelPredictor`: a trained OC or FC network. It renders, at each step, only the newest
  image of each ball (a glimpse centred on it, or the frame and its mask), the same bits as the
  code that drew the training windows (:func:`cueball.inputs.render_inputs`; the tables are
  prepared once per imagination, :class:`cueball.inputs.StepInputs`), keeps the last
  ``history`` images, and advances the LSTM by one frame. Stepping frame by frame equals
  running the network on the whole sequence at once (a test says so). On CPU it predicts in
  float32 by default: a step is a few dozen small images, where bf16 autocast costs more than
  it saves (see :meth:`ModelPredictor.load`).
- :class:`ConstantVelocity`: the last observed displacement, repeated (the paper's CV); a force
  applied at ``t`` adds its ``F / m`` (so CV can also be imagined and planned with from rest).
- :class:`Oracle`: the simulator itself, restarted at every step from the observed positions and
  the velocities it carries.

Padded balls (worlds with fewer balls than the batch's largest) predict zeros.
"""

from __future__ import annotations

import dataclasses
import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from cueball.batch import WorldBatch, world_list
from cueball.checkpoint import RunConfig, model_from_checkpoint, read_checkpoint
from cueball.devices import check_device
from cueball.inputs import StepInputs, WindowConfig, render_inputs, window_group
from cueball.models import DisplacementNet, Group
from cueball.physics import PhysicsConfig, pack, simulate_packed
from cueball.scene import Scene
from cueball.world import World, mass_for_radius

__all__ = ["ConstantVelocity", "get", "INFERENCE_VERSION", "inner_spec", "ModelPredictor", "Oracle",
           "Predictor", "ROLLOUT", "RolloutForecast"]

INFERENCE_VERSION = 3
"""Bumped when what a learned predictor outputs for the same checkpoint and inputs changes (so
results made with it are re-made; ``cueball reproduce`` keys its stages on it). 1: the training
precision everywhere; 2: float32 on CPU, and ATen's LSTM kernel for one frame per call; 3: a ball
at rest through the observed frames starts afresh at the push (:meth:`Predictor.restart`)."""


class Predictor(ABC):
    """What evaluate, imagine and plan need from a forward model (see the module docstring)."""

    kind: str = "predictor"
    horizon: int = 20
    learned: bool = False
    """A trained model, whose imagination error grows with the horizon (the planner's default
    cost weighs time for these; see ``cueball.plan.PlanConfig.time_weight``)."""

    @abstractmethod
    def reset(self, worlds: Sequence[World]) -> Any:
        """A fresh state for ``worlds`` (B of them), before frame 0 is observed."""

    @abstractmethod
    def step(self, state: Any, positions: np.ndarray,
             forces: np.ndarray | None) -> tuple[np.ndarray, Any]:
        """Observe frame t -> (displacements ``(B, N, h, 2)`` float64, next state)."""

    def step_frames(self, state: Any, positions: np.ndarray) -> tuple[np.ndarray, Any]:
        """Observe frames t .. t + k - 1 at once, ``positions`` ``(B, k, N, 2)``, with no push
        among them -> (the displacements predicted at the last, ``(B, N, h, 2)``, next state):
        what ``k`` calls of :meth:`step` give, which is this default. Chunked imagination
        (:func:`cueball.imagination.imagine` with ``chunk``) calls it; a learned predictor
        draws and encodes the k frames in one batch."""
        u = None
        for j in range(positions.shape[1]):
            u, state = self.step(state, positions[:, j], None)
        return u, state

    def select(self, state: Any, keep: np.ndarray) -> Any:
        """The state of the worlds ``keep`` (a boolean mask over the B) only, so that a rollout
        can stop stepping worlds it no longer needs (the planner's early stop). ``None``: not
        supported (the caller then keeps stepping every world)."""
        return None

    def restart(self, state: Any, balls: np.ndarray) -> Any:
        """The state with the memory of ``balls`` (a ``(B, N)`` boolean mask) cleared, so that
        their next step is taken as if it were their first. :func:`cueball.imagination.imagine`
        restarts the balls that rest through the observed frames, at the push. A predictor
        without per-ball memory (CV: a resting ball's last displacement is zero already; the
        Oracle: its carried velocity is zero) returns the state as it is."""
        return state


def _worlds(worlds: Sequence[World]) -> list[World]:
    return world_list(worlds, "a predictor")


def _check_obs(positions, forces, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pos = np.asarray(positions, dtype=np.float64)
    f = np.zeros_like(pos) if forces is None else np.asarray(forces, dtype=np.float64)
    if pos.shape != (*mask.shape, 2) or f.shape != pos.shape:
        raise ValueError(f"positions and forces must have shape {(*mask.shape, 2)}, got "
                         f"{pos.shape} and {f.shape}")
    return pos, f


class ConstantVelocity(Predictor):
    """CV: ``u_{t+k} = u_t`` for every k (plus ``F / m`` of a force applied at t)."""

    kind = "cv"

    def __init__(self, horizon: int = 20) -> None:
        self.horizon = int(horizon)

    def reset(self, worlds: Sequence[World]) -> Any:
        worlds = _worlds(worlds)
        return {"padded": WorldBatch.of(worlds), "previous": None}

    def step(self, state: Any, positions: np.ndarray,
             forces: np.ndarray | None = None) -> tuple[np.ndarray, Any]:
        pad = state["padded"]
        pos, f = _check_obs(positions, forces, pad.ball_mask)
        prev = state["previous"]
        u = np.zeros_like(pos) if prev is None else pos - prev
        u = np.where(pad.ball_mask[..., None], u + f / pad.masses[..., None], 0.0)
        out = np.repeat(u[:, :, None], self.horizon, axis=2)  # (B, N, h, 2)
        return out, {"padded": pad, "previous": pos}

    def select(self, state: Any, keep: np.ndarray) -> Any:
        prev = state["previous"]
        return {"padded": state["padded"].take(keep),
                "previous": None if prev is None else prev[keep]}


class Oracle(Predictor):
    """The simulator as a predictor: from the observed positions and the velocities it has
    carried (plus ``F / m``), it simulates the next h frames exactly."""

    kind = "oracle"

    def __init__(self, horizon: int = 20, physics: PhysicsConfig | None = None) -> None:
        self.horizon = int(horizon)
        self.physics = physics or PhysicsConfig()

    def reset(self, worlds: Sequence[World]) -> Any:
        worlds = _worlds(worlds)
        packed = pack([w.replace(forces=np.zeros_like(w.forces)) for w in worlds])
        return {"packed": packed, "padded": WorldBatch.of(worlds),
                "velocities": packed.initial_velocities}

    def step(self, state: Any, positions: np.ndarray,
             forces: np.ndarray | None = None) -> tuple[np.ndarray, Any]:
        pad = state["padded"]
        pos, f = _check_obs(positions, forces, pad.ball_mask)
        v = state["velocities"] + np.where(pad.ball_mask[..., None], f / pad.masses[..., None], 0)
        packed = dataclasses.replace(state["packed"], positions=pos).with_initial_velocities(v)
        roll = simulate_packed(packed, self.horizon, self.physics)
        u = np.diff(roll.positions, axis=1).transpose(0, 2, 1, 3)  # (B, N, h, 2)
        return u, {**state, "velocities": roll.velocities[:, 1]}

    def select(self, state: Any, keep: np.ndarray) -> Any:
        return {"packed": state["packed"].take(keep), "padded": state["padded"].take(keep),
                "velocities": state["velocities"][keep]}


class ModelPredictor(Predictor):
    """A trained OC or FC network behind the predictor interface."""

    learned = True

    def __init__(self, model: DisplacementNet, window: WindowConfig,
                 device: str | torch.device = "cpu", bf16: bool = False,
                 channels_last: bool = False) -> None:
        if model.config.kind != window.kind:
            raise ValueError(f"a {model.config.kind} model with {window.kind} windows")
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.window = window
        self.one = dataclasses.replace(window, length=1, history=1)  # the newest image only
        self.kind = model.config.kind
        self.horizon = model.config.horizon
        self.bf16 = bool(bf16)
        self.channels_last = bool(channels_last)
        if self.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        if self.device.type == "cpu":  # few rows per matrix product: column-major is faster
            self.model.column_major_()

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu",
             bf16: bool | None = None) -> ModelPredictor:
        """From a checkpoint (``cueball train``'s ``model.safetensors``) alone, in the memory
        layout it was trained with (channels-last or not). ``bf16`` (autocast) defaults to the
        training precision on a GPU and to float32 on CPU, which plans faster there
        (docs/planning.md, "Speed")."""
        ckpt = read_checkpoint(path)
        try:
            run = RunConfig.from_dict(ckpt["run_config"])
        except (TypeError, ValueError, KeyError) as exc:
            raise ValueError(f"{path}: bad run_config ({exc})") from None
        dev = torch.device(device)
        if bf16 is None:
            bf16 = run.train.bf16 and dev.type != "cpu"
        return cls(model_from_checkpoint(ckpt, device, where=str(path)), run.window, device,
                   bf16=bf16,
                   channels_last=run.train.channels_last)

    def reset(self, worlds: Sequence[World]) -> Any:
        worlds = _worlds(worlds)
        pad = WorldBatch.of(worlds)
        b_idx, n_idx = np.nonzero(pad.ball_mask)  # the (world, ball) pairs, M of them
        scene = Scene.from_batch(pad, dtype=torch.float64)  # padded tables and balls
        centers = pad.centers  # (B, 2), as in training windows
        b_t = torch.from_numpy(b_idx)
        static = {"vertices": scene.vertices[b_t], "vertex_mask": scene.vertex_mask[b_t],
                  "radii": scene.radii[b_t], "ball_mask": scene.ball_mask[b_t],
                  "ball_colors": scene.ball_colors[b_t], "wall_color": scene.wall_color[b_t],
                  "ball": torch.from_numpy(n_idx.astype(np.int64)),
                  "frame_center": torch.from_numpy(centers[b_idx])}
        return {"padded": pad, "pairs": (b_idx, n_idx), "static": static,
                "inputs": StepInputs(static, self.one, self.device), "images": None,
                "lstm": None, "fresh": None, "previous": None, "before": None}

    def _group(self, state, pos: np.ndarray) -> tuple[Group | None, np.ndarray | None]:
        """IOC: the pairs grouped by world, at ``pos`` ``(B, N, 2)``, and their displacements
        ``(B, N, 2)`` (None, None for OC and FC). A pair's displacement is the step from the
        previous observation, its ``before`` the one of the step before that (zero where not
        seen, and for pairs restarted)."""
        if not self.window.world_windows:
            return None, None
        b_idx, n_idx = state["pairs"]
        prev = state["previous"]
        u = np.zeros_like(pos) if prev is None else pos - prev
        before = np.zeros_like(pos) if state["before"] is None else state["before"].copy()
        if state["fresh"] is not None:
            fresh = state["fresh"].cpu().numpy()
            u[b_idx[fresh], n_idx[fresh]] = 0
            before[b_idx[fresh], n_idx[fresh]] = 0
        return self._group_frames(state, pos[:, None], u[:, None], before[:, None]), u

    def _group_frames(self, state, pos: np.ndarray, u: np.ndarray, before: np.ndarray
                      ) -> Group:
        """IOC's :class:`Group` of the pairs over k frames: centres ``pos``, displacements
        ``u`` and the displacements of the steps before them ``before`` ``(B, k, N, 2)``."""
        b_idx, n_idx = state["pairs"]
        n_w, n_n = state["padded"].ball_mask.shape
        dev = self.device

        def rows(x):  # (B, k, N, 2) -> (M, k, 2) on the device
            return torch.from_numpy(np.ascontiguousarray(x[b_idx, :, n_idx])).to(
                dev, torch.float32)

        static = state["static"]
        radii = static["radii"][torch.arange(len(n_idx)), static["ball"]]
        index = torch.from_numpy(b_idx * n_n + n_idx).to(dev)
        pad = state["padded"]  # the worlds' own tables, (B, V, 2)
        return Group(index, n_w, n_n, rows(pos), rows(u), radii.to(dev, torch.float32),
                     torch.ones(len(n_idx), dtype=torch.bool, device=dev),
                     torch.from_numpy(pad.vertices).to(dev, torch.float32),
                     torch.from_numpy(pad.vertex_mask).to(dev), rows(before))

    def _render(self, state, pos: np.ndarray) -> torch.Tensor:
        """The newest input of every (world, ball) pair at ball positions ``pos`` ``(B, N, 2)``:
        ``(M, C (+1 FC mask), P, P)``."""
        b_idx, _ = state["pairs"]
        return state["inputs"](torch.from_numpy(pos[b_idx]))

    @torch.no_grad()
    def views(self, world: World, history: np.ndarray) -> np.ndarray:
        """What the network sees of ``world`` after the frames ``history`` ``(F, N, 2)``: per
        ball the K most recent images, oldest first, ``(N, K, C, P, P)`` floats in [0, 1] --
        as :meth:`step` stacks them (before frame K - 1, frame 0 repeats). FC: the frame (the
        same for every ball); OC: each ball's glimpse."""
        hist = np.asarray(history, dtype=np.float64)
        if hist.ndim != 3 or len(hist) == 0 or hist.shape[1:] != (world.n_balls, 2):
            raise ValueError(f"history must be (frames, {world.n_balls}, 2), got {hist.shape}")
        state = self.reset([world])
        k, c = self.window.history, self.window.channels
        frames = [self._render(state, h[None])[:, :c] for h in hist[-k:]]  # K x (N, C, P, P)
        frames = [frames[0]] * (k - len(frames)) + frames
        return torch.stack(frames, 1).float().cpu().numpy()

    @torch.no_grad()
    def step(self, state: Any, positions: np.ndarray,
             forces: np.ndarray | None = None) -> tuple[np.ndarray, Any]:
        pad = state["padded"]
        pos, f = _check_obs(positions, forces, pad.ball_mask)
        b_idx, n_idx = state["pairs"]
        new = self._render(state, pos)  # (M, C (+1), P, P)
        c = self.window.channels
        frame = new[:, :c]
        k = self.window.history
        # The network's input, written in one pass into its memory layout: the last K images,
        # oldest first (before frame 0 they repeat frame 0, as in training), then FC's mask.
        x = torch.empty((new.shape[0], k * c + new.shape[1] - c, *new.shape[2:]),
                        device=new.device, dtype=new.dtype,
                        memory_format=torch.channels_last if self.channels_last
                        else torch.contiguous_format)  # (M, K * C (+1), P, P)
        imgs = x[:, : k * c].unflatten(1, (k, c))  # (M, K, C, P, P), a view
        fresh = state["fresh"]  # pairs restarted: their history starts at this frame
        if state["images"] is None:
            imgs.copy_(frame[:, None].expand_as(imgs))
        else:
            imgs[:, :-1] = state["images"][:, 1:]
            imgs[:, -1] = frame
            if fresh is not None:
                imgs[fresh] = frame[fresh, None].expand(-1, k, *frame.shape[1:])
        if self.window.kind == "fc":
            x[:, k * c:] = new[:, c:]  # the queried ball's mask
        force = torch.from_numpy(f[b_idx, n_idx]).to(self.device, torch.float32)
        group, u_now = self._group(state, pos)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            u, lstm = self.model(x[:, None], force[:, None], state["lstm"],
                                 group=group)  # (M, 1, h, 2)
        out = np.zeros((*pad.ball_mask.shape, self.horizon, 2))
        out[b_idx, n_idx] = u[:, 0].float().cpu().numpy()
        # The motion each ball leaves this step with: its displacement and its push's F / m.
        left = None if u_now is None else u_now + f / mass_for_radius(pad.radii)[..., None]
        return out, {**state, "images": imgs, "lstm": lstm, "fresh": None, "previous": pos,
                     "before": left}

    @torch.no_grad()
    def step_frames(self, state: Any, positions: np.ndarray) -> tuple[np.ndarray, Any]:
        """:meth:`Predictor.step_frames` in one batch: the k frames' inputs drawn in one
        renderer call, their images stacked into k histories, the network run on a k-frame
        window (the LSTM carried over from ``state``) -- k steps' work in one call (equal to k
        :meth:`step` calls up to float rounding; a test says so)."""
        pos = np.asarray(positions, dtype=np.float64)
        pad = state["padded"]
        if pos.ndim != 4 or pos.shape[::2] != pad.ball_mask.shape or pos.shape[3] != 2:
            raise ValueError(f"positions must be (B, k, N, 2) for {pad.ball_mask.shape}, got "
                             f"{pos.shape}")
        n_k = pos.shape[1]
        if n_k == 1 or state["images"] is None or state["fresh"] is not None:
            return super().step_frames(state, pos)  # a first or restarted frame: one by one
        b_idx, n_idx = state["pairs"]
        n_m, c, k = len(b_idx), self.window.channels, self.window.history
        key = ("inputs", n_k)  # the pairs' tables, prepared for k frames at once
        if key not in state:
            state = {**state, key: state["inputs"].take(torch.arange(n_m).repeat(n_k))}
        flat = torch.from_numpy(pos[b_idx].transpose(1, 0, 2, 3).reshape(-1, *pos.shape[2:]))
        new = state[key](flat).unflatten(0, (n_k, n_m)).transpose(0, 1)  # (M, k, C (+1), P, P)
        seq = torch.cat([state["images"][:, 1:], new[:, :, :c]], 1)  # (M, K - 1 + k, C, P, P)
        x = seq.unfold(1, k, 1).permute(0, 1, 5, 2, 3, 4)  # (M, k, K, C, P, P)
        x = x.flatten(2, 3)  # (M, k, K * C, P, P)
        if self.window.kind == "fc":
            x = torch.cat([x, new[:, :, c:]], 2)  # the queried ball's mask
        if self.channels_last:
            x = x.flatten(0, 1).contiguous(memory_format=torch.channels_last).view(x.shape)
        group = disp = None
        if self.window.world_windows:
            prev = np.concatenate([state["previous"][:, None], pos[:, :-1]], 1)
            disp = pos - prev  # (B, k, N, 2)
            last = np.zeros_like(pos[:, 0]) if state["before"] is None else state["before"]
            group = self._group_frames(state, pos, disp,
                                       np.concatenate([last[:, None], disp[:, :-1]], 1))
        force = torch.zeros((n_m, n_k, 2), device=self.device)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            u, lstm = self.model(x, force, state["lstm"], group=group)  # (M, k, h, 2)
        out = np.zeros((*pad.ball_mask.shape, self.horizon, 2))
        out[b_idx, n_idx] = u[:, -1].float().cpu().numpy()
        return out, {**state, "images": seq[:, -k:], "lstm": lstm, "previous": pos[:, -1],
                     "before": None if disp is None else disp[:, -1]}

    def restart(self, state: Any, balls: np.ndarray) -> Any:
        """OC and FC keep an LSTM state and an image history per (world, ball) pair: the
        restarted pairs' are zeroed (what :meth:`reset` starts from) and their history begins
        again at the next frame. Every push of the training data met such a fresh state (the
        sequences start at it), and a push after frames at rest is far off the data: the
        shipped 1-ball OC model, pushed after 3 frames at rest, is 51.6 px off at frame 10
        against 4.9 px from a fresh state (docs/planning.md, "A push after frames at rest")."""
        pm = np.asarray(balls, bool)[state["pairs"]]  # (M,)
        if state["lstm"] is None or not pm.any():
            return state  # nothing remembered yet
        dev = state["lstm"][0].device
        keep = torch.from_numpy(~pm).to(dev)[None, :, None]  # (1, M, 1)
        fresh = torch.from_numpy(pm).to(state["images"].device)
        return {**state, "lstm": tuple(x * keep for x in state["lstm"]), "fresh": fresh}

    def select(self, state: Any, keep: np.ndarray) -> Any:
        keep = np.asarray(keep, bool)
        b_idx, n_idx = state["pairs"]
        pk = keep[b_idx]  # the (world, ball) pairs of the kept worlds
        renumber = np.cumsum(keep) - 1
        pt = torch.from_numpy(np.flatnonzero(pk))
        lstm = state["lstm"]
        inputs = state["inputs"].take(pt)  # gathers the static states too
        return {"padded": state["padded"].take(keep), "pairs": (renumber[b_idx[pk]], n_idx[pk]),
                "static": inputs.states, "inputs": inputs,
                "images": None if state["images"] is None else state["images"][pt.to(
                    state["images"].device)],
                "lstm": None if lstm is None else tuple(x[:, pt.to(x.device)] for x in lstm),
                "fresh": None if state["fresh"] is None else state["fresh"][
                    pt.to(state["fresh"].device)],
                "previous": None if state["previous"] is None else state["previous"][keep],
                "before": None if state["before"] is None else state["before"][keep]}

    @torch.no_grad()
    def observe_sequences(self, states: dict, forces: torch.Tensor, chunk: int = 2000,
                          worlds: np.ndarray | None = None) -> np.ndarray:
        """Teacher-forced fast path for evaluation: the predictions at every frame of M whole
        observed sequences in large batches -- ``states`` as :func:`render_inputs` takes them for
        windows of T frames (positions ``(M, T + K - 1, N, 2)``), ``forces`` ``(M, T, 2)`` --
        -> ``(M, T, h, 2)``. Equal to :meth:`step` frame by frame (a test says so); about
        ``chunk`` frames are drawn and run at a time. ``worlds`` ``(M,)`` (non-decreasing)
        says which rows are balls of one world: needed by IOC, whose chunks hold whole
        worlds."""
        n_m, n_t = forces.shape[:2]
        cfg = dataclasses.replace(self.window, length=n_t)
        out = np.zeros((n_m, n_t, self.horizon, 2))
        per = max(1, chunk // n_t)
        grouped = self.window.world_windows
        if grouped and worlds is None:
            raise ValueError("an ioc model needs the rows' worlds (worlds=...)")
        wid = np.arange(n_m) if worlds is None else np.asarray(worlds, dtype=np.int64)
        if len(wid) != n_m or np.any(np.diff(wid) < 0):
            raise ValueError(f"worlds must be {n_m} non-decreasing world ids")
        a = 0
        while a < n_m:  # rows a .. b-1: about `per` rows, never splitting a world
            b = min(n_m, a + per)
            if grouped and b < n_m and wid[b] == wid[b - 1]:
                b = int(np.searchsorted(wid, wid[b - 1], side="right"))
            part = {k: v[a:b] for k, v in states.items()}
            if grouped:  # on the device once, for the renderer and the grouping alike
                part = {k: v.to(self.device) for k, v in part.items()}
            x = render_inputs(part, cfg, device=self.device)  # (m, T, C, P, P)
            if self.channels_last:
                x = x.flatten(0, 1).contiguous(memory_format=torch.channels_last).view(x.shape)
            f = forces[a:b].to(self.device, torch.float32)
            group = None
            if grouped:
                _, local = np.unique(wid[a:b], return_inverse=True)
                group = window_group(part, self.window.history, torch.from_numpy(local),
                                     int(local.max()) + 1, f)
            with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
                u, _ = self.model(x, f, group=group)
            out[a:b] = u.float().cpu().numpy()
            a = b
        return out


ROLLOUT = "rollout:"
"""The prefix of a predictor spec whose forecasts are rebuilt from its own rollout."""


class RolloutForecast(Predictor):
    """Another predictor's forecasts rebuilt from its own one-step rollout (``rollout:SPEC``):
    at each observed frame its forecast for t+1 is ``inner``'s; then it moves the balls by that
    step, observes the imagined frame (new glimpses and messages) and takes the first step
    forecast there as its forecast for t+2, and so on to ``horizon`` (which may pass
    ``inner``'s). A chain of contacts that one look cannot foresee is then re-read frame by
    frame, as :func:`cueball.imagination.imagine` does, at ``horizon`` times the cost. The
    observed state goes on; the rollout's is dropped."""

    def __init__(self, inner: Predictor, horizon: int) -> None:
        if isinstance(inner, RolloutForecast):
            raise ValueError("a rollout of a rollout: name the predictor after one 'rollout:'")
        self.inner, self.horizon, self.learned = inner, int(horizon), inner.learned
        self.kind = f"rollout-{inner.kind}"

    def reset(self, worlds: Sequence[World]) -> Any:
        return self.inner.reset(worlds)

    def step(self, state: Any, positions: np.ndarray,
             forces: np.ndarray | None = None) -> tuple[np.ndarray, Any]:
        u, after = self.inner.step(state, positions, forces)  # (B, N, h_inner, 2)
        out = np.zeros((*u.shape[:2], self.horizon, 2))
        out[:, :, 0] = u[:, :, 0]
        pos, imagined = np.asarray(positions, np.float64), after
        for k in range(1, self.horizon):
            pos = pos + out[:, :, k - 1]  # the imagined frame t+k
            v, imagined = self.inner.step(imagined, pos, None)
            out[:, :, k] = v[:, :, 0]
        return out, after

    def step_frames(self, state: Any, positions: np.ndarray) -> tuple[np.ndarray, Any]:
        if self.horizon == 1:  # a one-frame rollout is the inner forecast: its batched path
            return self.inner.step_frames(state, positions)
        return super().step_frames(state, positions)

    def select(self, state: Any, keep: np.ndarray) -> Any:
        return self.inner.select(state, keep)

    def restart(self, state: Any, balls: np.ndarray) -> Any:
        return self.inner.restart(state, balls)

    def __getattr__(self, name: str) -> Any:
        """What else a caller reads of a learned predictor (``window``, ``views``, ``model``,
        ``device``) is the inner one's."""
        if name == "inner":  # not set yet (e.g. while copying): no recursion
            raise AttributeError(name)
        return getattr(self.inner, name)


def inner_spec(spec: str) -> str:
    """The predictor spec a ``rollout:`` spec rolls out (the spec itself otherwise)."""
    return spec[len(ROLLOUT):] if spec.startswith(ROLLOUT) else spec


def get(spec: str, horizon: int = 20, device: str | torch.device = "cpu",
        physics: PhysicsConfig | None = None) -> Predictor:
    """A predictor by name: ``"cv"``, ``"oracle"``, ``"shipped:NAME"`` (a checkpoint shipped
    with cueball, e.g. ``shipped:oc-rect-1b``) or the path of a trained checkpoint; any of them
    after ``rollout:`` for its forecasts rebuilt from its own rollout (:class:`RolloutForecast`,
    ``horizon`` frames). ``horizon`` applies to CV, the Oracle and rollouts (a checkpoint has
    its own).

    >>> from cueball.predictors import get
    >>> oc = get("shipped:oc-rect-1b")  # the 1-ball object-centric model, on CPU
    >>> oc.kind, oc.learned, oc.horizon, oc.window.history  # it sees 4 frames, predicts 20
    ('oc', True, 20, 4)
    >>> cv = get("cv", horizon=1)
    >>> cv.kind, cv.learned, cv.horizon
    ('cv', False, 1)

    :func:`cueball.imagination.imagine` rolls any of them out."""
    check_device(device)
    if spec.startswith(ROLLOUT):
        return RolloutForecast(get(inner_spec(spec), 1, device, physics), horizon)
    if spec == "cv":
        return ConstantVelocity(horizon)
    if spec == "oracle":
        return Oracle(horizon, physics)
    return ModelPredictor.load(spec, device)  # (shipped:NAME read by checkpoint_file)


