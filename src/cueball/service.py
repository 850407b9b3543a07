"""What ``cueball serve`` does, without the web: the predictors a server offers
(:class:`Predictors`), request validation (worlds within :class:`Limits`, balls, forces;
:class:`BadRequest`, a one-line reason and its HTTP status) and the work behind each endpoint of
docs/serve.md's JSON API (:func:`sample`, :func:`simulate_world`, :func:`imagine_push`,
:func:`glimpses`, :func:`plan_push`, :func:`info`, the results view), as plain functions on plain
values. ``cueball.serve`` is the FastAPI layer over it; this module imports no web framework
(tests/test_service.py runs it with them blocked), so it runs and is tested alone.
"""

from __future__ import annotations

import base64
import io
import math
import re
import threading
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cueball.families import FAMILIES, FORCE_RANGE
from cueball.tasks import TASKS
from cueball.world import World

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from cueball.predictors import ModelPredictor, Predictor

__all__ = ["BadRequest", "Cancel", "Cancelled", "check_ball", "check_force", "check_frames",
           "check_glimpse_frames", "check_host", "check_plan", "check_speeds", "check_timing",
           "DEFAULT_MODELS", "EXACT", "glimpses", "imagine_push", "info", "is_loopback", "Limits",
           "markdown_page", "model_name", "OUTCOME_FIELDS", "parse_world", "plan_push", "png_url",
           "Predictors", "RESULTS_CSP", "results_file", "results_index", "results_root", "rounded",
           "sample", "simulate_world", "table_picture", "world_record"]

OUTCOME_FIELDS = ("collided", *dict.fromkeys(f for t in TASKS.values() for f in t.outcome_fields))
"""The outcome fields of a planned shot's score (every task's; None where not the shot's)."""

EXACT = ("cv", "oracle")
"""Predictors every server has besides its checkpoints."""
_PLAN_LOCK = threading.Lock()
"""One plan at a time: the planner swaps numpy's global generator state around pycma's calls,
which concurrent plans on the heavy pool's threads would interleave (and so change results)."""


DEFAULT_MODELS = ("shipped:oc-rect-1b", "shipped:oc-small-rect-1b", "shipped:oc-rect-3b",
                  "shipped:oc-mixed-1b", "shipped:ioc-rect-3b")
"""The checkpoints ``cueball serve`` offers unless ``--models`` says otherwise."""


@dataclass(frozen=True)
class Limits:
    """What one request may ask for (bounds the work per request)."""

    max_balls: int = 6
    max_frames: int = 200
    max_vertices: int = 64
    max_extent: float = 2000.0
    """Largest table side (world px)."""
    max_speed: float = 50.0
    """Largest initial ball speed, velocity plus push F / m (px per frame; a full push on a
    default ball gives 10)."""
    max_queue: int = 128
    """Heavy requests waiting beyond this get 503."""
    picture_px: int = 800
    """The table picture's longer side at most (pixels)."""
    max_plan_work: int = 96
    """A plan's balls x table vertices at most: the planner's cost grows with both (6 balls on
    a 64-vertex table took 47 s a shot); every sampled world is within it (6 x 12 = 72)."""


class BadRequest(ValueError):
    """A request the server refuses (400 unless ``status`` says otherwise)."""

    def __init__(self, message: str, status: int = 400) -> None:
        super().__init__(message)
        self.status = status


class Cancelled(BadRequest):
    """Work dropped: its client left, or the server is shutting down (nobody reads it)."""

    def __init__(self) -> None:
        super().__init__("cancelled: the client left or the server is stopping", 499)


class Cancel:
    """A cancel flag that the planner polls between CMA-ES generations (it is handed in as the
    planner's ``progress``, whose ``update`` it checks)."""

    def __init__(self) -> None:
        self.event = threading.Event()

    def set(self) -> None:
        self.event.set()

    def check(self) -> None:
        if self.event.is_set():
            raise Cancelled

    def update(self, _n: float = 1) -> None:
        self.check()


def model_name(spec: str) -> str:
    """The short name a checkpoint spec is shown and asked for by."""
    if spec.startswith("shipped:"):
        return spec.split(":", 1)[1]
    path = Path(spec)
    return path.parent.name if path.suffix == ".safetensors" and path.stem == "model" else path.stem


class Predictors:
    """The predictors a server offers, by name: its checkpoints plus CV and the Oracle."""

    def __init__(self, specs: Iterable[str], device: str = "cpu") -> None:
        from cueball.predictors import get

        self.specs: dict[str, str] = {}
        self.by_name: dict[str, Any] = {}
        for spec in specs:
            name = model_name(spec)
            if name in self.by_name:
                raise ValueError(f"two models are called {name!r}: {self.specs[name]}, {spec}")
            self.by_name[name] = get(spec, horizon=1, device=device)
            self.specs[name] = spec
        for name in EXACT:  # imagination and planning read t+1 only
            self.by_name[name] = get(name, horizon=1)
            self.specs[name] = name

    def __getitem__(self, name: str) -> Predictor:
        if name not in self.by_name:
            raise BadRequest(f"unknown model {name!r}; this server has "
                             f"{', '.join(self.by_name)}", 404)
        return self.by_name[name]

    def learned(self, name: str) -> ModelPredictor:
        pred = self[name]
        if not getattr(pred, "learned", False):
            raise BadRequest(f"{name!r} is not a learned model: it has no glimpses")
        return pred

    def info(self) -> list[dict]:
        return [{"name": n, "kind": getattr(p, "name", n), "learned": bool(p.learned),
                 "spec": self.specs[n]} for n, p in self.by_name.items()]

    def suggest(self, family: str, balls: int) -> list[str]:
        """What the page ticks for a new world: the learned model meant for it (as the demo
        picks: the small 1-ball OC network for one ball on the ``rect`` family, whose 1-ball
        shots, reach and bank, it plans as well; the 1-ball OC model on ``rect-large``; the
        interaction model for several balls on rectangles, the 3-ball OC model for several
        balls elsewhere, the mixed one off rectangles), and CV."""
        from cueball.checkpoint import PLANNER_1B

        learned = [n for n, p in self.by_name.items() if p.learned and p.window.object_centric]
        rect = family.startswith("rect")
        if balls > 1:
            wants: tuple[str, ...] = ("ioc-rect-3b", "3b") if rect else ("oc-rect-3b", "3b")
        elif family == "rect":
            wants = (PLANNER_1B, "oc-rect-1b", "rect-1b")
        else:
            wants = ("oc-rect-1b", "rect-1b") if rect else ("mixed",)
        pick = next((n for w in wants for n in learned if w in n),
                    learned[0] if learned else None)
        return ([pick] if pick else []) + ["cv"]


# -- validation and conversion ------------------------------------------------------------------
def rounded(a: ArrayLike, digits: int = 3) -> list:
    """A numpy array as nested lists for JSON, rounded, NaN / inf as null."""
    arr = np.round(np.asarray(a, dtype=np.float64), digits)
    out = arr.astype(object)
    out[~np.isfinite(arr)] = None
    return out.tolist()


def _count(d: Any, *keys) -> int:
    """The length of ``d[keys...]`` when it is a list (0 otherwise): sizes checked before the
    world is validated, whose cost grows with them."""
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return 0
        d = d[k]
    return len(d) if isinstance(d, list) else 0


def parse_world(d: Any, limits: Limits) -> World:
    """A world from request JSON, within the limits; :class:`BadRequest` with the reason."""
    if _count(d, "positions") > limits.max_balls:
        raise BadRequest(f"too many balls: {_count(d, 'positions')} > {limits.max_balls}")
    if _count(d, "table", "vertices") > limits.max_vertices:
        raise BadRequest(f"too many table vertices: {_count(d, 'table', 'vertices')} > "
                         f"{limits.max_vertices}")
    try:
        world = World.from_dict(d)
    except (TypeError, ValueError, KeyError) as exc:
        raise BadRequest(f"bad world: {exc}") from None
    lo, hi = world.table.bounds
    if float(np.max(hi - lo)) > limits.max_extent:
        raise BadRequest(f"table too large: {float(np.max(hi - lo)):.0f} px > "
                         f"{limits.max_extent:.0f} px")
    check_speeds(world, limits)
    return world


def check_speeds(world: World, limits: Limits) -> None:
    """Refuse balls faster than ``limits.max_speed`` at the start (a very fast or very light
    ball makes the exact simulator work through huge numbers of contacts)."""
    speed = float(np.linalg.norm(world.initial_velocities(), axis=1).max())
    if not speed <= limits.max_speed:
        raise BadRequest(f"a ball starts at {speed:.3g} px/frame; at most "
                         f"{limits.max_speed:g} (velocity plus push / mass)")


def check_frames(frames: int, limits: Limits) -> int:
    if not 1 <= frames <= limits.max_frames:
        raise BadRequest(f"frames must be in 1..{limits.max_frames}, got {frames}")
    return int(frames)


def check_ball(world: World, ball: int, what: str = "ball") -> int:
    if not 0 <= ball < world.n_balls:
        raise BadRequest(f"{what} must be in 0..{world.n_balls - 1}, got {ball}")
    return int(ball)


def check_force(force: ArrayLike) -> np.ndarray:
    f = np.asarray(force, dtype=np.float64)
    mag = float(np.linalg.norm(f))
    if f.shape != (2,) or not np.isfinite(f).all() or mag > FORCE_RANGE[1] * (1 + 1e-9):
        raise BadRequest(f"force must be two finite numbers of magnitude <= {FORCE_RANGE[1]:g} N")
    return f


def table_picture(world: World, limits: Limits) -> dict:
    """The table (walls, no balls) drawn by the renderer, as a PNG data URL with the mapping
    from world px: pixel (i, j) has centre ``origin + (j + 0.5, i + 0.5) * pixel_size``."""
    import dataclasses

    import torch

    from cueball.render import frame_view, render_frames, to_uint8
    from cueball.scene import Scene

    scene = Scene.from_worlds([world])
    scene = dataclasses.replace(scene, ball_mask=torch.zeros_like(scene.ball_mask))
    lo, hi = world.table.bounds
    pixel = max(1.0, float(np.max(hi - lo)) / limits.picture_px)
    origin, size = frame_view(scene, pixel)
    img = to_uint8(render_frames(scene, pixel, origin=origin, size=size))[0]  # (H, W, 3)
    return {"png": _data_url(img), "origin": [float(origin[0]), float(origin[1])],
            "pixel_size": pixel, "width": int(img.shape[1]), "height": int(img.shape[0])}


def _data_url(image: np.ndarray) -> str:
    """A uint8 image ``(H, W)`` or ``(H, W, 3)`` as a PNG data URL."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def png_url(image: np.ndarray) -> str:
    """A float image ``(H, W)`` or ``(H, W, 3)`` in [0, 1] as a PNG data URL."""
    return _data_url((np.clip(np.asarray(image), 0, 1) * 255 + 0.5).astype(np.uint8))


def world_record(world: World, limits: Limits) -> dict:
    return {"world": world.to_dict(), "picture": table_picture(world, limits)}


# -- the work behind each endpoint (plain functions: the tests call them too) --------------------
def sample(family: str, balls: int, seed: int | None, limits: Limits) -> dict:
    from cueball.families import sample_world

    if family not in FAMILIES:
        raise BadRequest(f"unknown family {family!r}; choose from {', '.join(FAMILIES)}")
    if not 1 <= balls <= limits.max_balls:
        raise BadRequest(f"balls must be in 1..{limits.max_balls}, got {balls}")
    if seed is None:
        seed = int(np.random.default_rng().integers(0, 2**31 - 1))
    if not 0 <= seed < 2**63:
        raise BadRequest(f"seed must be a non-negative integer, got {seed}")
    world = sample_world(family, balls, np.random.default_rng(seed))
    world = world.replace(forces=np.zeros((balls, 2)))  # the page pushes
    return {"family": family, "balls": balls, "seed": seed, **world_record(world, limits)}


def simulate_world(world: World, frames: int) -> dict:
    from cueball.physics import simulate

    roll = simulate(world, frames)
    return {"frames": frames, "positions": rounded(roll.positions[0]),
            "events": roll.events.tolist()}


def imagine_push(preds: Predictors, world: World, ball: int, force: np.ndarray, frames: int,
                 models: list[str], limits: Limits | None = None) -> dict:
    """The push's true rollout and each model's imagination, with the position error (px,
    mean over balls) per frame."""
    from cueball.imagination import imagine
    from cueball.physics import simulate
    from cueball.tasks import push

    if not models:
        raise BadRequest("models must name at least one predictor")
    if len(set(models)) != len(models):
        raise BadRequest("models must not repeat a predictor")
    chosen = {m: preds[m] for m in models}
    w = push(world, ball, force)
    check_speeds(w, limits or Limits())
    t0 = time.perf_counter()
    true = simulate(w, frames).positions[0]  # (T+1, N, 2)
    seconds = {"truth": time.perf_counter() - t0}
    imagined, errors = {}, {}
    for name, pred in chosen.items():
        t0 = time.perf_counter()
        im = imagine(pred, [w], frames)[0]
        seconds[name] = time.perf_counter() - t0
        imagined[name] = rounded(im)
        errors[name] = rounded(np.linalg.norm(im - true, axis=-1).mean(axis=1), 2)
    return {"frames": frames, "world": w.to_dict(), "truth": rounded(true),
            "imagined": imagined, "error_px": errors,
            "seconds": {k: round(v, 4) for k, v in seconds.items()}}


def glimpses(preds: Predictors, world: World, model: str, positions: ArrayLike) -> dict:
    """What ``model`` sees at the last frame of ``positions`` ``(F, N, 2)``: per ball its image
    stack (the K most recent frames, oldest first) as PNG data URLs."""
    pred = preds.learned(model)
    try:
        hist = np.asarray(positions, dtype=np.float64)
    except (TypeError, ValueError):
        hist = np.zeros(0)
    if hist.ndim != 3 or hist.shape[1:] != (world.n_balls, 2) or len(hist) == 0:
        raise BadRequest(f"positions must be (frames, {world.n_balls}, 2)")
    lo, hi = world.table.bounds
    margin = float(np.max(hi - lo))
    if not (np.isfinite(hist).all() and (hist >= lo - margin).all()
            and (hist <= hi + margin).all()):
        raise BadRequest("positions must be finite and near the table")
    views = pred.views(world, hist)  # (N, K, C, P, P)
    c = pred.window.channels
    images = [[png_url(v[:c].transpose(1, 2, 0) if c == 3 else v[0]) for v in ball]
              for ball in views]
    return {"model": model, "kind": pred.kind, "glimpse_px": int(views.shape[-1]),
            "glimpse_world": float(pred.window.glimpse_world if pred.window.object_centric
                                   else pred.window.frame_world),
            "balls": images}


def plan_push(preds: Predictors, world: World, task: str, ball: int, target: ArrayLike | None,
              target_ball: int | None, model: str, seed: int, cancel: Cancel | None = None
              ) -> dict:
    """One planned shot: CMA-ES over imagined pushes of ``ball`` (the same planner as
    ``cueball plan``, one trial), executed in the simulator and scored; ``cancel`` is polled
    between generations (:class:`Cancelled`)."""
    from cueball.plan import PlanConfig, plan_shot
    from cueball.tasks import THRESHOLDS, Trial, execute

    try:
        cfg = PlanConfig.for_task(task)  # the task's default budget, as cueball plan's
    except ValueError as exc:
        raise BadRequest(str(exc)) from None
    spec = cfg.spec
    pred = preds[model]
    rest = world.replace(velocities=np.zeros((world.n_balls, 2)),
                         forces=np.zeros((world.n_balls, 2)))
    if world.n_balls < spec.balls:
        raise BadRequest(f"{task} needs at least {spec.balls} balls")
    point = other = None
    if "target_ball" in spec.needs:
        if target_ball is None:
            raise BadRequest(f"{task} needs target_ball")
        other = check_ball(world, target_ball, "target_ball")
        if other == ball:
            raise BadRequest("target_ball must differ from ball")
    if "target" in spec.needs:
        if target is None:
            raise BadRequest(f"{task} needs a target point")
        point = np.asarray(target, dtype=np.float64)
        if point.shape != (2,) or not np.isfinite(point).all():
            raise BadRequest("target must be two finite numbers")
        if not bool(world.table.contains(point[None])[0]):
            raise BadRequest("target must lie on the table")
    trial = Trial(rest, ball, point, other, rest.positions[None], rest)
    t0 = time.perf_counter()
    with _PLAN_LOCK:  # pycma draws from numpy's global generator, swapped in per search
        if cancel is not None:
            cancel.check()  # it may have waited for the lock
        force, rec = plan_shot(pred, cfg, trial, seed, 0, keep_last=True, progress=cancel)
    planned = time.perf_counter() - t0
    outcome = execute(cfg, trial, force)
    last = rec["last_generation"]
    return {"task": task, "model": model, "force": rounded(force, 1),
            "magnitude": round(float(np.linalg.norm(force)), 1),
            "last_generation": rounded(last["trajectories"][:, :, ball], 2),
            "chosen_imagined": rounded(rec["chosen_imagined"]),
            "truth": rounded(outcome["true_trajectory"]),
            "score": {"min_distance": (None if outcome["min_distance"] is None
                                       else round(outcome["min_distance"], 2)),
                      **{f"hit_{p}": outcome[f"hit_{p}"] for p in THRESHOLDS},
                      **{f: outcome.get(f) for f in OUTCOME_FIELDS}},
            "outcome": spec.describe(outcome),
            "thresholds": list(THRESHOLDS), "horizon": cfg.horizon,
            "seconds": round(planned, 3)}


def info(preds: Predictors, limits: Limits, results: bool) -> dict:
    """What ``GET /api/info`` answers: the predictors, families, limits, force range and tasks
    (with what each needs besides the pushed ball), and whether there is a results folder."""
    return {"models": preds.info(), "families": list(FAMILIES), "limits": asdict(limits),
            "force_range": list(FORCE_RANGE), "tasks": list(TASKS),
            "task_needs": {name: list(t.needs) for name, t in TASKS.items()},
            "results": results}


def check_glimpse_frames(positions: list, limits: Limits) -> None:
    """Refuse a glimpse request with more frames than a rollout may have."""
    if len(positions) > limits.max_frames + 1:
        raise BadRequest(f"positions: at most {limits.max_frames + 1} frames")


def check_plan(world: World, ball: int, seed: int, limits: Limits) -> None:
    """Refuse a plan whose full push would move ``ball`` too fast, or a seed out of range."""
    if FORCE_RANGE[1] / world.masses[ball] > limits.max_speed:
        raise BadRequest(f"ball {ball} is too light: a full push would move it faster than "
                         f"{limits.max_speed:g} px/frame")
    if not 0 <= seed < 2**31:
        raise BadRequest(f"seed must be in 0..{2**31 - 1}, got {seed}")
    work = world.n_balls * len(world.table.vertices)
    if work > limits.max_plan_work:
        raise BadRequest(f"too costly to plan: {world.n_balls} balls x "
                         f"{len(world.table.vertices)} table vertices = {work}, more than "
                         f"{limits.max_plan_work}")


def check_timing(record: dict) -> dict:
    """The page's timings (``None`` left out), each a finite number >= 0."""
    rec = {k: v for k, v in record.items() if v is not None}
    for k, v in rec.items():
        if not (math.isfinite(v) and v >= 0):
            raise BadRequest(f"{k} must be a finite number >= 0")
    return rec


# -- the results view (a reproduce / demo folder) -------------------------------------------------
def results_root(results: str | None) -> Path:
    """The results folder, resolved; 404 when the server shows none."""
    if results is None:
        raise BadRequest("this server shows no results: start it with --results DIR", 404)
    return Path(results).resolve()


def results_index(root: Path) -> str:
    """An HTML page linking every markdown file of ``root`` (up to two folders down)."""
    import html
    from urllib.parse import quote

    from cueball.htmlpage import markdown_html

    pages = sorted(p.relative_to(root).as_posix()
                   for pattern in ("*.md", "*/*.md", "*/*/*.md") for p in root.glob(pattern))
    items = "".join(f'<li><a href="/results/{quote(p)}">{html.escape(p)}</a></li>'
                    for p in pages)
    page = markdown_html(f"# Results in `{root.name}`\n", f"cueball results: {root.name}")
    return page.replace("</body>", f"<ul>{items or '<li>none</li>'}</ul></body>")


def results_file(root: Path, path: str) -> Path:
    """The file ``path`` names inside ``root``; 404 for anything else (``..``, absolute paths,
    folders, missing files)."""
    shown = path if len(path) <= 200 else path[:200] + "..."
    try:
        target = (root / path).resolve()
        if not target.is_relative_to(root) or not target.is_file():
            raise BadRequest(f"not found: {shown}", 404)
    except (OSError, RuntimeError, ValueError):  # a symlink loop, a NUL byte, too long a name
        raise BadRequest(f"not found: {shown}", 404) from None
    return target


def markdown_page(target: Path, path: str) -> str:
    """A markdown file of the results folder as a self-contained HTML page."""
    from cueball.htmlpage import markdown_html

    return markdown_html(target.read_text(errors="replace"), f"cueball: {path}", sanitise=True)


RESULTS_CSP = ("default-src 'none'; img-src 'self'; media-src 'self'; style-src 'unsafe-inline'; "
               "frame-ancestors 'none'; base-uri 'none'; form-action 'none'")
"""The Content-Security-Policy of every results response: no script runs on the API's origin,
whatever a results file holds (an ``.html`` file is served as it is, under this policy)."""


# -- the address a server listens on ------------------------------------------------------------
_HOSTNAME = re.compile(r"(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?\.?)+")


def check_host(host: str) -> str:
    """``host`` if it is an IP address or a host name (``ValueError`` otherwise: ``999.1.1.1``
    fails here, before a URL is printed)."""
    import ipaddress

    try:
        ipaddress.ip_address(host)
        return host
    except ValueError:
        pass
    if (not isinstance(host, str) or not _HOSTNAME.fullmatch(host)
            or re.fullmatch(r"[0-9.]+", host)):
        raise ValueError(f"--host must be an IP address or a host name, got {host!r}")
    return host


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address -- by address class (all of 127.0.0.0/8, ::1),
    not by spelling -- or ``localhost``."""
    import ipaddress

    if host.lower().rstrip(".") == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
