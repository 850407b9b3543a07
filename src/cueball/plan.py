"""Action planning with imagined rollouts (paper, section 6, Table 2).

Tasks (the trials depend only on ``(seed, trial)``, so every method meets identical worlds):

- ``reach``: a ``rect`` world with one ball at rest and a target point; choose the push (direction,
  magnitude in [30 000, 80 000] N) that brings the ball closest to the target within the horizon.
  Scored on the true simulation: a hit at p px if the closest point of the trajectory lies within
  p of the target, p = 10, 25, 50.
- ``hit``: two balls, the second already moving (the predictor observes ``context`` frames of its
  motion before the push); push the first so that it collides with the second within the horizon.
  Scored by whether the true simulation has that collision, and by the closest approach (gap
  between the balls' rims; hit at p px if it falls within p).

Methods: any predictor (``oracle``, ``cv``, a trained OC/FC checkpoint) planned with CMA-ES (pycma,
ask/tell; each generation's whole population is one batched :func:`cueball.imagine.imagine`
call), or ``random`` (a uniformly random push). The chosen push is executed in the simulator.
pycma draws from numpy's global generator, seeded per trial from ``(seed, trial)``.
"""

from __future__ import annotations

import contextlib
import functools
import numbers
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from cueball.imagine import imagine
from cueball.physics import PhysicsConfig, simulate
from cueball.predictors import Predictor
from cueball.world import FAMILIES, FORCE_RANGE, World, sample_positions, sample_world

TASKS = ("reach", "hit")
THRESHOLDS = (10, 25, 50)
HORIZONS = {"reach": 65, "hit": 40}
"""Frames simulated after the push, per task (the reach horizon is calibrated so that Random's
accuracy lands near the paper's; see docs/planning.md)."""
TIME_WEIGHTS = {"reach": 2.0, "hit": 1.0}
"""The time weight (px per frame) learned models plan with by default, per task, chosen on seed 1
(not the reported seed 0) with the OC checkpoints; see docs/planning.md."""


@dataclass(frozen=True)
class PlanConfig:
    """One planning experiment; saved in its JSON."""

    task: str = "reach"
    family: str = "rect"
    """World family of the trials (the paper's: rect)."""
    horizon: int = 0
    """Frames after the push (0: the task's default in ``HORIZONS``)."""
    population: int = 16
    generations: int = 10
    """CMA-ES generations. 10 rather than 8, chosen on seed 1 (not the reported seed 0): with the
    1-ball OC checkpoint, 60 reach trials hit 38 / 73 / 93 % against 32 / 68 / 92 % with 8."""
    sigma0: float = 0.5
    time_weight: float | None = None
    """Planner's cost: closest distance + ``time_weight`` (px per frame) x the frame it happens,
    so that of two pushes imagined equally close the earlier wins. ``None`` (auto): for a learned
    predictor, whose imagination error grows with the horizon, the task's ``TIME_WEIGHTS``; for
    the Oracle and CV, 0 (the distance alone, as in the paper: an exact model loses accuracy by
    trading distance for time). Scoring always uses the distance alone."""
    context: int = 4
    """hit: frames of the moving ball observed before the push (the push is at the last)."""
    force_range: tuple[float, float] = FORCE_RANGE

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"unknown task {self.task!r}; choose from {', '.join(TASKS)}")
        if self.family not in FAMILIES:
            raise ValueError(f"unknown family {self.family!r}; choose from {', '.join(FAMILIES)}")
        if self.horizon == 0:
            object.__setattr__(self, "horizon", HORIZONS[self.task])
        for name in ("horizon", "population", "generations", "context"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.time_weight is not None:
            w = self.time_weight
            if isinstance(w, bool) or not isinstance(w, numbers.Real) or not (
                    np.isfinite(w) and w >= 0):
                raise ValueError(f"time_weight must be a finite number >= 0 or None, got {w!r}")
            object.__setattr__(self, "time_weight", float(w))
        if self.population < 2:
            raise ValueError("CMA-ES needs a population of at least 2")
        lo, hi = self.force_range
        if not 0 < lo <= hi:
            raise ValueError(f"force range must satisfy 0 < low <= high, got {self.force_range}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["force_range"] = list(self.force_range)
        return d

    def resolve(self, predictor: Predictor | None) -> PlanConfig:
        """This config with an auto ``time_weight`` made concrete for ``predictor`` (None:
        random, which plans nothing)."""
        return self.for_learned(bool(getattr(predictor, "learned", False)))

    def for_learned(self, learned: bool) -> PlanConfig:
        """This config with an auto ``time_weight`` made concrete for a learned predictor or
        an exact one (see ``time_weight``)."""
        if self.time_weight is not None:
            return self
        return replace(self, time_weight=TIME_WEIGHTS[self.task] if learned else 0.0)


@dataclass
class Trial:
    """One task instance: the world at the push (velocities before it), what is to be reached."""

    world: World
    ball: int
    target: np.ndarray | None  # reach: (2,) point
    target_ball: int | None  # hit
    past: np.ndarray  # (context, N, 2): positions of the frames up to the push (the last)
    start: World  # the world at the first observed frame (what predictors are reset with)


def make_trial(cfg: PlanConfig, seed: int, index: int) -> Trial:
    """Trial ``index`` of ``seed`` (the same for every method)."""
    rng = np.random.default_rng([seed, index, 0 if cfg.task == "reach" else 1])
    return sample_trial(cfg, rng)


def sample_trial(cfg: PlanConfig, rng: np.random.Generator, balls: int | None = None) -> Trial:
    """A task instance drawn from ``rng``: a ``cfg.family`` world of ``balls`` balls (default 1
    for reach, 2 for hit) at rest; ball 0 is pushed. reach: a target point (clear of the other
    balls); hit: ball 1 moves."""
    n = (1 if cfg.task == "reach" else 2) if balls is None else int(balls)
    if n < (1 if cfg.task == "reach" else 2):
        raise ValueError(f"the {cfg.task} task needs at least {2 if cfg.task == 'hit' else 1} "
                         f"balls, got {n}")
    w = sample_world(cfg.family, n, rng)
    w = w.replace(forces=np.zeros((n, 2)), velocities=np.zeros((n, 2)))
    far = max(THRESHOLDS)  # no free hits: the target (or the other rim) starts beyond 50 px
    if cfg.task == "reach":
        for _ in range(1000):
            target = sample_positions(w.table, np.array([w.radii[0]]), rng)[0]
            gaps = np.linalg.norm(w.positions[1:] - target, axis=1) - w.radii[1:] - w.radii[0]
            if np.linalg.norm(target - w.positions[0]) > far and np.all(gaps > 0):
                break
        return Trial(w, 0, target, None, w.positions[None], w)
    for _ in range(1000):
        if np.linalg.norm(w.positions[0] - w.positions[1]) - w.radii[:2].sum() > far:
            break
        w = w.replace(positions=sample_positions(w.table, w.radii, rng))
    angle = rng.uniform(0, 2 * np.pi)
    speed = rng.uniform(*cfg.force_range) / w.masses[1]
    vel = np.zeros((n, 2))
    vel[1] = speed * np.array([np.cos(angle), np.sin(angle)])
    k = cfg.context
    # The observed past: simulate backwards from the push state (the physics is reversible).
    back = simulate(w.replace(velocities=-vel), k - 1)
    past = back.positions[0, ::-1].copy()  # (k, N, 2), frame k-1 = the push state
    start_v = -back.velocities[0, -1]
    world = w.replace(velocities=vel)
    start = w.replace(positions=past[0], velocities=start_v)
    return Trial(world, 0, None, 1, past, start)


def force_of(x: np.ndarray, cfg: PlanConfig) -> np.ndarray:
    """CMA-ES coordinates ``(..., 2)`` = (angle / pi, magnitude in [0, 1]) -> forces (N)."""
    x = np.asarray(x, dtype=np.float64)
    lo, hi = cfg.force_range
    mag = lo + (hi - lo) * np.clip(x[..., 1], 0.0, 1.0)
    ang = np.pi * x[..., 0]
    return np.stack([np.cos(ang), np.sin(ang)], -1) * mag[..., None]


def closest_approach(rel: np.ndarray, time_weight: float = 0.0, t0: int = 0) -> np.ndarray:
    """Smallest distance to the origin of the polylines ``rel`` ``(P, T+1, 2)`` (positions
    relative to the target, frame by frame), over the straight segments between frames.

    With ``time_weight`` ``w`` > 0 (px per frame), the smallest ``distance + w * t`` over the
    frames and each segment's closest point, ``t`` its (fractional) frame: an early approach
    beats an equally close later one; ``rel[:, 0]`` is frame ``t0``. Frames that are not finite
    (a diverged imagination) are passed over; a polyline with none finite gets NaN."""
    a, b = rel[:, :-1], rel[:, 1:]  # (P, T, 2)
    d = b - a
    dd = np.maximum((d * d).sum(-1), 1e-300)
    s = np.clip(-(a * d).sum(-1) / dd, 0.0, 1.0)
    near = a + s[..., None] * d
    at_frames = np.linalg.norm(rel, axis=-1)  # (P, T+1)
    if time_weight:
        at_frames = at_frames + time_weight * np.arange(t0, t0 + rel.shape[1])
    best = np.fmin.reduce(at_frames, axis=1)  # fmin: NaN only where every value is NaN
    if rel.shape[1] == 1:
        return best
    seg = np.linalg.norm(near, axis=-1)  # (P, T)
    if time_weight:
        seg = seg + time_weight * (np.arange(t0, t0 + rel.shape[1] - 1) + s)
    return np.fmin(np.fmin.reduce(seg, axis=1), best)


def _cost(cfg: PlanConfig, trial: Trial, traj: np.ndarray, time_weight: float = 0.0,
          t0: int = 0) -> np.ndarray:
    """Per candidate ``(P,)``: reach -- closest distance to the target; hit -- closest gap
    between the balls' rims (negative while they overlap, which only imagination allows: deeper
    is a more central hit). ``traj`` (P, T+1, N, 2) from the push on; between frames the balls
    move along straight segments. ``time_weight``: see :func:`closest_approach` (the planner's
    cost uses ``cfg.time_weight``; scoring uses 0, the paper's measure; ``traj[:, 0]`` is frame
    ``t0`` after the push)."""
    if cfg.task == "reach":
        return closest_approach(traj[:, :, trial.ball] - trial.target, time_weight, t0)
    rel = traj[:, :, trial.ball] - traj[:, :, trial.target_ball]
    radii = trial.world.radii[trial.ball] + trial.world.radii[trial.target_ball]
    return closest_approach(rel, time_weight, t0) - radii


def _settled(cfg: PlanConfig, trial: Trial):
    """For one :func:`imagine` call's ``until``: True once no candidate's cost can change any
    more (it keeps the costs so far, so each rollout needs its own).

    A frame ``s`` frames after the push costs at least ``time_weight * s`` plus the smallest
    distance there can be (reach: 0; hit: minus the two radii, the balls overlapping wholly), and
    every later frame or segment costs more. So once that floor reaches every candidate's cost so
    far, the rest of the rollout cannot change any cost, and stopping there is exact (later
    frames that are not finite are passed over by :func:`closest_approach` either way)."""
    w = cfg.time_weight
    if w <= 0:
        return None
    push = len(trial.past) - 1
    floor = 0.0 if cfg.task == "reach" else -float(trial.world.radii[trial.ball]
                                                   + trial.world.radii[trial.target_ball])

    best = None  # each candidate's cost so far, kept up one segment per frame

    def until(so_far: np.ndarray) -> bool:
        nonlocal best
        s = so_far.shape[1] - 1 - push  # frames since the push
        if s < 1:
            return False
        last = _cost(cfg, trial, so_far[:, -2:], w, t0=s - 1)  # frames s - 1, s and between
        best = last if best is None else np.fmin(best, last)
        return bool(w * s + floor >= best.max())

    return until


def imagine_pushes(predictor: Predictor, cfg: PlanConfig, trial: Trial,
                   forces: np.ndarray, early_stop: bool = True) -> np.ndarray:
    """Imagined trajectories ``(P, T + 1, N, 2)`` from the push, one per force ``(P, 2)``:
    ``T`` = the horizon, or fewer frames with ``early_stop`` once no candidate's planning cost
    can change (:func:`_settled`)."""
    cfg = cfg.resolve(predictor)
    p, n = len(forces), trial.world.n_balls
    f = np.zeros((p, n, 2))
    f[:, trial.ball] = forces
    k = len(trial.past)
    obs = np.repeat(trial.past[None], p, axis=0)
    traj = imagine(predictor, [trial.start] * p, k - 1 + cfg.horizon, forces=f, observed=obs,
                   until=_settled(cfg, trial) if early_stop else None)
    return traj[:, k - 1:]


def plan_shot(predictor: Predictor, cfg: PlanConfig, trial: Trial, seed: int, index: int,
              keep_last: bool = False) -> tuple[np.ndarray, dict]:
    """CMA-ES over the push: the chosen force ``(2,)`` and a record (cost, frames imagined, last
    generation). ``keep_last`` keeps the last generation's whole imagined trajectories (for
    the figure; the rollouts then run to the horizon, which changes no cost)."""
    import cma

    cfg = cfg.resolve(predictor)
    rng = np.random.default_rng([seed, index, 2])
    x0 = [rng.uniform(-1, 1), 0.5]
    es = cma.CMAEvolutionStrategy(
        x0, cfg.sigma0, {"popsize": cfg.population, "seed": int(rng.integers(1, 2**31 - 1)),
                         "bounds": [[-np.inf, 0.0], [np.inf, 1.0]], "verbose": -9,
                         "maxiter": cfg.generations, "tolfun": 0, "tolx": 0})
    best_x, best_c, best_traj, last, frames = None, np.inf, None, None, 0
    for _ in range(cfg.generations):
        xs = np.array(es.ask())
        forces = force_of(xs, cfg)
        traj = imagine_pushes(predictor, cfg, trial, forces, early_stop=not keep_last)
        frames += traj.shape[1] - 1
        cost = np.nan_to_num(_cost(cfg, trial, traj, cfg.time_weight), nan=1e9, posinf=1e9,
                             neginf=-1e9)
        es.tell(list(xs), cost.tolist())
        i = int(np.argmin(cost))
        if cost[i] < best_c:
            best_x, best_c, best_traj = xs[i], float(cost[i]), traj[i]
        if keep_last:
            last = {"forces": forces, "trajectories": traj, "costs": cost}
    info = {"imagined_cost": best_c, "imagined_frames": frames, "last_generation": last,
            "chosen_imagined": best_traj if keep_last else None}
    return force_of(best_x, cfg), info


def random_push(cfg: PlanConfig, seed: int, index: int) -> np.ndarray:
    """The Random baseline: direction uniform, magnitude uniform in the force range."""
    rng = np.random.default_rng([seed, index, 3])
    ang = rng.uniform(0, 2 * np.pi)
    return rng.uniform(*cfg.force_range) * np.array([np.cos(ang), np.sin(ang)])


def pushed(trial: Trial, force: np.ndarray) -> World:
    """The trial's world with ``force`` (N) on its pushed ball."""
    forces = np.zeros((trial.world.n_balls, 2))
    forces[trial.ball] = force
    return trial.world.replace(forces=forces)


def execute(cfg: PlanConfig, trial: Trial, force: np.ndarray,
            physics: PhysicsConfig | None = None) -> dict:
    """Run the push in the simulator and score it (the trial record's outcome fields)."""
    roll = simulate(pushed(trial, force), cfg.horizon, physics)
    traj = roll.positions[:1]
    d = max(float(_cost(cfg, trial, traj)[0]), 0.0)
    collided = None
    if cfg.task == "hit":
        ev = roll.events
        i, j = trial.ball, trial.target_ball
        collided = bool(np.any(((ev[:, 2] == i) & (ev[:, 3] == j)) |
                               ((ev[:, 2] == j) & (ev[:, 3] == i))))
        if collided:
            d = 0.0  # the rims touched (the frame samples may straddle the contact)
    out = {"min_distance": d, **{f"hit_{p}": bool(d <= p) for p in THRESHOLDS},
           "collided": collided}
    return {**out, "true_trajectory": traj[0]}


def trial_record(trial: Trial, force: np.ndarray, outcome: dict) -> dict:
    """The JSON of one trial (docs/planning.md): enough to re-check it with another simulator."""
    w = trial.world
    return {"table": w.table.vertices.tolist(), "radii": w.radii.tolist(),
            "masses": w.masses.tolist(), "positions": w.positions.tolist(),
            "velocities": w.velocities.tolist(), "ball": trial.ball,
            "target": None if trial.target is None else trial.target.tolist(),
            "target_ball": trial.target_ball, "force": np.asarray(force).tolist(),
            **{k: v for k, v in outcome.items() if k != "true_trajectory"}}


def _shot(method: str, cfg: PlanConfig, seed: int, predictor: Predictor | None,
          keep_first: bool, keep_executed: bool, i: int) -> dict:
    """Plan, time and execute trial ``i``: its JSON record, seconds, and what is kept."""
    trial = make_trial(cfg, seed, i)
    t = time.perf_counter()
    if method == "random":
        force, info = random_push(cfg, seed, i), {}
    else:
        force, info = plan_shot(predictor, cfg, trial, seed, i, keep_last=keep_first and i == 0)
    seconds = time.perf_counter() - t
    outcome = execute(cfg, trial, force)
    rec = trial_record(trial, force, outcome)
    if "imagined_cost" in info:
        rec["imagined_cost"] = info["imagined_cost"]
        rec["imagined_frames"] = info["imagined_frames"]
    first = ({"trial": trial, "force": force, "outcome": outcome, **info}
             if keep_first and i == 0 else None)
    executed = (pushed(trial, force), outcome["true_trajectory"]) if keep_executed else None
    return {"record": rec, "seconds": seconds, "first": first, "executed": executed}


_WORKER: dict = {}
"""A planning worker process's ``shot(i)`` (sent once, with the predictor, by the initializer)."""


def _init_worker(shot, threads: int) -> None:
    import torch

    torch.set_num_threads(threads)  # spawn does not inherit the parent's setting
    _WORKER["shot"] = shot


def _worker_shot(i: int) -> dict:
    return _WORKER["shot"](i)


@contextlib.contextmanager
def torch_threads(n: int | None):
    """torch's intra-op threads set to ``n`` for the block (``None``: left as they are)."""
    import torch

    before = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def run_plan(method: str, cfg: PlanConfig, trials: int, seed: int,
             predictor: Predictor | None = None, progress: bool = False,
             keep_first: bool = False, keep_executed: bool = False, workers: int = 1,
             threads: int | None = 1) -> dict:
    """Plan and execute ``trials`` shots with ``method`` (``random`` or a predictor's name).

    ``keep_first``: the result's ``first`` holds trial 0 in full (for :func:`plan_figure`);
    ``keep_executed``: ``executed`` holds every shot as ``(pushed world, true trajectory
    (T+1, N, 2))``. ``workers`` > 1 plans trials in that many CPU processes (each gets a copy
    of ``predictor``; a script calling this needs an ``if __name__ == "__main__":`` guard); the
    trials and pushes are the same as with one, since a trial depends only on ``(seed, trial)``
    (up to the last-bit rounding of torch kernels run with other thread counts). ``threads``:
    torch's threads in each planning process (``None``: the parent's, shared out among the
    workers). The default is 1: a planning step is a batch of one population (16), too small
    to split, and on a 2-core CPU one thread planned a shot in 4.6 s against 9.6 s with two.
    Seconds per shot are each shot's own planning time."""
    import torch
    from tqdm import tqdm

    if method != "random" and predictor is None:
        raise ValueError(f"method {method!r} needs a predictor")
    if int(trials) < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if threads is not None and (not isinstance(threads, int) or isinstance(threads, bool)
                                or threads < 1):
        raise ValueError(f"threads must be a positive integer or None, got {threads!r}")
    device = getattr(predictor, "device", None)
    if workers > 1 and device is not None and getattr(device, "type", "cpu") != "cpu":
        raise ValueError(f"workers > 1 plans on CPU processes; with a {device} model use 1")
    cfg = cfg.resolve(predictor)
    shot = functools.partial(_shot, method, cfg, seed, predictor, keep_first, keep_executed)
    jobs = range(int(trials))
    bar = tqdm(total=len(jobs), desc=f"plan {cfg.task} {method}", unit="shot",
               disable=None if progress else True)
    shots = []
    with bar:
        if workers == 1 or len(jobs) == 1:
            with torch_threads(threads):
                threads = torch.get_num_threads()
                for i in jobs:
                    shots.append(shot(i))
                    bar.update(1)
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor
            from concurrent.futures.process import BrokenProcessPool

            n = min(workers, len(jobs))
            if threads is None:
                threads = max(1, torch.get_num_threads() // n)
            # spawn, not fork: a forked copy of a process that has run torch's thread pool can hang.
            ctx = multiprocessing.get_context("spawn")
            try:
                with ProcessPoolExecutor(n, mp_context=ctx, initializer=_init_worker,
                                         initargs=(shot, threads)) as pool:
                    for shot in pool.map(_worker_shot, jobs):
                        shots.append(shot)
                        bar.update(1)
            except BrokenProcessPool as exc:
                raise ValueError(f"a planning worker process died ({exc}); out of memory, or a "
                                 "predictor that cannot be sent to another process? Try "
                                 "workers=1") from None
    records = [s["record"] for s in shots]
    times = [s["seconds"] for s in shots]
    summary = {"trials": len(records),
               **{f"hit_{p}": float(np.mean([r[f"hit_{p}"] for r in records])) for p in THRESHOLDS},
               "mean_min_distance": float(np.mean([r["min_distance"] for r in records])),
               "seconds_per_trial": float(np.mean(times)),
               "median_seconds_per_trial": float(np.median(times)), "workers": workers,
               "threads": threads}
    if cfg.task == "hit":
        summary["collided"] = float(np.mean([r["collided"] for r in records]))
    out = {"summary": summary, "trials": records, "first": shots[0]["first"], "config": cfg}
    if keep_executed:
        out["executed"] = [s["executed"] for s in shots]
    return out


def plan_document(model: str, method: str, cfg: PlanConfig, seed: int, result: dict) -> dict:
    """The results JSON of one experiment (docs/planning.md) from :func:`run_plan`'s result
    (whose ``config``, ``cfg`` resolved for the predictor, is the one recorded)."""
    cfg = result.get("config", cfg)
    from cueball import __version__

    return {"task": cfg.task, "model": model, "method": method, "seed": seed,
            "horizon": cfg.horizon, "cueball_version": __version__, "config": cfg.to_dict(),
            **{k: v for k, v in result.items() if k not in ("first", "executed", "config")}}


def summary_line(cfg: PlanConfig, method: str, summary: dict) -> str:
    """One printed line: hit rates, collisions, seconds per shot."""
    line = ", ".join(f"{p} px {100 * summary[f'hit_{p}']:.0f} %" for p in THRESHOLDS)
    extra = f"; collided {100 * summary['collided']:.0f} %" if "collided" in summary else ""
    return (f"{cfg.task} with {method}: {summary['trials']} trials, within {line}{extra}; "
            f"median {summary['median_seconds_per_trial']:.2f} s per shot")


def plan_figure(cfg: PlanConfig, first: dict, path, title: str = "") -> None:
    """Figure-8-style plot of one trial: the last CMA-ES generation's imagined trajectories of the
    pushed ball (thin), the chosen push imagined (dashed) and its true outcome (thick)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cueball.fileio import save_figure

    trial: Trial = first["trial"]
    fig, ax = plt.subplots(figsize=(5.5, 5))
    v = np.vstack([trial.world.table.vertices, trial.world.table.vertices[:1]])
    ax.plot(v[:, 0], v[:, 1], color="0.3", lw=2)
    b = trial.ball
    last = first.get("last_generation")
    if last is not None:
        for tr in last["trajectories"]:
            ax.plot(tr[:, b, 0], tr[:, b, 1], color="C0", alpha=0.25, lw=1)
    chosen = first.get("chosen_imagined")
    if chosen is not None:
        ax.plot(chosen[:, b, 0], chosen[:, b, 1], "--", color="C0", lw=2,
                label="chosen push, imagined")
    true = first["outcome"]["true_trajectory"]
    ax.plot(true[:, b, 0], true[:, b, 1], color="C3", lw=2, label="executed (true)")
    if trial.target is not None:
        ax.plot(*trial.target, marker="*", color="gold", ms=16, mec="k", label="target")
    if trial.target_ball is not None:
        j = trial.target_ball
        ax.plot(true[:, j, 0], true[:, j, 1], color="C2", lw=2, label="moving ball (true)")
    ax.plot(*true[0, b], "o", color="k", ms=6)
    ax.set_aspect("equal")
    ax.invert_yaxis()
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
