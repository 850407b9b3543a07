"""A PPO recipe (stable-baselines3) on the planning tasks, from the ``"vector"`` observation: the
recipe of docs/rl.md, run by ``scripts/train_ppo.py`` (needs the ``rl`` extra).

One episode is one push, so the task is a contextual bandit: PPO with ``MlpPolicy`` on
:class:`cueball.sb3.SB3VecEnv`, no wrapper. Every ``eval_every`` steps the deterministic policy
is scored on a fixed set of ``eval_episodes`` fresh episodes (their seeds never train), beside two
baselines on the very same episodes: ``aim`` (the task's geometric first guess,
:func:`cueball.env.aim_action`) and ``random`` (uniform actions). The score is the task's own
distance (reach: the true closest approach, px) and its 10 / 25 / 50 px hit rates.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cueball.checks import check_int, check_number
from cueball.sb3 import SB3VecEnv
from cueball.tasks import TASKS

if TYPE_CHECKING:
    import numpy.typing as npt
    from matplotlib.figure import Figure
    from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs

__all__ = ["PPORecipe", "score_actions", "train_ppo"]

EVAL_SEED_OFFSET = 1_000_000
"""Evaluation episodes are seeded ``seed + EVAL_SEED_OFFSET + i``: never a training seed."""


@dataclass(frozen=True)
class PPORecipe:
    """What a PPO run is: the task, the budget and PPO's settings (saved in its ``curve.json``)."""

    task: str = "reach"
    family: str = "rect"
    steps: int = 200_000
    envs: int = 16
    seed: int = 0
    n_steps: int = 64  # per env and update: envs * n_steps pushes a rollout
    batch_size: int = 256
    n_epochs: int = 10
    learning_rate: float = 3e-4
    log_std_init: float = -1.0  # a policy's first spread: std 0.37 of the [-1, 1] action
    net_arch: tuple[int, ...] = (128, 128)
    eval_every: int = 10_000
    eval_episodes: int = 256

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"unknown task {self.task!r}; choose from {', '.join(TASKS)}")
        check_int("steps", self.steps, 1, 10**9)
        check_int("envs", self.envs, 1, 4096)
        check_int("seed", self.seed, 0, 2**31)
        check_int("n_steps", self.n_steps, 1, 10**6)
        check_int("batch_size", self.batch_size, 2, 10**7)
        check_int("n_epochs", self.n_epochs, 1, 1000)
        check_number("learning_rate", self.learning_rate, 0.0, 1.0, low_open=True)
        check_number("log_std_init", self.log_std_init, -10.0, 2.0)
        check_int("eval_every", self.eval_every, 1, 10**9)
        check_int("eval_episodes", self.eval_episodes, 1, 100_000)


def score_actions(recipe: PPORecipe, act: Callable[[VecEnvObs, SB3VecEnv], npt.ArrayLike],
                  venv: SB3VecEnv | None = None) -> dict:
    """The recipe's evaluation episodes played by ``act(obs, venv) -> actions``: the mean score
    distance (px) and the hit rates (%), one push each."""
    if venv is None:
        venv = SB3VecEnv(recipe.eval_episodes, task=recipe.task, family=recipe.family,
                         obs="vector")
    venv.seed(recipe.seed + EVAL_SEED_OFFSET)
    obs = venv.reset()
    _, rewards, _, infos = venv.step(np.asarray(act(obs, venv), np.float32))
    d = -100.0 * rewards.astype(np.float64)  # the task's distance (bank without a wall: diagonal)
    out = {"mean_px": float(d.mean()), "median_px": float(np.median(d))}
    for p in (10, 25, 50):
        out[f"hit_{p}"] = float(100 * np.mean([i[f"hit_{p}"] for i in infos]))
    return out


def train_ppo(recipe: PPORecipe, out: str | Path,
              progress: Callable[[str], None] = print) -> dict:
    """Train PPO on ``recipe`` and write ``out/curve.json`` (the recipe, the learning curve, the
    baselines), ``out/curve.png`` and ``out/policy.safetensors`` (the policy's weights)."""
    import torch
    from safetensors.torch import save_file
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from cueball.fileio import atomic_write, check_writable, save_figure, write_json

    out = check_writable(out, folder=True)
    out.mkdir(parents=True, exist_ok=True)
    evaluator = SB3VecEnv(recipe.eval_episodes, task=recipe.task, family=recipe.family,
                          obs="vector")
    rng = np.random.default_rng([recipe.seed, 7])
    baselines = {
        "aim": score_actions(recipe, lambda o, v: v.aim_actions(), evaluator),
        "random": score_actions(recipe, lambda o, v: rng.uniform(-1, 1, (len(o), 2)),
                                evaluator)}
    progress(f"baselines: aim {baselines['aim']['mean_px']:.1f} px, random "
             f"{baselines['random']['mean_px']:.1f} px")
    env = SB3VecEnv(recipe.envs, task=recipe.task, family=recipe.family, obs="vector")
    env.seed(recipe.seed)
    model = PPO("MlpPolicy", env, n_steps=recipe.n_steps, batch_size=recipe.batch_size,
                n_epochs=recipe.n_epochs, learning_rate=recipe.learning_rate, gamma=0.0,
                gae_lambda=1.0, ent_coef=0.0, seed=recipe.seed, device="cpu", verbose=0,
                policy_kwargs={"log_std_init": recipe.log_std_init,
                               "net_arch": list(recipe.net_arch)})
    curve: list[dict] = []
    start = time.perf_counter()

    def evaluate() -> None:
        act = lambda o, v: model.predict(o, deterministic=True)[0]  # noqa: E731
        row = {"steps": int(model.num_timesteps), "seconds": time.perf_counter() - start,
               **score_actions(recipe, act, evaluator)}
        curve.append(row)
        progress(f"{row['steps']:>8d} steps  {row['seconds']:6.0f} s  mean {row['mean_px']:6.1f}"
                 f" px  hits {row['hit_10']:.0f} / {row['hit_25']:.0f} / {row['hit_50']:.0f} %")

    class Every(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps // recipe.eval_every > (self.num_timesteps - recipe.envs
                                                           ) // recipe.eval_every:
                evaluate()
            return True

    evaluate()  # the untrained policy
    model.learn(total_timesteps=recipe.steps, callback=Every())
    if curve[-1]["steps"] == model.num_timesteps:  # taken before the rollout's last update
        curve.pop()
    evaluate()  # the policy saved
    result = {"recipe": dataclasses.asdict(recipe), "baselines": baselines, "curve": curve,
              "torch_threads": torch.get_num_threads()}
    weights = {k: v.detach().contiguous() for k, v in model.policy.state_dict().items()}
    atomic_write(out / "policy.safetensors", lambda p: save_file(weights, str(p)))
    write_json(out / "curve.json", result)
    save_figure(curve_figure(result), out / "curve.png")
    return result


def curve_figure(results: dict | Sequence[dict], goal: float | None = None) -> Figure:
    """The learning curves (mean score distance against steps) of one run or several (seeds of
    one recipe), with the first run's baselines as lines and an optional ``goal`` (px)."""
    from cueball.figures import pyplot

    runs = [results] if isinstance(results, dict) else list(results)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for res in runs:
        c = res["curve"]
        ax.plot([r["steps"] for r in c], [r["mean_px"] for r in c], "o-", ms=3,
                label=f"PPO, seed {res['recipe']['seed']}")
    for name, style in (("aim", "--"), ("random", ":")):
        ax.axhline(runs[0]["baselines"][name]["mean_px"], ls=style, color="gray",
                   label=f"{name} baseline")
    if goal is not None:
        ax.axhline(goal, color="tab:red", lw=0.8, label=f"{goal:g} px")
    r = runs[0]["recipe"]
    ax.set(xlabel="environment steps (pushes)", ylabel="mean score distance (px)",
           title=f"PPO on {r['task']} ({r['family']})")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
