"""The task registry: each task's one distance serves the planner's cost, its frame-by-frame
early-stop bound and the executed score alike; the pot task's score, sampler and episodes."""

import numpy as np
import pytest

from cueball.physics import simulate
from cueball.plan import PlanConfig, _Settled, run_plan
from cueball.tasks import (
    TASKS,
    Pot,
    TaskConfig,
    Trial,
    execute,
    imagined_cost,
    make_trial,
    sample_trial,
)
from cueball.world import Table, World


def _random_rollouts(trial: Trial, n: int, frames: int, rng) -> np.ndarray:
    """``(n, frames + 1, N, 2)`` random walks of every ball from the trial's push state, with
    steps large enough to cross the table, meet walls and other balls."""
    start = trial.world.positions
    steps = rng.normal(0.0, 12.0, (n, frames, *start.shape))
    return np.concatenate([np.repeat(start[None, None], n, 0),
                           start[None, None] + np.cumsum(steps, 1)], 1)


@pytest.mark.parametrize("task", list(TASKS))
@pytest.mark.parametrize("w", [0.0, 1.5])
def test_the_cost_and_its_frame_by_frame_bound_agree_on_random_trajectories(task, w):
    """Replaying rollouts frame by frame through the planner's early-stop bookkeeping gives,
    for every candidate still live, the whole-trajectory cost of the frames so far; and a
    candidate's cost when it stops is its cost over the whole rollout (stopping is exact)."""
    rng = np.random.default_rng(3)
    cfg = PlanConfig(task=task, time_weight=w)
    trial = make_trial(cfg, 0, 1)
    traj = _random_rollouts(trial, 16, 30, rng)
    forces = rng.uniform(-8e4, 8e4, (len(traj), 2))
    settled = _Settled(cfg, [trial], [len(traj)], [True], forces)
    past = np.repeat(trial.past[None, :-1], len(traj), 0)  # frames observed before the push
    for s in range(1, traj.shape[1]):
        live = settled.live.copy()
        settled(np.concatenate([past, traj[:, : s + 1]], 1))
        so_far = imagined_cost(cfg, trial, traj[:, : s + 1], w, forces=forces)
        counted = live & np.isfinite(settled.best)
        if task != "pot":  # pot's cost before a contact is a fallback, not a distance
            assert np.all(np.isnan(so_far[live & ~np.isfinite(settled.best)]))
        assert np.allclose(settled.best[counted], so_far[counted], atol=1e-9)
    final = imagined_cost(cfg, trial, traj, w, forces=forces)
    met = np.isfinite(settled.best)
    assert met.any()
    assert np.allclose(settled.best[met], final[met], atol=1e-9)


@pytest.mark.parametrize("task", list(TASKS))
def test_the_score_measures_with_the_costs_distance(task):
    """The executed score is the task's distance from the frame its events say counts: equal to
    the planner's distance on the true trajectory from that frame."""
    cfg = TaskConfig(task=task)
    spec = cfg.spec
    for i in range(6):
        trial = make_trial(cfg, 5, i)
        ang = 2 * np.pi * i / 6
        force = 60_000 * np.array([np.cos(ang), np.sin(ang)])
        out = execute(cfg, trial, force)
        traj = out["true_trajectory"][None]
        goal = spec.goal([trial], [1])
        first = {"bank": out.get("wall_contact_frame"),
                 "pot": out.get("contact_frame")}.get(task, 0)
        if first is None:
            continue
        d = spec.distance(goal, traj, np.array([first]))[0]
        if task == "intercept" and out["collided"]:
            assert out["min_distance"] == 0.0
        else:
            assert out["min_distance"] == pytest.approx(max(d, 0.0) if task != "bank" else d)


def _straight(table_w=600.0, table_h=400.0, target=(450.0, 210.0), third=None) -> Trial:
    pos = [[100.0, 200.0], [300.0, 200.0]] + ([list(third)] if third is not None else [])
    n = len(pos)
    w = World(Table.rectangle(table_w, table_h), np.array(pos), np.full(n, 25.0),
              velocities=np.zeros((n, 2)))
    return Trial(w, 0, np.array(target), 1, w.positions[None], w)


def test_pot_scores_the_object_balls_closest_approach_after_contact():
    """Cue ball pushed along +x into the object ball on the same line: a head-on contact sends
    the object ball along y = 200, which passes the target (450, 210) at exactly 10 px."""
    cfg = TaskConfig(task="pot")
    out = execute(cfg, _straight(), np.array([60_000.0, 0.0]))
    assert out["contact_frame"] is not None and out["contact_frame"] > 0
    assert out["min_distance"] == pytest.approx(10.0, abs=1e-6)
    assert out["hit_10"] and out["hit_25"]
    # Pushed across the table (it bounces up and down on x = 100): no contact, a miss at the
    # table's diagonal.
    miss = execute(cfg, _straight(), np.array([0.0, -60_000.0]))
    assert miss["contact_frame"] is None
    assert miss["min_distance"] == pytest.approx(np.hypot(600, 400))
    assert not miss["hit_50"]
    # The cue ball itself passing the target does not count: the object ball is blocked by a
    # third ball placed on its line, so it never reaches the target.
    blocked = execute(cfg, _straight(third=(380.0, 200.0)), np.array([60_000.0, 0.0]))
    assert blocked["min_distance"] > 25


def test_pot_imagined_cost_before_and_after_contact():
    """Imagined: without contact the cost is the diagonal plus the closest gap between the rims
    (so the search is drawn to the object ball); with it, the object ball's distance."""
    cfg = TaskConfig(task="pot")
    trial = _straight()
    frames = np.arange(11)[:, None]
    miss = np.repeat(trial.world.positions[None], 11, 0).astype(float)
    miss[:, 0, 1] -= 10 * frames[:, 0]  # the cue ball rolls away along -y
    hit = np.repeat(trial.world.positions[None], 11, 0).astype(float)
    hit[:, 1, 0] += 20 * frames[:, 0]  # the object ball moves along +x through the target
    c = imagined_cost(cfg, trial, np.stack([miss, hit]))
    assert c[0] == pytest.approx(np.hypot(600, 400) + 200 - 50)
    assert c[1] == pytest.approx(10.0)


@pytest.mark.parametrize("balls", [2, 3])
def test_the_pot_sampler_places_a_straight_pot(balls):
    cfg = TaskConfig(task="pot")
    pot = TASKS["pot"]
    assert isinstance(pot, Pot)
    for i in range(8):
        trial = sample_trial(cfg, np.random.default_rng([9, i, pot.stream]), balls)
        w = trial.world
        assert w.n_balls == balls and np.all(w.velocities == 0)
        assert np.linalg.norm(trial.target - w.positions[1]) > 50
        aim = pot.straight_push(w, trial.target, cfg.force_range[1])
        assert aim is not None  # a cut of 10 to 60 degrees
        out = execute(cfg, trial, aim)
        assert out["contact_frame"] is not None and out["min_distance"] <= 1.0
        # The aim is at the ghost ball: the cue ball's path before the contact passes through
        # the point one diameter behind the object ball on its line to the target.
        roll = simulate(trial.world.replace(forces=np.stack([aim] + [np.zeros(2)] * (balls - 1))),
                        1)
        line = (trial.target - w.positions[1]) / np.linalg.norm(trial.target - w.positions[1])
        ghost = w.positions[1] - (w.radii[0] + w.radii[1]) * line
        a, b = roll.positions[0, 0, 0], roll.positions[0, 1, 0]
        step, off = b - a, ghost - a
        assert abs(step[0] * off[1] - step[1] * off[0]) / np.linalg.norm(step) < 1e-6
        assert step @ off > 0


def test_pot_is_planned_by_the_oracle_and_random_misses():
    cfg = PlanConfig(task="pot", population=8, generations=4)
    from cueball.predictors import Oracle

    res = run_plan("oracle", cfg, 3, 0, Oracle(horizon=1))
    assert res["summary"]["contact"] > 0 and "contact_frame" in res["trials"][0]
    rnd = run_plan("random", cfg, 3, 0)
    assert rnd["summary"]["trials"] == 3


def test_every_task_is_complete():
    """A task object carries everything the planner, env, serve and figures read."""
    for name, task in TASKS.items():
        assert task.name == name
        assert task.horizon >= 1 and task.time_weight >= 0 and task.balls >= 1
        assert set(task.summary_words) == set(task.summary([{f: 0 for f in
                                                             task.outcome_fields}]))
        assert set(task.needs) <= {"target", "target_ball"}
        cfg = TaskConfig(task=name)
        trial = make_trial(cfg, 0, 0)
        assert len(trial.past) == task.context(cfg)
        assert task.target_point(trial, trial.world.positions).shape == (2,)
    streams = [t.stream for t in TASKS.values() if t.name != "bank"]  # bank: reach's trials
    assert len(set(streams)) == len(streams) and not {2, 3} & set(streams)  # CMA-ES, Random
