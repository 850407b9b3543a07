"""The prediction metrics on hand-made cases."""

import numpy as np
import pytest

from cueball.dataset import BilliardsData
from cueball.evaluate import Scores, _near_collision, angle_error_deg, evaluate
from cueball.generate import GenerateConfig, generate
from cueball.train import build, resolve


def rotate(v, deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def test_angle_error():
    v = np.array([[1.0, 0.0], [0.0, 2.0], [-3.0, -3.0]])
    assert np.allclose(angle_error_deg(v, v), 0)
    for deg in (5.0, 90.0, 179.0, -30.0):
        assert np.allclose(angle_error_deg(rotate(v, deg), v), abs(deg))


def test_scores_truth_is_zero_and_rotation_is_its_angle():
    rng = np.random.default_rng(0)
    true = rng.normal(size=(30, 5, 2))
    speed = np.linalg.norm(true, axis=-1)
    valid = np.ones((30, 5), bool)
    near = np.zeros((30, 5), bool)
    near[10:14] = True
    s = Scores(5)
    s.add(true, true, speed, valid, near)
    r = s.result()
    assert np.allclose(r["overall"]["angle_deg"], 0)
    assert np.allclose(r["overall"]["magnitude_rel"], 0)
    assert r["overall"]["count"] == [30] * 5 and r["near_collision"]["count"] == [4] * 5
    s = Scores(5)
    s.add(rotate(true, 12.0) * 1.5, true, speed, valid, near)
    r = s.result()
    assert np.allclose(r["overall"]["angle_deg"], 12.0)
    assert np.allclose(r["overall"]["magnitude_rel"], 0.5)


def test_at_rest_and_invalid_entries_are_left_out():
    true = np.ones((4, 2, 2))
    speed = np.ones((4, 2))
    speed[0] = 0.0
    valid = np.ones((4, 2), bool)
    valid[3, 1] = False
    s = Scores(2)
    s.add(rotate(true, 90.0), true, speed, valid, np.zeros((4, 2), bool))
    r = s.result()
    assert r["at_rest"] == 2 and r["overall"]["count"] == [3, 2]


def test_near_collision_mask():
    events = np.array([[10, 0, -1], [30, 1, 0], [50, 1, -1]])
    near = _near_collision(events, 0, 60)
    assert np.flatnonzero(near).tolist() == list(range(6, 15)) + list(range(26, 35))


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    generate(GenerateConfig(family="rect", balls=2, sequences=6, seed=5, min_frames=30,
                            max_frames=60), out, workers=1)
    return BilliardsData(out)


def test_cv_is_exact_between_collisions_and_wrong_after_them(data):
    cfg = resolve("oc", "debug", "x").window
    r = evaluate("cv", data, range(6), cfg)
    # At t+1 CV is wrong only when a collision lies in (t, t+1]: its overall error is small,
    # and most of it sits near collisions.
    assert r["overall"]["angle_deg"][0] < r["near_collision"]["angle_deg"][0]
    assert r["overall"]["count"][0] > r["near_collision"]["count"][0] > 0
    # Errors grow with the horizon.
    assert r["overall"]["angle_deg"][-1] > r["overall"]["angle_deg"][0]


def test_a_model_runs_along_whole_sequences(data):
    run = resolve("oc", "debug", "x")
    r = evaluate(build(run.model), data, [0, 1], run.window)
    assert len(r["overall"]["angle_deg"]) == run.window.horizon
    cv = evaluate("cv", data, [0, 1], run.window)
    assert r["overall"]["count"] == cv["overall"]["count"]  # same entries for every predictor


def test_cv_scores_zero_on_a_straight_line(tmp_path):
    from cueball.dataset import Sequences, write_shard
    from cueball.physics import simulate
    from cueball.world import Table, World

    w = World(Table.rectangle(5000, 5000), [[2000.0, 2500.0]], forces=[[48000.0, 20000.0]])
    r = simulate(w, 59)
    seqs = Sequences(
        positions=r.positions[0], velocities=r.velocities[0], frame_offsets=np.array([0, 60]),
        radii=w.radii[None], masses=w.masses[None], forces=w.forces[None],
        ball_colors=w.ball_colors[None], wall_colors=w.wall_color[None],
        table_vertices=w.table.vertices, table_offsets=np.array([0, 4]),
        events=np.zeros((0, 4), np.int64), sequence_seeds=np.array([[0, 0]]))
    attrs = {"family": "rect", "n_balls": 1, "physics": {}, "generator_seed": 0,
             "n_sequences": 1, "shard_index": 0, "num_shards": 1, "frames_range": [60, 60],
             "force_range": [0, 1], "seeding": "hand-made"}
    path = write_shard(tmp_path / "shard-00000-of-00001.h5", seqs, attrs)
    res = evaluate("cv", BilliardsData(path), [0], resolve("oc", "debug", "x").window)
    assert np.allclose(res["overall"]["angle_deg"], 0, atol=1e-9)
    assert np.allclose(res["overall"]["magnitude_rel"], 0, atol=1e-12)
    assert res["near_collision"]["count"] == [0] * 5
