"""The native vector environment as a stable-baselines3 ``VecEnv`` (needs the ``rl`` extra).

stable-baselines3 does not take Gymnasium vector environments: its algorithms step a
``VecEnv`` of its own API. :class:`SB3VecEnv` presents :class:`cueball.env.BilliardsVectorEnv`
in it -- one batched simulation per step, as fast as the native env -- with SB3's conventions:
``step`` returns ``(obs, rewards, dones, infos)`` with one info dict per env holding the ended
episode's ``terminal_observation`` (every episode is one push, so every step ends them all and
the next ones begin at once, as SB3's own ``DummyVecEnv`` resets), ``TimeLimit.truncated`` and
the push's outcome (``min_distance``, the ``hit_*`` flags, the task's fields, ``force``,
``trajectory``) -- key for key what ``DummyVecEnv`` over :class:`cueball.env.BilliardsEnv`
gives. ``seed(s)`` seeds env i with ``s + i`` at the next reset, as SB3 seeds, so episode i is
then :class:`cueball.env.BilliardsEnv` reset with that seed.

>>> from stable_baselines3.common.vec_env import VecNormalize
>>> from cueball.sb3 import SB3VecEnv
>>> venv = VecNormalize(SB3VecEnv(num_envs=8, task="reach", obs="vector"))
>>> venv.seed(0)
[0, 1, 2, 3, 4, 5, 6, 7]
>>> obs = venv.reset()
>>> obs.shape
(8, 60)
>>> obs, rewards, dones, infos = venv.step(venv.action_space.sample()[None].repeat(8, 0))
>>> bool(dones.all()), sorted(infos[0])[:3]
(True, ['TimeLimit.truncated', 'force', 'hit_10'])
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import (
        VecEnv,
        VecEnvIndices,
        VecEnvObs,
        VecEnvStepReturn,
    )
except ModuleNotFoundError as exc:  # an optional extra
    raise ModuleNotFoundError("cueball.sb3 needs stable-baselines3: pip install 'cueball[rl]' "
                              "(or pip install stable-baselines3)") from exc

from cueball.env import BilliardsVectorEnv

if TYPE_CHECKING:
    import gymnasium

__all__ = ["SB3VecEnv"]


class SB3VecEnv(VecEnv):
    """``num_envs`` planning episodes as an SB3 ``VecEnv``; keyword arguments are
    :class:`cueball.env.BilliardsVectorEnv`'s (``task``, ``obs``, ``family``, ``balls``, ...)."""

    def __init__(self, num_envs: int = 8, **env_kwargs: Any) -> None:
        self.venv = BilliardsVectorEnv(num_envs=num_envs, **env_kwargs)
        super().__init__(self.venv.num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self._actions: np.ndarray | None = None
        self._started = False

    # -- the VecEnv API ---------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        seeds = None if all(s is None for s in self._seeds) else [
            int(np.random.SeedSequence().entropy % 2**32) if s is None else int(s)
            for s in self._seeds]
        if any(self._options):
            self.venv.reset(options=self._options[0])  # refused by the env with one line
        obs, info = self.venv.reset(seed=seeds)
        self.reset_infos = [self._one_info(info, i) for i in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        self._started = True
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        final = info["final_info"]
        infos = []
        for i in range(self.num_envs):
            one = self._one_info(final, i)
            one["terminal_observation"] = info["final_obs"][i]
            one["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            infos.append(one)
        self.reset_infos = [self._one_info(info, i) for i in range(self.num_envs)]
        return obs, rewards.astype(np.float32), terminated | truncated, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        values = self.venv.get_attr(attr_name)
        return [values[i] for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self.venv.set_attr(attr_name, value)  # one configuration for every env: render_px only

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        values = self.venv.call(method_name, *method_args, **method_kwargs)
        return [values[i] for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gymnasium.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]  # no Gymnasium wrappers inside

    def get_images(self) -> list[np.ndarray | None]:
        frames = self.venv.render()
        return [None] * self.num_envs if frames is None else list(frames)

    def aim_actions(self) -> np.ndarray:
        """The tasks' geometric first guesses for the current episodes, ``(num_envs, 2)``
        (:meth:`cueball.env.BilliardsVectorEnv.aim_actions`): the heuristic baseline."""
        return self.venv.aim_actions()

    # -- helpers ----------------------------------------------------------------------------
    @staticmethod
    def _one_info(info: dict, i: int) -> dict:
        """Env ``i``'s own info of a batched one laid out as Gymnasium's (a reset's
        ``target_px``, or a step's ``final_info``): the keys env ``i`` has, unbatched."""
        return {k: v[i] for k, v in info.items()
                if not k.startswith("_") and k not in ("final_obs", "final_info")
                and info[f"_{k}"][i]}
