"""The Gymnasium environment: the checker, seeding, the action mapping, the reward."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import cueball.env  # noqa: E402,F401  (registers cueball/Billiards-v0)
from cueball.distances import closest_approach  # noqa: E402
from cueball.env import ENV_ID, BilliardsEnv  # noqa: E402
from cueball.physics import simulate  # noqa: E402
from cueball.tasks import TASKS  # noqa: E402


def test_passes_the_gymnasium_checker():
    from gymnasium.utils.env_checker import check_env

    check_env(gymnasium.make(ENV_ID, render_mode="rgb_array").unwrapped, skip_render_check=False)
    check_env(BilliardsEnv(family="polygon", balls=3, image_px=32))


def test_make_by_id_and_twin_episodes_are_identical():
    runs = []
    for _ in range(2):
        env = gymnasium.make(ENV_ID, balls=2)
        obs, _ = env.reset(seed=7)
        out = env.step(np.array([0.3, -0.2], dtype=np.float32))
        runs.append((obs, out))
    (o1, s1), (o2, s2) = runs
    assert np.array_equal(o1["frame"], o2["frame"]) and np.array_equal(o1["target"], o2["target"])
    assert s1[1] == s2[1] and np.array_equal(s1[4]["trajectory"], s2[4]["trajectory"])
    env = gymnasium.make(ENV_ID, balls=2)
    o3, _ = env.reset(seed=8)
    assert not np.array_equal(o3["target"], o1["target"])


def test_action_maps_onto_the_force_range_and_reward_is_the_true_closest_distance():
    env = BilliardsEnv(horizon=40)
    env.reset(seed=1)
    f_lo, f_hi = env.force([0.0, -1.0]), env.force([0.5, 1.0])
    assert np.allclose(f_lo, [30_000, 0]) and np.allclose(f_hi, [0, 80_000], atol=1e-9)
    _, reward, terminated, truncated, info = env.step(np.array([0.5, 0.0], dtype=np.float32))
    assert terminated and not truncated
    trial = env._trial
    w = trial.world.replace(forces=np.array([info["force"]]))
    traj = simulate(w, 40).positions[0]  # (41, 1, 2)
    d = closest_approach((traj[:, 0] - trial.target)[None])[0]
    assert reward == pytest.approx(-d / 100) and info["hit_50"] == (d <= 50)
    assert np.allclose(info["force"], [0, 55_000], atol=1e-9)
    with pytest.raises(RuntimeError, match="one push per episode"):
        env.step(np.zeros(2, dtype=np.float32))


def test_target_is_drawn_where_the_observation_says():
    env = BilliardsEnv(image_px=64)
    obs, info = env.reset(seed=4)
    origin, side = env._view()
    assert np.allclose(obs["target"], (info["target_px"] - origin) / side, atol=1e-6)
    # the ball is drawn where its centre maps: the darkest pixel lies within 2 px of it
    ball = (env._trial.world.positions[0] - origin) / side * 64
    grey = obs["frame"].astype(float).sum(-1)
    inner = grey[8:-8, 8:-8]  # away from the walls
    i, j = np.unravel_index(np.argmin(inner), inner.shape)
    assert np.hypot(j + 8.5 - ball[0], i + 8.5 - ball[1]) < 3


def test_bad_arguments():
    with pytest.raises(ValueError, match="unknown family"):
        BilliardsEnv(family="hexagon")
    with pytest.raises(ValueError, match="balls >= 1"):
        BilliardsEnv(balls=0)
    with pytest.raises(RuntimeError, match="reset"):
        BilliardsEnv().step(np.zeros(2, dtype=np.float32))


def test_bad_actions_and_horizon_are_clear_errors():
    env = BilliardsEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="2 finite numbers"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="2 real numbers"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="horizon"):
        BilliardsEnv(horizon=0)


@pytest.mark.parametrize("action", [[5.0, 0.0], [0.0, -1e9], [1.001, 0.0], [np.inf, 0.0]])
def test_out_of_range_actions_are_refused_not_clipped(action):
    env = BilliardsEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"finite numbers in \[-1, 1\]"):
        env.step(np.array(action))
    with pytest.raises(ValueError, match="real numbers"):
        env.step(np.array([0.5 + 1j, 0.0]))
    with pytest.raises(ValueError, match="real numbers"):
        env.step(np.array(["a", "b"]))
    with pytest.raises(ValueError, match="no options"):
        env.reset(seed=0, options={"target": [1, 2]})
    env.reset(seed=0, options={})
    edge = np.array([np.nextafter(np.float32(1), np.float32(2)), -1.0], np.float32)  # rounding
    _, reward, *_ = env.step(edge)
    again = BilliardsEnv()
    again.reset(seed=0)
    assert again.step(np.array([1.0, -1.0]))[1] == reward  # as the clipped action


def test_reach_targets_lie_clear_of_the_other_balls():
    env = BilliardsEnv(balls=6)
    for seed in range(20):
        env.reset(seed=seed)
        w, t = env._trial.world, env._trial.target
        gaps = np.linalg.norm(w.positions[1:] - t, axis=1) - w.radii[1:] - w.radii[0]
        assert np.all(gaps > 0)


def _same(a, b, i: int | None = None) -> bool:
    """Observations (dicts of arrays, or arrays) equal key by key (``b`` batched when ``i`` is
    given)."""
    if not isinstance(a, dict):
        return np.array_equal(a, b if i is None else b[i])
    return set(a) == set(b) and all(
        np.array_equal(a[k], b[k] if i is None else b[k][i]) for k in a)


def _identical(a, b, where: str = "info") -> None:
    """Nested infos the same: keys, types, dtypes, shapes and values (NaN equal to NaN)."""
    assert type(a) is type(b), (where, type(a), type(b))
    if isinstance(a, dict):
        assert set(a) == set(b), (where, sorted(a), sorted(b))
        for k in a:
            _identical(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, tuple) or (isinstance(a, np.ndarray) and a.dtype == object):
        assert len(a) == len(b), where
        for j, (x, y) in enumerate(zip(a, b, strict=True)):
            _identical(x, y, f"{where}[{j}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, (where, a.dtype, b.dtype, a.shape,
                                                          b.shape)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), where
    else:
        assert a == b, (where, a, b)


@pytest.mark.parametrize(("task", "obs"), [("reach", "pixels"), ("intercept", "pixels"),
                                           ("bank", "state"), ("intercept", "state"),
                                           ("pot", "pixels")])
def test_the_vector_env_is_n_single_envs_stepped_together(task, obs):
    """make_vec(..., vector_entry_point): sub-environment i of a reset with seed s is the single
    environment reset with seed s + i -- the same observations, rewards, trajectories' ends --
    and its same-step autoreset starts the episode the single one's next reset() starts."""
    n = 5
    kw = {"balls": 2, "horizon": 30, "task": task, "obs": obs}
    vec = gymnasium.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    assert isinstance(vec, cueball.env.BilliardsVectorEnv)
    assert vec.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    obs0, info = vec.reset(seed=11)
    assert vec.observation_space.contains(obs0)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, (n, 2)).astype(np.float32) for _ in range(2)]
    steps = [vec.step(a) for a in actions]
    for nxt, _, _, _, inf in steps:
        assert vec.observation_space.contains(nxt)
        assert all(vec.single_observation_space.contains(o) for o in inf["final_obs"])
    for i in range(n):
        single = BilliardsEnv(**kw)
        o, si = single.reset(seed=11 + i)
        assert _same(o, obs0, i) and np.array_equal(si["target_px"], info["target_px"][i])
        for k, (nxt, reward, term, trunc, inf) in enumerate(steps):
            fo, r, t, _, si = single.step(actions[k][i])
            assert t and term[i] and not trunc[i] and r == reward[i]
            assert _same(fo, inf["final_obs"][i])
            assert np.allclose(si["force"], inf["final_info"]["force"][i])
            for f in TASKS[task].outcome_fields:  # the task's own outcome fields
                assert np.array_equal(si[f], inf["final_info"][f][i])
            o, _ = single.reset()  # the next episode: the vector env started it already
            assert _same(o, nxt, i)
    with pytest.raises(ValueError, match="actions"):
        vec.step(np.zeros((n, 3), np.float32))
    with pytest.raises(ValueError, match=r"in \[-1, 1\]"):
        vec.step(np.full((n, 2), 2.0, np.float32))
    with pytest.raises(ValueError, match="no options"):
        vec.reset(options={"x": 1})
    with pytest.raises(ValueError, match="seeds"):
        vec.reset(seed=[1, 2])


@pytest.mark.parametrize(("task", "obs"), [("intercept", "pixels"), ("bank", "pixels"),
                                           ("reach", "state"), ("intercept", "state"),
                                           ("pot", "pixels"), ("pot", "state")])
def test_every_task_and_observation_passes_the_checker(task, obs):
    from gymnasium.utils.env_checker import check_env

    check_env(BilliardsEnv(task=task, obs=obs, family="polygon", image_px=32))


def test_hit_observes_the_moving_ball_and_scores_the_collision():
    env = BilliardsEnv(task="intercept", balls=2, image_px=48)
    o, info = env.reset(seed=3)
    trial = env._trial
    assert o["frames_before"].shape == (trial.past.shape[0] - 1, 48, 48, 3)
    assert not np.array_equal(o["frames_before"][0], o["frame"])  # ball 1 moved
    np.testing.assert_array_equal(info["target_px"], trial.world.positions[1])
    state = BilliardsEnv(task="intercept", balls=2, obs="state")
    s, _ = state.reset(seed=3)
    np.testing.assert_allclose(s["velocities"], trial.world.velocities, rtol=1e-6)
    assert np.linalg.norm(s["velocities"][1]) > 0 and np.all(s["velocities"][0] == 0)
    # aim straight at where ball 1 is now: reward 0 exactly when the simulator says they touched
    d = trial.world.positions[1] - trial.world.positions[0]
    _, r, _, _, si = env.step(np.array([np.arctan2(d[1], d[0]) / np.pi, 1.0], np.float32))
    assert (r == 0.0) == si["collided"]
    if not si["collided"]:
        assert r == -si["min_distance"] / 100


def test_state_observation_is_the_world():
    env = BilliardsEnv(obs="state", family="polygon", balls=3)
    s, info = env.reset(seed=5)
    w = env._trial.world
    np.testing.assert_allclose(s["positions"], w.positions, rtol=1e-6)
    k = int(s["table_mask"].sum())
    np.testing.assert_allclose(s["table"][:k], w.table.vertices, rtol=1e-6)
    assert np.all(s["table"][k:] == 0) and np.allclose(s["target"], info["target_px"])
    o, _, _, _, si = env.step(np.array([0.2, 0.4], np.float32))
    np.testing.assert_allclose(o["positions"], si["trajectory"][-1], rtol=1e-6)


def test_a_bank_shot_that_never_meets_a_wall_scores_the_diagonal():
    env = BilliardsEnv(task="bank", horizon=3)  # 3 frames: no push reaches a wall in time
    env.reset(seed=2)
    _, r, _, _, info = env.step(np.array([0.0, -1.0], np.float32))
    lo, hi = env._trial.world.table.bounds
    assert info["wall_contact_frame"] == -1 and np.isnan(info["min_distance"])
    assert r == pytest.approx(-np.linalg.norm(hi - lo) / 100)
    with pytest.raises(ValueError, match="unknown task"):
        BilliardsEnv(task="fly")
    with pytest.raises(ValueError, match="unknown obs"):
        BilliardsEnv(obs="sound")
    with pytest.raises(ValueError, match="balls >= 2"):
        BilliardsEnv(task="intercept", balls=1)


def test_the_vector_env_agrees_with_gymnasiums_sync_vector_env():
    sync = gymnasium.make_vec(ENV_ID, num_envs=3, vectorization_mode="sync",
                              vector_kwargs={"autoreset_mode":
                                             gymnasium.vector.AutoresetMode.SAME_STEP})
    native = gymnasium.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    a_obs, _ = sync.reset(seed=4)
    b_obs, _ = native.reset(seed=4)
    assert np.array_equal(a_obs["frame"], b_obs["frame"])
    act = np.array([[0.1, 0.5], [-0.7, 0.0], [0.9, -0.9]], np.float32)
    a, b = sync.step(act), native.step(act)
    assert np.array_equal(a[1], b[1]) and np.array_equal(a[0]["target"], b[0]["target"])


@pytest.mark.parametrize(("task", "obs"), [("reach", "pixels"), ("bank", "state"),
                                           ("intercept", "pixels"), ("pot", "vector"),
                                           ("intercept", "vector")])
def test_the_vector_env_answers_as_sync_vector_env_key_for_key(task, obs):
    """Gymnasium's vector conventions: reset and step give the same observations, rewards,
    flags and infos as SyncVectorEnv over BilliardsEnv on the same seeds -- the same keys with
    their "_key" masks, final_obs an object array of per-episode observations, final_info the
    single infos batched -- compared key by key, dtype and shape included."""
    kw = {"task": task, "obs": obs, "balls": 3, "horizon": 30, "image_px": 32}
    sync = gymnasium.make_vec(ENV_ID, num_envs=4, vectorization_mode="sync", vector_kwargs={
        "autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP}, **kw)
    native = gymnasium.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point", **kw)
    assert native.single_observation_space == sync.single_observation_space
    assert native.observation_space == sync.observation_space
    a, b = sync.reset(seed=9), native.reset(seed=9)
    _identical(a, b, "reset")
    rng = np.random.default_rng(3)
    for k in range(2):
        act = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        _identical(sync.step(act), native.step(act), f"step {k}")


def test_the_vector_env_renders_as_its_sub_environments_do():
    """``make_vec(..., render_mode="rgb_array")`` (a TypeError before): ``render()`` is a tuple
    of the sub-environments' frames, each the very image BilliardsEnv reset with that seed
    renders, after a reset and after a step (whose autoreset began new episodes)."""
    import gymnasium

    vec = gymnasium.make_vec("cueball/Billiards-v0", num_envs=3, render_mode="rgb_array",
                             render_px=96, vectorization_mode="vector_entry_point")
    vec.reset(seed=11)
    frames = vec.render()
    assert isinstance(frames, tuple) and len(frames) == 3
    for i, f in enumerate(frames):
        single = BilliardsEnv(render_mode="rgb_array", render_px=96)
        single.reset(seed=11 + i)
        assert f.shape == (96, 96, 3) and f.dtype == np.uint8
        assert np.array_equal(f, single.render())
    vec.step(np.zeros((3, 2), np.float32))
    assert all(f.shape == (96, 96, 3) for f in vec.render())
    assert gymnasium.make_vec("cueball/Billiards-v0", num_envs=2,
                              vectorization_mode="vector_entry_point").render() is None


def test_get_attr_and_call_answer_as_sync_vector_env_does():
    import gymnasium

    native = gymnasium.make_vec("cueball/Billiards-v0", num_envs=3, balls=2,
                                vectorization_mode="vector_entry_point")
    sync = gymnasium.make_vec("cueball/Billiards-v0", num_envs=3, balls=2,
                              vectorization_mode="sync")
    for name in ("balls", "image_px", "render_px", "obs", "action_space",
                 "observation_space"):
        assert native.get_attr(name) == sync.get_attr(name), name
    a = np.array([0.25, -0.5])
    for x, y in zip(native.call("force", a), sync.call("force", a), strict=True):
        assert np.array_equal(x, y)
    with pytest.raises(ValueError, match="steps its episodes together"):
        native.call("step", a)
    with pytest.raises(ValueError, match="share one configuration"):
        native.set_attr("balls", 3)
    with pytest.raises(ValueError, match="different values"):
        native.set_attr("render_px", [64, 96, 64])
    # what may change, changes as SyncVectorEnv's does: the frames render() draws
    kw = {"num_envs": 3, "balls": 2, "render_mode": "rgb_array"}
    a = gymnasium.make_vec("cueball/Billiards-v0", vectorization_mode="vector_entry_point", **kw)
    b = gymnasium.make_vec("cueball/Billiards-v0", vectorization_mode="sync", **kw)
    a.reset(seed=2)
    b.reset(seed=2)
    a.set_attr("render_px", 72)
    b.set_attr("render_px", [72, 72, 72])
    assert a.get_attr("render_px") == b.get_attr("render_px") == (72, 72, 72)
    for x, y in zip(a.render(), b.render(), strict=True):
        assert x.shape == (72, 72, 3) and np.array_equal(x, y)
