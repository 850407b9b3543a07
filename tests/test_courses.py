"""Courses through one cushion (cueball.courses) and the IOC locality that follows them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cueball.checkpoint import _grown_messages
from cueball.courses import CONTACT_FRAMES, CUSHION_GEOMETRY, cushion_courses, walls
from cueball.models import GEOMETRY, IMPACT_GEOMETRY, Group, ModelConfig, RelationConfig, build
from cueball.train import configure, init_from, resolve, save_checkpoint

RECT = [[0.0, 0.0], [200.0, 0.0], [200.0, 100.0], [0.0, 100.0]]
L_TABLE = [[0.0, 0.0], [200.0, 0.0], [200.0, 100.0], [100.0, 100.0], [100.0, 200.0],
           [0.0, 200.0]]


def _table(verts, pad=0):
    v = torch.tensor([verts + [[0.0, 0.0]] * pad])
    return v, torch.tensor([[True] * len(verts) + [False] * pad])


def _courses(pos, vel, radii, verts):
    p = torch.tensor(pos, dtype=torch.float32)[None, :, None]  # (1, N, 1, 2)
    u = torch.tensor(vel, dtype=torch.float32)[None, :, None]
    return cushion_courses(p, u, torch.tensor([radii], dtype=torch.float32), *_table(verts),
                           100.0, 10.0)


def _first_contact(p_i, p_j, u_j, wall_y, reach, dt=1e-4, until=40.0):
    """Brute force: ball j moves at u_j and bounces off the line y = wall_y; ball i rests at
    p_i. The first time their centres are ``reach`` apart."""
    t = np.arange(0, until, dt)
    x = p_j[0] + u_j[0] * t
    y = p_j[1] + u_j[1] * t
    y = np.where(y > wall_y, 2 * wall_y - y, y)
    hit = np.flatnonzero(np.hypot(x - p_i[0], y - p_i[1]) <= reach)
    return t[hit[0]] if len(hit) else np.inf


@pytest.mark.parametrize("order", [1, -1])
def test_walls_are_the_edges_with_inward_normals_either_way_round(order):
    verts = L_TABLE[::order]
    start, tangent, length, normal, ok = walls(*_table(verts, pad=2))
    assert ok[0].tolist() == [True] * 6 + [False] * 2
    v = np.array(verts)
    for e in range(6):
        a, b = v[e], v[(e + 1) % 6]
        np.testing.assert_allclose(length[0, e].item(), np.linalg.norm(b - a), atol=1e-5)
        np.testing.assert_allclose(tangent[0, e].numpy(), (b - a) / np.linalg.norm(b - a),
                                   atol=1e-6)
        # A point just inside the wall's midpoint is inside the table (the L's interior).
        q = (a + b) / 2 + 1e-3 * normal[0, e].numpy()
        inside = (0 < q[0] < 200 and 0 < q[1] < 100) or (0 < q[0] < 100 and 0 < q[1] < 200)
        assert inside, (e, q)


def test_a_course_through_one_cushion_meets_as_the_bounced_ball_does():
    """Ball j goes up-right, bounces off the top wall and meets ball i, at rest below: the
    course's frames equal the first contact of the real (bounced) motion, for both balls of the
    pair, and say which of them bounces."""
    p_i, p_j, u_j = (150.0, 30.0), (100.0, 60.0), (2.5, 5.0)
    feats, t = _courses([p_i, p_j], [(0.0, 0.0), u_j], [5.0, 5.0], RECT)
    ref = _first_contact(p_i, p_j, u_j, wall_y=95.0, reach=10.0)
    assert 7 < ref < 20  # after the bounce (frame 7), within the horizon
    np.testing.assert_allclose(t[0, 0, 1, 0, 0].item(), ref, atol=1e-3)
    np.testing.assert_allclose(t[0, 1, 0, 0, 0].item(), ref, atol=1e-3)
    assert feats.shape == (1, 2, 2, 1, CUSHION_GEOMETRY)
    # Ball i sees j's image in the line a radius below the top wall: at (100, 130), moving
    # (2.5, -5); the wall's inward normal points down; i does not bounce.
    np.testing.assert_allclose(feats[0, 0, 1, 0].numpy(),
                               [-0.5, 1.0, 0.25, -0.5, ref / CONTACT_FRAMES, 0, -1, 0], atol=1e-4)
    # Ball j is the one that bounces: it sees i's image in its own line, at (150, 160).
    np.testing.assert_allclose(feats[0, 1, 0, 0].numpy(),
                               [0.5, 1.0, -0.25, -0.5, ref / CONTACT_FRAMES, 0, -1, 1], atol=1e-4)


def test_a_bounce_beside_a_wall_or_away_from_every_wall_is_no_course():
    """On the L-shaped table, ball j going up passes beside the inner wall y = 100 (which ends
    at x = 100): its mirror image there would meet ball i in 22 frames, but j meets the top
    wall, y = 200, and its image there comes too late. Balls at rest have no course."""
    feats, t = _courses([(50.0, 20.0), (50.0, 50.0)], [(0.0, 0.0), (0.0, 5.0)], [5.0, 5.0],
                        L_TABLE)
    assert t[0, 0, 1, 0, 0].item() == CONTACT_FRAMES
    np.testing.assert_allclose(feats[0, 0, 1, 0].numpy(), [0, 0, 0, 0, 1, 0, 0, 0], atol=0)
    # The same balls on a rectangle whose top wall is that line: j bounces and meets i.
    feats, t = _courses([(50.0, 20.0), (50.0, 50.0)], [(0.0, 0.0), (0.0, 5.0)], [5.0, 5.0],
                        RECT)
    np.testing.assert_allclose(t[0, 0, 1, 0, 0].item(), 22.0, atol=1e-4)
    _, t = _courses([(50.0, 20.0), (150.0, 50.0)], [(0.0, 0.0), (0.0, 0.0)], [5.0, 5.0], RECT)
    assert (t == CONTACT_FRAMES).all()


def _cushion_group(pos, disp, radii, verts):
    b, n = len(pos), len(pos[0])
    tables = torch.tensor(verts, dtype=torch.float32)[None].expand(b, -1, -1)
    return Group(torch.arange(b * n), b, n, torch.as_tensor(pos).reshape(b * n, 1, 2).float(),
                 torch.as_tensor(disp).reshape(b * n, 1, 2).float(),
                 torch.as_tensor(radii).reshape(-1).float(), torch.ones(b * n, dtype=torch.bool),
                 tables, torch.ones(tables.shape[:2], dtype=torch.bool))


def test_the_locality_hears_a_pair_on_course_through_a_cushion_only_when_it_follows_them():
    small = dict(encoder=16, lstm=16, image_px=16, in_channels=4,
                 conv=({"out": 8, "kernel": 3, "stride": 2, "padding": 1},))
    group = _cushion_group([[(150.0, 30.0), (100.0, 60.0)]], [[(0.0, 0.0), (2.5, 5.0)]],
                           [[5.0, 5.0]], RECT)
    f = torch.zeros(2, 1, 2)
    plain = build(ModelConfig(kind="ioc", **small)).interaction
    _, k = plain.geometry(group, f)
    assert k[0, 0, 1].item() == 0  # not on a straight course, 35 px apart
    near = build(ModelConfig(kind="ioc", relation=RelationConfig(cushion=True), **small))
    geo, k = near.interaction.geometry(group, f)
    assert geo.shape[-1] == GEOMETRY + CUSHION_GEOMETRY
    t = 18.2111  # the frames of the course (test above)
    np.testing.assert_allclose(k[0, 0, 1].item(), 1 - t / 20, atol=1e-4)
    far = build(ModelConfig(kind="ioc", relation=RelationConfig(cushion=True, reach_frames=30),
                            **small))
    _, k = far.interaction.geometry(group, f)
    np.testing.assert_allclose(k[0, 1, 0].item(), 1 - t / 30, atol=1e-4)
    with pytest.raises(ValueError, match="tables"):
        near.interaction.geometry(Group(group.index, 1, 2, group.centers, group.displacements,
                                        group.radii, group.real), f)


def test_every_preset_follows_cushions_and_forecasts_outcomes():
    for preset in ("debug", "cpu", "paper"):
        rel = resolve("ioc", preset, "x").model.relation
        assert rel.cushion and rel.reach_frames == 24.0 and rel.outcome


def test_the_added_relation_fields_stay_out_of_saved_configs_at_their_defaults():
    cfg = ModelConfig(kind="ioc")
    saved = cfg.to_dict()["relation"]
    assert not {"cushion", "reach_frames", "outcome"} & set(saved)
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    on = ModelConfig(kind="ioc", relation=RelationConfig(cushion=True, reach_frames=24.0,
                                                         outcome=True))
    assert on.to_dict()["relation"]["cushion"] is True
    assert on.to_dict()["relation"]["reach_frames"] == 24.0
    assert on.to_dict()["relation"]["outcome"] is True
    assert ModelConfig.from_dict(on.to_dict()) == on
    for bad in ({"cushion": 1}, {"reach_frames": 0}, {"reach_frames": CONTACT_FRAMES + 1},
                {"outcome": "yes"}):
        with pytest.raises(ValueError, match="relation"):
            RelationConfig(**bad)


def test_new_feature_blocks_enter_with_zero_weights_where_they_belong():
    """Widening the messages' first layer keeps every old column in its place: the pair's
    encodings, the geometry, the impact (when the old model saw it), zeros for what is new."""
    g = torch.Generator().manual_seed(0)
    have, want = RelationConfig(impact=True), RelationConfig(impact=True, cushion=True)
    old = torch.randn(8, 6 + GEOMETRY + IMPACT_GEOMETRY, generator=g)
    new = _grown_messages({"interaction.message.0.weight": old}, have, want)[
        "interaction.message.0.weight"]
    assert new.shape == (8, old.shape[1] + CUSHION_GEOMETRY)
    assert torch.equal(new[:, :old.shape[1]], old)
    assert (new[:, old.shape[1]:] == 0).all()
    # impact added to a cushion model: its columns go between the geometry and the cushion's
    have, want = RelationConfig(cushion=True), RelationConfig(impact=True, cushion=True)
    old = torch.randn(8, 6 + GEOMETRY + CUSHION_GEOMETRY, generator=g)
    new = _grown_messages({"interaction.message.0.weight": old}, have, want)[
        "interaction.message.0.weight"]
    cut = 6 + GEOMETRY
    assert torch.equal(new[:, :cut], old[:, :cut])
    assert (new[:, cut:cut + IMPACT_GEOMETRY] == 0).all()
    assert torch.equal(new[:, cut + IMPACT_GEOMETRY:], old[:, cut:])


def test_an_ioc_checkpoint_starts_one_that_follows_cushions(tmp_path):
    """Same messages where no pair is on course through a cushion; refused the other way."""
    run = resolve("ioc", "debug", "x", sets={"model": {"relation": {"cushion": False,
                                                                      "reach_frames": 20.0}}})
    net = build(run.model)
    with torch.no_grad():
        for p in net.interaction.effect.parameters():
            p.normal_(0, 0.2)
    path = save_checkpoint(tmp_path / "ioc.safetensors", net, run, 0)
    follows = configure(run, {"model": {"relation": {"cushion": True, "reach_frames": 24}}})
    grown = build(follows.model)
    init_from(grown, str(path))
    rng = np.random.default_rng(0)
    group = _cushion_group(rng.uniform(20, 180, (2, 3, 1, 2)) * [1, 0.5], np.zeros((2, 3, 2)),
                           np.full((2, 3), 5.0), RECT)
    z = torch.randn(6, 1, run.model.encoder)
    f = torch.zeros(6, 1, 2)
    assert torch.allclose(net.interaction(z, f, group)[0], grown.interaction(z, f, group)[0],
                          atol=1e-6)
    saved = save_checkpoint(tmp_path / "grown.safetensors", grown, follows, 0)
    with pytest.raises(ValueError, match="does not match"):
        init_from(build(run.model), str(saved))
