"""Imagination and planning: the Oracle imagines exactly, trials are shared, JSON, errors."""

import json

import numpy as np
import pytest

from cueball.cli import main
from cueball.dataset import BilliardsData
from cueball.distances import closest_approach
from cueball.families import sample_world
from cueball.generate import GenerateConfig, generate
from cueball.imagination import imagination_error, imagine, position_error
from cueball.models import DisplacementNet
from cueball.physics import simulate
from cueball.plan import (
    PlanConfig,
    imagine_pushes,
    plan_document,
    plan_shot,
    run_plan,
)
from cueball.predictors import ConstantVelocity, ModelPredictor, Oracle
from cueball.tasks import TASKS, Trial, execute, force_of, make_trial
from cueball.tasks import imagined_cost as _cost
from cueball.train import resolve
from cueball.world import Table, World


def test_the_oracle_imagines_the_truth():
    rng = np.random.default_rng(4)
    worlds = [sample_world(f, 3, rng) for f in ("rect", "polygon", "rect-large")]
    im = imagine(Oracle(), worlds, 60)
    true = simulate(worlds, 60).positions
    assert np.abs(im - true).max() < 1e-6
    assert all(v < 1e-6 for v in position_error(im, true).values())


def test_cv_imagines_straight_lines_through_walls():
    w = World(Table.rectangle(400, 400), [[200.0, 200.0]], forces=[[80000.0, 0.0]])
    im = imagine(ConstantVelocity(), [w], 30)[0, :, 0]
    assert np.allclose(im[:, 0], 200 + 10 * np.arange(31)) and np.allclose(im[:, 1], 200)


def test_forces_override_and_observed_frames():
    w = World(Table.rectangle(600, 600), [[300.0, 300.0]])
    forces = np.array([[[40000.0, 0.0]], [[0.0, -40000.0]]])
    im = imagine(Oracle(), [w, w], 10, forces=forces)
    assert np.allclose(im[0, -1, 0], [350, 300]) and np.allclose(im[1, -1, 0], [300, 250])
    obs = np.array([[[300.0, 300.0]], [[301.0, 300.0]], [[302.0, 300.0]]])[None]
    cv = imagine(ConstantVelocity(), [w], 5, observed=obs)[0, :, 0]
    assert np.allclose(cv[:, 0], 300 + np.arange(6))  # continues the observed motion
    with pytest.raises(ValueError, match="forces must have shape"):
        imagine(Oracle(), [w], 5, forces=np.zeros((2, 2)))


@pytest.mark.parametrize("rest", [2, 4])
def test_a_ball_resting_through_the_observed_frames_is_imagined_as_from_a_fresh_start(rest):
    """A learned model's push after frames at rest equals the same push from a reset state
    (the memory of the resting frames is cleared at the push), in a batch with a world whose
    ball moves before the push and is not restarted."""
    from cueball.checkpoint import shipped_checkpoint

    pred = ModelPredictor.load(shipped_checkpoint("oc-rect-1b"))
    rng = np.random.default_rng(7)
    w = sample_world("rect", 1, rng)
    w = w.replace(velocities=np.zeros((1, 2)), forces=[[30000.0, 12000.0]])
    still = np.repeat(w.positions[None, None], rest, axis=1)  # (1, K, 1, 2)
    moving = still + np.arange(rest)[None, :, None, None] * np.array([1.5, 0.0]) - (
        rest - 1) * np.array([1.5, 0.0])  # arrives at the same push state, moving
    fresh = imagine(pred, [w], 12)
    both = imagine(pred, [w, w], rest - 1 + 12, observed=np.concatenate([still, moving]))
    np.testing.assert_allclose(both[0, rest - 1:], fresh[0], atol=1e-3)  # batch rounding
    assert np.abs(both[1, rest - 1:] - fresh[0]).max() > 0.1  # the moving one remembers
    spied = []

    class Spy(ConstantVelocity):
        def restart(self, state, balls):
            spied.append(balls.copy())
            return state

    imagine(Spy(), [w, w], rest + 3, observed=np.concatenate([still, moving]))
    assert len(spied) == 1 and spied[0].tolist() == [[True], [False]]
    imagine(Spy(), [w], 5)  # no observed frames: nothing to restart
    assert len(spied) == 1


def _frame_by_frame(pred, worlds, frames, observed=None, until=None):
    """The reference: one predictor step per frame, each frame the last plus the displacement
    predicted for t+1 (observed frames fed as they are; resting balls restarted at the push)."""
    from cueball.batch import WorldBatch

    pos = WorldBatch.of(worlds).positions
    f0 = WorldBatch.of(worlds).forces
    out = [pos if observed is None else observed[:, 0]]
    push = 0 if observed is None else observed.shape[1] - 1
    state = pred.reset(worlds)
    for t in range(frames):
        if t == push and observed is not None and push > 0:
            state = pred.restart(state, (observed == observed[:, :1]).all(axis=(1, 3)))
        u, state = pred.step(state, out[t], f0 if t == push else None)
        nxt = out[t] + u[:, :, 0]
        if observed is not None and t + 1 < observed.shape[1]:
            nxt = observed[:, t + 1]
        out.append(nxt)
        if until is not None and until(np.stack(out, 1)):
            break
    return np.stack(out, 1)


@pytest.mark.parametrize("name", ["oc-rect-1b", "ioc-rect-3b"])
def test_chunked_imagination(name):
    """``chunk=1`` is frame-by-frame imagination bit for bit (with observed frames, a restart
    and an early end); a learned predictor's one-batch ``step_frames`` equals k of its steps
    (float rounding); and with an exact predictor, chunks of 8 are still exact."""
    from cueball.checkpoint import shipped_checkpoint
    from cueball.imagination import check_chunk
    from cueball.predictors import Predictor

    pred = ModelPredictor.load(shipped_checkpoint(name))
    rng = np.random.default_rng(5)
    n = 3 if "3b" in name else 1
    worlds = [sample_world("rect", n, rng) for _ in range(3)]
    assert np.array_equal(imagine(pred, worlds, 25, chunk=1), _frame_by_frame(pred, worlds, 25))
    obs = np.stack([simulate(w.replace(forces=np.zeros((n, 2))), 3).positions[0]
                    for w in worlds])
    obs[0] = obs[0, :1]  # world 0 rests through the observed frames: restarted at the push
    stop = lambda so_far: so_far.shape[1] > 12  # noqa: E731
    assert np.array_equal(imagine(pred, worlds, 20, observed=obs, chunk=1, until=stop),
                          _frame_by_frame(pred, worlds, 20, obs, stop))
    truth = np.stack([simulate(w, 9).positions[0] for w in worlds])
    s0 = pred.step(pred.reset(worlds), truth[:, 0], np.stack([w.forces for w in worlds]))[1]
    fast, s_fast = pred.step_frames(s0, truth[:, 1:6])
    slow, s_slow = Predictor.step_frames(pred, s0, truth[:, 1:6])  # 5 calls of step
    np.testing.assert_allclose(fast, slow, atol=1e-4)
    np.testing.assert_allclose(pred.step(s_fast, truth[:, 6])[0], pred.step(s_slow, truth[:, 6])[0],
                               atol=1e-4)  # the state carried on is the same
    chunked = imagine(pred, worlds, 30, chunk=4)
    assert chunked.shape == (3, 31, n, 2) and np.array_equal(chunked[:, :2], imagine(
        pred, worlds, 1))  # the first frame comes from the push's step either way
    assert not np.array_equal(chunked, imagine(pred, worlds, 30))
    w = sample_world("rect", 2, np.random.default_rng(1))
    np.testing.assert_allclose(imagine(Oracle(horizon=8), [w], 40, chunk=8),
                               simulate(w, 40).positions, atol=1e-9)
    for bad in (0, 21, 2.5, True):
        with pytest.raises(ValueError, match="chunk must be"):
            check_chunk(bad, pred)


def test_imagination_error_on_a_test_set(tmp_path):
    generate(GenerateConfig(family="rect", balls=2, sequences=4, seed=9, min_frames=30,
                            max_frames=40), tmp_path, workers=1)
    d = BilliardsData(tmp_path)
    r = imagination_error(Oracle(), d, frames=20)
    assert r["sequences"] == 4 and all(v < 1e-6 for v in r["frames"].values())
    cv = imagination_error(ConstantVelocity(), d, frames=20)
    assert cv["frames"]["20"] > cv["frames"]["5"] >= 0


@pytest.mark.parametrize("task", ["reach", "intercept"])
def test_trials_are_identical_across_methods_and_reproducible(task):
    cfg = PlanConfig(task=task, population=4, generations=2)
    a = run_plan("random", cfg, 3, seed=5)
    b = run_plan("oracle", cfg, 3, seed=5, predictor=Oracle(1))
    c = run_plan("oracle", cfg, 3, seed=5, predictor=Oracle(1))
    keys = ("table", "radii", "masses", "positions", "velocities", "target", "target_ball")
    for ra, rb in zip(a["trials"], b["trials"], strict=True):
        assert all(ra[k] == rb[k] for k in keys)
    assert b["trials"] == c["trials"]  # twin runs from one seed are identical
    assert run_plan("random", cfg, 3, seed=6)["trials"][0]["table"] != a["trials"][0]["table"]


def test_planning_in_worker_processes_gives_the_same_results():
    """Trials depend on (seed, trial) only, so 2 spawned workers reproduce one process exactly,
    a torch model sent to them included."""
    run = resolve("oc", "debug", "x")
    model = ModelPredictor(DisplacementNet(run.model), run.window)
    cfg = PlanConfig(task="intercept", population=4, generations=2, horizon=10)
    one = run_plan("oc", cfg, 3, seed=2, predictor=model, keep_first=True, keep_executed=True)
    two = run_plan("oc", cfg, 3, seed=2, predictor=model, keep_first=True, keep_executed=True,
                   workers=2)
    assert one["trials"] == two["trials"]
    assert np.array_equal(one["first"]["force"], two["first"]["force"])
    assert all(np.array_equal(a[1], b[1])
               for a, b in zip(one["executed"], two["executed"], strict=True))
    with pytest.raises(ValueError, match="workers"):
        run_plan("random", cfg, 2, seed=0, workers=0)
    with pytest.raises(ValueError, match="worker process died"):
        run_plan("cv", cfg, 2, seed=0, predictor=_Unsendable(1), workers=2)


@pytest.mark.parametrize(("task", "w"), [("reach", 2.0), ("intercept", 8.0), ("bank", 8.0)])
def test_early_stopped_rollouts_change_no_cost(task, w):
    """Stopping a generation's rollouts once the time floor passes every candidate's cost so far
    is exact: every candidate's cost equals its cost rolled out to the horizon, and so do the
    planned pushes, from fewer frames (hit: 4 observed frames before the push, negative gaps)."""
    cfg = PlanConfig(task=task, time_weight=w)
    rng = np.random.default_rng(7)
    stopped = 0
    for i in range(4):
        trial = make_trial(cfg, 0, i)
        for _ in range(3):  # batches of candidate pushes around a random direction
            x = np.clip(rng.normal([rng.uniform(-1, 1), 0.7], [0.05, 0.1], (16, 2)), -9, 1)
            forces = force_of(x, cfg)
            short = imagine_pushes(Oracle(1), cfg, trial, forces)
            full = imagine_pushes(Oracle(1), cfg, trial, forces, early_stop=False)
            assert full.shape[1] == cfg.horizon + 1 and short.shape[1] <= full.shape[1]
            # each candidate equals the full rollout until it stops, then is NaN to the end
            seen = np.isfinite(short).all(axis=(2, 3))  # (P, T+1)
            assert np.array_equal(seen, np.cumprod(seen, axis=1).astype(bool))
            assert np.array_equal(short[seen], full[:, : short.shape[1]][seen])
            assert np.array_equal(_cost(cfg, trial, short, w, forces=forces),
                                  _cost(cfg, trial, full, w, forces=forces), equal_nan=True)
            stopped += short.shape[1] < full.shape[1]
    assert stopped >= 3  # the stop is exercised, not just allowed
    for i in (2, 19):
        trial = make_trial(cfg, 0, i)
        force, info = plan_shot(Oracle(1), cfg, trial, 0, i)
        full_force, full_info = plan_shot(Oracle(1), cfg, trial, 0, i, keep_last=True)
        assert np.array_equal(force, full_force)
        assert info["imagined_cost"] == full_info["imagined_cost"]
        assert full_info["imagined_frames"] == cfg.generations * cfg.horizon
        assert info["imagined_frames"] <= full_info["imagined_frames"]
    flat = PlanConfig(task=task, population=8, generations=4, time_weight=0.0)
    trial = make_trial(flat, 0, 2)
    assert plan_shot(Oracle(1), flat, trial, 0, 2)[1]["imagined_frames"] == 4 * flat.horizon


@pytest.mark.parametrize("task", ["reach", "intercept"])
def test_rollouts_stop_exactly_when_the_last_candidate_arrives(task):
    """CV pushes straight along +x at 4 speeds: the reach target (hit: a resting ball, its
    centre) 400 px ahead is met at frame 400 / v. Up to then the cost so far is still falling
    (speed > w), so the rollouts may stop only once the slowest candidate is there: at frame
    400 / 4 = 100 after the push (a floor 3 frames too high stops early and changes its cost)."""
    w = World(Table.rectangle(1200, 600), [[100.0, 300.0]] if task == "reach"
              else [[100.0, 300.0], [500.0, 300.0]])
    cfg = PlanConfig(task=task, horizon=130, time_weight=2.0)
    k = 1 if task == "reach" else cfg.context  # frames observed up to the push
    trial = Trial(w, 0, np.array([500.0, 300.0]) if task == "reach" else None,
                  None if task == "reach" else 1, np.repeat(w.positions[None], k, 0), w)
    forces = np.array([[v * w.masses[0], 0.0] for v in (4.0, 5.0, 8.0, 10.0)])  # v px/frame
    short = imagine_pushes(ConstantVelocity(1), cfg, trial, forces)
    full = imagine_pushes(ConstantVelocity(1), cfg, trial, forces, early_stop=False)
    assert short.shape[1] - 1 == 100  # frames after the push
    assert np.array_equal(_cost(cfg, trial, short, 2.0), _cost(cfg, trial, full, 2.0))
    floor = 0.0 if task == "reach" else -2 * w.radii[0]
    assert np.allclose(_cost(cfg, trial, full, 2.0), floor + 2.0 * 400 / np.array([4, 5, 8, 10]))


def test_closest_approach_passes_over_diverged_frames():
    rel = np.array([[[3.0, 0.0], [1.0, 0.0], [np.nan, np.nan]],
                    [[np.nan, np.nan]] * 3])
    assert closest_approach(rel)[0] == 1.0 and np.isnan(closest_approach(rel)[1])
    assert closest_approach(rel, 1.0)[0] == 2.0


def test_planning_threads_are_recorded_and_restored():
    import torch

    cfg = PlanConfig(task="reach", population=4, generations=2, horizon=10)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        res = run_plan("cv", cfg, 2, seed=0, predictor=ConstantVelocity(1), threads=1)
        assert res["summary"]["threads"] == 1 and torch.get_num_threads() == 2
        assert run_plan("cv", cfg, 1, seed=0, predictor=ConstantVelocity(1),
                        threads=None)["summary"]["threads"] == 2
        with pytest.raises(RuntimeError, match="broken"):  # restored after a failure too
            run_plan("cv", cfg, 1, seed=0, predictor=_Broken(1), threads=1)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="threads"):
            run_plan("cv", cfg, 1, seed=0, predictor=ConstantVelocity(1), threads=bad)
    for bad in (-1.0, float("nan"), "2"):
        with pytest.raises(ValueError, match="time_weight"):
            PlanConfig(time_weight=bad)
    assert PlanConfig(time_weight=np.float32(0.5)).time_weight == 0.5


class _Broken(ConstantVelocity):
    def step(self, state, positions, forces=None):
        raise RuntimeError("broken")


def test_the_time_weight_is_resolved_per_predictor_and_recorded():
    """Auto: learned models weigh time (their imagination error grows with it), the exact
    models do not; the resolved weight is what the JSON records."""
    run = resolve("oc", "debug", "x")
    learned = ModelPredictor(DisplacementNet(run.model), run.window)
    for task in ("reach", "intercept"):
        cfg = PlanConfig(task=task)
        assert cfg.time_weight is None
        assert cfg.resolve(learned).time_weight == TASKS[task].time_weight > 0
        assert cfg.resolve(Oracle(1)).time_weight == cfg.resolve(None).time_weight == 0.0
        assert PlanConfig(task=task, time_weight=0.5).resolve(learned).time_weight == 0.5
    cfg = PlanConfig(task="reach", population=4, generations=2, horizon=10)
    res = run_plan("oc", cfg, 1, seed=0, predictor=learned)
    doc = plan_document("x", "oc", cfg, 0, res)
    assert doc["config"]["time_weight"] == TASKS["reach"].time_weight


class _Unsendable(ConstantVelocity):
    """A predictor that cannot be rebuilt in another process."""

    def __setstate__(self, state):
        raise RuntimeError("cannot be unpickled")


def test_hit_trials_show_the_moving_ball_before_the_push():
    cfg = PlanConfig(task="intercept")
    t = make_trial(cfg, 0, 0)
    assert t.past.shape == (cfg.context, 2, 2)
    assert np.allclose(t.past[-1], t.world.positions)
    # The observed past runs forward into the push state.
    fwd = simulate(t.start, cfg.context - 1).positions[0]
    assert np.allclose(fwd, t.past, atol=1e-9)
    assert np.allclose(t.past[:, 0], t.past[0, 0])  # the pushed ball is at rest


def test_the_oracle_plans_better_than_random():
    cfg = PlanConfig(task="reach", population=12, generations=6)
    oracle = run_plan("oracle", cfg, 6, seed=1, predictor=Oracle(1))["summary"]
    rand = run_plan("random", cfg, 6, seed=1)["summary"]
    assert oracle["hit_50"] == 1.0 and oracle["mean_min_distance"] < rand["mean_min_distance"]


def test_closest_approach_between_frames():
    rel = np.array([[[-10.0, 3.0], [10.0, 3.0]], [[5.0, 5.0], [6.0, 5.0]]])  # (2, 2, 2)
    assert np.allclose(closest_approach(rel), [3.0, np.hypot(5, 5)])


def test_time_weighted_approach_prefers_the_earlier_pass():
    # A ball at 4 px/frame along x passes the target (the origin) at frame 2.5, turns back at
    # frame 10 and passes it again at frame 17.5: distance + w * t is smallest, w * 2.5, at the
    # first pass (between frames), whatever w below the speed.
    t = np.arange(21.0)
    x = np.where(t <= 10, 4 * (t - 2.5), 4 * (17.5 - t))
    rel = np.stack([x, np.zeros_like(x)], -1)[None]  # (1, 21, 2)
    assert closest_approach(rel)[0] == 0.0
    for w in (0.5, 1.0, 3.0):
        assert np.isclose(closest_approach(rel, w)[0], 2.5 * w)
    # Split at frame 4, with the second part's times offset: the same costs (the planner's
    # early stop keeps the cost up one segment at a time this way).
    for w in (0.0, 1.0):
        parts = np.fmin(closest_approach(rel[:, :5], w), closest_approach(rel[:, 4:], w, t0=4))
        assert np.array_equal(parts, closest_approach(rel, w))
    # A weight above the speed: waiting is dearer than closing in, so t = 0 wins (10 px).
    assert np.isclose(closest_approach(rel, 5.0)[0], 10.0)
    # Without a pass, the weighted cost of a straight approach is its distance at the end.
    rel2 = np.stack([10.0 - t[:3], np.full(3, 2.0)], -1)[None]  # 10 -> 8 px along x
    assert np.isclose(closest_approach(rel2, 0.5)[0],
                      min(np.hypot(10 - k, 2) + 0.5 * k for k in range(3)))


def test_execute_scores_the_true_outcome():
    """A push straight at a target 200 px away at 10 px/frame passes through it (distance 0,
    every hit); the push away from it never comes nearer than the start (200 px, no hit): on a
    table too big to bounce back within the horizon."""
    w = World(Table.rectangle(2000, 1000), [[500.0, 500.0]])
    trial = Trial(w, 0, np.array([700.0, 500.0]), None, w.positions[None], w)
    cfg = PlanConfig(task="reach", horizon=30)
    m = w.masses[0]
    at = execute(cfg, trial, np.array([10.0 * m, 0.0]))
    assert at["min_distance"] < 1e-9 and at["hit_10"] and at["hit_50"]
    assert np.allclose(at["true_trajectory"][20, 0], [700.0, 500.0])
    away = execute(cfg, trial, np.array([-10.0 * m, 0.0]))
    assert np.isclose(away["min_distance"], 200.0) and not away["hit_50"]
    side = execute(cfg, trial, np.array([0.0, 10.0 * m]))  # along y: closest at the start
    assert np.isclose(side["min_distance"], 200.0)
    assert np.allclose(force_of(np.array([0.5, 1.0]), cfg), [0.0, 80000.0], atol=1e-6)


def test_plan_command_writes_the_documented_json(tmp_path):
    out = tmp_path / "plan.json"
    assert main(["plan", "--task", "intercept", "--model", "cv", "--trials", "2", "--population",
                 "4", "--generations", "2", "--seed", "3", "--out", str(out),
                 "--figure", str(tmp_path / "f.png"), "--time-weight", "0.5",
                 "--threads", "1"]) == 0
    rec = json.loads(out.read_text())
    assert rec["config"]["time_weight"] == 0.5 and rec["summary"]["threads"] == 1
    for key in ("task", "model", "seed", "horizon", "cueball_version", "config", "summary",
                "trials"):
        assert key in rec
    for key in ("trials", "hit_10", "hit_25", "hit_50", "seconds_per_trial", "collided"):
        assert key in rec["summary"]
    t = rec["trials"][0]
    for key in ("table", "radii", "masses", "positions", "velocities", "ball", "target",
                "target_ball", "force", "min_distance", "hit_10", "hit_25", "hit_50",
                "collided"):
        assert key in t
    # Re-check a trial with the simulator from the JSON alone.
    w = World(Table(t["table"]), t["positions"], radii=t["radii"], masses=t["masses"],
              velocities=t["velocities"],
              forces=[t["force"] if i == t["ball"] else [0, 0] for i in range(2)])
    roll = simulate(w, rec["horizon"])
    collided = bool(np.any((roll.events[:, 2] >= 0) & (roll.events[:, 3] >= 0)))
    assert collided == t["collided"]
    pos = roll.positions[0]
    gap = closest_approach((pos[:, 0] - pos[:, 1])[None])[0] - sum(t["radii"])
    assert np.isclose(0.0 if collided else gap, t["min_distance"], atol=1e-6)
    assert (tmp_path / "f.png").stat().st_size > 0


def test_each_task_plans_at_its_own_default_budget_and_the_old_one_is_a_flag_away(tmp_path):
    """``PlanConfig.for_task`` (what plan, serve and demo use) takes the task's budget;
    ``PlanConfig()`` keeps the budget of before; ``cueball plan`` records the budget it used,
    and the old budget's flags give the old config exactly (whose records are those of before:
    docs/planning.md, "Budgets")."""
    from dataclasses import asdict

    from cueball.tasks import TASKS

    old = {"start": "broad", "population": 16, "generations": 10, "chunk": 1, "patience": 0}
    assert {k: getattr(PlanConfig(), k) for k in old} == old
    reach = PlanConfig.for_task("reach")
    assert (reach.start, reach.population, reach.generations, reach.chunk) == ("aim", 16, 5, 4)
    assert PlanConfig.for_task("pot").chunk == 4 and PlanConfig.for_task("pot").start == "aim"
    bank = PlanConfig.for_task("bank")
    assert (bank.start, bank.population, bank.generations, bank.chunk) == ("aim", 16, 5, 1)
    assert PlanConfig.for_task("intercept") == PlanConfig(task="intercept")  # none held it
    for name, spec in TASKS.items():
        assert set(spec.budget) <= set(old), name
        assert PlanConfig.for_task(name, generations=3).generations == 3  # fields override
    with pytest.raises(ValueError, match="unknown task"):
        PlanConfig.for_task("fly")
    base = ["plan", "--model", "cv", "--trials", "1", "--population", "4", "--seed", "3"]
    assert main([*base, "--task", "reach", "--out", str(tmp_path / "a.json")]) == 0
    cfg = json.loads((tmp_path / "a.json").read_text())["config"]
    assert (cfg["start"], cfg["generations"], cfg["chunk"], cfg["population"]) == ("aim", 5, 4, 4)
    flags = ["--start", "broad", "--generations", "10", "--chunk", "1"]
    assert main([*base, "--task", "bank", *flags, "--out", str(tmp_path / "b.json")]) == 0
    cfg = json.loads((tmp_path / "b.json").read_text())["config"]
    assert cfg == {**asdict(PlanConfig(task="bank", population=4, time_weight=0.0)),
                   "force_range": [30000.0, 80000.0]}


def test_plan_takes_an_earlier_plans_config_and_set_overrides(tmp_path):
    first = tmp_path / "a.json"
    assert main(["plan", "--task", "intercept", "--model", "cv", "--trials", "1", "--population",
                 "4", "--generations", "2", "--set", "sigma0=0.3", "--out", str(first)]) == 0
    a = json.loads(first.read_text())
    assert a["config"]["sigma0"] == 0.3 and a["config"]["horizon"] == 40
    second = tmp_path / "b.json"
    assert main(["plan", "--config", str(first), "--model", "cv", "--trials", "1",
                 "--generations", "3", "--out", str(second)]) == 0
    b = json.loads(second.read_text())
    assert b["config"] == {**a["config"], "generations": 3}
    assert b["trials"][0]["target_ball"] == a["trials"][0]["target_ball"] == 1


def test_plan_and_imagine_errors(tmp_path, capsys):
    assert main(["plan", "--task", "reach", "--model", str(tmp_path / "none.pt"),
                 "--out", str(tmp_path / "x.json")]) == 2
    assert main(["plan", "--task", "reach", "--model", "cv", "--out", str(tmp_path / "x")]) == 2
    assert main(["plan", "--task", "reach", "--model", "cv", "--time-weight", "-1",
                 "--out", str(tmp_path / "x.json")]) == 2
    with pytest.raises(SystemExit):
        main(["plan", "--task", "fly", "--model", "cv", "--out", str(tmp_path / "x.json")])
    assert main(["imagine", "--model", str(tmp_path / "none.pt"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "traceback" not in err.lower()
    with pytest.raises(ValueError, match="unknown task"):
        PlanConfig(task="fly")


def test_imagine_command_with_a_model(tmp_path):
    run = resolve("oc", "debug", "x")
    pred = ModelPredictor(DisplacementNet(run.model), run.window)
    im = imagine(pred, [sample_world("rect", 2, np.random.default_rng(0))], 8)
    assert im.shape == (1, 9, 2, 2) and np.all(np.isfinite(im))
    assert main(["imagine", "--model", "oracle", "--balls", "2", "--frames", "12", "--seed", "3",
                 "--gif", "--out", str(tmp_path)]) == 0
    rec = json.loads((tmp_path / "imagine.json").read_text())
    assert all(v < 1e-6 for v in rec["position_error_px"].values())
    assert (tmp_path / "imagination.gif").stat().st_size > 0
    assert (tmp_path / "trajectories.png").stat().st_size > 0


def test_imagination_video_is_labelled_and_keeps_the_rendered_frames():
    from cueball.imagination import side_by_side
    from cueball.physics import simulate
    from cueball.video import CAPTION_PX, iter_rollout_frames

    world = sample_world("rect", 1, np.random.default_rng(0))
    true = simulate(world, 5).positions[0]
    imagined = true + 10.0
    frames = np.concatenate(list(side_by_side(world, imagined, true, label="imagined (OC)")))
    left = np.concatenate(list(iter_rollout_frames(world, imagined, trail=30)))
    right = np.concatenate(list(iter_rollout_frames(world, true, trail=30)))
    h, w = left.shape[1:3]
    assert frames.shape == (6, CAPTION_PX + h, 2 * w + 12, 3)
    np.testing.assert_array_equal(frames[:, CAPTION_PX:, :w], left)  # the halves are untouched
    np.testing.assert_array_equal(frames[:, CAPTION_PX:, w + 12:], right)
    band = frames[:, :CAPTION_PX].min(axis=-1)  # (T, CAPTION_PX, W): dark where text is
    assert (band[:, :, :w // 2] < 0.5).any() and (band[:, :, w + 12: w + 12 + w // 2] < 0.5).any()
    np.testing.assert_array_equal(band[0, :, :w], band[5, :, :w])  # the labels stay put
    assert not np.array_equal(band[0, :, -60:], band[1, :, -60:])  # the frame number moves on
    assert (band[:, :, -60:] < 0.5).any(axis=(1, 2)).all()


def test_trials_on_another_family_and_the_paper_trials_unchanged():
    from cueball.plan import PlanConfig
    from cueball.tasks import make_trial

    poly = [make_trial(PlanConfig(family="polygon"), 0, i).world for i in range(6)]
    assert any(len(w.table.vertices) != 4 for w in poly)
    # golden: trial 0 of seed 0 (reach) and trial 3 (hit), as in every Table 2 run so far
    rect = make_trial(PlanConfig(), 0, 0)
    assert np.allclose(rect.world.positions, [[41.76802221952481, 30.246643001014487]])
    assert np.allclose(rect.target, [417.49333906557194, 142.2662033024958])
    hit = make_trial(PlanConfig(task="intercept"), 0, 3)
    assert np.allclose(hit.world.positions, [[145.1740191461571, 412.8710204726505],
                                             [160.84982709767252, 157.02172924432054]])
    assert np.allclose(hit.world.velocities, [[0, 0], [2.8116988967405137, -4.920438087588668]])
    with pytest.raises(ValueError, match="unknown family"):
        PlanConfig(family="hexagon")
