"""Training: presets, the loss, the loop, self-describing checkpoints, exact resume.

A run folder holds ``config.json`` (the resolved run config), ``metrics.jsonl`` (one JSON row per
log interval and validation), ``ckpt.pt`` (the latest resume state, written atomically),
``model.safetensors`` (the final model) and, when tensorboard is installed, ``tb/`` scalars
(file formats: :mod:`cueball.checkpoint`).

Exact resume: the windows of step k are items ``k*B .. k*B+B-1`` of a dataset whose items depend
only on (seed, index), the model starts from ``torch.manual_seed(seed)`` and nothing else draws
random numbers, so a run killed at any point and resumed from its last checkpoint ends at the
same weights as an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from cueball import __version__
from cueball.checkpoint import (  # noqa: F401 (TrainConfig, RunConfig, init_from: re-exported)
    MODEL_FILE,
    STATE_FILE,
    RunConfig,
    TrainConfig,
    check_run_folder,
    init_from,
    read_checkpoint,
    save_model,
    save_state,
    split_data,
    truncate_metrics,
)
from cueball.dataset import BilliardsData
from cueball.fileio import locked_folder, write_json
from cueball.inputs import WindowConfig, render_inputs, window_group
from cueball.models import (
    ConvLayer,
    DisplacementNet,
    Group,
    ModelConfig,
    RelationConfig,
    build,
    load_alexnet,
)
from cueball.progress import progress_bar
from cueball.windows import WindowDataset

__all__ = ["DERIVED", "PRESETS", "SECTIONS", "Preset", "RunConfig", "TrainConfig", "configure",
           "flatten_worlds", "horizon_weights", "init_from", "native_bf16", "prediction_error",
           "prediction_loss", "resolve", "save_checkpoint", "train"]


@dataclass(frozen=True)
class Preset:
    """A named bundle: the window (inputs), the network sizes and the training schedule."""

    window: WindowConfig
    conv: tuple[ConvLayer, ...]
    encoder: int
    lstm: int
    train: TrainConfig
    lstm_layers: int = 2
    kind_train: dict = field(default_factory=dict)
    """Per model kind, ``TrainConfig`` fields that differ from ``train`` (e.g. FC's precision)."""
    kind_model: dict = field(default_factory=dict)
    """Per model kind, ``ModelConfig`` fields that differ from the defaults (FC's norm)."""
    kind_window: dict = field(default_factory=dict)
    """Per model kind, ``WindowConfig`` fields that differ from ``window`` (IOC's contact share)."""
    bf16_if_native: bool = False
    """``train.bf16`` holds only where the device computes bf16 natively (:func:`native_bf16`);
    elsewhere the run resolves to float32, which is faster there. The resolved value is what
    ``config.json`` records; ``bf16`` given to :func:`resolve` (or ``--set train.bf16=...``)
    overrides it."""


def native_bf16(device: str | torch.device) -> bool:
    """Whether ``device`` has native bf16 arithmetic, where autocast to it speeds training up: a
    CUDA GPU that supports it, or a CPU with AMX tiles or AVX512-BF16. Without them torch emulates
    bf16 and trains slower than in float32 (this 2-core AVX-512 CPU, OC with the ``cpu`` preset:
    98 windows/s with autocast against 187 without)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    cpu = torch.cpu
    checks = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(bool(getattr(cpu, name, lambda: False)()) for name in checks)


IOC_RELATION = RelationConfig(cushion=True, reach_frames=24.0, outcome=True, trust=True,
                              own=True, push=True, rest=True, steady=True, exact=True,
                              recover=True)
"""Every preset's IOC relation: courses through one cushion too, 24 frames ahead (the horizon
and the 4 frames past a contact that near-collision scores count), and the per-horizon contact
head, trusting the outcome of the pairs that meet first and each ball's own course, a pushed
ball's at t+1 ungated, a steady ball's at every horizon up to a heard contact (a ball just past
a bounce or a contact counted steady at its motion after it), and where those courses are
exact (steady balls, their first contact) nothing learned added; a ball at rest stays so until
a course meets it (docs/multiball.md, the ablation)."""

PRESETS: dict[str, Preset] = {
    # Seconds, for tests: tiny images, short windows, a few steps.
    "debug": Preset(
        window=WindowConfig(length=6, horizon=5, glimpse_px=16, frame_px=16),
        conv=(ConvLayer(8, 3, 2, 1), ConvLayer(8, 3, 2, 1)),
        encoder=16, lstm=16,
        train=TrainConfig(steps=12, batch=4, warmup=2, val_every=6, val_batches=2, ckpt_every=4,
                          log_every=2),
        kind_model={"ioc": {"relation": IOC_RELATION}},
    ),
    # This 2-core CPU: a strided 32-64-96-128 CNN on 32-px glimpses, 2 x 256 LSTM; OC with bf16
    # autocast where the CPU has native bf16 (AMX / AVX512-BF16), float32 elsewhere.
    # A quarter of the windows start at the push (frame 0), so the force input is trained: with
    # uniform start frames only ~1 % do, and the model predicted half the push's velocity.
    # OC: three quarters of the windows hide walls from the glimpse for stretches, so that the
    # LSTM learns to carry the velocity where the view cannot show it (bigger tables), and 4000
    # steps, which that harder task needs to match the in-distribution accuracy (ablation in
    # docs/generalisation.md: 0.75 beat 0.5 on both rect-1b and rect-large-1b).
    # A quarter of the other windows hold a ball-ball contact (multi-ball data only).
    "cpu": Preset(
        window=WindowConfig(glimpse_px=32, frame_px=32, first_frame_share=0.25,
                            contact_share=0.25, hide_share=0.75),
        conv=(ConvLayer(32, 5, 2, 2), ConvLayer(64, 3, 2, 1), ConvLayer(96, 3, 2, 1),
              ConvLayer(128, 3, 2, 1)),
        encoder=256, lstm=256,
        train=TrainConfig(steps=2500, bf16=True, channels_last=True),
        # FC in fp32: 135 windows/s against 85 with bf16 autocast (this CPU, 32-px frames; two
        # separate runs, and this VM's speed drifts, so a rough figure).
        # FC: 5000 steps, and GroupNorm after each conv. Without the norm FC sat on the
        # no-motion plateau (loss 0.50) for ~1750 of its 2500 steps; with it the loss is 0.35
        # by step 400, and 5000 steps reach the paper's FC (docs/generalisation.md, "The FC
        # baseline").
        # IOC: a batch is 20 world windows (40-60 ball windows at 2-3 balls); it starts from
        # a trained OC model (docs/multiball.md), hence half the learning rate.
        kind_train={"oc": {"steps": 4000}, "fc": {"bf16": False, "steps": 5000},
                    "ioc": {"batch": 20, "lr": 5e-4}},
        kind_model={"fc": {"norm": "group"}, "ioc": {"relation": IOC_RELATION}},
        # IOC: half of the windows not at the push hold a ball-ball contact (docs/multiball.md).
        kind_window={"ioc": {"contact_share": 0.5}},
        bf16_if_native=True,
    ),
    # The paper's AlexNet-style layout at 227 px, for a GPU (conv2/conv3 take AlexNet weights).
    "paper": Preset(
        window=WindowConfig(glimpse_px=227, frame_px=227, first_frame_share=0.25,
                            contact_share=0.25, hide_share=0.75),
        conv=(ConvLayer(64, 11, 4, 2, pool=3), ConvLayer(192, 5, 1, 2, pool=3),
              ConvLayer(384, 3, 1, 1), ConvLayer(128, 3, 1, 1, pool=3)),
        encoder=1024, lstm=1024,
        train=TrainConfig(steps=60_000, lr=3e-4, warmup=1000, val_every=2000,
                          ckpt_every=2000, log_every=100, workers=4),
        kind_model={"fc": {"norm": "group"}, "ioc": {"relation": IOC_RELATION}},
    ),
}


def resolve(kind: str, preset: str, data: str | os.PathLike | Sequence[str | os.PathLike],
            sets: dict | None = None, **overrides) -> RunConfig:
    """The run config of model ``kind`` (``oc``/``fc``/``ioc``) on ``preset`` and ``data`` (one
    dataset or several: :attr:`RunConfig.data`), with ``TrainConfig``
    field overrides (e.g. ``steps=100``), run fields (``init``, ``device``, ...) and ``sets``
    (``--set`` overrides of any field, :func:`configure`)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    p = PRESETS[preset]
    train_fields = {f.name for f in dataclasses.fields(TrainConfig)}
    train_over = {**p.kind_train.get(kind, {}),
                  **{k: v for k, v in overrides.items() if k in train_fields and v is not None}}
    run_over = {k: v for k, v in overrides.items() if k not in train_fields}
    # Hiding walls from the view is an object-centric augmentation; FC sees whole frames.
    window = dataclasses.replace(p.window, kind=kind,
                                 **({"hide_share": 0.0} if kind == "fc" else {}),
                                 **p.kind_window.get(kind, {}))
    model = ModelConfig(kind=kind, in_channels=window.input_shape()[1],
                        image_px=window.input_shape()[2], conv=p.conv, encoder=p.encoder,
                        lstm=p.lstm, lstm_layers=p.lstm_layers, horizon=window.horizon,
                        **p.kind_model.get(kind, {}))
    run = RunConfig(model=model, window=window, train=dataclasses.replace(p.train, **train_over),
                    preset=preset, data=data, **run_over)
    run = configure(run, sets) if sets else run
    chosen = "bf16" in train_over or "bf16" in (sets or {}).get("train", {})
    if p.bf16_if_native and run.train.bf16 and not chosen and not native_bf16(run.device):
        run = dataclasses.replace(run, train=dataclasses.replace(run.train, bf16=False))
    return run


SECTIONS = ("window", "model", "train")
"""The sections of a run config that ``--set SECTION.FIELD=VALUE`` reaches (a bare ``FIELD``
is a run field: ``data``, ``init``, ``device``, ...)."""
DERIVED = ("kind", "in_channels", "image_px", "horizon")
"""Model fields that follow the window (``window.kind``, its image size and horizon)."""


def configure(run: RunConfig, sets: dict[str, dict]) -> RunConfig:
    """``run`` with overrides ``{section: {field: value}}`` (:func:`cueball.overrides.parse_sets`
    of ``--set`` items): the window first, then the model (its input size and horizon follow
    the window), the training, the run's own fields. Unknown sections or fields and bad values
    are ``ValueError``s; every config's own validation runs."""
    from cueball.overrides import override

    unknown = sorted(set(sets) - {"", *SECTIONS})
    if unknown:
        raise ValueError(f"unknown config section {unknown[0]!r}; --set takes "
                         f"{', '.join(s + '.FIELD' for s in SECTIONS)} or a run FIELD")
    window = override(run.window, sets.get("window", {}), "window")
    derived = sorted(set(sets.get("model", {})) & set(DERIVED))
    if derived:
        raise ValueError(f"model.{derived[0]} follows the window; set window.kind, "
                         "window.glimpse_px / frame_px, window.history or window.horizon instead")
    shape = window.input_shape()
    model = dataclasses.replace(run.model, kind=window.kind, in_channels=shape[1],
                                image_px=shape[2], horizon=window.horizon)
    model = override(model, sets.get("model", {}), "model")
    train = override(run.train, sets.get("train", {}), "train")
    top = sets.get("", {})
    nested = sorted(set(top) & {*SECTIONS, "cueball_version"})
    if nested:
        raise ValueError(f"{nested[0]} is a section or fixed; set {nested[0]}.FIELD=VALUE")
    return override(dataclasses.replace(run, window=window, model=model, train=train), top, "run")


# -- loss ---------------------------------------------------------------------------------------
def horizon_weights(h: int) -> torch.Tensor:
    """The paper's ``w_k = exp(-k^(1/4))``, k = 1..h."""
    k = torch.arange(1, h + 1, dtype=torch.float64)
    return torch.exp(-k ** 0.25).float()


def prediction_error(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                     velocity_scale: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The loss's numerator ``sum w_k ||u~ - u||^2`` (units of ``velocity_scale``) over the
    valid entries, and its denominator ``sum w_k`` over them (summed across processes in DDP);
    ``pred``/``target`` (B, W, h, 2), ``mask`` (B, W, h)."""
    w = horizon_weights(pred.shape[-2]).to(pred.device)  # (h,)
    err = ((pred.float() - target) / velocity_scale).square().sum(-1)  # (B, W, h)
    m = mask.to(err.dtype) * w
    return (err * m).sum(), m.sum().detach()


def prediction_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                    velocity_scale: float) -> torch.Tensor:
    """The paper's ``sum_k w_k ||u~_{t+k} - u_{t+k}||^2``, ``w_k = exp(-k^(1/4))``, as a weighted
    mean over valid (window, frame, k) entries (masked past the sequence end)."""
    num, den = prediction_error(pred, target, mask, velocity_scale)
    return num / den.clamp_min(1e-12)


# -- checkpoints --------------------------------------------------------------------------------
def save_checkpoint(path: Path, model: DisplacementNet, run: RunConfig, step: int,
                    optimizer: torch.optim.Optimizer | None = None,
                    scheduler: torch.optim.lr_scheduler.LRScheduler | None = None,
                    seconds: float | None = None) -> Path:
    """Write a self-describing checkpoint atomically: a model checkpoint (safetensors) for a
    ``.safetensors`` path, else a resume state (torch's format, tensors and plain containers
    only) with the optimizer, scheduler and RNG state, and the ``seconds`` trained so far."""
    if Path(path).suffix == ".safetensors":
        return save_model(path, model, run.model.to_dict(), run.to_dict(), step)
    return save_state(path, {
        "cueball_version": __version__, "model_config": run.model.to_dict(),
        "run_config": run.to_dict(), "model": model.state_dict(), "step": step,
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "scheduler": scheduler.state_dict() if scheduler is not None else None,
        "rng": {"torch": torch.get_rng_state()}, "seconds": seconds})


# -- the loop -----------------------------------------------------------------------------------
def _schedule(cfg: TrainConfig):
    def factor(step: int) -> float:
        if step < cfg.warmup:
            return (step + 1) / cfg.warmup
        t = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
        return cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * t))

    return factor


@dataclass(frozen=True)
class _Dist:
    """This process's place in a ``torchrun`` job (world 1 when run alone)."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @classmethod
    def from_env(cls) -> _Dist:
        return cls(int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1)),
                   int(os.environ.get("LOCAL_RANK", 0)))

    @property
    def main(self) -> bool:
        """Rank 0 alone writes files."""
        return self.rank == 0

    def sum(self, t: torch.Tensor) -> torch.Tensor:
        if self.world > 1:
            torch.distributed.all_reduce(t)
        return t


class _Run:
    """Everything one training run holds; :func:`train` drives it."""

    def __init__(self, run: RunConfig, out: Path, resume: bool, dist: _Dist = _Dist()) -> None:
        self.run, self.out, self.dist = run, out, dist
        cfg = run.train
        if cfg.batch % dist.world:
            raise ValueError(f"batch {cfg.batch} does not split over {dist.world} processes")
        device = run.device
        if dist.world > 1 and device.startswith("cuda"):
            device = f"cuda:{dist.local_rank}"
        self.device = torch.device(device)
        self.data = BilliardsData(run.data)
        train_ids, val_ids = split_data(self.data, cfg.val_fraction)
        self.train_set = WindowDataset(self.data, run.window, cfg.steps * cfg.batch, cfg.seed,
                                       render=False, sequences=train_ids)
        self.val_set = WindowDataset(self.data, run.window, cfg.val_batches * cfg.batch,
                                     cfg.seed + 1, render=False, sequences=val_ids)
        torch.manual_seed(cfg.seed)
        self.model = build(run.model).to(self.device)
        if cfg.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr,
                                     weight_decay=cfg.weight_decay)
        self.sched = torch.optim.lr_scheduler.LambdaLR(self.opt, _schedule(cfg))
        self.step = 0
        self.saved_step: int | None = None  # the step of the last checkpoint written (resume's)
        self.seconds = 0.0  # trained before this process: resumed runs carry their checkpoint's
        self.started = time.perf_counter()  # _steps restarts it where its loop starts
        ckpt_path = out / STATE_FILE
        if resume and ckpt_path.exists():
            ckpt = read_checkpoint(ckpt_path)
            if _as_run(ckpt["run_config"]) != run:  # (read: a 0.1.0 run's names are older)
                raise ValueError(f"{ckpt_path} was made by another configuration; resume with "
                                 "the same arguments or use a new --out")
            self.model.load_state_dict(ckpt["model"])
            self.opt.load_state_dict(ckpt["optimizer"])
            self.sched.load_state_dict(ckpt["scheduler"])
            torch.set_rng_state(ckpt["rng"]["torch"])
            self.step = int(ckpt["step"])
            self.saved_step = self.step
            self.seconds = float(ckpt.get("seconds") or 0.0)  # (none before 2026-12-24)
        else:
            if run.init:
                init_from(self.model, run.init)
            if run.alexnet_weights:
                load_alexnet(self.model, run.alexnet_weights)
        self.net = self.model  # what forward and backward go through (DDP-wrapped in a job)
        if dist.world > 1:
            ids = [dist.local_rank] if self.device.type == "cuda" else None
            self.net = torch.nn.parallel.DistributedDataParallel(self.model, device_ids=ids)

    def batches(self, dataset: WindowDataset, start: int, stop: int):
        """Minibatches ``start..stop-1`` of ``dataset``: batch k is items ``k*B .. k*B+B-1``
        (so resuming is exact), of which this process takes its ``B / world`` share."""
        b, world, rank = self.run.train.batch, self.dist.world, self.dist.rank
        part = b // world
        items = [k * b + rank * part + j for k in range(start, stop) for j in range(part)]
        loader = torch.utils.data.DataLoader(
            torch.utils.data.Subset(dataset, items), batch_size=part, shuffle=False,
            num_workers=self.run.train.workers)
        yield from loader

    def forward(self, batch) -> tuple[torch.Tensor, torch.Tensor]:
        """(loss to backpropagate, the whole batch's loss for logging), equal in all processes:
        each holds its share of the numerator over the whole batch's denominator, times the
        world size (DDP averages gradients), so the gradient is the whole batch's."""
        cfg = self.run.train
        group = None
        if self.run.window.world_windows:
            batch, group = flatten_worlds(batch, self.run.window.history, self.device)
        x = render_inputs(batch, self.run.window, device=self.device)  # (B, W, C, P, P)
        if cfg.channels_last:
            x = x.flatten(0, 1).contiguous(memory_format=torch.channels_last).view(x.shape)
        forces = batch["forces"].to(self.device)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
            pred, _ = self.net(x, forces, group=group)
        num, den = prediction_error(pred, batch["targets"].to(self.device),
                                    batch["target_mask"].to(self.device),
                                    self.run.model.velocity_scale)
        den = self.dist.sum(den.clone()).clamp_min(1e-12)
        whole = self.dist.sum(num.detach().clone()) / den
        return num / den * self.dist.world, whole

    @torch.no_grad()
    def validate(self) -> float:
        self.model.eval()
        losses = [float(self.forward(b)[1])
                  for b in self.batches(self.val_set, 0, self.run.train.val_batches)]
        self.model.train()
        return float(np.mean(losses))

    def diverged(self, loss: torch.Tensor) -> None:
        """Stop: the loss of the next step is not finite (the last checkpoint is kept)."""
        kept = (f"{self.out / STATE_FILE} keeps the last checkpoint (step {self.saved_step})"
                if self.saved_step is not None else "before its first checkpoint")
        raise ValueError(f"the loss is not finite at step {self.step + 1} ({loss.item()}); "
                         f"training stopped, {kept}: lower train.lr or check the data")

    def elapsed(self) -> float:
        """Seconds of training up to now, over every attempt up to the checkpoint resumed."""
        return self.seconds + time.perf_counter() - self.started

    def checkpoint(self) -> Path:
        self.saved_step = self.step
        return save_checkpoint(self.out / STATE_FILE, self.model, self.run, self.step, self.opt,
                               self.sched, seconds=round(self.elapsed(), 3))


def _as_run(d: dict) -> RunConfig | None:
    try:
        return RunConfig.from_dict(d)
    except (TypeError, ValueError, KeyError):
        return None


def flatten_worlds(batch: dict, history: int, device: str | torch.device) -> tuple[dict, Group]:
    """A batch of B world windows (every entry ``(B, N, ...)``) as rows (world-major), one
    per real ball, and their :class:`cueball.models.Group`. Padded slots (worlds of fewer
    balls than the dataset's most) are dropped: they would be drawn and carried for nothing."""
    if "states" not in batch:
        raise ValueError("world windows are grouped from their states: make the dataset "
                         "with render=False")
    mask = batch["ball_mask"]  # (B, N)
    n_b, n_n = mask.shape
    keep = mask.flatten()  # (B * N,)
    rows = {k: v.flatten(0, 1)[keep] for k, v in batch.items()
            if k not in ("states", "ball_mask")}
    rows["states"] = {k: v.flatten(0, 1)[keep].to(device) for k, v in batch["states"].items()}
    worlds = torch.arange(n_b).repeat_interleave(n_n)[keep].to(device)
    return rows, window_group(rows["states"], history, worlds, n_b, rows.get("forces"))


def _kill_switch() -> int | None:
    """Test hook: ``CUEBALL_TEST_SIGKILL_AT=k`` SIGKILLs this process after step k is taken."""
    value = os.environ.get("CUEBALL_TEST_SIGKILL_AT")
    return int(value) if value else None


def train(run: RunConfig, out: str | os.PathLike, resume: bool = False,
          progress: bool = True) -> Path:
    """Train ``run`` into folder ``out``; returns the final checkpoint ``out/model.safetensors``.

    Under ``torchrun`` (``WORLD_SIZE > 1``) the processes split every minibatch
    (DistributedDataParallel; gloo on CPU, nccl on GPU) and rank 0 alone writes.
    """
    dist = _Dist.from_env()
    out = Path(out)
    check_run_folder(out, resume)
    if dist.world > 1:
        backend = "nccl" if run.device.startswith("cuda") else "gloo"
        torch.distributed.init_process_group(backend)
    try:
        return _loop(run, out, resume, progress, dist)
    finally:
        if dist.world > 1:
            torch.distributed.destroy_process_group()


def _loop(run: RunConfig, out: Path, resume: bool, progress: bool, dist: _Dist) -> Path:
    r = _Run(run, out, resume, dist)  # reads the data and checkpoints first: bad inputs fail
    if not dist.main:  # rank 0 alone writes, and holds the folder
        return _steps(run, out, r, progress, dist)
    with locked_folder(out, "training"):  # made here, after the inputs were read
        check_run_folder(out, resume)  # again: a run may have finished beside this one
        return _steps(run, out, r, progress, dist)


def _steps(run: RunConfig, out: Path, r: _Run, progress: bool, dist: _Dist) -> Path:
    """The training loop of :func:`train` (rank 0 inside the folder's lock)."""
    cfg = run.train
    metrics = tb = None
    if dist.main:
        write_json(out / "config.json", run.to_dict())
        truncate_metrics(out / "metrics.jsonl", r.step)
        metrics = (out / "metrics.jsonl").open("a")
        tb = _tensorboard(out / "tb")
    kill_at = _kill_switch()
    bar = progress_bar(cfg.steps, f"train {run.model.kind}", "step",
                       enabled=progress and dist.main, initial=r.step)
    shown: dict = {}
    t0, n0 = time.perf_counter(), r.step
    r.started = t0
    for batch in r.batches(r.train_set, r.step, cfg.steps):
        loss, whole = r.forward(batch)
        if not torch.isfinite(loss.detach()).item():
            r.diverged(loss)
        r.opt.zero_grad(set_to_none=True)
        loss.backward()
        grad = torch.nn.utils.clip_grad_norm_(r.model.parameters(), cfg.clip)
        r.opt.step()
        r.sched.step()
        r.step += 1
        bar.update(1)
        row = None
        if r.step % cfg.log_every == 0 or r.step == cfg.steps:
            rate = (r.step - n0) * cfg.batch / (time.perf_counter() - t0)
            row = {"step": r.step, "loss": whole.item(), "grad_norm": grad.item(),
                   "lr": r.sched.get_last_lr()[0], "windows_per_s": rate,
                   "seconds": round(r.elapsed(), 1)}
        if r.step % cfg.val_every == 0 or r.step == cfg.steps:
            row = (row or {"step": r.step}) | {"val_loss": r.validate()}
        if row is not None and dist.main:
            metrics.write(json.dumps(row) + "\n")
            metrics.flush()
            shown["loss"] = f"{row.get('loss', whole.item()):.4f}"
            if "val_loss" in row:
                shown["val_loss"] = f"{row['val_loss']:.4f}"
            if "windows_per_s" in row:
                shown["windows_per_s"] = f"{row['windows_per_s']:.0f}"
            bar.set_postfix(**shown)
            if tb is not None:
                for k, v in row.items():
                    if k != "step":
                        tb.add_scalar(k, v, r.step)
        if dist.main and (r.step % cfg.ckpt_every == 0 or r.step == cfg.steps):
            r.checkpoint()
        if kill_at is not None and r.step == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
    bar.close()
    if not dist.main:
        return out / MODEL_FILE
    metrics.close()
    if tb is not None:
        tb.close()
    r.checkpoint()
    return save_checkpoint(out / MODEL_FILE, r.model, run, r.step)


def _tensorboard(folder: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard not installed: scalars stay in metrics.jsonl only
        return None
    return SummaryWriter(str(folder))
