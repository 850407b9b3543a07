"""The evaluation protocol (paper, section 4, Table 1, Figure 4), frozen in one module.

A predictor (:mod:`cueball.predictors`) runs along each test sequence from frame 0 with its
recurrent state, seeing the true positions and the force at frame 0; at every frame t it predicts
the displacements ``u_{t+1} .. u_{t+h}``, each compared with the truth where the sequence has it:

- angle error: degrees between predicted and true displacement;
- relative magnitude error: ``| |u~| - |u| | / |v|``, with ``v`` the true instantaneous velocity
  at the target frame (dividing by ``|u|`` would let bounce frames, where ``|u|`` can be near 0,
  dominate; the paper's near-zero CV magnitude errors suggest its denominator was the speed).

Target frames where the ball is at rest are left out (and counted). "Near collisions" keeps the
target frames within [-4, 4] frames of a collision of that ball. Predictions are scored from
t = 1, the first frame with a previous displacement for CV, so every predictor is scored on the
same entries. Sequences are batched (sorted by length, so that little is wasted on padding) and
every ball of a batch is predicted at once.

The standard test sets (:data:`TEST_SETS`) are generated from fixed seeds, disjoint from the
training seeds of the README (0, 1, 2), by :func:`ensure_test_set` whenever they are missing, so
a result is reproducible from the protocol alone. See ``docs/evaluation.md``.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from cueball import __version__
from cueball.checkpoint import MODEL_FILE, RunConfig, read_checkpoint, split_data
from cueball.dataset import BilliardsData, DataFormatError
from cueball.physics import NEAR_COLLISION_WINDOW, PhysicsConfig, near_collision_mask
from cueball.predictors import ConstantVelocity, ModelPredictor, Predictor
from cueball.progress import progress_bar

__all__ = ["BATCH", "PROTOCOL_VERSION", "TABLE_HORIZONS", "TEST_SETS", "Scores", "TestSet",
           "angle_error_deg", "check_disjoint", "ensure_test_set", "evaluate", "evaluate_run",
           "near_collision", "physics_of", "result_record", "table_cell", "table_rows"]

PROTOCOL_VERSION = 1
TABLE_HORIZONS = (1, 5, 20)
BATCH = 256
"""Balls predicted together (sequences per batch: ``BATCH // balls``)."""


@dataclasses.dataclass(frozen=True)
class TestSet:
    """One standard test set: ``sequences`` worlds of ``family`` with ``balls`` balls."""

    family: str
    balls: int
    sequences: int
    seed: int

    @property
    def name(self) -> str:
        return f"{self.family}-{self.balls}b"


# Seeds 10_000 + ... never meet the training seeds (0, 1, 2 in the README; any seed < 10 000).
TEST_SETS = {ts.name: ts for ts in (
    TestSet("rect", 1, 500, 10_001), TestSet("rect", 2, 300, 10_002),
    TestSet("rect", 3, 200, 10_003), TestSet("rect", 4, 150, 10_004),
    TestSet("rect", 6, 100, 10_006), TestSet("rect-large", 1, 300, 10_101),
    TestSet("polygon", 1, 300, 10_201), TestSet("polygon-concave", 1, 300, 10_301),
)}


def ensure_test_set(root: str | Path, name: str, workers: int | None = None) -> Path:
    """The folder of standard test set ``name`` under ``root``, generated if missing."""
    from cueball.generate import GenerateConfig, generate

    if name not in TEST_SETS:
        raise ValueError(f"unknown test set {name!r}; choose from {', '.join(TEST_SETS)}")
    ts = TEST_SETS[name]
    out = Path(root) / name
    if not any(out.glob("shard-*.h5")):
        generate(GenerateConfig(family=ts.family, balls=ts.balls, sequences=ts.sequences,
                                seed=ts.seed), out, workers=workers)
    a = BilliardsData(out, in_memory=False).attrs
    want = {"family": ts.family, "n_balls": ts.balls, "generator_seed": ts.seed,
            "n_sequences": ts.sequences}
    got = {k: a.get(k) for k in want}
    if {k: str(v) for k, v in got.items()} != {k: str(v) for k, v in want.items()}:
        raise ValueError(f"{out} holds {got}, not the standard test set {name} {want}; remove "
                         "it (it is regenerated) or choose another data root")
    return out


# -- metrics -----------------------------------------------------------------------------------
def angle_error_deg(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Angle in degrees between 2-D vectors ``(..., 2)`` (0..180)."""
    a = np.arctan2(pred[..., 1], pred[..., 0]) - np.arctan2(true[..., 1], true[..., 0])
    return np.degrees(np.abs((a + np.pi) % (2 * np.pi) - np.pi))


class Scores:
    """Running sums of angle and magnitude errors per horizon, overall and near collisions."""

    def __init__(self, horizon: int) -> None:
        self.h = horizon
        self.sums = {g: np.zeros((2, horizon)) for g in ("overall", "near_collision")}
        self.counts = {g: np.zeros(horizon, dtype=np.int64) for g in self.sums}
        self.at_rest = 0

    def add(self, pred: np.ndarray, true: np.ndarray, speed: np.ndarray, valid: np.ndarray,
            near: np.ndarray) -> None:
        """Entries ``(..., h)``: predictions/truth ``(..., h, 2)``, the true speed at the
        target frame, whether the target exists, whether it is near a collision."""
        h = self.h
        pred, true = pred.reshape(-1, h, 2), true.reshape(-1, h, 2)
        speed, valid, near = (a.reshape(-1, h) for a in (speed, valid, near))
        moving = speed > 1e-9
        self.at_rest += int((valid & ~moving).sum())
        ok = valid & moving
        ang = angle_error_deg(pred, true)
        mag = np.abs(np.linalg.norm(pred, axis=-1) - np.linalg.norm(true, axis=-1))
        mag = mag / np.where(moving, speed, 1.0)
        for group, mask in (("overall", ok), ("near_collision", ok & near)):
            self.sums[group][0] += np.where(mask, ang, 0).sum(0)
            self.sums[group][1] += np.where(mask, mag, 0).sum(0)
            self.counts[group] += mask.sum(0)

    def result(self) -> dict:
        out = {"horizons": list(range(1, self.h + 1)), "at_rest": self.at_rest}
        for g in self.sums:  # a horizon with no entries has no mean (None)
            c = self.counts[g]
            n = np.maximum(c, 1)
            out[g] = {key: [float(v) if k > 0 else None for v, k in zip(vals / n, c, strict=True)]
                      for key, vals in (("angle_deg", self.sums[g][0]),
                                        ("magnitude_rel", self.sums[g][1]))}
            out[g]["count"] = c.tolist()
        return out


def near_collision(events: np.ndarray, n_balls: int, length: int) -> np.ndarray:
    """``(length, n_balls)`` bool: frame f lies within ``NEAR_COLLISION_WINDOW`` frames of a
    collision of that ball; ``events`` rows ``(frame, ball_i, ball_j)`` (``-1``: a wall)."""
    ev = np.asarray(events, dtype=np.int64).reshape(-1, 3)
    ev = np.concatenate([np.zeros((len(ev), 1), np.int64), ev], axis=1)  # one world
    return near_collision_mask(ev, (1, length, n_balls), NEAR_COLLISION_WINDOW)[0]


# -- running a predictor along sequences ----------------------------------------------------------
def evaluate(predictor: Predictor, data: BilliardsData, sequences: Iterable[int] | None = None,
             batch: int = BATCH, progress: bool = False, fast: bool = True) -> dict:
    """Score ``predictor`` on every ball of ``sequences`` (global ids; default all) of ``data``,
    ``batch`` balls at a time. A trained model sees true observations only, so with ``fast`` it
    runs each whole sequence in one teacher-forced pass
    (:meth:`~cueball.predictors.ModelPredictor.observe_sequences`), equal to stepping it frame by
    frame through the predictor interface (``fast=False``, the reference).

    Returns per-horizon means and counts, overall and near collisions (see the module docstring).
    """

    h = predictor.horizon
    seqs = np.arange(data.n_sequences) if sequences is None else np.asarray(
        list(sequences), dtype=np.int64)
    if len(seqs) == 0:
        raise ValueError("no sequences to evaluate")
    scores = Scores(h)
    # Group by shard (one ball count each), sort by length, cut into batches.
    located = [data.locate(int(s)) for s in seqs]
    groups: dict[int, list[int]] = {}
    for (shard, j) in located:
        groups.setdefault(id(shard), []).append(j)
    shards = {id(s): s for s, _ in located}
    bar = progress_bar(len(seqs), f"evaluate {predictor.kind}", "seq", enabled=progress)
    for key, js in groups.items():
        shard = shards[key]
        js = sorted(js, key=lambda j: int(shard.lengths[j]))
        per = max(1, batch // shard.n_balls)
        for start in range(0, len(js), per):
            part = js[start: start + per]
            _score_batch(predictor, shard, part, scores, fast)
            bar.update(len(part))
    bar.close()
    return scores.result()


def _score_batch(predictor: Predictor, shard, js: list[int], scores: Scores,
                 fast: bool = True) -> None:
    h, n_n = predictor.horizon, shard.n_balls
    lengths = np.array([int(shard.lengths[j]) for j in js])
    n_b, n_t = len(js), int(lengths.max())
    pos = np.empty((n_b, n_t, n_n, 2))
    vel = np.empty((n_b, n_t, n_n, 2))
    near = np.zeros((n_b, n_t, n_n), bool)
    for b, j in enumerate(js):
        p, v = shard.frames(j), shard.frames(j, field="velocities")
        pos[b], vel[b] = p[np.minimum(np.arange(n_t), len(p) - 1)], v[np.minimum(
            np.arange(n_t), len(v) - 1)]  # finished sequences hold their last frame
        near[b] = np.pad(near_collision(shard.seq_events(j), n_n, len(p)),
                         ((0, n_t - len(p)), (0, 0)))
    forces = shard.forces[js]
    if fast and isinstance(predictor, ModelPredictor):
        pred = _teacher_forced(predictor, shard, js, pos)
    else:
        state = predictor.reset([shard.world(j) for j in js])
        pred = np.zeros((n_b, n_t, n_n, h, 2))
        for t in range(n_t - 1):  # the last frame has nothing to predict
            u, state = predictor.step(state, pos[:, t], forces if t == 0 else None)
            pred[:, t] = u
    disp = np.concatenate([np.zeros_like(pos[:, :1]), np.diff(pos, axis=1)], 1)  # u_t
    tk = np.arange(n_t)[:, None] + np.arange(1, h + 1)[None]  # (T, h) target frames
    tk_c = np.minimum(tk, n_t - 1)
    true = disp[:, tk_c].transpose(0, 1, 3, 2, 4)  # (B, T, N, h, 2)
    speed = np.linalg.norm(vel[:, tk_c], axis=-1).transpose(0, 1, 3, 2)  # (B, T, N, h)
    near_k = near[:, tk_c].transpose(0, 1, 3, 2)
    valid = (tk[None] <= lengths[:, None, None] - 1) & (np.arange(n_t) >= 1)[None, :, None]
    valid = np.broadcast_to(valid[:, :, None], (n_b, n_t, n_n, h))
    scores.add(pred, true, speed, valid, near_k)


def _teacher_forced(predictor: ModelPredictor, shard, js: list[int],
                    pos: np.ndarray) -> np.ndarray:
    """``(B, T, N, h, 2)`` predictions of a model along the observed sequences ``js`` (their
    positions ``pos`` ``(B, T, N, 2)``, finished ones holding their last frame), every ball."""
    import torch

    from cueball.windows import window_states

    n_b, n_t, n_n = pos.shape[:3]
    k = predictor.window.history
    frames = np.maximum(np.arange(n_t + k - 1) - (k - 1), 0)  # frames before 0 repeat frame 0
    n_v = max(len(shard.table(j)) for j in js)
    items = [window_states(shard, j, ball, pos[b][frames], n_v, n_n) for b, j in enumerate(js)
             for ball in range(n_n)]
    states = torch.utils.data.default_collate(items)
    forces = torch.zeros((n_b * n_n, n_t, 2))
    forces[:, 0] = torch.from_numpy(shard.forces[js].reshape(-1, 2))
    u = predictor.observe_sequences(states, forces,
                                    worlds=np.repeat(np.arange(n_b), n_n))  # (B * N, T, h, 2)
    return u.reshape(n_b, n_n, n_t, *u.shape[2:]).transpose(0, 2, 1, 3, 4)


def physics_of(data: BilliardsData) -> PhysicsConfig:
    """The physics options a dataset was generated with (for the Oracle)."""
    phys = data.attrs.get("physics", {})
    if isinstance(phys, str):
        phys = json.loads(phys)
    return PhysicsConfig(**phys)


def check_disjoint(model_path: str | Path, data: BilliardsData) -> None:
    """``ValueError`` if ``data`` was generated like the model's own training data (same family,
    ball count and seed): testing on training worlds would flatter the model."""
    try:
        run = RunConfig.from_dict(read_checkpoint(model_path)["run_config"])
    except (TypeError, KeyError) as exc:
        raise ValueError(f"{model_path}: bad run_config ({exc})") from None
    def key(attrs: dict) -> tuple[str, ...]:
        return tuple(str(attrs.get(k)) for k in ("family", "n_balls", "generator_seed"))

    try:  # every generation of the training data (a run may join several)
        trained = {key(s.attrs) for s in BilliardsData(run.data, in_memory=False).shards}
    except (DataFormatError, OSError, KeyError, TypeError, ValueError):
        return  # the training data is not on this machine (or unreadable): nothing to compare
    for shard in data.shards:  # every one: a folder or list may join several generations
        a = shard.attrs
        if key(a) in trained:
            named = run.data if isinstance(run.data, str) else ", ".join(run.data)
            raise ValueError(f"{shard.path} was generated with the same family, ball count and "
                             f"seed ({a.get('generator_seed')}) as the model's training data "
                             f"{named}; evaluate on other worlds (e.g. the standard test "
                             "sets: --suite paper)")


def result_record(model: str, data_path: str, scores: dict, predictor: Predictor,
                  data: BilliardsData, sequences: int) -> dict:
    """The documented JSON of one evaluation (docs/evaluation.md)."""
    attrs = data.attrs
    return {
        "model": model, "data": str(data_path), **scores,
        "sequences": sequences,
        "config": {"protocol_version": PROTOCOL_VERSION, "horizon": predictor.horizon,
                   "near_collision_window": NEAR_COLLISION_WINDOW, "scored_from_frame": 1,
                   "predictor": predictor.kind,
                   "data_family": attrs.get("family"), "data_balls": int(attrs.get("n_balls")),
                   "data_seed": int(attrs.get("generator_seed"))},
        "cueball_version": __version__,
    }


def table_rows(results: dict[str, dict],
               horizons: Iterable[int] = TABLE_HORIZONS) -> list[str]:
    """A Table-1-style markdown table: ``angle°/magnitude`` per predictor, overall and near
    collisions, at the given horizons."""
    names = list(results)
    head = "| time | " + " | ".join(f"{n} overall" for n in names) + " | " + " | ".join(
        f"{n} near coll." for n in names) + " |"
    rows = [head, "|" + "---|" * (1 + 2 * len(names))]
    for k in horizons:
        cells = []
        for group in ("overall", "near_collision"):
            cells += [table_cell(results[n], group, k) for n in names]
        rows.append(f"| t+{k} | " + " | ".join(cells) + " |")
    return rows


def table_cell(record: dict, group: str, k: int) -> str:
    """``angle°/magnitude`` of an evaluation record at horizon ``k`` (``-`` where unscored)."""
    g = record[group]
    if k > len(g["angle_deg"]) or g["angle_deg"][k - 1] is None:
        return "-"
    return f"{g['angle_deg'][k - 1]:.1f}°/{g['magnitude_rel'][k - 1]:.2f}"


def evaluate_run(run_dir: str | Path, sequences: int | None = None, device: str = "cpu") -> dict:
    """Score a training run's final model and CV on the run's held-out validation sequences."""

    run_dir = Path(run_dir)
    ckpt = read_checkpoint(run_dir / MODEL_FILE)
    run = RunConfig.from_dict(ckpt["run_config"])
    data = BilliardsData(run.data)
    _, val = split_data(data, run.train.val_fraction)
    val = val if sequences is None else val[:sequences]
    model = ModelPredictor.load(run_dir / MODEL_FILE, device)
    return {run.model.kind: evaluate(model, data, val),
            "cv": evaluate(ConstantVelocity(model.horizon), data, val),
            "sequences": val.tolist()}
