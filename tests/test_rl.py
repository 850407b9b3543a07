"""RL out of the box: the ``"vector"`` observation, the stable-baselines3 adapter against SB3's
own checker and its ``DummyVecEnv``, and the PPO recipe run for a few thousand steps.

stable-baselines3 is the ``rl`` extra (and in ``test``); these tests skip where it is absent,
unless ``CUEBALL_REQUIRE_RL=1`` (CI) makes that a failure."""

from __future__ import annotations

import json
import os
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from cueball.env import BilliardsEnv  # noqa: E402
from cueball.observations import VECTOR_BOUND, vector_size  # noqa: E402


def require_sb3():
    """Import stable-baselines3, or skip (fail under ``CUEBALL_REQUIRE_RL``)."""
    try:
        import stable_baselines3
    except ModuleNotFoundError:
        if os.environ.get("CUEBALL_REQUIRE_RL"):
            pytest.fail("CUEBALL_REQUIRE_RL is set but stable-baselines3 is missing")
        pytest.skip("stable-baselines3 is not installed (pip install -e '.[rl]')")
    return stable_baselines3


def test_the_vector_observation_is_the_world_normalised():
    """Its entries are what the docstring says: the target and ball 0 about the table's centre
    in half-sides, the bearing of the target (a reach push straight along it hits), the
    vertices and their mask -- and it lies in its Box for every family and task."""
    env = BilliardsEnv(obs="vector", balls=2)
    assert env.observation_space.shape == (vector_size(2),) == (69,)
    obs, info = env.reset(seed=3)
    w = env._trial.world
    lo, hi = w.table.bounds
    c, s = (lo + hi) / 2, (hi - lo).max() / 2
    np.testing.assert_allclose(obs[:2], (info["target_px"] - c) / s, rtol=1e-6)
    ball0 = obs[3:12]
    np.testing.assert_allclose(ball0[:2], (w.positions[0] - c) / s, rtol=1e-6)
    d = info["target_px"] - w.positions[0]
    assert ball0[6] == pytest.approx(np.arctan2(d[1], d[0]) / np.pi, abs=1e-6)
    k = 3 + 9 * 2
    verts, mask = obs[k:k + 32].reshape(16, 2), obs[k + 32:]
    assert mask.sum() == len(w.table.vertices) and set(np.unique(mask)) <= {0.0, 1.0}
    np.testing.assert_allclose(verts[: len(w.table.vertices)] * s + c, w.table.vertices,
                               atol=1e-3)
    # the bearing read off the observation is a straight shot: it reaches the target
    _, reward, *_ = env.step(np.array([ball0[6], 1.0], np.float32))
    assert -100 * reward < 2.0
    for task in ("reach", "bank", "intercept", "pot"):
        for family in ("rect", "polygon", "rect-large"):
            e = BilliardsEnv(obs="vector", task=task, family=family, horizon=40)
            for seed in range(8):
                o, _ = e.reset(seed=seed)
                o2, *_ = e.step(e.action_space.sample())
                for x in (o, o2):
                    assert e.observation_space.contains(x) and np.abs(x).max() <= VECTOR_BOUND


def test_sb3s_checker_passes_the_vector_observation_without_a_warning():
    require_sb3()
    from stable_baselines3.common.env_checker import check_env

    for task in ("reach", "bank", "intercept", "pot"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(BilliardsEnv(obs="vector", task=task), warn=True)


@pytest.mark.parametrize(("task", "obs"), [("reach", "vector"), ("bank", "vector"),
                                           ("intercept", "pixels")])
def test_the_adapter_is_dummy_vec_env_over_single_envs(task, obs):
    """SB3VecEnv steps as SB3's DummyVecEnv of BilliardsEnv seeded alike: the same observations,
    rewards, dones and infos (terminal_observation, TimeLimit.truncated, the outcome)."""
    require_sb3()
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cueball.sb3 import SB3VecEnv

    kw = {"task": task, "obs": obs, "balls": 2, "image_px": 32}
    a = SB3VecEnv(4, **kw)
    b = DummyVecEnv([lambda: BilliardsEnv(**kw) for _ in range(4)])
    assert a.observation_space == b.observation_space and a.action_space == b.action_space
    assert a.seed(5) == b.seed(5)
    oa, ob = a.reset(), b.reset()
    _equal(oa, ob)
    _equal(a.reset_infos, b.reset_infos)
    rng = np.random.default_rng(0)
    for _ in range(3):
        act = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        ra, rb = a.step(act), b.step(act)
        for x, y in zip(ra, rb, strict=True):
            _equal(x, y)
        _equal(a.reset_infos, b.reset_infos)
    assert a.get_attr("balls") == b.get_attr("balls") == [2] * 4
    assert a.get_attr("obs", [1, 3]) == [obs, obs] and a.env_is_wrapped(gymnasium.Wrapper) == [
        False] * 4
    with pytest.raises(ValueError, match="share one configuration"):
        a.set_attr("balls", 3)


def _equal(x, y) -> None:
    if isinstance(x, dict):
        assert set(x) == set(y), (sorted(x), sorted(y))
        for k in x:
            _equal(x[k], y[k])
    elif isinstance(x, list | tuple):
        assert len(x) == len(y)
        for u, v in zip(x, y, strict=True):
            _equal(u, v)
    else:
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape, (x.dtype, y.dtype, x.shape, y.shape)
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f")


def test_vec_normalize_and_ppo_run_on_the_adapter_with_no_wrapper(tmp_path):
    """The issue's crash: VecNormalize over the state observation's MultiBinary. Over the vector
    observation it normalises, and the PPO recipe's real entry point learns: after 4096 pushes
    its policy beats random on the evaluation episodes, and the saved weights load back into a
    fresh policy that acts the same."""
    require_sb3()
    import importlib.util

    from safetensors.torch import load_file
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from cueball.rl import PPORecipe, score_actions
    from cueball.sb3 import SB3VecEnv

    venv = VecNormalize(SB3VecEnv(8, obs="vector"))
    venv.seed(0)
    obs = venv.reset()
    for _ in range(3):
        obs, *_ = venv.step(np.zeros((8, 2), np.float32))
    assert obs.shape == (8, 60) and np.all(np.isfinite(obs))

    spec = importlib.util.spec_from_file_location(
        "train_ppo", os.path.join(os.path.dirname(__file__), "..", "scripts", "train_ppo.py"))
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    out = tmp_path / "ppo"
    assert script.main(["--steps", "4096", "--eval-every", "2048", "--eval-episodes", "64",
                        "--out", str(out)]) == 0
    result = json.loads((out / "curve.json").read_text())
    curve, base = result["curve"], result["baselines"]
    assert [r["steps"] for r in curve] == [0, 2048, 4096]
    assert curve[-1]["mean_px"] < base["random"]["mean_px"]
    assert base["aim"]["mean_px"] < 5 and base["aim"]["hit_10"] > 90  # aimed reach shots hit
    assert (out / "curve.png").stat().st_size > 0
    fresh = PPO("MlpPolicy", SB3VecEnv(2, obs="vector"), device="cpu",
                policy_kwargs={"net_arch": list(result["recipe"]["net_arch"])})
    fresh.policy.load_state_dict(load_file(out / "policy.safetensors"))
    again = score_actions(PPORecipe(eval_episodes=64),
                          lambda o, v: fresh.policy.predict(o, deterministic=True)[0])
    assert again == {k: curve[-1][k] for k in again}  # the same policy, the same episodes
    assert script.main(["--steps", "0", "--out", str(out)]) == 2  # a bad recipe: one line
