"""``cueball demo``: the main job on the shipped checkpoints, in a few minutes on a CPU.

It samples unseen worlds, shows a visual imagination beside the truth, plans ``reach`` shots and
one ``intercept`` shot with the object-centric model and, on rectangular tables, one ``pot`` shot
with the interaction model, whose balls see each other (CMA-ES over imagined rollouts), executes
them in the simulator and writes a folder::

    OUT/imagination/imagination.mp4   imagination | truth (and trajectories.png, imagine.json)
    OUT/reach.png, intercept.png, pot.png   planning figures (last CMA-ES generation, chosen, true)
    OUT/reach-0.mp4 ... OUT/pot.mp4   the executed shots, simulated
    OUT/summary.md, OUT/summary.json  what happened, with links
    OUT/index.html                    summary.md as a web page, videos inline

Worlds come from ``seed``: the demo's seeds start at 20 000 (away from training, test and
planning seeds), so what it shows is unseen.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cueball import __version__
from cueball.checkpoint import PLANNER_1B, PLANNER_TASKS, SHIPPED_AS
from cueball.fileio import atomic_write, write_json
from cueball.htmlpage import write_index
from cueball.plan import PlanConfig

if TYPE_CHECKING:
    from cueball.predictors import Predictor

__all__ = ["SEED_BASE", "TRAIN_HINT", "DemoConfig", "load_predictor", "run_demo", "summary_text"]

SEED_BASE = 20_000


@dataclass(frozen=True)
class DemoConfig:
    """What the demo shows. Models default to the shipped checkpoints: ``oc-small-rect-1b``
    (:data:`~cueball.checkpoint.PLANNER_1B`, the 1-ball OC model with a smaller network) for
    reach shots on the ``rect`` family, ``oc-rect-1b`` for intercept there, for a 1-ball
    imagination and on ``rect-large`` (``oc-mixed-1b`` on the other families), the
    interaction model ``ioc-rect-3b`` for imagination with several balls on rectangular tables
    and for the pot shot (``oc-rect-3b`` imagines several balls on the other families, where no
    pot is shot). Intercept plans with the 1-ball model: a ball imagined as if alone is imagined
    best up to the contact (docs/planning.md, "A push after frames at rest")."""

    model: str | None = None
    """One checkpoint for everything instead of the shipped ones."""
    family: str = "rect"
    balls: int = 2
    """Balls of the imagination world."""
    seed: int = 0
    frames: int = 60
    reach_shots: int = 3
    population: int | None = None
    generations: int | None = None
    """The planner's budget (None: each task's default, ``PlanConfig.for_task``)."""
    device: str = "cpu"

    @property
    def rect(self) -> bool:
        """Rectangular tables, the interaction model's (and the pot shot's here)."""
        return self.family in ("rect", "rect-large")

    def checkpoint(self, balls: int, task: str | None = None) -> str:
        """The checkpoint spec for worlds of ``balls`` balls; for planning ``task`` (None:
        imagination) on the paper's rectangles, the small planning network where it plans as
        well (:data:`~cueball.checkpoint.PLANNER_TASKS`; on ``rect-large`` tables it is less
        accurate than ``oc-rect-1b``)."""
        if self.model is not None:
            return self.model
        if balls > 1:
            return f"shipped:{SHIPPED_AS['ioc-3b' if self.rect else 'oc-3b']}"
        if self.family == "rect" and task in PLANNER_TASKS:
            return f"shipped:{PLANNER_1B}"
        return f"shipped:{SHIPPED_AS['oc-1b' if self.rect else 'oc-mixed-1b']}"


TRAIN_HINT = ("train one: `cueball generate --family rect --balls 1 --sequences 10000 --seed 0 "
              "--out data/rect-1b && cueball train --kind oc --data data/rect-1b --preset cpu "
              "--out runs/oc-1b` (10-25 min on a 2-core CPU; README, section '`cueball "
              "train`'), then pass --model runs/oc-1b/model.safetensors")


def load_predictor(path: str, device: str = "cpu") -> Predictor:
    """The object-centric (OC or IOC) predictor of checkpoint ``path``; a ``ValueError`` saying
    how to train one if it is missing, unreadable or not an object-centric model of this
    cueball."""
    from cueball.devices import check_device
    from cueball.predictors import get

    check_device(device)  # a device problem is not a checkpoint problem
    try:
        pred = get(path, horizon=1, device=device)
    except (ValueError, RuntimeError, KeyError, TypeError) as exc:
        raise ValueError(f"cannot use checkpoint {path}: {exc}; {TRAIN_HINT}") from None
    if pred.kind not in ("oc", "ioc"):
        raise ValueError(f"{path} is a {pred.kind} model; the demo shows the object-centric "
                         f"one: {TRAIN_HINT}")
    return pred


def _video(world, positions: np.ndarray, path: Path) -> Path:
    from cueball.video import iter_rollout_frames, write_video

    write_video(path, iter_rollout_frames(world, positions, trail=40), fps=30)
    return path


def run_demo(cfg: DemoConfig, out: str | Path, log: Callable[[str], None] = print,
             progress: bool = True) -> dict:
    """Run the demo into folder ``out``; returns ``summary.json``'s content."""
    from cueball.families import sample_world
    from cueball.figures import plan_figure
    from cueball.imagination import write_imagination
    from cueball.plan import run_plan

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    t0 = time.perf_counter()
    seed = SEED_BASE + cfg.seed
    plans = [("reach", cfg.reach_shots, 1), ("intercept", 1, 1)]
    plans += [("pot", 1, 2)] if cfg.rect else []
    # The model of each part: the imagination's for its ball count (2 stands for several),
    # each shot's for its task and balls; every distinct checkpoint loaded once.
    models = {"imagination": cfg.checkpoint(1 if cfg.balls == 1 else 2)}
    models |= {task: cfg.checkpoint(balls, task) for task, _, balls in plans}
    preds = {spec: load_predictor(spec, cfg.device) for spec in dict.fromkeys(models.values())}
    out.mkdir(parents=True, exist_ok=True)

    # 1. Visual imagination
    log(f"1/{len(plans) + 1} imagination: {cfg.family} world, {cfg.balls} balls, "
        f"{cfg.frames} frames")
    world = sample_world(cfg.family, cfg.balls, np.random.default_rng(seed))
    im = write_imagination(preds[models["imagination"]], world, cfg.frames, out / "imagination",
                           progress=progress,
                           title=f"imagined (x) vs true (o), {cfg.family}, demo seed {cfg.seed}",
                           config={"model": models["imagination"],
                                   "family": cfg.family, "balls": cfg.balls, "seed": seed})
    err = im["position_error_px"]
    log("   position error (px): " + ", ".join(f"frame {k}: {v:.1f}" for k, v in err.items()))

    # 2. Reach shots, 3. one intercept shot, 4. one pot shot (rectangular tables)
    shots = []
    for step, (task, trials, _) in enumerate(plans, 2):
        if trials < 1:
            continue
        pred = preds[models[task]]
        budget = {k: v for k, v in (("population", cfg.population),
                                    ("generations", cfg.generations)) if v is not None}
        pc = PlanConfig.for_task(task, family=cfg.family, **budget)
        log(f"{step}/{len(plans) + 1} plan {trials} {task} shot(s) with CMA-ES "
            f"({pc.population} x {pc.generations} imagined rollouts each, {pred.kind.upper()})")
        res = run_plan(pred.kind, pc, trials, seed, pred, progress=progress, keep_first=True,
                       keep_executed=True)
        plan_figure(pc, res["first"], out / f"{task}.png",
                    title=f"{task}, {pred.kind.upper()}, demo shot 0")
        for i, (rec, (world, traj)) in enumerate(zip(res["trials"], res["executed"],
                                                     strict=True)):
            name = f"{task}-{i}.mp4" if trials > 1 or task == "reach" else f"{task}.mp4"
            _video(world, traj, out / name)
            shot = {"task": task, "index": i, "video": name,
                    "force_newtons": [round(x) for x in rec["force"]],
                    "min_distance_px": rec["min_distance"],
                    "hit_10": rec["hit_10"], "hit_25": rec["hit_25"], "hit_50": rec["hit_50"],
                    **{f: rec[f] for f in ("collided", *pc.spec.outcome_fields)},
                    "outcome": pc.spec.describe(rec)}
            shots.append(shot)
            log(f"   {task} shot {i}: |F| = {np.linalg.norm(rec['force']):.0f} N, "
                f"{shot['outcome']}")
        s = res["summary"]
        log(f"   {s['median_seconds_per_trial']:.1f} s per shot (median)")
        for shot in shots:
            if shot["task"] == task:
                shot["seconds_per_shot"] = s["median_seconds_per_trial"]
    seconds = time.perf_counter() - t0
    summary = {"cueball_version": __version__, "config": asdict(cfg), "seed": seed,
               "models": models,
               "imagination_error_px": err, "shots": shots,
               "seconds": round(seconds, 1)}
    write_json(out / "summary.json", summary)
    text = summary_text(summary)
    atomic_write(out / "summary.md", lambda tmp: tmp.write_text(text))
    write_index(out / "summary.md", f"cueball demo: {cfg.family}, seed {cfg.seed}")
    log(f"done in {seconds:.0f} s; wrote {out / 'summary.md'} (and index.html, to open in a "
        "browser)")
    return summary


def summary_text(s: dict) -> str:
    """``summary.md``: what the demo did, with links to its files."""
    c = s["config"]
    lines = ["# cueball demo", "",
             f"cueball {s['cueball_version']}, {s['seconds']:.0f} s. Models: " + ", ".join(
                 f"{k} `{Path(v).name}`" for k, v in s["models"].items()) + ".", "",
             "## Visual imagination", "",
             f"A {c['family']} world with {c['balls']} balls (seed {s['seed']}), pushed and "
             f"imagined for {c['frames']} frames by `{s['models']['imagination']}`, each frame "
             "rendered from its own predictions: [video (imagination | truth)]"
             "(imagination/imagination.mp4), ![trajectories](imagination/trajectories.png)", "",
             "Mean position error (px): " + ", ".join(
                 f"frame {k}: {v:.1f}" for k, v in s["imagination_error_px"].items()), "",
             "## Planned shots", "",
             "CMA-ES over imagined rollouts chooses each push; the simulator executes it.", "",
             "| shot | force (N) | outcome | video |", "|---|---|---|---|"]
    for sh in s["shots"]:
        outcome = f"{sh['outcome']} ({'hit' if sh['hit_25'] else 'miss'} at 25 px)"
        lines.append(f"| {sh['task']} {sh['index']} | {sh['force_newtons']} | {outcome} | "
                     f"[{sh['video']}]({sh['video']}) |")
    tasks = list(dict.fromkeys(sh["task"] for sh in s["shots"]))
    lines += ["", " ".join(f"![{t}]({t}.png)" for t in tasks), ""]
    return "\n".join(lines)
