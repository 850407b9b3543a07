"""Lockstep planning and the bank task: a trial's result does not depend on the trials planned
beside it; rows that stop early change nothing of the others; the bank rule counts only what
follows the first wall contact, and the planner's imagined bounces match the simulator's."""

import numpy as np
import pytest

from cueball.distances import after_bounce, bounces, walls_of
from cueball.families import sample_world
from cueball.imagination import imagine
from cueball.models import DisplacementNet
from cueball.physics import simulate
from cueball.plan import (
    PlanConfig,
    imagine_pushes,
    imagine_trials,
    plan_document,
    run_plan,
)
from cueball.predictors import ConstantVelocity, ModelPredictor, Oracle
from cueball.tasks import Trial, execute, force_of, make_trial
from cueball.tasks import imagined_cost as _cost
from cueball.train import resolve
from cueball.world import Table, World


def _debug_model(seed: int = 0) -> ModelPredictor:
    import torch

    torch.manual_seed(seed)
    run = resolve("oc", "debug", "x")
    return ModelPredictor(DisplacementNet(run.model), run.window)


@pytest.mark.parametrize("task", ["reach", "intercept", "bank"])
@pytest.mark.parametrize("name", ["oracle", "cv"])
def test_a_trial_alone_and_in_lockstep_give_identical_results(task, name):
    """Exact predictors: planning 5 trials one by one, in one lockstep batch, or in blocks of 2
    gives the very same records (pushes, outcomes, frames imagined)."""
    pred = Oracle(1) if name == "oracle" else ConstantVelocity(1)
    cfg = PlanConfig(task=task, population=6, generations=3,
                     time_weight=8.0 if task == "intercept" else 2.0)
    alone = run_plan(name, cfg, 5, seed=4, predictor=pred, lockstep=1)
    together = run_plan(name, cfg, 5, seed=4, predictor=pred)
    blocks = run_plan(name, cfg, 5, seed=4, predictor=pred, lockstep=2)
    assert together["summary"]["lockstep"] == 5 and alone["summary"]["lockstep"] == 1
    assert alone["trials"] == together["trials"] == blocks["trials"]
    if task != "bank":  # (bank's rollouts seldom stop: a candidate yet to bounce may still)
        assert len({r["imagined_frames"] for r in together["trials"]}) > 1  # they stop apart


def test_a_learned_trial_in_lockstep_imagines_what_it_imagines_alone():
    """A network's rollouts of one trial's candidates, alone or stacked with other trials' (of
    other worlds), agree to float32 rounding; the planned pushes of a whole run stay close."""
    model = _debug_model()
    cfg = PlanConfig(task="intercept", population=5, generations=2, horizon=12)
    trials = [make_trial(cfg, 0, i) for i in range(3)]
    rng = np.random.default_rng(0)
    forces = [force_of(rng.uniform([-1, 0], [1, 1], (5, 2)), cfg) for _ in trials]
    together, _ = imagine_trials(model, cfg, trials, forces, early_stop=False)
    for trial, f, t in zip(trials, forces, together, strict=True):
        alone = imagine_pushes(model, cfg, trial, f, early_stop=False)
        assert alone.shape == t.shape and np.allclose(alone, t, atol=1e-3)


def test_rows_that_stop_early_change_nothing_of_the_others():
    """imagine(until=mask): the stopped worlds are NaN after their stop, the others equal the
    full rollout: exactly with CV and the Oracle, to float32 rounding of batch size with the
    network (its state narrowed by select)."""
    rng = np.random.default_rng(3)
    worlds = [sample_world("rect", n, rng) for n in (1, 2, 2, 1, 2)]
    for pred in (_debug_model(), ConstantVelocity(), Oracle()):
        full = imagine(pred, worlds, 12)
        stop_at = {1: 3, 3: 6}  # world -> the frame after which it is no longer needed

        def until(so_far, stop_at=stop_at):
            t = so_far.shape[1] - 1
            return np.array([i in stop_at and t >= stop_at[i] for i in range(len(worlds))])

        part = imagine(pred, worlds, 12, until=until)
        assert part.shape == full.shape
        same = np.allclose if pred.learned else np.array_equal
        for i in range(len(worlds)):
            if i in stop_at:
                k = stop_at[i] + 1
                assert same(part[i, :k], full[i, :k])
                assert np.isnan(part[i, k:]).all()
            else:
                assert same(part[i], full[i]), (pred.kind, i)


def test_bank_counts_only_what_follows_the_first_wall_contact():
    """A ball pushed straight up at 10 px/frame passes a target 100 px above it at frame 10,
    meets the top cushion, and comes back through the target. reach scores the first pass;
    bank only the second, so with a horizon that ends before the ball is back it misses; and a
    shot that meets no wall scores nothing at all."""
    w = World(Table.rectangle(1200, 600), [[100.0, 300.0]])
    r, m = w.radii[0], w.masses[0]
    trial = Trial(w, 0, np.array([100.0, 200.0]), None, w.positions[None], w)
    up = np.array([0.0, -10.0 * m])
    contact = (300.0 - r) / 10.0  # y = r at this time
    back = int(np.ceil(contact + (200.0 - r) / 10.0))  # back at the target's height
    long_, short = PlanConfig(task="bank", horizon=back + 2), PlanConfig(task="bank",
                                                                          horizon=back - 8)
    out = execute(long_, trial, up)
    assert out["wall_contact_frame"] == int(np.ceil(contact))
    assert out["hit_10"] and out["min_distance"] < 1e-6
    out = execute(short, trial, up)
    assert out["wall_contact_frame"] == int(np.ceil(contact)) and not out["hit_50"]
    assert np.isclose(out["min_distance"], 80.0)  # the end of the horizon, 8 frames short
    reach = execute(PlanConfig(task="reach", horizon=back - 8), trial, up)
    assert reach["hit_10"]  # the pass on the way up
    # Sideways along the middle of a long table: no wall within the horizon.
    side = Trial(w, 0, np.array([300.0, 300.0]), None, w.positions[None], w)
    along = np.array([10.0 * m, 0.0])
    assert execute(PlanConfig(task="reach", horizon=30), side, along)["hit_10"]
    none = execute(PlanConfig(task="bank", horizon=30), side, along)
    assert none["min_distance"] is None and none["wall_contact_frame"] is None
    assert not any(none[f"hit_{p}"] for p in (10, 25, 50))
    # The imagined cost (the Oracle's rollout) follows the same rule; none without a bounce.
    for cfg, f, trial_, expect in ((long_, up, trial, 0.0), (short, up, trial, 80.0),
                                   (PlanConfig(task="bank", horizon=30), along, side, np.nan)):
        traj = imagine_pushes(Oracle(1), cfg, trial_, f[None], early_stop=False)
        assert np.allclose(_cost(cfg, trial_, traj), expect, atol=1e-6, equal_nan=True)


def test_imagined_bounces_are_found_off_edges_and_corners_only():
    """bounces(): a reflection off an edge at a known frame, none for a straight path or one
    gliding along a wall, one off the reflex corner of an L table; not fooled by the nearer
    wall in a corner of the table."""
    rect = World(Table.rectangle(400, 300), [[200.0, 150.0]])
    walls = walls_of([rect], [1])
    r = np.array([rect.radii[0]])
    t = np.arange(11.0)
    straight = np.stack([200 + 5 * t, np.full_like(t, 150)], -1)[None]
    assert not bounces(straight, walls, r).any()
    # Into the top cushion (y = r) at 8 px/frame, reflected at time 5.5 between frames 5 and 6.
    y = np.abs((r[0] + 44.0) - 8 * t - r[0]) + r[0]
    path = np.stack([np.full_like(t, 200), y], -1)[None]
    assert bounces(path, walls, r)[0].nonzero()[0].tolist() == [5]
    assert after_bounce(path, walls, r)[0] == 6
    glide = np.stack([200 + 5 * t, np.full_like(t, r[0])], -1)[None]
    assert not bounces(glide, walls, r).any()
    # Near the top-left corner, nearer the left wall, bouncing off the top one.
    corner = np.stack([r[0] + 3 + 0.5 * t, y], -1)[None]
    assert bounces(corner, walls, r)[0].nonzero()[0].tolist() == [5]
    # Into the reflex corner of an L head-on (from inside the cone of its two edges' normals)
    # and straight back; found by the corner alone too (edges left out).
    ell = Table([[0, 0], [400, 0], [400, 200], [200, 200], [200, 400], [0, 400]])
    c, d = np.array([200.0, 200.0]), np.array([1.0, 1.0]) / np.sqrt(2)
    dist = np.abs(30.0 - 6 * t)  # in, touching at frame 5, out
    path = (c - d * (r[0] + dist[:, None]))[None]
    w = World(ell, path[:, 0])
    walls = walls_of([w], [1])
    assert bounces(path, walls, r)[0].nonzero()[0].tolist() == [5]
    corner_only = {**walls, "edge_mask": np.zeros_like(walls["edge_mask"])}
    assert bounces(path, corner_only, r)[0].nonzero()[0].tolist() == [5]
    assert not bounces(path[:, :5], corner_only, r).any()  # not before it turns


def test_the_oracles_imagined_bounce_is_the_simulators_contact():
    """On 200 random pushes (rect and polygon tables) the planner's imagined bounce, read off the
    Oracle's frames, counts from the simulator's first-contact frame or the one after (never
    before it: what it counts the truth counts too)."""
    rng = np.random.default_rng(11)
    checked = 0
    for family in ("rect", "polygon"):
        cfg = PlanConfig(task="bank", family=family)
        for i in range(100):
            trial = make_trial(cfg, 5, i)
            f = force_of(rng.uniform([-1, 0], [1, 1], (1, 2)), cfg)
            traj = imagine_pushes(Oracle(1), cfg, trial, f, early_stop=False)
            first = execute(cfg, trial, f[0])["wall_contact_frame"]
            walls = walls_of([trial.world], [1])
            seen = after_bounce(traj[:, :, 0], walls, trial.world.radii[:1],
                                 f / trial.world.masses[0])[0]
            if first is None:
                assert seen == traj.shape[1]
                continue
            checked += 1
            assert seen - first in (0, 1) or seen == traj.shape[1] and first >= cfg.horizon - 1
    assert checked > 150


def test_bank_trials_are_the_reach_trials_and_the_json_records_the_contact():
    for i in range(3):
        a, b = make_trial(PlanConfig(task="reach"), 0, i), make_trial(PlanConfig(task="bank"), 0, i)
        assert np.array_equal(a.world.positions, b.world.positions)
        assert np.array_equal(a.target, b.target)
    cfg = PlanConfig(task="bank")
    res = run_plan("oracle", cfg, 4, seed=0, predictor=Oracle(1))
    doc = plan_document("oracle", "oracle", cfg, 0, res)
    assert doc["task"] == "bank" and "wall_contact" in doc["summary"]
    for t in doc["trials"]:
        assert "wall_contact_frame" in t
        # re-checked with the simulator from the JSON alone
        w = World(Table(t["table"]), t["positions"], radii=t["radii"], masses=t["masses"],
                  velocities=t["velocities"], forces=[t["force"]])
        roll = simulate(w, doc["horizon"])
        ev = roll.events[(roll.events[:, 3] == -1)]
        assert t["wall_contact_frame"] == (int(ev[:, 1].min()) if len(ev) else None)
    assert res["summary"]["hit_50"] == 1.0  # the Oracle banks


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_bad_lockstep_is_refused(bad):
    with pytest.raises(ValueError, match="lockstep"):
        run_plan("cv", PlanConfig(population=4, generations=1), 1, seed=0,
                 predictor=ConstantVelocity(1), lockstep=bad)


@pytest.mark.parametrize("task", ["reach", "bank"])
def test_the_executed_push_is_the_best_one_imagined(task):
    """With the Oracle and the distance alone as the cost, the executed shot's true closest
    distance is the best imagined cost (to rounding): the planner executes the best push it
    saw, not the last generation's; every push lies in the force range."""
    cfg = PlanConfig(task=task, population=8, generations=6, time_weight=0.0)
    res = run_plan("oracle", cfg, 6, seed=3, predictor=Oracle(1))
    lo, hi = cfg.force_range
    for t in res["trials"]:
        assert lo - 1e-6 <= np.linalg.norm(t["force"]) <= hi + 1e-6
        if task == "reach":
            assert abs(t["min_distance"] - t["imagined_cost"]) < 1e-6, t
        else:  # bank: the truth counts from the contact, the planner from its bounce frame
            assert t["min_distance"] <= t["imagined_cost"] + 1e-6, t  # (the same or later)
    if task == "bank":
        assert sum(abs(t["min_distance"] - t["imagined_cost"]) < 1e-6
                   for t in res["trials"]) >= 4


def _same_trial(a: Trial, b: Trial) -> bool:
    same_world = a.world == b.world and a.start == b.start
    fields = all(a.world.table.vertices.tobytes() == b.world.table.vertices.tobytes()
                 and getattr(a.world, f).tobytes() == getattr(b.world, f).tobytes()
                 for f in ("positions", "radii", "masses", "velocities", "forces",
                           "ball_colors", "wall_color"))
    target = (a.target is None and b.target is None) or (
        a.target is not None and b.target is not None
        and a.target.tobytes() == b.target.tobytes())
    return (same_world and fields and target and a.ball == b.ball
            and a.target_ball == b.target_ball and np.array_equal(a.past, b.past))


@pytest.mark.parametrize(("task", "family", "balls"), [
    ("reach", "rect", None), ("bank", "rect-large", 1),  # the fast path
    ("reach", "polygon", None), ("reach", "rect", 2),
    ("intercept", "rect", None)])  # sample_trial's
def test_sample_trials_draws_what_sample_trial_draws(task, family, balls):
    from cueball.tasks import sample_trial, sample_trials

    cfg = PlanConfig(task=task, family=family)
    seeds = list(range(200))  # a few redraw the target (within 50 px of the ball)
    fast = sample_trials(cfg, [np.random.default_rng(s) for s in seeds], balls)
    rngs = [np.random.default_rng(s) for s in seeds]
    slow = [sample_trial(cfg, rng, balls) for rng in rngs]
    assert all(_same_trial(a, b) for a, b in zip(fast, slow, strict=True))
    # ... and leaves every generator where sample_trial leaves it (the next episode's draws).
    again = [np.random.default_rng(s) for s in seeds]
    sample_trials(cfg, again, balls)
    assert [g.random() for g in again] == [g.random() for g in rngs]


@pytest.mark.parametrize("task", ["reach", "bank", "intercept"])
def test_a_batch_of_shots_scores_each_as_it_scores_alone(task):
    from cueball.tasks import execute_all

    cfg = PlanConfig(task=task)
    trials = [make_trial(cfg, 5, i) for i in range(24)]
    rng = np.random.default_rng(0)
    forces = force_of(np.stack([rng.uniform(-1, 1, 24), rng.uniform(0, 1, 24)], -1), cfg)
    together = execute_all(cfg, trials, list(forces))
    for trial, force, got in zip(trials, forces, together, strict=True):
        alone = execute(cfg, trial, force)
        assert got.keys() == alone.keys()
        for k, v in alone.items():
            assert np.array_equal(got[k], v) if isinstance(v, np.ndarray) else got[k] == v, k
    if task == "bank":  # both kinds of shot occur: some meet a wall, some do not
        assert {o["min_distance"] is None for o in together} == {True, False}
    if task == "intercept":
        assert {o["collided"] for o in together} == {True, False}


@pytest.mark.parametrize("task", ["reach", "bank", "intercept"])
def test_the_planner_returns_the_best_push_of_every_generation(monkeypatch, task):
    """Every cost each search is told is recorded; the chosen push is the one of the lowest
    over all generations (not the last generation's best), and its reported cost is that cost.
    Some trial's best comes before its last generation, so keeping the last one fails here."""
    from cueball import plan as pl

    told: dict[int, list] = {}
    real = pl._Search.tell

    def recording(self, xs, costs):
        told.setdefault(id(self), []).append((np.array(xs), np.array(costs)))
        return real(self, xs, costs)

    monkeypatch.setattr(pl._Search, "tell", recording)
    pred = Oracle(1)  # (CV never bounces: every bank cost would tie)
    cfg = PlanConfig(task=task, population=6, generations=5).resolve(pred)
    trials = [make_trial(cfg, 3, i) for i in range(12)]
    out = pl.plan_shots(pred, cfg, trials, [(3, i) for i in range(12)])
    history = list(told.values())
    assert len(history) == len(trials) and all(len(h) == 5 for h in history)
    earlier = 0
    for (force, record), gens in zip(out, history, strict=True):
        costs = np.concatenate([c for _, c in gens])
        xs = np.concatenate([x for x, _ in gens])
        k = int(np.argmin(costs))
        assert record["imagined_cost"] == costs[k]
        np.testing.assert_array_equal(force, force_of(xs[k], cfg))
        earlier += k < 4 * 6 and costs[k] < gens[-1][1].min()
    assert earlier > 0  # the test can tell the best push from the last generation's


# -- the first guess and early stopping (issue 31) ----------------------------------------------
def test_reach_aims_straight_at_the_target_and_the_search_starts_there(monkeypatch):
    from cueball import plan as pl

    cfg = PlanConfig(task="reach", start="aim")
    trial = make_trial(cfg, 5, 0)
    d = cfg.spec.aim(trial, 5.0)
    to = trial.target - trial.world.positions[0]
    assert abs(d[0] * to[1] - d[1] * to[0]) < 1e-9 * np.linalg.norm(to) ** 2 and d @ to > 0
    seen = {}
    real = pl._Search.__init__

    def spy(self, cfg, seed, index, aim=None):
        real(self, cfg, seed, index, aim)
        seen["x0"], seen["sigma"] = self.es.mean.copy(), self.es.sigma

    monkeypatch.setattr(pl._Search, "__init__", spy)
    pl.plan_shots(Oracle(1), replace_generations(cfg, 1), [trial], [(5, 0)])
    assert np.isclose(seen["x0"][0], np.arctan2(to[1], to[0]) / np.pi)
    assert seen["sigma"] == cfg.aim_sigma


def replace_generations(cfg, n):
    import dataclasses

    return dataclasses.replace(cfg, generations=n, population=4)


def test_bank_aims_at_a_mirror_image_whose_bounce_passes_the_target():
    """Followed as a straight line that turns on the wall (moved in by the radius), the aim
    reaches the target: the mirror image's defining property."""
    from cueball.physics import pack

    cfg = PlanConfig(task="bank")
    checked = 0
    for i in range(20):
        trial = make_trial(cfg, 2, i)
        d = cfg.spec.aim(trial, 5.0)
        if d is None:
            continue
        g = pack([trial.world])
        p, r = trial.world.positions[0], trial.world.radii[0]
        hits = []
        for a, n in zip(g.edge_start[0], g.edge_normal[0], strict=True):
            across = d @ n
            if across < 0:
                s = (r - (p - a) @ n) / across
                hits.append((s, a, n))
        s, a, n = min(hits, key=lambda h: h[0] if h[0] > 0 else np.inf)
        q = p + s * d  # where the centre meets the (moved-in) wall
        out = d - 2 * (d @ n) * n  # the bounce
        to = trial.target - q
        assert abs(out[0] * to[1] - out[1] * to[0]) < 1e-6 * np.linalg.norm(to) * np.linalg.norm(
            out) and out @ to > 0, i
        checked += 1
    assert checked >= 15


def test_intercept_aims_where_the_balls_meet_and_pot_at_the_ghost_ball():
    cfg = PlanConfig(task="intercept")
    trial = make_trial(cfg, 0, 1)
    w, speed = trial.world, 6.0
    d = cfg.spec.aim(trial, speed)
    t = np.linalg.norm(d) / speed  # the pushed ball reaches the aim point at t ...
    assert np.allclose(w.positions[0] + d, w.positions[1] + w.velocities[1] * t)  # ... so does 1
    pot = PlanConfig(task="pot")
    trial = make_trial(pot, 0, 0)
    w = trial.world
    ghost = w.positions[0] + pot.spec.aim(trial, speed)
    assert np.isclose(np.linalg.norm(ghost - w.positions[1]), w.radii[0] + w.radii[1])
    line = trial.target - w.positions[1]  # the object ball leaves along ghost -> ball 1
    away = w.positions[1] - ghost
    assert abs(line[0] * away[1] - line[1] * away[0]) < 1e-6 * np.linalg.norm(line) ** 2


@pytest.mark.parametrize(("costs", "generations_run"), [
    (lambda g: 100.0, 3),  # no improvement after the first: patience 2 ends it at the third
    (lambda g: 100.0 - 10 * g, 8),  # improving every generation: the whole budget
])
def test_a_search_ends_when_its_best_stops_improving(monkeypatch, costs, generations_run):
    from cueball import plan as pl

    gens = {"n": 0}

    def fake_cost(cfg, trial, traj, w, forces=None):
        return np.full(len(traj), costs(gens["n"]))

    told = []
    real = pl._Search.tell
    monkeypatch.setattr(pl._Search, "tell", lambda self, x, c: (told.append(1), real(self, x, c),
                                                                gens.__setitem__("n", len(told))))
    monkeypatch.setattr(pl, "imagined_cost", fake_cost)
    cfg = PlanConfig(task="reach", population=4, generations=8, patience=2)
    pl.plan_shots(ConstantVelocity(1), cfg, [make_trial(cfg, 0, 0)], [(0, 0)])
    assert len(told) == generations_run
    gens["n"], told[:] = 0, []
    pl.plan_shots(ConstantVelocity(1), replace_patience(cfg), [make_trial(cfg, 0, 0)], [(0, 0)])
    assert len(told) == 8  # patience 0: never stops early


def replace_patience(cfg):
    import dataclasses

    return dataclasses.replace(cfg, patience=0)
