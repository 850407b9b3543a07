"""A ball at rest stays so until a course meets it (RelationConfig.rest): the frames it rests
against the simulator, the model's forecast with the rule against the one without, the
evaluation of pushed data untouched, and a model grown either way."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cueball.courses import (
    CONTACT_FRAMES,
    contact_frames,
    cushion_courses,
    impact,
    rest_frames,
)
from cueball.dataset import BilliardsData
from cueball.evaluate import evaluate
from cueball.generate import GenerateConfig, generate
from cueball.models import ADDED_RELATION, Group, RelationConfig, build
from cueball.outcomes import at_contact, chain_meets, walls_first
from cueball.physics import simulate
from cueball.predictors import ModelPredictor
from cueball.train import configure, init_from, resolve, save_checkpoint
from cueball.world import Table, World, mass_for_radius

W, H = 200.0, 100.0
TABLE = torch.tensor([[[0.0, 0.0], [W, 0.0], [W, H], [0.0, H]]])


def _rest(pos, vel, radii, forces=None, real=None, cushion=False) -> torch.Tensor:
    """rest_frames of one world on the W x H rectangle, as the interaction module computes it
    (with ``cushion``: the earlier of the straight course and the one through a cushion)."""
    p = torch.tensor(pos, dtype=torch.float32)[None, :, None]  # (1, N, 1, 2)
    u = torch.tensor(vel, dtype=torch.float32)[None, :, None]
    r = torch.tensor([radii], dtype=torch.float32)
    n = p.shape[1]
    d = p[:, None] - p[:, :, None]  # (1, N, N, 1, 2)
    du = u[:, None] - u[:, :, None]
    frames = contact_frames(d, du, (r[:, None, :, None, None] + r[:, :, None, None, None])
                            .expand(*d.shape[:-1], 1))
    if cushion:
        _, t = cushion_courses(p, u, r, TABLE, torch.ones((1, 4), dtype=torch.bool), 100.0, 10.0)
        frames = torch.minimum(frames, t)
    real = torch.ones(n, dtype=torch.bool) if real is None else torch.tensor(real)
    links = real[None, :, None] & real[None, None, :] & ~torch.eye(n, dtype=torch.bool)
    f = torch.zeros_like(u) if forces is None else torch.tensor(forces).float()[None, :, None]
    return rest_frames(frames, links, u, f)[0, :, 0]  # (N,)


def test_the_frames_a_ball_rests_by_hand():
    """Ball 1 rests at x 100; ball 0 comes from x 60 at 4 px/frame, radii 6 + 6: 28 px of gap,
    7 frames. The moving ball rests 0; a pushed ball at rest 0; a ball no course meets rests
    CONTACT_FRAMES; a padded ball's course counts for nothing."""
    pos, vel, radii = [(60.0, 50.0), (100.0, 50.0)], [(4.0, 0.0), (0.0, 0.0)], [6.0, 6.0]
    assert _rest(pos, vel, radii).tolist() == pytest.approx([0.0, 7.0])
    assert _rest(pos, vel, radii, forces=[(0.0, 0.0), (0.0, 3.0)]).tolist() == [0.0, 0.0]
    away = [(-4.0, 0.0), (0.0, 0.0)]
    assert _rest(pos, away, radii).tolist() == [0.0, CONTACT_FRAMES]
    three = [*pos, (100.0, 80.0)]
    assert _rest(three, [*vel, (0.0, -1.0)], [*radii, 6.0]).tolist() == pytest.approx(
        [0.0, 7.0, 0.0])  # ball 2 would meet ball 1 in 18 frames: ball 0 comes first
    assert _rest(three, [(-4.0, 0.0), (0.0, 0.0), (0.0, -1.0)], [*radii, 6.0],
                 real=[True, True, False]).tolist() == [0.0, CONTACT_FRAMES, 0.0]
    # two balls at rest: neither meets the other
    assert _rest(pos, [(0.0, 0.0), (0.0, 0.0)], radii).tolist() == [CONTACT_FRAMES] * 2


@pytest.mark.parametrize("case", ["straight", "through a cushion"])
def test_a_resting_ball_rests_in_the_simulator_as_long_as_it_says(case):
    """The simulated ball at rest (ball 1) does not move in any frame up to its rest frames,
    and moves in the frame of its contact: friction slows the striking ball, so the straight
    course's frames are a lower bound. Through a cushion: ball 0 bounces off the top wall
    first (its straight course misses ball 1)."""
    radii = [6.0, 9.0]
    pos, vel = {"straight": ([(60.0, 44.0), (120.0, 50.0)], [(4.0, 0.0), (0.0, 0.0)]),
                "through a cushion": ([(100.0, 60.0), (150.0, 30.0)], [(2.5, 5.0), (0.0, 0.0)]),
                }[case]
    cushion = case != "straight"
    rest = _rest(pos, vel, radii, cushion=cushion)[1].item()
    if cushion:
        assert _rest(pos, vel, radii)[1].item() == CONTACT_FRAMES
    world = World(Table.rectangle(W, H, clearance=1.0), np.array(pos), radii=np.array(radii),
                  velocities=np.array(vel))
    roll = simulate(world, 40)
    balls = roll.events[roll.events[:, 3] >= 0]
    f = int(balls[0, 1])  # the contact lies in frame (f - 1, f]
    assert 3 <= rest <= f
    moved = np.abs(roll.positions[0, :, 1] - roll.positions[0, 0, 1]).max(-1)  # (T + 1,)
    assert (moved[:int(rest) + 1] == 0).all()
    assert moved[f + 1] > 0.1


def _group(pos, disp, radii, steps=2) -> Group:
    """One world per row block of ``pos`` ``(B, N, 2)`` held still for ``steps`` steps."""
    b, n = len(pos), len(pos[0])
    p = torch.tensor(pos, dtype=torch.float32).reshape(b * n, 1, 2).repeat(1, steps, 1)
    u = torch.tensor(disp, dtype=torch.float32).reshape(b * n, 1, 2).repeat(1, steps, 1)
    return Group(torch.arange(b * n), b, n, p, u, torch.tensor(radii).float().reshape(-1),
                 torch.ones(b * n, dtype=torch.bool), TABLE.expand(b, -1, -1),
                 torch.ones((b, 4), dtype=torch.bool))


def _twins():
    """The debug ioc model without ``rest`` (its effect weights drawn, so that messages change
    the forecast) and the same weights with it, both in eval mode, and images for 6 balls."""
    run = configure(resolve("ioc", "debug", "x"), {"model": {"relation": {"rest": False}}})
    rest_run = configure(run, {"model": {"relation": {"rest": True}}})
    torch.manual_seed(0)
    net = build(run.model)
    with torch.no_grad():
        for p in net.interaction.effect.parameters():
            p.normal_(0, 0.2)
    held = build(rest_run.model)
    held.load_state_dict(net.state_dict())
    cfg = run.model
    g = torch.Generator().manual_seed(0)
    images = torch.rand((6, 2, cfg.in_channels, cfg.image_px, cfg.image_px), generator=g)
    return net.eval(), held.eval(), images


def test_a_model_with_rest_holds_the_resting_ball_and_nothing_else():
    """The same weights with and without ``rest``: the resting ball's forecast is zero up to
    its rest frames (2 and 4 here; the horizon is 5) and unchanged after; the other balls'
    are unchanged."""
    net, held, images = _twins()
    forces = torch.zeros((6, 2, 2))
    forces[2] = torch.tensor([3e4, 0.0])  # ball 2 of world 0 pushed: not at rest
    # world 0: ball 0 (x 60, 14 px/frame) meets ball 1 (x 100) in 2 frames (radii 6);
    # world 1: in 4 frames at 7 px/frame; each world's ball 2 sits far off
    pos = [[(60.0, 50.0), (100.0, 50.0), (180.0, 90.0)], [(60.0, 50.0), (100.0, 50.0),
                                                          (10.0, 90.0)]]
    disp = [[(14.0, 0.0), (0.0, 0.0), (0.0, 0.0)], [(7.0, 0.0), (0.0, 0.0), (0.0, 0.0)]]
    group = _group(pos, disp, [[6.0] * 3] * 2)
    with torch.no_grad():
        a, _ = net(images, forces, group=group)  # (6, 2, h, 2)
        b, _ = held(images, forces, group=group)
    h = a.shape[2]
    for row, frames in ((1, 2), (4, 4)):
        assert (b[row, :, :frames] == 0).all()
        assert torch.equal(b[row, :, frames:], a[row, :, frames:])
        assert a[row, :, :frames].abs().max() > 0  # the rule changed something
    # world 1's ball 2 is at rest, unpushed, and never met: held at every horizon
    assert (b[5] == 0).all() and h == b.shape[2]
    for row in (0, 2, 3):
        assert torch.equal(a[row], b[row])


def test_a_ball_pushed_from_rest_is_met_on_its_course_after_the_push():
    """A plan's first step: every ball still, the cue ball (0) pushed. The object ball (1)
    rests until the cue ball's course after the push (``u + F / m``) meets it, 2 frames at
    14 px/frame and 4 at 7 px/frame (28 px of gap), not for the whole forecast as on the
    courses before the push; ball 2, off every course, rests throughout."""
    net, held, images = _twins()
    m = float(mass_for_radius(1.0)) * 6.0**2
    forces = torch.zeros((6, 2, 2))
    forces[0] = torch.tensor([14.0 * m, 0.0])
    forces[3] = torch.tensor([7.0 * m, 0.0])
    pos = [[(60.0, 50.0), (100.0, 50.0), (180.0, 90.0)]] * 2
    group = _group(pos, [[(0.0, 0.0)] * 3] * 2, [[6.0] * 3] * 2)
    with torch.no_grad():
        a, _ = net(images, forces, group=group)
        b, _ = held(images, forces, group=group)
        _, _, rest = held.interaction(torch.zeros((6, 2, net.config.encoder)), forces, group)
    assert rest[:, -1].tolist() == pytest.approx([0.0, 2.0, CONTACT_FRAMES, 0.0, 4.0,
                                                  CONTACT_FRAMES], abs=1e-4)
    for row, frames in ((1, 2), (4, 4)):
        assert (b[row, :, :frames] == 0).all()
        assert torch.equal(b[row, :, frames:], a[row, :, frames:])
    for row in (0, 3):  # the pushed balls are left alone
        assert torch.equal(a[row], b[row])


def test_the_rule_leaves_evaluation_of_pushed_worlds_alone(tmp_path):
    """Every ball of the generated data is pushed at its first frame and none comes to rest
    before the sequence ends: a model's scores are the same with the rule and without."""
    generate(GenerateConfig(family="rect", balls=3, sequences=6, seed=11, min_frames=30,
                            max_frames=50), tmp_path / "3b", workers=1)
    data = BilliardsData(tmp_path / "3b")
    run = configure(resolve("ioc", "debug", "x"), {"model": {"relation": {"rest": False}}})
    torch.manual_seed(2)
    net = build(run.model)
    held = build(configure(run, {"model": {"relation": {"rest": True}}}).model)
    held.load_state_dict(net.state_dict())
    a = evaluate(ModelPredictor(net, run.window), data, fast=True)
    b = evaluate(ModelPredictor(held, run.window), data, fast=True)
    for g in ("overall", "near_collision"):
        assert a[g]["angle_deg"] == b[g]["angle_deg"]
        assert a[g]["magnitude_rel"] == b[g]["magnitude_rel"]


def test_rest_is_left_out_of_a_saved_config_and_grows_either_way(tmp_path):
    """``rest`` has no weights: a model with it starts from one without, and back; a config
    without it saves as every config saved before it did."""
    assert ADDED_RELATION["rest"] is False
    base = configure(resolve("ioc", "debug", "x"), {"model": {"relation": {"rest": False}}})
    rest = configure(base, {"model": {"relation": {"rest": True}}})
    assert "rest" not in base.model.to_dict()["relation"]
    assert rest.model.to_dict()["relation"]["rest"] is True
    for have, want in ((base, rest), (rest, base)):
        path = save_checkpoint(tmp_path / "have.safetensors", build(have.model), have, 0)
        init_from(build(want.model), str(path))
    with pytest.raises(ValueError, match="rest takes true or false"):
        configure(base, {"model": {"relation": {"rest": 1}}})
    with pytest.raises(ValueError, match="relation rest must be true or false"):
        RelationConfig(rest=1)


def test_a_steady_ball_follows_its_course_exactly_and_no_other():
    """``steady`` on the same weights: a ball moving on as in the step before, far from the
    others and the walls, is forecast at exactly its motion at every horizon; one whose step
    changed (a contact's share in it) is forecast as without the rule."""
    run = configure(resolve("ioc", "debug", "x"), {"model": {"relation": {"steady": False}}})
    torch.manual_seed(0)
    net = build(run.model).eval()
    sure = build(configure(run, {"model": {"relation": {"steady": True}}}).model).eval()
    sure.load_state_dict(net.state_dict())
    cfg = run.model
    images = torch.rand((3, 1, cfg.in_channels, cfg.image_px, cfg.image_px),
                        generator=torch.Generator().manual_seed(0))
    pos = torch.tensor([[[60.0, 50.0]], [[140.0, 30.0]], [[150.0, 75.0]]])  # (3, 1, 2)
    u = torch.tensor([[[0.5, 0.2]], [[-0.3, 0.1]], [[0.2, -0.1]]])
    before = u.clone()
    before[1] += torch.tensor([0.4, 0.0])  # ball 1's step changed
    group = Group(torch.arange(3), 1, 3, pos, u, torch.full((3,), 6.0),
                  torch.ones(3, dtype=torch.bool), TABLE, torch.ones((1, 4), dtype=torch.bool),
                  before)
    forces = torch.zeros((3, 1, 2))
    with torch.no_grad():
        a, _ = net(images, forces, group=group)  # (3, 1, h, 2)
        b, _ = sure(images, forces, group=group)
    for row in (0, 2):
        torch.testing.assert_close(b[row, 0], u[row].expand_as(b[row, 0]), atol=1e-5, rtol=0)
        assert (a[row, 0] - u[row]).abs().max() > 1e-3  # without the rule it is learned
    torch.testing.assert_close(a[1], b[1])
    # Without the steps before (an older caller), no ball is steady: as without the rule.
    old = Group(*[getattr(group, f) for f in ("index", "n_worlds", "n_balls", "centers",
                                                "displacements", "radii", "real", "tables",
                                                "table_mask")])
    with torch.no_grad():
        torch.testing.assert_close(sure(images, forces, group=old)[0], a)


def _rule_twins(sets: dict, name: str):
    """The debug IOC with ``sets`` and ``name`` off, its outcome head's learned terms made
    non-zero, and the same weights with ``name`` on: (run, without, with)."""
    run = configure(resolve("ioc", "debug", "x"),
                    {"model": {"relation": {**sets, name: False}}})
    torch.manual_seed(0)
    net = build(run.model).eval()
    with torch.no_grad():
        for p in net.interaction.outcome.out.parameters():
            p.normal_(0.0, 0.5, generator=torch.Generator().manual_seed(1))
    sure = build(configure(run, {"model": {"relation": {name: True}}}).model).eval()
    sure.load_state_dict(net.state_dict())
    return run, net, sure


def _forecasts(run, nets, pos, u, before) -> list[np.ndarray]:
    """Each of ``nets``' forecasts ``(3, h, 2)`` for the 3 balls of one world on the W x H
    table at centres ``pos``, displacements ``u`` and ``before`` ``(3, 2)`` (random glimpses,
    no push)."""
    cfg = run.model

    def rows(x):
        return torch.tensor(np.asarray(x), dtype=torch.float32)[:, None]  # (3, 1, 2)

    group = Group(torch.arange(3), 1, 3, rows(pos), rows(u), torch.full((3,), 6.0),
                  torch.ones(3, dtype=torch.bool), TABLE, torch.ones((1, 4), dtype=torch.bool),
                  rows(before))
    images = torch.rand((3, 1, cfg.in_channels, cfg.image_px, cfg.image_px),
                        generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        return [net(images, torch.zeros((3, 1, 2)), group=group)[0][:, 0].numpy()
                for net in nets]


def test_exact_courses_are_the_simulators_and_carry_no_learned_term():
    """``exact`` on the same weights, its head's learned terms made non-zero: balls 0 and 1,
    steady, meet 2.48 frames on (off-centre); ball 2, 10 px from ball 0 (heard) but on no
    course, has just changed its step. The two are forecast at the simulator's displacements at
    every horizon, before and after the contact; ball 2 as without the rule; without it the two
    are not exact."""
    run, net, sure = _rule_twins({}, "exact")
    assert run.model.relation.steady
    pos = np.array([[60.0, 50.0], [80.0, 54.0], [62.0, 72.0]])
    vel = np.array([[4.0, 0.0], [0.5, 0.0], [-0.2, 0.3]])
    world = World(Table.rectangle(W, H, clearance=1.0), pos, radii=np.full(3, 6.0),
                  velocities=vel)
    roll = simulate(world, run.model.horizon)
    assert [tuple(e[2:]) for e in roll.events] == [(0, 1)]  # the one contact, in frame 3
    true = np.diff(roll.positions[0], axis=0).transpose(1, 0, 2)  # (3, h, 2)
    before = vel.copy()
    before[2] += [0.3, 0.0]  # ball 2's step changed
    a, b = _forecasts(run, (net, sure), pos, vel, before)
    np.testing.assert_allclose(b[:2], true[:2], atol=1e-4)
    assert np.abs(a[:2] - true[:2]).max() > 1e-2
    np.testing.assert_allclose(a[2], b[2], atol=1e-6)


@pytest.mark.parametrize("t", [3, 4])
def test_recovered_balls_are_forecast_exactly_after_an_event(t):
    """``recover`` on the same weights (with ``exact``, the head's learned terms non-zero):
    balls 0 and 1 meet in frame 3, ball 2 bounces off a wall in frame 7. Forecast at frame 3
    (the contact's chord is the last displacement) and 4 (it is the step before), every ball
    is at the simulator's displacements at every horizon; without ``recover`` the two that
    met are not (their last step spans the contact)."""
    run, net, sure = _rule_twins({"exact": True}, "recover")
    world = World(Table.rectangle(W, H, clearance=1.0),
                  np.array([[60.0, 50.0], [80.0, 54.0], [150.0, 20.0]]), radii=np.full(3, 6.0),
                  velocities=np.array([[4.0, 0.0], [0.5, 0.0], [3.3, -2.1]]))
    roll = simulate(world, t + run.model.horizon)
    assert roll.events[:, 1:].tolist() == [[3, 0, 1], [7, 2, -1]]
    p = roll.positions[0]
    u = np.diff(p, axis=0, prepend=p[:1])  # u[t] = p[t] - p[t - 1]
    a, b = _forecasts(run, (net, sure), p[t], u[t], u[t - 1])
    true = u[t + 1: t + 1 + run.model.horizon].transpose(1, 0, 2)  # (3, h, 2)
    np.testing.assert_allclose(b, true, atol=1e-4)
    assert np.abs(a[:2] - true[:2]).max() > 1e-2


def test_an_exact_outcome_stops_where_it_meets_a_third_ball():
    """``exact`` and a chain: ball 0 strikes ball 1 in frame 2, which strikes ball 2 in frame 5
    (``chain_meets`` puts that second contact in the simulator's frame). Up to it every ball is
    forecast at the simulator's displacements; after it the rule claims nothing: balls 1 and 2
    are forecast as without ``exact``."""
    run, net, sure = _rule_twins({}, "exact")
    pos = np.array([[60.0, 50.0], [76.0, 50.0], [100.0, 50.5]])
    vel = np.array([[4.0, 0.0], [0.5, 0.0], [0.0, 0.3]])
    world = World(Table.rectangle(W, H, clearance=1.0), pos, radii=np.full(3, 6.0),
                  velocities=vel)
    h = run.model.horizon
    roll = simulate(world, h)
    assert roll.events[:, 1:].tolist() == [[2, 0, 1], [5, 1, 2]]
    true = np.diff(roll.positions[0], axis=0).transpose(1, 0, 2)  # (3, h, 2)
    p, u = (torch.tensor(x, dtype=torch.float32)[None, :, None] for x in (pos, vel))
    r = torch.full((1, 3), 6.0)
    d, du = p[:, None] - p[:, :, None], u[:, None] - u[:, :, None]
    frames = contact_frames(d, du, torch.full((*d.shape[:-1], 1), 12.0))
    change = impact(d, du, frames, r[:, None, :, None, None], r[:, :, None, None, None], 1.0)
    mask = torch.ones((1, 4), dtype=torch.bool)
    _, after, normal, until = walls_first(p, u, r, TABLE, mask, frames, change[..., 2:])
    at, t, _ = at_contact(p, u, frames)
    meets = chain_meets(p, u, r, at, t, change[..., 2:], after, normal, until,
                        ~torch.eye(3, dtype=torch.bool)[None])
    second = float(meets[0, 1, 0, 2, 0, 0])  # ball 1, struck by 0, meets ball 2
    assert 4 < second <= 5 and float(meets[0, 0, 1].min()) >= CONTACT_FRAMES
    a, b = _forecasts(run, (net, sure), pos, vel, vel)
    np.testing.assert_allclose(b[:, :4], true[:, :4], atol=1e-4)  # frames 1 .. 4
    np.testing.assert_allclose(b[1:, 4:], a[1:, 4:], atol=1e-6)  # frame 5 on: as without
    assert np.abs(a[:, :4] - true[:, :4]).max() > 1e-2


def test_a_trusting_model_without_the_tables_is_refused_plainly():
    """A trusting IOC (``recover`` and the walls after a contact read the table) given rows
    without their worlds' tables raises a clear error, not one from deep inside."""
    run, net, _ = _rule_twins({}, "exact")
    cfg = run.model
    rows = torch.zeros((3, 1, 2))
    group = Group(torch.arange(3), 1, 3, rows, rows, torch.full((3,), 6.0),
                  torch.ones(3, dtype=torch.bool), before=rows)
    images = torch.zeros((3, 1, cfg.in_channels, cfg.image_px, cfg.image_px))
    with pytest.raises(ValueError, match="needs the worlds' tables"):
        net(images, torch.zeros((3, 1, 2)), group=group)
