"""The prediction metrics on hand-made cases."""

import json

import numpy as np
import pytest

from cueball.cli import main
from cueball.dataset import BilliardsData
from cueball.evaluate import Scores, angle_error_deg, evaluate, near_collision, physics_of
from cueball.generate import GenerateConfig, generate
from cueball.models import DisplacementNet
from cueball.physics import PhysicsConfig
from cueball.predictors import ConstantVelocity, ModelPredictor, Oracle
from cueball.train import resolve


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
    events = np.array([[10, 0, -1], [30, 1, 0], [50, 1, -1], [2, 1, -1]])
    near = near_collision(events, 2, 60)
    assert np.flatnonzero(near[:, 0]).tolist() == list(range(6, 15)) + list(range(26, 35))
    assert np.flatnonzero(near[:, 1]).tolist() == (list(range(0, 7)) + list(range(26, 35))
                                                   + list(range(46, 55)))
    assert not near_collision(np.zeros((0, 3), np.int64), 1, 5).any()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    generate(GenerateConfig(family="rect", balls=2, sequences=6, seed=5, min_frames=30,
                            max_frames=60), out, workers=1)
    return BilliardsData(out)


class Rotated(Oracle):
    """The truth, turned by a known angle and scaled by a known factor."""

    def __init__(self, deg, scale, physics):
        super().__init__(physics=physics)
        self.deg, self.scale = deg, scale

    def step(self, state, positions, forces=None):
        u, state = super().step(state, positions, forces)
        return rotate(u, self.deg) * self.scale, state


def test_the_truth_scores_zero_and_a_rotation_its_angle(data):
    truth = evaluate(Oracle(physics=physics_of(data)), data)
    assert np.allclose(truth["overall"]["angle_deg"], 0, atol=1e-4)
    assert np.allclose(truth["overall"]["magnitude_rel"], 0, atol=1e-9)
    assert truth["near_collision"]["count"][0] > 0
    turned = evaluate(Rotated(7.0, 1.0, physics_of(data)), data)
    assert np.allclose(turned["overall"]["angle_deg"], 7.0, atol=1e-4)
    assert np.allclose(turned["near_collision"]["angle_deg"], 7.0, atol=1e-4)
    assert turned["overall"]["count"] == truth["overall"]["count"]


def _bounce_data(tmp_path):
    """One hand-made sequence of 25 frames: a ball at 10 px/frame along +x, 53 px from the
    right cushion (contact at t = 5.3), back along -x; the next wall is 38 frames away. Frame 6
    straddles the bounce: u_6 = -4 px while the speed stays 10 px/frame."""
    from cueball.dataformat import write_shard
    from cueball.generate import simulate_sequences
    from cueball.world import Table, World

    w = World(Table.rectangle(400, 100), [[337.0, 50.0]], radii=[10.0])
    w = w.replace(forces=np.array([[10.0 * w.masses[0], 0.0]]))
    seqs = simulate_sequences([w], [25], [[99, 0]])
    assert np.allclose(np.diff(seqs.positions[:, 0, 0])[4:7], [10, -4, -10])
    attrs = {"family": "rect", "n_balls": 1, "physics": PhysicsConfig().to_dict(),
             "generator_seed": 99, "n_sequences": 1, "shard_index": 0, "num_shards": 1,
             "frames_range": [25, 25], "force_range": [0, 1e9], "seeding": "hand-made"}
    write_shard(tmp_path / "shard-00000-of-00001.h5", seqs, attrs)
    return BilliardsData(tmp_path)


def test_metrics_on_a_hand_made_bounce(tmp_path):
    """CV at t+1 on the bounce sequence, computed by hand: entries t = 1..23 predict u_{t+1}
    with u_t. Only t = 5 (10 vs -4: 180 degrees, | 10 - 4 | / 10 = 0.6) and t = 6 (-4 vs -10: 0
    degrees, 0.6) are wrong; the magnitude error divides by the speed (10), not by |u| (4).
    Near collisions (targets within 4 frames of the event frame 6: t = 1..9)."""
    r = evaluate(ConstantVelocity(1), _bounce_data(tmp_path))
    assert r["overall"]["count"] == [23] and r["near_collision"]["count"] == [9]
    assert r["overall"]["angle_deg"][0] == pytest.approx(180 / 23, abs=1e-9)
    assert r["overall"]["magnitude_rel"][0] == pytest.approx(1.2 / 23, abs=1e-9)
    assert r["near_collision"]["angle_deg"][0] == pytest.approx(180 / 9, abs=1e-9)
    assert r["near_collision"]["magnitude_rel"][0] == pytest.approx(1.2 / 9, abs=1e-9)


def test_cv_is_exact_between_collisions_and_wrong_after_them(data):
    """Away from collisions CV's error is exactly zero: the whole overall sum sits in the near-
    collision entries (frictionless data, so straight segments repeat exactly)."""
    r = evaluate(ConstantVelocity(), data)
    for key in ("angle_deg", "magnitude_rel"):
        overall = np.array(r["overall"][key][:1]) * r["overall"]["count"][:1]
        near = np.array(r["near_collision"][key][:1]) * r["near_collision"]["count"][:1]
        assert np.allclose(overall, near, rtol=1e-9, atol=1e-9), key
        assert near[0] > 0
    assert r["overall"]["count"][0] > r["near_collision"]["count"][0] > 0
    # Errors grow with the horizon.
    assert r["overall"]["angle_deg"][-1] > r["overall"]["angle_deg"][0]


def test_batching_does_not_change_the_scores(data):
    a = evaluate(ConstantVelocity(), data, batch=128)
    b = evaluate(ConstantVelocity(), data, range(6), batch=2)
    assert a["overall"]["count"] == b["overall"]["count"]
    assert np.allclose(a["overall"]["angle_deg"], b["overall"]["angle_deg"], rtol=1e-12)


def test_a_model_runs_along_whole_sequences(data):
    """Scored on every entry CV is (all frames of the whole sequences, every horizon), and the
    scores depend on the state carried from frame 0: restarting the network at every frame
    (no memory) scores differently."""
    run = resolve("oc", "debug", "x")
    model = ModelPredictor(DisplacementNet(run.model), run.window)
    r = evaluate(model, data, [0, 1], fast=False)
    assert len(r["overall"]["angle_deg"]) == run.window.horizon
    cv = evaluate(ConstantVelocity(run.window.horizon), data, [0, 1])
    assert r["overall"]["count"] == cv["overall"]["count"]  # same entries for every predictor
    lengths = [int(sh.lengths[j]) for sh, j in (data.locate(s) for s in (0, 1))]
    balls = data.shards[0].n_balls
    # entries: every ball, every frame t >= 1 whose target t + k exists (no ball at rest here)
    assert r["overall"]["count"] == [balls * sum(max(0, n - 1 - k) for n in lengths)
                                     for k in range(1, run.window.horizon + 1)]

    class Forgetful(ModelPredictor):  # the same network, its LSTM state dropped every frame
        def step(self, state, positions, forces=None):
            u, state = super().step(state, positions, forces)
            return u, {**state, "lstm": None}

    amnesiac = evaluate(Forgetful(model.model, run.window), data, [0, 1], fast=False)
    assert amnesiac["overall"]["count"] == r["overall"]["count"]
    assert not np.allclose(amnesiac["overall"]["angle_deg"], r["overall"]["angle_deg"])


def test_the_oracle_follows_the_data_physics(tmp_path):
    generate(GenerateConfig(family="rect", balls=2, sequences=3, seed=2, min_frames=40,
                            max_frames=60, physics=PhysicsConfig(friction=0.02,
                                                                 restitution=0.9,
                                                                 wall_restitution=0.9)),
             tmp_path, workers=1)
    d = BilliardsData(tmp_path)
    assert physics_of(d).friction == 0.02
    r = evaluate(Oracle(physics=physics_of(d)), d)
    assert np.allclose(r["overall"]["magnitude_rel"], 0, atol=1e-9)
    wrong = evaluate(Oracle(), d)  # frictionless physics: wrong magnitudes
    assert wrong["overall"]["magnitude_rel"][-1] > 0.01


def test_cv_scores_zero_on_a_straight_line(tmp_path):
    from cueball.dataformat import Sequences, write_shard
    from cueball.physics import simulate
    from cueball.world import Table, World

    w = World(Table.rectangle(5000, 5000), [[2000.0, 2500.0]], forces=[[48000.0, 20000.0]])
    r = simulate(w, 59)
    seqs = Sequences(
        positions=r.positions[0], velocities=r.velocities[0], frame_offsets=np.array([0, 60]),
        radii=w.radii[None], masses=w.masses[None], forces=w.forces[None],
        ball_colors=w.ball_colors[None], wall_color=w.wall_color[None],
        table_vertices=w.table.vertices, table_offsets=np.array([0, 4]),
        events=np.zeros((0, 4), np.int64), sequence_seeds=np.array([[0, 0]]))
    attrs = {"family": "rect", "n_balls": 1, "physics": {}, "generator_seed": 0,
             "n_sequences": 1, "shard_index": 0, "num_shards": 1, "frames_range": [60, 60],
             "force_range": [0, 1], "seeding": "hand-made"}
    path = write_shard(tmp_path / "shard-00000-of-00001.h5", seqs, attrs)
    res = evaluate(ConstantVelocity(5), BilliardsData(path))
    assert np.allclose(res["overall"]["angle_deg"], 0, atol=1e-9)
    assert np.allclose(res["overall"]["magnitude_rel"], 0, atol=1e-12)
    assert res["near_collision"]["count"] == [0] * 5


def test_evaluate_command_writes_the_documented_json(tmp_path, data):
    out = tmp_path / "cv.json"
    path = data.shards[0].path.parent
    assert main(["evaluate", "--model", "cv", "--data", str(path), "--out", str(out)]) == 0
    rec = json.loads(out.read_text())
    for key in ("model", "data", "horizons", "overall", "near_collision", "config",
                "cueball_version", "at_rest", "sequences"):
        assert key in rec, key
    assert rec["horizons"] == list(range(1, 21)) and rec["model"] == "cv"
    for group in ("overall", "near_collision"):
        assert set(rec[group]) == {"angle_deg", "magnitude_rel", "count"}
        assert len(rec[group]["angle_deg"]) == 20
    assert rec["config"]["data_seed"] == 5 and rec["sequences"] == 6
    same = evaluate(ConstantVelocity(), data)
    assert np.allclose(rec["overall"]["angle_deg"], same["overall"]["angle_deg"])


def test_evaluate_command_errors(tmp_path, data, capsys):
    path = str(data.shards[0].path.parent)
    assert main(["evaluate", "--model", "cv", "--data", path, "--out", str(tmp_path / "x")]) == 2
    assert main(["evaluate", "--model", "cv", "--data", str(tmp_path / "none"),
                 "--out", str(tmp_path / "x.json")]) == 2
    assert main(["evaluate", "--model", str(tmp_path / "no.pt"), "--data", path,
                 "--out", str(tmp_path / "x.json")]) == 2
    assert main(["evaluate", "--data", path, "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "must be a .json" in err and "no such dataset" in err and "does not exist" in err
    assert "traceback" not in err.lower()


def test_evaluating_a_model_on_its_own_training_worlds_is_refused(tmp_path, data, capsys):
    from cueball.train import train

    path = data.shards[0].path.parent
    model = train(resolve("oc", "debug", path), tmp_path / "run", progress=False)
    assert main(["evaluate", "--model", str(model), "--data", str(path),
                 "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "same family, ball count and seed" in err and "training data" in err
    assert not (tmp_path / "x.json").exists()
    # its rollout too (the check reads the checkpoint behind "rollout:")
    assert main(["evaluate", "--model", f"rollout:{model}", "--data", str(path),
                 "--out", str(tmp_path / "x.json")]) == 2
    assert "same family, ball count and seed" in capsys.readouterr().err


def test_evaluate_command_scores_a_rollout(tmp_path, data):
    """``--model rollout:cv``: CV's rollout is CV (constant motion composes), and the record
    names the rollout's kind."""
    out = tmp_path / "r.json"
    path = data.shards[0].path.parent
    assert main(["evaluate", "--model", "rollout:cv", "--data", str(path), "--out",
                 str(out)]) == 0
    rec = json.loads(out.read_text())
    assert rec["model"] == "rollout:cv" and rec["config"]["predictor"] == "rollout-cv"
    same = evaluate(ConstantVelocity(), data)
    np.testing.assert_allclose(rec["overall"]["angle_deg"], same["overall"]["angle_deg"],
                               atol=1e-9)


def test_paper_suite_on_tiny_test_sets(tmp_path, monkeypatch, data):
    import dataclasses

    from cueball import evaluate as ev
    from cueball.suite import paper_entries, run_suite
    from cueball.train import train

    for name, ts in list(ev.TEST_SETS.items()):
        monkeypatch.setitem(ev.TEST_SETS, name, dataclasses.replace(ts, sequences=2))
    runs = tmp_path / "runs"
    train(resolve("fc", "debug", data.shards[0].path.parent), runs / "fc-1b", progress=False)
    summary = run_suite(tmp_path / "out", runs, tmp_path / "tests", progress=False)
    res = summary["results"]
    assert "fc-1b@rect-1b" in res and "cv@rect-1b" in res and "fc-1b@polygon-1b" in res
    assert "fc-2b@rect-3b" in summary["missing"]
    assert set(res) | set(summary["missing"]) == {e.key for e in paper_entries()}
    assert res["cv@rect-1b"]["config"]["data_seed"] == ev.TEST_SETS["rect-1b"].seed
    saved = json.loads((tmp_path / "out" / "results.json").read_text())
    assert saved["results"]["cv@rect-1b"]["overall"] == res["cv@rect-1b"]["overall"]
    table = (tmp_path / "out" / "table.md").read_text()
    assert "Table 1" in table and "(5.1°/0.03)" in table and "fc-1b@rect-large-1b" in table
    for fig in ("figure4_left.png", "figure4_right.png"):
        assert (tmp_path / "out" / fig).stat().st_size > 0


@pytest.mark.parametrize("kind", ["oc", "fc"])
def test_the_teacher_forced_fast_path_equals_stepping(data, kind):
    import torch

    from cueball.evaluate import _teacher_forced

    torch.manual_seed(1)
    run = resolve(kind, "debug", "x")
    model = ModelPredictor(DisplacementNet(run.model), run.window)
    shard, js = data.shards[0], [0, 3, 5]
    n_t = max(int(shard.lengths[j]) for j in js)
    pos = np.stack([shard.frames(j)[np.minimum(np.arange(n_t), shard.lengths[j] - 1)]
                    for j in js])
    fast = _teacher_forced(model, shard, js, pos)
    state = model.reset([shard.world(j) for j in js])
    for t in range(n_t):
        u, state = model.step(state, pos[:, t], shard.forces[js] if t == 0 else None)
        np.testing.assert_allclose(fast[:, t], u, atol=2e-5)
    a = evaluate(model, data, fast=True)
    b = evaluate(model, data, fast=False)
    assert a["overall"]["count"] == b["overall"]["count"]
    np.testing.assert_allclose(a["overall"]["angle_deg"], b["overall"]["angle_deg"], atol=1e-2)
