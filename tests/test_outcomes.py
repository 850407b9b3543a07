"""What a contact does to the forecast (cueball.outcomes): the course's velocity change against
the simulator, the per-horizon step against the protocol's frames, and a model grown with it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cueball.courses import contact_frames, cushion_courses, reflect
from cueball.models import Group, RelationConfig, build
from cueball.outcomes import (
    STEADY_PX,
    TRUST_AFTER,
    TRUST_BEFORE,
    TRUST_OWN,
    Outcome,
    at_contact,
    contact_outcome,
    first_contacts,
    own_course,
    recovered,
    steady,
    walls_first,
)
from cueball.physics import simulate
from cueball.train import configure, init_from, resolve, save_checkpoint
from cueball.world import Table, World

W, H = 200.0, 100.0
TABLE = torch.tensor([[[0.0, 0.0], [W, 0.0], [W, H], [0.0, H]]])


def _outcome(pos, vel, radii, motion=False):
    """contact_outcome of every ordered pair of one world on the W x H rectangle, as the
    interaction module computes it (with ``motion``: from the receiving ball's motion)."""
    p = torch.tensor(pos, dtype=torch.float32)[None, :, None]  # (1, N, 1, 2)
    u = torch.tensor(vel, dtype=torch.float32)[None, :, None]
    r = torch.tensor([radii], dtype=torch.float32)
    d = p[:, None] - p[:, :, None]  # (1, N, N, 1, 2)
    du = u[:, None] - u[:, :, None]
    r_other, r_self = r[:, None, :, None, None], r[:, :, None, None, None]
    frames = contact_frames(d, du, (r_other + r_self).expand(*d.shape[:-1], 1))
    table = torch.tensor([[[0.0, 0.0], [W, 0.0], [W, H], [0.0, H]]])
    via, t = cushion_courses(p, u, r, table, torch.ones((1, 4), dtype=torch.bool), 100.0, 10.0)
    return contact_outcome(d, du, frames, r_other, r_self, via, t, 100.0, 10.0,
                           u[:, :, None].expand_as(du) if motion else None)


@pytest.mark.parametrize("case", ["straight", "the other bounces", "this one bounces"])
def test_a_course_outcome_is_the_simulated_velocity_change(case):
    """Ball 0 receives. Straight: ball 1 strikes it off-centre. The other bounces: ball 1 goes
    up, bounces off the top wall and strikes ball 0 at rest. This one bounces: ball 0 does
    that and strikes ball 1 at rest. The simulator's velocity change of ball 0 across the
    contact, and the contact's frame, are what the course says; the radii differ, so the
    masses do."""
    radii = [6.0, 9.0]
    pos, vel = {
        "straight": ([(120.0, 50.0), (60.0, 44.0)], [(0.0, 0.0), (4.0, 0.0)]),
        "the other bounces": ([(150.0, 30.0), (100.0, 60.0)], [(0.0, 0.0), (2.5, 5.0)]),
        "this one bounces": ([(100.0, 60.0), (150.0, 30.0)], [(2.5, 5.0), (0.0, 0.0)]),
    }[case]
    world = World(Table.rectangle(W, H, clearance=1.0), np.array(pos), radii=np.array(radii),
                  velocities=np.array(vel))
    roll = simulate(world, 40)
    balls = roll.events[roll.events[:, 3] >= 0]
    f = int(balls[0, 1])  # the first ball-ball contact lies in frame (f - 1, f]
    walls = roll.events[(roll.events[:, 3] < 0) & (roll.events[:, 2] == 0)]
    assert case != "this one bounces" or (len(walls) and walls[0, 1] < f - 1)
    v = roll.velocities[0, :, 0]
    want = v[f] - v[f - 1]  # ball 0's change across the contact (nothing else in that frame)
    assert np.abs(want).max() > 0.5
    frames, change = _outcome(pos, vel, radii)
    assert f - 1 < frames[0, 0, 1, 0, 0].item() <= f
    np.testing.assert_allclose(change[0, 0, 1, 0].numpy(), want, atol=1e-4)
    # from ball 0's motion now: its bounce too, where it bounces first
    _, total = _outcome(pos, vel, radii, motion=True)
    np.testing.assert_allclose(total[0, 0, 1, 0].numpy(), v[f] - v[0], atol=1e-4)


def test_balls_not_on_course_have_no_outcome():
    frames, change = _outcome([(50.0, 50.0), (150.0, 50.0)], [(0.0, 1.0), (0.0, -1.0)],
                              [6.0, 6.0])
    off = ~torch.eye(2, dtype=torch.bool)  # the pairs (a ball and itself overlap)
    assert (frames[0][off] == 40).all() and (change[0][off] == 0).all()


def test_the_step_falls_on_the_protocols_frames():
    """With weights that pass through the share of frame t+k after the contact, the correction
    for t+k is that share of the velocity change, times the locality weight, summed over the
    other balls: a contact 7.5 frames ahead changes t+8 by half, t+9 on fully."""
    head = Outcome(hidden=4, horizon=12, velocity_scale=10.0)
    with torch.no_grad():
        for lin in (head.pair, head.step, head.out):
            for p in lin.parameters():
                p.zero_()
        head.step.weight[0, 0] = 1.0  # unit 0 = clamp(k - frames, 0, 1)
        head.out.weight[0, 0] = 1.0  # a = unit 0, b = 0
    m = torch.randn(1, 2, 2, 1, 4)
    frames = torch.tensor([40.0, 7.5, 7.5, 40.0]).view(1, 2, 2, 1, 1)
    change = torch.tensor([[0.0, 0.0], [2.0, -1.0], [-3.0, 0.5], [0.0, 0.0]]).view(1, 2, 2, 1, 2)
    w = torch.tensor([0.0, 0.8, 0.5, 0.0]).view(1, 2, 2, 1, 1)
    out = head(m, frames, change, w).detach()  # (1, 2, 1, 12, 2)
    share = np.clip(np.arange(1, 13) - 7.5, 0, 1)
    np.testing.assert_allclose(out[0, 0, 0].numpy(), 0.8 * share[:, None] * [2.0, -1.0],
                               atol=1e-6)
    np.testing.assert_allclose(out[0, 1, 0].numpy(), 0.5 * share[:, None] * [-3.0, 0.5],
                               atol=1e-6)


def test_an_ioc_model_grown_with_the_outcome_predicts_what_it_did(tmp_path):
    """A cushion model's checkpoint starts one with the outcome module: the same forecasts
    (the module starts at zero), and the outcome's model is not taken back."""
    run = configure(resolve("ioc", "debug", "x"), {"model": {"relation": {"outcome": False}}})
    net = build(run.model)
    with torch.no_grad():
        for p in net.interaction.effect.parameters():
            p.normal_(0, 0.2)
    path = save_checkpoint(tmp_path / "ioc.safetensors", net, run, 0)
    rel = run.model.relation
    grown_run = configure(run, {"model": {"relation": {
        "cushion": rel.cushion, "reach_frames": rel.reach_frames, "outcome": True}}})
    assert grown_run.model.relation == RelationConfig(**{**rel.__dict__, "outcome": True})
    grown = build(grown_run.model)
    init_from(grown, str(path))
    cfg = run.model
    g = torch.Generator().manual_seed(0)
    images = torch.rand((6, 2, cfg.in_channels, cfg.image_px, cfg.image_px), generator=g)
    forces = torch.zeros((6, 2, 2))
    pos = torch.tensor([[60.0, 50.0], [100.0, 52.0], [300.0, 200.0]] * 2)[:, None].repeat(1, 2, 1)
    disp = torch.tensor([[3.0, 0.0], [0.0, 0.0], [0.0, -2.0]] * 2)[:, None].repeat(1, 2, 1)
    table = torch.tensor([[[0.0, 0.0], [600.0, 0.0], [600.0, 400.0], [0.0, 400.0]]] * 2)
    group = Group(torch.arange(6), 2, 3, pos, disp, torch.full((6,), 12.0),
                  torch.ones(6, dtype=torch.bool), table, torch.ones((2, 4), dtype=torch.bool))
    net.eval(), grown.eval()
    with torch.no_grad():
        before, _ = net(images, forces, group=group)
        after, _ = grown(images, forces, group=group)
    assert torch.equal(before, after)
    with torch.no_grad():  # ... until the module learns: then pairs on course change them
        grown.interaction.outcome.out.weight.normal_(0, 0.5, generator=g)
        moved, _ = grown(images, forces, group=group)
    assert (moved - before).abs().amax() > 1e-3
    far = torch.tensor([0, 1, 3, 4])  # balls 0 and 1 meet; ball 2 is far from both
    assert torch.equal(moved[~torch.isin(torch.arange(6), far)],
                       before[~torch.isin(torch.arange(6), far)])
    saved = save_checkpoint(tmp_path / "grown.safetensors", grown, grown_run, 0)
    with pytest.raises(ValueError, match="does not match"):
        init_from(build(run.model), str(saved))


def test_a_trusting_head_pulls_the_forecast_toward_the_courses_outcome():
    """With ``trust`` and the learned gate at zero, ball i's forecast for t+k moves by
    ``s_k (now_i + share_k du_ij - forecast_ik)``, ``s_k`` the sigmoid of the starting logits
    blended by ``share_k``,
    averaged over the pairs that pull where their gates sum past 1; the others (not ``first``)
    do not pull. A gate opened fully gives the course's outcome, bounced in the wall the
    ball meets after the contact, until it meets the next."""
    head = Outcome(hidden=4, horizon=12, velocity_scale=10.0, trust=True)
    g = torch.Generator().manual_seed(0)
    m = torch.randn((1, 3, 3, 1, 4), generator=g)
    frames = torch.full((1, 3, 3, 1, 1), 40.0)
    change = torch.zeros((1, 3, 3, 1, 2))
    w = torch.zeros((1, 3, 3, 1, 1))
    # ball 0 meets ball 1 in 7.5 frames and ball 2 in 3 frames; ball 1 is also near ball 2 but
    # not on course; ball 2 meets ball 0 (the same contact) but lies outside its locality
    for (i, j), (f, du, wij) in {(0, 1): (7.5, (2.0, -1.0), 0.6), (0, 2): (3.0, (0.5, 1.0), 0.9),
                                 (1, 2): (40.0, (0.0, 0.0), 0.4),
                                 (2, 0): (3.0, (1.0, 1.0), 0.0)}.items():
        frames[0, i, j, 0, 0], w[0, i, j, 0, 0] = f, wij
        change[0, i, j, 0] = torch.tensor(du)
    now = torch.randn((1, 3, 1, 2), generator=g)
    forecast = torch.randn((1, 3, 1, 12, 2), generator=g)
    first = torch.zeros((1, 3, 3, 1, 1), dtype=torch.bool)
    first[0, 0, 1], first[0, 0, 2] = True, True  # (both pull here, to test the average)
    after = torch.full((1, 3, 3, 1, 1), torch.inf)
    normal = torch.zeros((1, 3, 3, 1, 2))
    walls = {"after": after, "normal": normal, "until": after.clone()}
    out = head(m, frames, change, w, first, **walls, forecast=forecast, now=now).detach()
    # (1, 3, 1, 12, 2)
    k = np.arange(1, 13)
    def gate(f):
        share = np.clip(k - f, 0, 1)
        return 1 / (1 + np.exp(-(TRUST_AFTER * share + TRUST_BEFORE * (1 - share))))

    pulls, gates = [], []
    for f, du in ((7.5, (2.0, -1.0)), (3.0, (0.5, 1.0))):
        s = gate(f)
        goal = now[0, 0, 0].numpy() + np.clip(k - f, 0, 1)[:, None] * np.array(du)
        pulls.append(s[:, None] * (goal - forecast[0, 0, 0].numpy()))
        gates.append(s)
    want = sum(pulls) / np.maximum(1, sum(gates))[:, None]
    np.testing.assert_allclose(out[0, 0, 0].numpy(), want, atol=1e-5)
    assert (out[0, 1:] == 0).all()
    with torch.no_grad():  # the gate wide open: the forecast becomes the course's outcome
        head.out.bias[0] = 50.0
    # ... bouncing off a wall of normal (-0.6, 0.8) 3 frames after the contact, up to the
    # next wall 4 frames after it
    walls["after"][0, 0, 1], walls["until"][0, 0, 1] = 3.0, 4.0
    walls["normal"][0, 0, 1] = torch.tensor([-0.6, 0.8])
    out = head(m[:, :2, :2], frames[:, :2, :2], change[:, :2, :2], w[:, :2, :2],
               first[:, :2, :2], **{key: x[:, :2, :2] for key, x in walls.items()},
               forecast=forecast[:, :2], now=now[:, :2]).detach()
    v = now[0, 0, 0].numpy() + np.array([2.0, -1.0])
    bounced = reflect(torch.tensor(v), torch.tensor([-0.6, 0.8])).numpy()
    rel = k - 7.5
    goal = (v - (1 - np.clip(rel, 0, 1))[:, None] * np.array([2.0, -1.0])
            + np.clip(rel - 3, 0, 1)[:, None] * (bounced - v))
    until = rel <= 4  # t+1 .. t+11, the last half past the wall
    np.testing.assert_allclose((forecast[0, 0, 0] + out[0, 0, 0]).numpy()[until], goal[until],
                               atol=1e-5)
    np.testing.assert_allclose(out[0, 0, 0].numpy()[~until], 0, atol=1e-6)


def test_trust_is_an_outcome_heads_and_grows_only_from_none(tmp_path):
    """``trust`` is off without ``outcome`` (so ``"outcome": false`` over a trusting preset
    turns both off); a saved config leaves it out when off (older checkpoints read as
    before); a trusting head starts from a model without a head, not from a plain head (its
    weights mean another thing), and not the other way."""
    assert RelationConfig(trust=True).trust is False
    with pytest.raises(ValueError, match="trust must be true or false"):
        RelationConfig(outcome=True, trust="yes")
    base = configure(resolve("ioc", "debug", "x"), {"model": {"relation": {"outcome": False}}})
    plain = configure(base, {"model": {"relation": {"outcome": True}}})
    trusting = configure(base, {"model": {"relation": {"outcome": True, "trust": True}}})
    assert "trust" not in plain.model.to_dict()["relation"]
    assert trusting.model.to_dict()["relation"]["trust"] is True
    assert build(trusting.model).interaction.outcome.trust
    _check_growth(tmp_path, ((base, trusting, True), (plain, trusting, False),
                             (trusting, plain, False)))


def _check_growth(tmp_path, cases) -> None:
    """Each (have, want, ok): a model of ``want`` starts from a checkpoint of ``have`` (or
    refuses to, where not ``ok``)."""
    for i, (have, want, ok) in enumerate(cases):
        path = save_checkpoint(tmp_path / f"{i}.safetensors", build(have.model), have, 0)
        if ok:
            init_from(build(want.model), str(path))
        else:
            with pytest.raises(ValueError, match="does not match"):
                init_from(build(want.model), str(path))


def test_only_first_contacts_pull_and_walls_come_after_the_contact():
    """Ball 1 (x 60, 4 px/frame) strikes ball 0 at rest (x 100) in 7 frames on a 200 x 100
    table; ball 0 then goes on at 4 px/frame and meets its line (x 194) 23.5 frames later,
    and the left one 47 after that; ball 1 alone would meet its line in 33.5. A third ball
    that ball 0 meets sooner, or a wall that one of the pair meets before the contact, makes
    the pair not the first."""
    p = torch.tensor([[100.0, 50.0], [60.0, 50.0], [100.0, 20.0]])[None, :, None]  # (1,3,1,2)
    u = torch.tensor([[0.0, 0.0], [4.0, 0.0], [0.0, 0.0]])[None, :, None]
    r = torch.full((1, 3), 6.0)
    d = p[:, None] - p[:, :, None]
    du = u[:, None] - u[:, :, None]
    reach = torch.full((*d.shape[:-1], 1), 12.0)
    frames = contact_frames(d, du, reach)
    _, change = contact_outcome(d, du, frames, r[:, None, :, None, None],
                                r[:, :, None, None, None], motion=u[:, :, None].expand_as(du))
    table = torch.tensor([[[0.0, 0.0], [W, 0.0], [W, H], [0.0, H]]])
    walls, after, normal, until = walls_first(p, u, r, table, torch.ones((1, 4), dtype=torch.bool),
                                              frames, change)
    assert frames[0, 0, 1, 0, 0].item() == pytest.approx(7.0)
    assert after[0, 0, 1, 0, 0].item() == pytest.approx(23.5)
    assert normal[0, 0, 1, 0].tolist() == [-1.0, 0.0]  # the right wall; then the left, 188 px on
    assert until[0, 0, 1, 0, 0].item() == pytest.approx(23.5 + 188 / 4)
    assert walls[0, 0, 1, 0, 0].item() == pytest.approx(33.5)
    pairs = ~torch.eye(3, dtype=torch.bool)[None, :, :, None, None]  # (a ball is not heard)
    heard = (frames < 40) & pairs
    first = first_contacts(frames, walls, heard)
    assert first[0, 0, 1, 0, 0] and first[0, 1, 0, 0, 0] and not first[0, 0, 2, 0, 0]
    sooner = frames.clone()
    sooner[0, 0, 2], sooner[0, 2, 0] = 3.0, 3.0  # ball 0 meets ball 2 first
    assert not first_contacts(sooner, walls, (sooner < 40) & pairs)[0, 0, 1, 0, 0]
    assert not first_contacts(frames, torch.full_like(walls, 5.0), heard)[0, 0, 1, 0, 0]


@pytest.mark.parametrize("case", ["the other bounces", "this one bounces"])
def test_the_walls_after_a_contact_are_timed_from_the_contact_of_the_course_met(case):
    """Through a cushion, ball 0 meets ball 1 and then two walls. The other bounces: ball 1
    bounces off the top wall and strikes ball 0, moving (its straight course never meets ball
    1). This one bounces: ball 0 bounces off the top wall and strikes ball 1 at rest. The
    contact and both walls lie in the simulator's frames, timed from where ball 0 is at the
    course's contact; its motion after the first wall is the course's outcome bounced in that
    wall's normal; the pair meets first (the course's bounce is not a wall before it)."""
    radii = [6.0, 9.0]
    pos, vel = {"the other bounces": ([(150.0, 30.0), (100.0, 60.0)], [(-1.0, 0.5), (2.5, 5.0)]),
                "this one bounces": ([(100.0, 60.0), (150.0, 30.0)], [(2.5, 5.0), (0.0, 0.0)]),
                }[case]
    world = World(Table.rectangle(W, H, clearance=1.0), np.array(pos), radii=np.array(radii),
                  velocities=np.array(vel))
    roll = simulate(world, 120)
    ev = roll.events[roll.events[:, 2] == 0]  # ball 0's (world, frame, 0, other)
    c = int(np.flatnonzero(ev[:, 3] == 1)[0])
    assert (ev[c + 1:c + 3, 3] == -1).all()  # the contact, then two walls
    hit, second = ev[c + 1, 1], ev[c + 2, 1]
    p = torch.tensor(pos)[None, :, None]  # (1, 2, 1, 2)
    u = torch.tensor(vel)[None, :, None]
    r = torch.tensor([radii])
    d, du = p[:, None] - p[:, :, None], u[:, None] - u[:, :, None]
    r_other, r_self = r[:, None, :, None, None], r[:, :, None, None, None]
    frames = contact_frames(d, du, (r_other + r_self).expand(*d.shape[:-1], 1))
    table = torch.tensor([[[0.0, 0.0], [W, 0.0], [W, H], [0.0, H]]])
    mask = torch.ones((1, 4), dtype=torch.bool)
    via, t = cushion_courses(p, u, r, table, mask, 100.0, 10.0)
    met, change = contact_outcome(d, du, frames, r_other, r_self, via, t, 100.0, 10.0,
                                  u[:, :, None].expand_as(du))
    walls, after, normal, until = walls_first(p, u, r, table, mask, frames, change, via, t,
                                              100.0, 10.0)
    contact = met[0, 0, 1, 0, 0].item()
    assert frames[0, 0, 1, 0, 0].item() == 40 and ev[c, 1] - 1 < contact <= ev[c, 1]
    assert hit - 1 < contact + after[0, 0, 1, 0, 0].item() <= hit
    assert second - 1 < contact + until[0, 0, 1, 0, 0].item() <= second
    v = u[0, 0, 0] + change[0, 0, 1, 0]
    np.testing.assert_allclose(reflect(v, normal[0, 0, 1, 0]).numpy(),
                               roll.velocities[0, hit + 1, 0], atol=1e-4)
    heard = (met < 40) & ~torch.eye(2, dtype=torch.bool)[None, :, :, None, None]
    assert walls[0, 0, 1, 0, 0].item() > contact and first_contacts(met, walls, heard)[0, 0, 1]
    # the receiving balls' centres handed in (as the exact head does) give the same bits
    at = at_contact(p, u, frames, via, t, 100.0, 10.0)[0]
    handed = walls_first(p, u, r, table, mask, frames, change, via, t, 100.0, 10.0, at=at)
    for a, b in zip(handed, (walls, after, normal, until), strict=True):
        assert torch.equal(a, b)
    # and the centre handed in is the one used: another centre moves the walls after contact
    moved = walls_first(p, u, r, table, mask, frames, change, via, t, 100.0, 10.0, at=at + 5.0)
    assert not torch.equal(moved[1], after)


def test_a_balls_own_course_is_its_push_and_its_walls():
    """A ball pushed on a 200 x 100 table: its own course's motion is the simulator's first
    step (``F / m``, the contract's mass), and its next two walls lie in the simulator's
    frames, the motion past the first mirrored in that wall's normal."""
    world = World(Table.rectangle(W, H, clearance=1.0), np.array([[80.0, 40.0]]),
                  radii=np.array([7.0]), forces=np.array([[5000.0, 600.0]]))
    roll = simulate(world, 120)
    walls = roll.events[:, 1]
    assert len(walls) >= 2 and (roll.events[:, 3] == -1).all()
    p = torch.tensor([[[[80.0, 40.0]]]])  # (1, 1, 1, 2)
    table = torch.tensor([[[0.0, 0.0], [W, 0.0], [W, H], [0.0, H]]])
    v, after, normal, until, pushed = own_course(p, torch.zeros_like(p), torch.tensor([[7.0]]),
                                                 torch.tensor([[[[5000.0, 600.0]]]]), table,
                                                 torch.ones((1, 4), dtype=torch.bool))
    assert pushed.tolist() == [[[True]]]
    np.testing.assert_allclose(v[0, 0, 0].numpy(), world.initial_velocities()[0], rtol=1e-6)
    np.testing.assert_allclose(v[0, 0, 0].numpy(), roll.velocities[0, 1, 0], rtol=1e-6)
    assert walls[0] - 1 < after.item() <= walls[0] and walls[1] - 1 < until.item() <= walls[1]
    np.testing.assert_allclose(reflect(v[0, 0, 0], normal[0, 0, 0]).numpy(),
                               roll.velocities[0, walls[0] + 1, 0], atol=1e-5)


@pytest.mark.parametrize("push, steady", [(False, False), (True, False), (True, True)])
def test_the_own_course_pulls_up_to_the_earliest_heard_contact(push, steady):
    """With ``own`` and its gate at the start, a ball's forecast for t+k moves by
    ``s (v - forecast_k)`` (``s`` = sigmoid(TRUST_OWN), ``v`` its course's motion, mirrored past
    its wall), shared with the pairs that pull, as far as its earliest heard contact (the
    share of that frame before it); a ball that hears none is pulled up to its second wall.
    With ``push``, ball 0, pushed now, is pulled all the way (``s`` = 1) at t+1 only; ball 1,
    not pushed, as without it. With ``steady``, ball 1, steady over its last step, is pulled all
    the way at every horizon up to its second wall; ball 0, not steady, as without it."""
    head = Outcome(hidden=4, horizon=12, velocity_scale=10.0, trust=True, own=True, push=push,
                   steady=steady)
    still = torch.tensor([[[False], [True]]]) if steady else None
    g = torch.Generator().manual_seed(1)
    m = torch.randn((1, 2, 2, 1, 4), generator=g)
    frames = torch.full((1, 2, 2, 1, 1), 40.0)
    frames[0, 0, 1], frames[0, 1, 0] = 6.5, 6.5  # heard, not first: it does not pull
    w = torch.zeros((1, 2, 2, 1, 1))
    w[0, 0, 1] = 0.7
    first = torch.zeros((1, 2, 2, 1, 1), dtype=torch.bool)
    pairs = {"after": torch.full((1, 2, 2, 1, 1), torch.inf),
             "normal": torch.zeros((1, 2, 2, 1, 2)),
             "until": torch.full((1, 2, 2, 1, 1), torch.inf)}
    v = torch.tensor([[[[3.0, -1.0]], [[0.5, 2.0]]]])  # (1, 2, 1, 2)
    after = torch.tensor([[[4.0], [2.0]]])  # ball 0 meets a wall 4 frames on, ball 1 2
    normal = torch.tensor([[[[-1.0, 0.0]], [[1.0, 0.0]]]])
    until = torch.tensor([[[torch.inf], [7.5]]])  # ball 1's second wall, 7.5 frames on
    now = torch.zeros((1, 2, 1, 2))
    forecast = torch.randn((1, 2, 1, 12, 2), generator=g)
    out = head(m, frames, torch.zeros((1, 2, 2, 1, 2)), w, first, **pairs,
               own=(v, after, normal, until, torch.tensor([[[True], [False]]]), still),
               forecast=forecast, now=now).detach()
    s = 1 / (1 + np.exp(-TRUST_OWN))
    k = np.arange(1, 13)
    s0 = np.where((k == 1) & push, 1.0, s)
    bounce = np.clip(k - 4.0, 0, 1)[:, None]
    goal0 = np.array([3.0, -1.0]) + bounce * (np.array([-3.0, -1.0]) - np.array([3.0, -1.0]))
    on0 = 1 - np.clip(k - 6.5, 0, 1)  # up to the contact heard 6.5 frames on
    want0 = (s0 * on0)[:, None] * (goal0 - forecast[0, 0, 0].numpy())
    want0 /= np.maximum(1, s0 * on0)[:, None]
    np.testing.assert_allclose(out[0, 0, 0].numpy(), want0, atol=1e-5)
    bounce = np.clip(k - 2.0, 0, 1)[:, None]
    goal1 = np.array([0.5, 2.0]) + bounce * (np.array([-0.5, 2.0]) - np.array([0.5, 2.0]))
    on1 = (k - 1 < 7.5).astype(float)  # hears nothing: up to its second wall
    s1 = 1.0 if steady else s
    want1 = (s1 * on1)[:, None] * (goal1 - forecast[0, 1, 0].numpy())
    np.testing.assert_allclose(out[0, 1, 0].numpy(), want1, atol=1e-5)
    if push:  # a contact heard 0.4 frames on: the pushed ball's course holds that share of t+1
        frames[0, 0, 1], frames[0, 1, 0] = 0.4, 0.4
        out = head(m, frames, torch.zeros((1, 2, 2, 1, 2)), w, first, **pairs,
                   own=(v, after, normal, until, torch.tensor([[[True], [False]]]), still),
                   forecast=forecast, now=now).detach()
        np.testing.assert_allclose(out[0, 0, 0, 0].numpy(),
                                   0.4 * (goal0[0] - forecast[0, 0, 0, 0].numpy()), atol=1e-5)


def test_own_is_a_trusting_heads_and_grows_from_one(tmp_path):
    """``own`` is off without ``trust``, left out of a saved config when off; an own course
    starts from a trusting model (its gate new), not the other way."""
    assert RelationConfig(outcome=True, own=True).own is False
    base = configure(resolve("ioc", "debug", "x"),
                     {"model": {"relation": {"outcome": True, "trust": True, "own": False}}})
    own = configure(base, {"model": {"relation": {"own": True}}})
    assert "own" not in base.model.to_dict()["relation"]
    assert own.model.to_dict()["relation"]["own"] is True
    assert build(own.model).interaction.outcome.own is not None
    _check_growth(tmp_path, ((base, own, True), (own, base, False)))
    # push: nothing without own; no weights, so a model grows either way
    assert RelationConfig(outcome=True, trust=True, push=True).push is False
    push = configure(own, {"model": {"relation": {"push": True}}})
    assert "push" not in own.model.to_dict()["relation"]
    assert push.model.to_dict()["relation"]["push"] is True
    assert build(push.model).interaction.outcome.push
    _check_growth(tmp_path, ((own, push, True), (push, own, True), (base, push, True)))
    # steady, exact and recover: likewise (each nothing without the one before, no weights)
    steady = _flag_grows(tmp_path, push, "steady", {"outcome": True, "trust": True})
    assert build(steady.model).interaction.outcome.steady
    exact = _flag_grows(tmp_path, steady, "exact", {"outcome": True, "trust": True, "own": True})
    assert build(exact.model).interaction.outcome.exact
    _flag_grows(tmp_path, exact, "recover", {"outcome": True, "trust": True, "own": True})


def _flag_grows(tmp_path, have, name: str, short: dict):
    """A relation flag without weights, added to ``have``: off with the ``short`` of what it
    needs, left out of a saved config when off, set when on; a model grows either way."""
    assert getattr(RelationConfig(**short, **{name: True}), name) is False
    want = configure(have, {"model": {"relation": {name: True}}})
    assert name not in have.model.to_dict()["relation"]
    assert want.model.to_dict()["relation"][name] is True
    _check_growth(tmp_path, ((have, want, True), (want, have, True)))
    return want

def test_steady_balls_are_those_whose_step_did_not_change():
    """``steady``: a ball moving on as in the step before (to within STEADY_PX), not one
    whose step changed by a contact's or a bounce's share (a ball at rest is steady: the push
    rule and ``rest`` decide its forecast's first frames)."""
    u = torch.tensor([[[[3.0, 1.0]], [[3.0, 1.0]], [[2.0, 0.0]], [[0.0, 0.0]]]])  # (1, 4, 1, 2)
    before = torch.tensor([[[[3.0, 1.0]], [[3.0, 1.0 + 2 * STEADY_PX]], [[2.0, 0.5]],
                            [[0.0, 0.0]]]])
    assert steady(u, before)[0, :, 0].tolist() == [True, False, False, True]


def test_recovered_motion_is_the_simulators_through_a_bounce_and_a_contact():
    """``recovered``: three balls on a 200 x 100 table, balls 0 and 1 meeting in frame 3 and
    ball 2 bouncing off a wall in frame 7. At every frame each ball's motion is known and is the
    simulator's velocity -- in the step of the event (its displacement the event's chord), the
    step after (its step before the chord) and elsewhere. A ``before`` off by a pixel (a
    wrong history) leaves the event's balls unknown, at their displacement."""
    pos = np.array([[60.0, 50.0], [80.0, 54.0], [150.0, 20.0]])
    vel = np.array([[4.0, 0.0], [0.5, 0.0], [3.3, -2.1]])
    world = World(Table.rectangle(W, H, clearance=1.0), pos, radii=np.full(3, 6.0),
                  velocities=vel)
    roll = simulate(world, 12)
    assert roll.events[:, 1:].tolist() == [[3, 0, 1], [7, 2, -1]]
    p = roll.positions[0]
    u = np.diff(p, axis=0, prepend=p[:1])  # (13, 3, 2): u[t] = p[t] - p[t - 1]

    def at(t, before):
        x = [torch.tensor(a, dtype=torch.float32)[None, :, None] for a in (p[t], u[t], before)]
        motion, known = recovered(*x, torch.full((1, 3), 6.0), TABLE,
                                  torch.ones((1, 4), dtype=torch.bool),
                                  ~torch.eye(3, dtype=torch.bool)[None])
        return motion[0, :, 0].numpy(), known[0, :, 0].numpy()

    for t in range(2, 13):
        motion, known = at(t, u[t - 1])
        assert known.all(), t
        np.testing.assert_allclose(motion, roll.velocities[0, t], atol=1e-4)
    for t, balls in ((3, [0, 1]), (4, [0, 1]), (7, [2]), (8, [2])):
        wrong = u[t - 1].copy()
        wrong[balls, 1] += 1.0
        motion, known = at(t, wrong)
        assert not known[balls].any(), t
        np.testing.assert_allclose(motion[balls], u[t, balls], atol=1e-5)
