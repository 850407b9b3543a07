"""Checkpoint files: weights as safetensors, configuration as JSON -- data, never code.

A **model checkpoint** (``model.safetensors``, what ``cueball train`` writes last and what every
command that takes ``--model`` reads) is one safetensors file: the network's tensors, and in the
file's JSON header, under the metadata key ``"cueball"``, the JSON text of ``{"format",
"cueball_version", "model_config", "run_config", "step"}``. It can be shared, inspected (the
header is plain JSON: ``python -m cueball.checkpoint FILE`` prints it) and loaded without trusting
whoever made it: nothing in it is code. The training folder beside it also holds the run config
as ``config.json`` (the Hugging Face convention of ``config.json`` + ``model.safetensors``); a
folder passed where a checkpoint is expected means its ``model.safetensors``.

The **resume state** (``ckpt.pt``: weights, optimizer, scheduler and RNG state, what ``train
--resume`` continues from) stays in torch's format, which the optimizer's state needs, and is
read with ``torch.load(weights_only=True)``: tensors and plain containers only, so a file that
holds any other pickled object is refused before anything in it runs. Older ``.pt`` model
checkpoints load through the same path.

Everything read is checked: the configuration must describe the weights (names and shapes), and
every weight must be finite; a bad file gets a one-line ``ValueError`` naming it.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from cueball import __version__
from cueball.checks import check_bool, check_int, check_number
from cueball.fileio import atomic_write
from cueball.inputs import WindowConfig
from cueball.models import DisplacementNet, ModelConfig, build

if TYPE_CHECKING:
    from cueball.dataset import BilliardsData

__all__ = ["FORMAT", "MAX_HEADER_BYTES", "MAX_WEIGHT_BYTES", "MODEL_FILE", "PLANNER_1B",
           "PLANNER_TASKS", "SHIPPED", "SHIPPED_AS",
           "STATE_FILE", "SUFFIXES", "RunConfig", "TrainConfig", "check_run_folder",
           "checkpoint_file", "convert", "init_from", "load", "model_from_checkpoint",
           "read_checkpoint", "resolve_spec", "save_model", "save_state", "shipped_checkpoint",
           "split_data", "split_sequences", "truncate_metrics"]

FORMAT = 1
"""The model checkpoint format (the ``"format"`` of its metadata)."""
MODEL_FILE = "model.safetensors"
"""A training run's final model checkpoint, inside its folder."""
STATE_FILE = "ckpt.pt"
"""A training run's resume state, inside its folder."""
SUFFIXES = (".safetensors", ".pt")
"""What a checkpoint file may be: safetensors (the format), or torch's (read weights-only)."""


# -- the run configuration a checkpoint carries ---------------------------------------------
@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and bookkeeping of one run."""

    steps: int = 5000
    batch: int = 50
    """Windows per minibatch (paper: 50 windows of 20 frames)."""
    lr: float = 1e-3
    weight_decay: float = 1e-4
    clip: float = 1.0
    """Gradient-norm clipping."""
    warmup: int = 200
    """Linear warm-up steps, then cosine decay to ``min_lr_ratio * lr``."""
    min_lr_ratio: float = 0.1
    val_fraction: float = 0.05
    """Share of the dataset's sequences held out for validation (the last ones)."""
    val_every: int = 500
    val_batches: int = 10
    ckpt_every: int = 250
    log_every: int = 25
    seed: int = 0
    bf16: bool = False
    """bfloat16 autocast (CPU and GPU)."""
    channels_last: bool = False
    workers: int = 0
    """DataLoader worker processes."""

    def __post_init__(self) -> None:
        for name in ("steps", "batch", "val_every", "val_batches", "ckpt_every", "log_every"):
            check_int(f"train {name}", getattr(self, name), 1, 10**8)
        check_int("train warmup", self.warmup, 0, 10**8)
        check_int("train seed", self.seed, 0, 2**63 - 1)
        check_int("train workers", self.workers, 0, 256)
        if not (isinstance(self.lr, int | float) and self.lr > 0):  # the historic message
            raise ValueError(f"need lr > 0, clip > 0 and 0 <= min_lr_ratio <= 1 (lr {self.lr!r})")
        check_number("train lr", self.lr, 0, 10, low_open=True)
        check_number("train clip", self.clip, 0, 1e6, low_open=True)
        check_number("train min_lr_ratio", self.min_lr_ratio, 0, 1)
        check_number("train weight_decay", self.weight_decay, 0, 10)
        check_number("train val_fraction", self.val_fraction, 0, 1, low_open=True)
        if self.val_fraction == 1:
            raise ValueError("train val_fraction must lie in (0, 1), got 1")
        check_bool("train bf16", self.bf16)
        check_bool("train channels_last", self.channels_last)


@dataclass(frozen=True)
class RunConfig:
    """The resolved configuration of a run: saved as ``config.json`` and in every checkpoint."""

    model: ModelConfig
    window: WindowConfig
    train: TrainConfig
    preset: str
    data: str | tuple[str, ...]
    """The training data: one dataset folder or shard file, or several joined into one
    training set (:class:`cueball.dataset.BilliardsData`; saved as a JSON list)."""
    init: str | None = None
    alexnet_weights: str | None = None
    device: str = "cpu"
    cueball_version: str = field(default=__version__)

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", data_spec(self.data))

    def to_dict(self) -> dict:
        d = {**asdict(self), "model": self.model.to_dict()}
        if isinstance(self.data, tuple):
            d["data"] = list(self.data)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> RunConfig:
        return cls(model=ModelConfig.from_dict(d["model"]),
                   window=WindowConfig.from_dict(d["window"]), train=TrainConfig(**d["train"]),
                   **{k: v for k, v in d.items() if k not in ("model", "window", "train")})


def data_spec(data: str | os.PathLike | Sequence[str | os.PathLike]
              ) -> str | tuple[str, ...]:
    """A run's ``data`` in its saved form: one path as a string (as every run before several
    were allowed), several as a tuple of strings; ``ValueError`` for none or a non-path."""
    many = isinstance(data, list | tuple)
    items = list(data) if many else [data]
    if not items or not all(isinstance(x, str | os.PathLike) and str(x) for x in items):
        raise ValueError(f"data takes a dataset path or a list of them, got {data!r}")
    paths = tuple(str(x) for x in items)
    if len(set(paths)) < len(paths):
        raise ValueError(f"data names a dataset twice: {list(paths)}")
    return paths[0] if len(paths) == 1 else paths


def split_sequences(n: int, val_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Train and validation sequence ids: the last ``val_fraction`` (at least one) is held out."""
    if n < 2:
        raise ValueError("need at least 2 sequences to hold some out for validation")
    n_val = min(n - 1, max(1, round(n * val_fraction)))
    ids = np.arange(n)
    return ids[: n - n_val], ids[n - n_val:]


def split_data(data: BilliardsData, val_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Train and validation global sequence ids of a :class:`cueball.dataset.BilliardsData`:
    :func:`split_sequences` within each generation it joins (shards agreeing on
    :data:`cueball.dataformat.GENERATION_ATTRS`), so that joined datasets each keep their own
    held-out tail; one generation's split is :func:`split_sequences` of the whole."""
    from cueball.dataformat import GENERATION_ATTRS

    groups: dict[str, list[np.ndarray]] = {}
    for shard, start in zip(data.shards, data.offsets[:-1], strict=True):
        key = json.dumps([str(shard.attrs.get(k)) for k in GENERATION_ATTRS])
        groups.setdefault(key, []).append(start + np.arange(shard.n_sequences))
    train, val = [], []
    for parts in groups.values():
        ids = np.concatenate(parts)
        tr, va = split_sequences(len(ids), val_fraction)
        train.append(ids[tr])
        val.append(ids[va])
    return np.sort(np.concatenate(train)), np.sort(np.concatenate(val))


# -- files -----------------------------------------------------------------------------------
def save_model(path: str | os.PathLike, model: torch.nn.Module, model_config: dict,
               run_config: dict, step: int) -> Path:
    """Write ``model``'s weights and its configuration as a safetensors file, atomically. The
    same weights and configuration give the same bytes."""
    from safetensors.torch import save

    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    meta = {"format": FORMAT, "cueball_version": __version__, "model_config": model_config,
            "run_config": run_config, "step": int(step)}
    data = save(tensors, metadata={"cueball": json.dumps(meta, sort_keys=True)})
    return atomic_write(Path(path), lambda tmp: tmp.write_bytes(data))


def save_state(path: str | os.PathLike, state: dict) -> Path:
    """Write a resume state (tensors and plain containers only) in torch's format, atomically;
    serialised in memory first, so the bytes do not depend on the temporary file's name."""
    buf = io.BytesIO()
    torch.save(state, buf)
    data = buf.getvalue()
    return atomic_write(Path(path), lambda tmp: tmp.write_bytes(data))


def check_run_folder(out: Path, resume: bool) -> None:
    """A run folder is not a dataset's (nor inside one), and a new run does not start where one
    is (``FileExistsError``)."""
    from cueball.dataformat import SHARD_GLOB

    for folder in (out, *out.resolve().parents):
        if folder.is_dir() and next(folder.glob(SHARD_GLOB), None) is not None:
            raise ValueError(f"--out {out} is inside the dataset folder {folder}; write the run "
                             "elsewhere")
    if (out / STATE_FILE).exists() and not resume:
        raise FileExistsError(f"{out} already holds a run; pass --resume to continue it or "
                              "choose another --out")


def truncate_metrics(path: Path, step: int) -> None:
    """On resume, drop rows written after the checkpoint (they will be written again), and a
    last row torn by the kill (not JSON, or no step); a torn row before the last is damage
    this run did not make, and an error."""
    if not path.exists():
        return
    lines = [line for line in path.read_text(errors="replace").splitlines() if line.strip()]
    rows = []
    for i, line in enumerate(lines):
        try:
            row = json.loads(line)
            at = int(row["step"])
        except (ValueError, TypeError, KeyError):
            if i == len(lines) - 1:
                break  # the kill tore the last write: it is rewritten by the resumed run
            raise ValueError(f"{path}: line {i + 1} is not a metrics row; move the file away "
                             "to resume") from None
        if at <= step:
            rows.append(line)
    atomic_write(path, lambda tmp: tmp.write_text("".join(r + "\n" for r in rows)))


def resolve_spec(spec: str) -> str:
    """The file behind a checkpoint spec: ``shipped:NAME`` -> the shipped file; else ``spec``."""
    if spec.startswith("shipped:"):
        return str(shipped_checkpoint(spec.split(":", 1)[1]))
    return spec


def checkpoint_file(path: str | os.PathLike) -> Path:
    """The checkpoint file behind ``path``: itself, a folder's ``model.safetensors``, or the
    shipped file of ``shipped:NAME`` (every name the command line takes)."""
    path = Path(resolve_spec(path) if isinstance(path, str) else path)
    if path.is_dir():
        path = path / MODEL_FILE
    if not path.is_file():
        raise ValueError(f"checkpoint {path} does not exist")
    if path.suffix not in SUFFIXES:
        raise ValueError(f"{path} is not a checkpoint (expected a .safetensors or .pt file)")
    return path


def read_checkpoint(path: str | os.PathLike) -> dict:
    """A checkpoint's contents: ``model_config``, ``run_config`` (dicts), ``model`` (the state
    dict), ``step``, ``cueball_version``; from a resume state also ``optimizer``, ``scheduler``,
    ``rng`` and ``seconds`` (trained up to it; None before 2026-12-24). Nothing is unpickled
    but tensors and plain containers."""
    path = checkpoint_file(path)
    ckpt = _read_safetensors(path) if path.suffix == ".safetensors" else _read_torch(path)
    for key in ("model_config", "run_config"):
        if not isinstance(ckpt.get(key), dict):
            raise ValueError(f"{path} is not a cueball checkpoint (no {key})")
    if not isinstance(ckpt.get("model"), dict) or not all(
            isinstance(v, torch.Tensor) for v in ckpt["model"].values()):
        raise ValueError(f"{path} is not a cueball checkpoint (no model weights)")
    return ckpt


MAX_WEIGHT_BYTES = 1 << 30
"""The most weight data a checkpoint may declare (the largest cueball model holds ~60 MB): a
header declaring more is refused before any tensor is read."""
MAX_HEADER_BYTES = 100 << 20  # the safetensors format's own cap


def _read_safetensors(path: Path) -> dict:
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        header = _safetensors_header(path)
        declared = max((int(v["data_offsets"][1]) for k, v in header.items()
                        if k != "__metadata__"), default=0)
        if declared > MAX_WEIGHT_BYTES:
            raise ValueError(f"it declares {declared / 2**20:.0f} MB of weights, more than any "
                             f"cueball model ({MAX_WEIGHT_BYTES >> 20} MB at most)")
        if declared > path.stat().st_size:
            raise ValueError("it declares more weight data than the file holds (truncated?)")
        weights = load_file(path)  # read lazily, tensor by tensor, never the file whole
    except (SafetensorError, OSError, ValueError, RuntimeError, KeyError, TypeError,
            IndexError) as exc:
        raise ValueError(f"{path} is not a readable safetensors file: {exc}") from None
    text = header.get("__metadata__", {}).get("cueball")
    if text is None:
        raise ValueError(f"{path} is a safetensors file without cueball's metadata (not a "
                         "cueball checkpoint)")
    try:
        meta = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"{path}: cueball metadata is not JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: cueball metadata is not a JSON object")
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: checkpoint format {meta.get('format')!r}; this cueball "
                         f"reads format {FORMAT}")
    return {**meta, "model": weights}


def _safetensors_header(path: Path) -> dict:
    """A safetensors file's header (its JSON: tensor entries and ``__metadata__``), read from
    the file's start alone."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(8)
        if len(head) < 8:
            raise ValueError("too short for a safetensors header")
        n = int.from_bytes(head, "little")
        if n > min(size - 8, MAX_HEADER_BYTES):
            raise ValueError("header longer than the file or than 100 MB")
        raw = f.read(n)
    try:
        header = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise ValueError(f"header is not JSON ({exc})") from None
    if not isinstance(header, dict) or not isinstance(header.get("__metadata__", {}), dict):
        raise ValueError("header metadata is not an object")
    return header


def _read_torch(path: Path) -> dict:
    import pickle

    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path} holds pickled objects other than tensors and plain "
                         f"containers; cueball does not load it, since unpickling can run code "
                         f"({first})") from None
    except Exception as exc:  # torch raises many kinds on a bad file
        raise ValueError(f"{path} is not a readable checkpoint: {exc}") from None
    if not isinstance(ckpt, dict):
        raise ValueError(f"{path} is not a cueball checkpoint (not a dict)")
    return ckpt


def model_from_checkpoint(ckpt: dict, device: str | torch.device = "cpu",
                          where: str = "checkpoint") -> DisplacementNet:
    """The network of a checkpoint read by :func:`read_checkpoint`, in eval mode; a
    ``ValueError`` if its configuration does not describe its weights or a weight is not
    finite."""
    try:
        cfg = ModelConfig.from_dict(ckpt["model_config"])
        with torch.device("meta"):  # shapes only: nothing allocated before they match
            want = build(cfg).state_dict()
    except (TypeError, ValueError, KeyError) as exc:
        raise ValueError(f"{where}: bad model_config ({exc})") from None
    weights = ckpt["model"]
    missing = sorted(set(want) - set(weights))
    extra = sorted(set(weights) - set(want))
    wrong = sorted(k for k in set(want) & set(weights)
                   if tuple(want[k].shape) != tuple(weights[k].shape))
    if missing or extra or wrong:
        parts = [f"{name}: {', '.join(keys[:3])}{' ...' if len(keys) > 3 else ''}"
                 for name, keys in (("missing", missing), ("unexpected", extra),
                                    ("wrong shape", wrong)) if keys]
        raise ValueError(f"{where}: its model_config does not match its weights "
                         f"({'; '.join(parts)})")
    cast = sorted(k for k in want if weights[k].dtype != want[k].dtype and not (
        weights[k].is_floating_point() and want[k].is_floating_point()))
    if cast:
        raise ValueError(f"{where}: weights of the wrong dtype ({', '.join(cast[:3])}: "
                         f"{weights[cast[0]].dtype}, expected {want[cast[0]].dtype})")
    bad = sorted(k for k, v in weights.items() if v.is_floating_point()
                 and not bool(torch.isfinite(v).all()))
    if bad:
        raise ValueError(f"{where}: non-finite weights in {', '.join(bad[:3])}")
    model = build(cfg)
    model.load_state_dict(weights)
    return model.to(device).eval()


def load(path: str | os.PathLike, device: str | torch.device = "cpu") -> DisplacementNet:
    """Rebuild the network of a checkpoint from the file alone, in eval mode."""
    return model_from_checkpoint(read_checkpoint(path), device, where=str(path))


SHIPPED = Path(__file__).resolve().parent / "checkpoints"
"""Checkpoints shipped with cueball (see checkpoints/README.md there)."""


SHIPPED_AS = {"oc-1b": "oc-rect-1b", "oc-3b": "oc-rect-3b", "oc-mixed-1b": "oc-mixed-1b",
              "ioc-3b": "ioc-rect-3b"}
"""Which ``cueball reproduce`` run each shipped checkpoint is (run name -> shipped name)."""

PLANNER_1B = "oc-small-rect-1b"
"""The shipped 1-ball OC model that ``cueball demo`` and the ``cueball serve`` page plan 1-ball
shots of :data:`PLANNER_TASKS` on rectangles with: the paper's OC with a smaller network (a
16-32-48-64 CNN, 128-wide encoder and LSTM layers; a quarter of ``oc-rect-1b``'s weights), as
accurate as ``oc-rect-1b`` on ``rect-1b`` and a few times cheaper a planning step
(docs/planning.md, "A smaller network for planning")."""
PLANNER_TASKS = ("reach", "bank")
"""The tasks :data:`PLANNER_1B` plans as well as ``oc-rect-1b`` (intercept, a push after frames at
rest, it plans worse: 78 % of collisions against 89 %, so intercept keeps ``oc-rect-1b``)."""


def shipped_checkpoint(name: str = "oc-rect-1b") -> Path:
    """Path of a shipped checkpoint; ``ValueError`` naming the choices if there is none."""
    path = SHIPPED / f"{name}.safetensors"
    if not path.is_file():
        have = sorted(p.stem for p in SHIPPED.glob("*.safetensors"))
        raise ValueError(f"no shipped checkpoint {name!r} (have {have}); train one with "
                         "`cueball train --kind oc --data DIR --preset cpu --out DIR`")
    return path


def convert(src: str | os.PathLike, dst: str | os.PathLike, force: bool = False) -> Path:
    """Rewrite a checkpoint (an older ``.pt`` model or resume state, read weights-only) as a
    model checkpoint in safetensors; the weights are checked against their config first, as
    every loader checks them. An existing ``dst`` is replaced only with ``force``, a symbolic
    link never."""
    from cueball.fileio import check_writable

    dst = Path(dst)
    if dst.suffix != ".safetensors":
        raise ValueError(f"{dst}: the converted checkpoint must be a .safetensors file")
    if dst.is_symlink():
        raise ValueError(f"{dst} is a symbolic link; it is not replaced")
    check_writable(dst)
    if dst.exists() and not force:
        raise FileExistsError(f"{dst} already exists; pass --force to replace it")
    ckpt = read_checkpoint(src)
    model = model_from_checkpoint(ckpt, where=str(src))
    return save_model(dst, model, ckpt["model_config"], ckpt["run_config"],
                      int(ckpt.get("step", 0)))


def init_from(model: DisplacementNet, path: str) -> None:
    """Start ``model`` from the weights of checkpoint ``path`` (``--init``): a model of the same
    config, or for an ``ioc`` model also an ``oc`` one of the same sizes, whose weights fill all
    but the interaction module (which starts at zero: the same predictions as the OC model, but
    where a trusting outcome head pulls), or
    for an ``ioc`` model that sees more pair features (the predicted impact, courses through a
    cushion) also an ``ioc`` one that sees fewer, whose messages' first layer gets zero weights
    for the new features, and whose locality may reach another number of frames (the same
    predictions, but for pairs heard now and not before), or that has no outcome module (a new
    one starts at zero), or a trusting one without the own course (its gate starts half
    open)."""
    src = read_checkpoint(path)
    model_from_checkpoint(src, where=f"--init {path}")  # checks the weights
    have, want = ModelConfig.from_dict(src["model_config"]), model.config
    if have == want:
        model.load_state_dict(src["model"])
        return
    if want.kind == "ioc" and have == dataclasses.replace(want, kind="oc", relation=None):
        missing, extra = model.load_state_dict(src["model"], strict=False)
        assert not extra and all(k.startswith("interaction.") for k in missing), (missing, extra)
        return
    if want.kind == "ioc" and have.kind == "ioc" and _grown_relation(have.relation, want.relation):
        state = _grown_messages(src["model"], have.relation, want.relation)
        missing, extra = model.load_state_dict(
            state, strict=have.relation.outcome and have.relation.own == want.relation.own)
        assert not extra and all(k.startswith("interaction.outcome.") for k in missing), (
            missing, extra)  # a new Outcome module starts at zero: the same predictions
        return
    raise ValueError(f"--init {path}: its model does not match this one (same --model and "
                     "--preset needed; an ioc model also starts from an oc one)")


def _grown_relation(have, want) -> bool:
    """``want`` is ``have`` with feature blocks or the outcome module (either kind) added, or
    the own course added to a trusting one, and any locality reach, ``push``, ``rest``,
    ``steady``, ``exact`` or ``recover`` (no weights)."""
    same = dataclasses.replace(want, impact=have.impact, cushion=have.cushion,
                               reach_frames=have.reach_frames, outcome=have.outcome,
                               trust=have.trust, own=have.own, push=have.push,
                               rest=have.rest, steady=have.steady, exact=have.exact,
                               recover=have.recover)
    return (same == have and set(have.features) <= set(want.features)
            and want.outcome >= have.outcome and (not have.outcome or want.trust == have.trust)
            and want.own >= have.own)


def _grown_messages(state: dict, have, want) -> dict:
    """``state`` with its messages' first layer widened from ``have``'s feature blocks to
    ``want``'s, zero columns for the blocks added."""
    state = dict(state)
    key = "interaction.message.0.weight"
    old = state[key]  # (H, 2E + features), the blocks in RelationConfig.features order
    n_pair = old.shape[1] - sum(w for _, w in have.features)
    parts, at = {}, n_pair
    for name, width in have.features:
        parts[name], at = old[:, at:at + width], at + width
    state[key] = torch.cat([old[:, :n_pair], *(parts.get(name, old.new_zeros(old.shape[0], width))
                                               for name, width in want.features)], 1)
    return state


def _main(argv: list[str] | None = None) -> int:
    """``python -m cueball.checkpoint FILE``: print a checkpoint's metadata and tensor shapes;
    ``python -m cueball.checkpoint FILE --to NEW.safetensors``: convert it."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m cueball.checkpoint")
    ap.add_argument("path")
    ap.add_argument("--to", help="write it as this .safetensors model checkpoint")
    ap.add_argument("--force", action="store_true", help="replace an existing --to file")
    args = ap.parse_args(argv)
    try:
        if args.to:
            text = f"wrote {convert(args.path, args.to, force=args.force)}"
        else:
            ckpt = read_checkpoint(args.path)
            model_from_checkpoint(ckpt, where=args.path)  # what a loader refuses is refused
            shapes = {k: list(v.shape) for k, v in ckpt["model"].items()}
            meta = {k: v for k, v in ckpt.items()
                    if k not in ("model", "optimizer", "scheduler", "rng")}
            text = json.dumps({**meta, "tensors": shapes}, indent=1)
    except (ValueError, OSError) as exc:  # FileExistsError among them
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        print(text)
        sys.stdout.flush()
    except BrokenPipeError:  # ``... | head -3``: the reader left, which is no error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
