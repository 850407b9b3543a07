"""Prediction metrics (paper, section 4 and Table 1) — the core of the evaluation protocol.

A predictor runs along each test sequence from frame 0 with its recurrent state, seeing the true
observations; at every frame t it predicts the displacements ``u_{t+1} .. u_{t+h}``. Each
prediction is compared with the truth where the sequence has it:

- angle error: degrees between predicted and true displacement;
- relative magnitude error: ``| |u~| - |u| | / |v|``, with ``v`` the true instantaneous velocity
  at the target frame (dividing by ``|u|`` would let bounce frames, where ``|u|`` can be near 0,
  dominate; the paper's near-zero CV magnitude errors suggest its denominator was the speed).

Target frames where the ball is at rest are left out (and counted). "Near collisions" keeps the
target frames within [-4, 4] frames of a collision of that ball. Predictions are scored from
t = 1, the first frame with a previous displacement for CV, so every predictor is scored on the
same entries. The full protocol, its CLI and suites are issue 5's; this module holds the parts
that training already needs.
"""

from __future__ import annotations

import numpy as np
import torch

from cueball.dataset import BilliardsData
from cueball.models import Predictor
from cueball.physics import NEAR_COLLISION_WINDOW
from cueball.windows import WindowConfig, WindowDataset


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
        """Entries ``(T, h)``: predictions/truth ``(T, h, 2)``, true speed at the target frame,
        whether the target exists, whether it is near a collision."""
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
        for g in self.sums:
            n = np.maximum(self.counts[g], 1)
            out[g] = {"angle_deg": (self.sums[g][0] / n).tolist(),
                      "magnitude_rel": (self.sums[g][1] / n).tolist(),
                      "count": self.counts[g].tolist()}
        return out


def _near_collision(events: np.ndarray, ball: int, length: int) -> np.ndarray:
    """``(length,)`` bool: frame within ``NEAR_COLLISION_WINDOW`` of a collision of ``ball``."""
    frames = events[(events[:, 1] == ball) | (events[:, 2] == ball), 0]
    near = np.zeros(length, bool)
    for f in frames:
        near[max(0, f - NEAR_COLLISION_WINDOW): f + NEAR_COLLISION_WINDOW + 1] = True
    return near


@torch.no_grad()
def evaluate(predictor: Predictor | str, data: BilliardsData, sequences, config: WindowConfig,
             device: str = "cpu") -> dict:
    """Score ``predictor`` (a model, or ``"cv"``) on every ball of ``sequences`` (global ids)."""
    ds = WindowDataset(data, config, samples=1, render=True)
    h = config.horizon
    scores = Scores(h)
    if isinstance(predictor, Predictor):
        predictor.eval()
    for seq in np.asarray(sequences, dtype=np.int64):
        shard, j = data.locate(int(seq))
        length = int(shard.lengths[j])
        pos = shard.frames(j)  # (L, N, 2)
        vel = shard.frames(j, field="velocities")
        for ball in range(shard.n_balls):
            # Truth in float64 from the stored positions: true[t, k-1] = u_{t+k}.
            disp = np.concatenate([np.zeros((1, 2)), np.diff(pos[:, ball], axis=0)])  # u_t
            tk = np.arange(length)[:, None] + np.arange(1, h + 1)[None]  # target frames (L, h)
            valid = tk <= length - 1
            tk_c = np.minimum(tk, length - 1)
            true = disp[tk_c]  # (L, h, 2)
            if predictor == "cv":
                pred = np.repeat(disp[:, None], h, axis=1)  # the last true displacement
            else:
                item = ds.window(int(seq), ball, 0, length=length)
                x = item["inputs"][None].to(device)
                pred, _ = predictor(x, item["forces"][None].to(device))
                pred = pred[0].float().cpu().numpy().astype(np.float64)
            speed = np.linalg.norm(vel[tk_c, ball], axis=-1)
            near = _near_collision(shard.seq_events(j), ball, length)[tk_c]
            valid = valid & (np.arange(length) >= 1)[:, None]  # scored from t = 1
            scores.add(pred, true, speed, valid, near)
    return scores.result()


def table_rows(results: dict[str, dict], horizons=(1, 5, 20)) -> list[str]:
    """A Table-1-style markdown table: ``angle°/magnitude`` per predictor, overall and near
    collisions, at the given horizons."""
    names = list(results)
    head = "| time | " + " | ".join(f"{n} overall" for n in names) + " | " + " | ".join(
        f"{n} near coll." for n in names) + " |"
    rows = [head, "|" + "---|" * (1 + 2 * len(names))]
    for k in horizons:
        cells = []
        for group in ("overall", "near_collision"):
            for n in names:
                g = results[n][group]
                if k <= len(g["angle_deg"]):
                    cells.append(f"{g['angle_deg'][k - 1]:.1f}°/{g['magnitude_rel'][k - 1]:.2f}")
                else:
                    cells.append("-")
        rows.append(f"| t+{k} | " + " | ".join(cells) + " |")
    return rows


def evaluate_run(run_dir, sequences: int | None = None, device: str = "cpu") -> dict:
    """Score a training run's final model and CV on the run's held-out validation sequences."""
    from pathlib import Path

    from cueball.train import RunConfig, load, read_checkpoint, split_sequences

    run_dir = Path(run_dir)
    ckpt = read_checkpoint(run_dir / "model.pt")
    run = RunConfig.from_dict(ckpt["run_config"])
    data = BilliardsData(run.data)
    _, val = split_sequences(data.n_sequences, run.train.val_fraction)
    val = val if sequences is None else val[:sequences]
    model = load(run_dir / "model.pt", device)
    return {run.model.kind: evaluate(model, data, val, run.window, device),
            "cv": evaluate("cv", data, val, run.window, device),
            "sequences": val.tolist()}
