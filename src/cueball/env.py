"""A Gymnasium environment over the simulator: ``cueball/Billiards-v0`` (needs the ``gym`` extra).

Importing this module registers the id (without the import:
``gymnasium.make("cueball.env:cueball/Billiards-v0")``):

>>> import gymnasium
>>> import numpy as np
>>> import cueball.env  # registers cueball/Billiards-v0
>>> env = gymnasium.make("cueball/Billiards-v0", family="rect", balls=1)  # reach, by default
>>> obs, info = env.reset(seed=0)
>>> obs["frame"].shape, obs["frame"].dtype  # the table drawn by the renderer
((64, 64, 3), dtype('uint8'))
>>> obs["target"].round(1)  # the target in the image, in [0, 1]^2
array([0.9, 0.4], dtype=float32)
>>> action = np.array([0.0, 1.0], dtype=np.float32)  # angle 0 (push right), full force
>>> obs, reward, terminated, truncated, info = env.step(action)
>>> terminated, truncated, info["force"].tolist(), info["trajectory"].shape
(True, False, [80000.0, 0.0], (66, 1, 2))
>>> reward == -info["min_distance"] / 100
True

One episode is one push, a planning task of docs/planning.md (``task``): ``reach`` (the paper's,
section 6) -- ``reset`` samples a world of ``family`` with ``balls`` balls at rest and a target
point > 50 px from the pushed ball; ``bank`` -- the same, but only the trajectory after the
ball's first wall contact counts; ``intercept`` -- ball 1 is moving (observed for ``context`` frames
up to the push) and is to be hit; ``pot`` -- ball 0 is to send ball 1 (at rest) to the target
(any task of :data:`cueball.tasks.TASKS`). The action is the force on ball 0 (the balls of a sampled
world are exchangeable), a ``Box(-1, 1, (2,))`` read as ``(angle / pi, magnitude)`` with the
magnitude mapped linearly from [-1, 1] onto the force range [30 000, 80 000] N (the planner's own
parametrisation; an action outside the box is a ``ValueError``, not clipped: :func:`check_actions`);
``step`` simulates ``horizon`` frames (default: the task's, reach 65, bank 65, intercept 40, pot 80)
exactly and ends the episode. The reward is minus the task's score distance (px) divided by 100: the
closest approach of the ball's true trajectory to the target (bank: after its first wall contact; a
bank shot that meets no wall scores the table's diagonal; intercept: 0 once the balls touch; pot:
the object ball's, after the cue ball meets it, else the diagonal); ``info`` has that distance
(NaN where the task gives none: a bank shot that meets no wall), the 10/25/50 px hit flags, the
task's own outcome fields (``collided``, ``wall_contact_frame``, ``contact_frame``: -1 for a
contact that never came, so that every key keeps one type and Gymnasium's vector envs can batch
it), the force and the trajectory.

Observations (``obs``) are dicts. ``"pixels"`` (default): ``frame`` -- the table rendered by the
one renderer as an ``(image_px, image_px, 3)`` uint8 image, the table's bounding square fitted
to the image -- and ``target`` -- the target's position in that image, in [0, 1]^2 (x right, y
down; intercept: the target ball's centre); intercept adds ``frames_before`` ``(context - 1,
image_px, image_px, 3)``, the frames observed before the push, oldest first, so the target's
motion can be seen. ``"state"``, for state-based baselines: ``positions`` and ``velocities``
``(balls, 2)`` (world px, px per frame), ``radii`` ``(balls,)``, ``table`` ``(MAX_VERTICES, 2)``
vertices (counter-clockwise, y down, padded with zeros) with ``table_mask``, and ``target`` (world
px).
Every random draw comes from the generator ``reset(seed=...)`` seeds, so twin episodes from one
seed are identical. ``render()`` (``render_mode="rgb_array"``) draws the current state larger,
with the last push's trail.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ModuleNotFoundError as exc:  # an optional extra
    raise ModuleNotFoundError("cueball.env needs gymnasium: pip install 'cueball[gym]' (or "
                              "pip install gymnasium)") from exc

from cueball.batch import WorldBatch
from cueball.checks import check_int
from cueball.families import SIDE_RANGES
from cueball.observations import (
    FAST,
    MAX_VERTICES,
    OBS_KINDS,
    VECTOR_BOUND,
    draw_state,
    observe,
    observe_trials,
    table_layers,
    target_points,
    vector_size,
    views,
)
from cueball.physics import MAX_FRAMES, PhysicsConfig
from cueball.tasks import (
    TASKS,
    TaskConfig,
    Trial,
    aim_direction,
    execute,
    execute_all,
    force_of,
    sample_trial,
    sample_trials,
)
from cueball.world import MAX_BALLS

if TYPE_CHECKING:
    import numpy.typing as npt

ENV_ID = "cueball/Billiards-v0"
__all__ = ["ENV_ID", "OBS_KINDS", "BilliardsEnv", "BilliardsVectorEnv", "check_actions",
           "check_options", "draw_state", "observe", "observe_trials", "table_layers"]

ACTION_SLACK = 1e-6
"""How far outside [-1, 1] an action may lie and be taken (float32 rounding), clipped."""


def check_actions(actions: npt.ArrayLike, shape: tuple[int, ...]) -> np.ndarray:
    """``actions`` as float64 of ``shape``, each number real, finite and in [-1, 1] (within
    :data:`ACTION_SLACK`): anything else is a ``ValueError``, never silently clipped (SB3 and
    Gymnasium's ``ClipAction`` clip a policy's samples before they reach an env)."""
    raw = np.asarray(actions)
    what = "an action is 2" if len(shape) == 1 else f"actions are {shape}"
    if raw.dtype.kind not in "iuf" or raw.shape != shape:
        raise ValueError(f"{what} real numbers in [-1, 1], got {raw.dtype} of shape {raw.shape}")
    a = raw.astype(np.float64)
    if not np.all(np.isfinite(a)) or np.abs(a).max() > 1 + ACTION_SLACK:
        raise ValueError(f"{what} finite numbers in [-1, 1], got {actions!r}")
    return np.clip(a, -1.0, 1.0)


def check_options(options: dict | None) -> None:
    """``reset(options=...)`` takes none yet: ``None`` or ``{}``, else a ``ValueError``."""
    if options is not None and (not isinstance(options, dict) or options):
        raise ValueError(f"reset takes no options, got {options!r}")


def _spaces(cfg: TaskConfig, obs: str, balls: int, px: int) -> spaces.Space:
    if obs == "state":
        # Sampled tables lie in [0, largest side]^2; a push gives at most F_max / m px per
        # frame and a collision of equal balls at most sqrt(2) times that.
        far, fast = 2.0 * max(hi for _, hi in SIDE_RANGES.values()), FAST
        return spaces.Dict({
            "positions": spaces.Box(0.0, far, (balls, 2), dtype=np.float32),
            "velocities": spaces.Box(-fast, fast, (balls, 2), dtype=np.float32),
            "radii": spaces.Box(0.0, far, (balls,), dtype=np.float32),
            "table": spaces.Box(0.0, far, (MAX_VERTICES, 2), dtype=np.float32),
            "table_mask": spaces.MultiBinary(MAX_VERTICES),
            "target": spaces.Box(0.0, far, (2,), dtype=np.float32)})
    if obs == "vector":
        return spaces.Box(-VECTOR_BOUND, VECTOR_BOUND, (vector_size(balls),), dtype=np.float32)
    d = {"frame": spaces.Box(0, 255, (px, px, 3), dtype=np.uint8),
         "target": spaces.Box(0.0, 1.0, (2,), dtype=np.float32)}
    context = cfg.spec.context(cfg)
    if context > 1:
        d["frames_before"] = spaces.Box(0, 255, (context - 1, px, px, 3), dtype=np.uint8)
    return spaces.Dict(d)


def aim_action(cfg: TaskConfig, trial: Trial) -> np.ndarray:
    """The task's geometric first guess (:meth:`cueball.tasks.Task.aim`: reach straight at the
    target, bank at its mirror image, intercept leading the moving ball, pot at the ghost ball)
    as an action ``(2,)`` float32 at the middle of the force range -- the planner's aimed start,
    a baseline for a learned policy."""
    d = aim_direction(cfg, trial)
    if d is None:  # no guess: straight at the task's point
        d = cfg.spec.target_point(trial, trial.world.positions) - trial.world.positions[trial.ball]
    return np.array([np.arctan2(d[1], d[0]) / np.pi, 0.0], np.float32)


def _index(obs, i: int):
    """Episode ``i``'s observation of batched observations (a dict of arrays, or one array)."""
    return obs[i] if isinstance(obs, np.ndarray) else {k: v[i] for k, v in obs.items()}


NO_FRAME = -1
"""An info's frame field (``wall_contact_frame``, ``contact_frame``) when it never happened."""


def _info(outcome: dict) -> dict:
    """A scored push as an env ``info``: one type per key whatever happened, as Gymnasium's
    vector envs need to batch it -- a frame that never came is :data:`NO_FRAME`, a missing
    score distance NaN, and ``collided`` only where the task has it."""
    out = {}
    for k, v in outcome.items():
        if v is None and k.endswith("_frame"):
            v = NO_FRAME
        elif v is None and k == "min_distance":
            v = float("nan")
        elif v is None:
            continue
        out[k] = v
    return out


def _reward(trial: Trial, outcome: dict) -> float:
    """Minus the score distance / 100; a bank shot that meets no wall scores the diagonal."""
    d = outcome["min_distance"]
    if d is None:
        lo, hi = trial.world.table.bounds
        d = float(np.linalg.norm(hi - lo))
    return -float(d) / 100.0


class BilliardsEnv(gymnasium.Env):
    """One planning task as a one-step episode (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(self, family: str = "rect", balls: int | None = None,
                 horizon: int | None = None, image_px: int = 64, render_px: int = 256,
                 render_mode: str | None = None, physics: PhysicsConfig | None = None,
                 task: str = "reach", obs: str = "pixels") -> None:
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; choose from {', '.join(TASKS)}")
        if obs not in OBS_KINDS:
            raise ValueError(f"unknown obs {obs!r}; choose from {', '.join(OBS_KINDS)}")
        least = TASKS[task].balls
        balls = least if balls is None else balls
        if int(balls) < least:
            raise ValueError(f"need balls >= {least} for {task}, got {balls}")
        check_int("balls", balls, least, MAX_BALLS)
        if horizon is not None:
            check_int("horizon (frames)", horizon, 1, MAX_FRAMES)
        check_int("image_px", image_px, 8, 1024)
        check_int("render_px", render_px, 8, 4096)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.family, self.balls, self.task, self.obs = family, int(balls), task, obs
        self.cfg = TaskConfig(task=task, family=family,
                              horizon=0 if horizon is None else int(horizon), balls=self.balls)
        self.physics = physics or PhysicsConfig()
        self.image_px, self.render_px = int(image_px), int(render_px)
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = _spaces(self.cfg, obs, self.balls, self.image_px)
        self._trial: Trial | None = None
        self._positions: np.ndarray | None = None  # current ball centres (N, 2)
        self._velocities: np.ndarray | None = None  # and velocities (N, 2)
        self._trail: np.ndarray | None = None  # the last push's trajectory (T+1, N, 2)

    # -- helpers ----------------------------------------------------------------------------
    def _view(self) -> tuple[np.ndarray, float]:
        """Top-left corner and side (world px) of the square the table is fitted into."""
        origin, side = views(WorldBatch.of([self._trial.world]))
        return origin[0], float(side[0])

    def _draw(self, px: int, trail: np.ndarray | None = None) -> np.ndarray:
        return draw_state(self._trial.world, self._positions, px, trail)

    def _obs(self) -> dict | np.ndarray:
        obs = observe_trials(self.task, [self._trial], self._positions[None],
                             self._velocities[None], self.obs, self.image_px,
                             before=self._trail is None)
        return _index(obs, 0)

    def force(self, action: npt.ArrayLike) -> np.ndarray:
        """The force (N) an action means: ``(angle / pi, magnitude in [-1, 1])``."""
        a = check_actions(action, (2,))
        return force_of(np.array([a[0], (a[1] + 1) / 2]), self.cfg)

    def aim_action(self) -> np.ndarray:
        """:func:`aim_action` of the current episode."""
        if self._trial is None:
            raise RuntimeError("call reset() before aim_action()")
        return aim_action(self.cfg, self._trial)

    # -- the Gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict | np.ndarray, dict]:
        check_options(options)
        super().reset(seed=seed)
        self._trial = sample_trial(self.cfg, self.np_random, self.balls)
        self._positions = self._trial.world.positions.copy()
        self._velocities = self._trial.world.velocities.copy()
        self._trail = None
        target = target_points(self.task, [self._trial], self._positions[None])[0]
        return self._obs(), {"target_px": target}

    def step(self, action: npt.ArrayLike) -> tuple[dict | np.ndarray, float, bool, bool, dict]:
        if self._trial is None:
            raise RuntimeError("call reset() before step()")
        if self._trail is not None:
            raise RuntimeError("the episode has ended (one push per episode); call reset()")
        force = self.force(action)
        outcome = execute(self.cfg, self._trial, force, self.physics)
        self._trail = outcome.pop("true_trajectory")
        self._velocities = outcome.pop("true_velocities")
        self._positions = self._trail[-1].copy()
        reward = _reward(self._trial, outcome)
        info = {**_info(outcome), "force": force, "trajectory": self._trail}
        return self._obs(), reward, True, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._trial is None:
            return None
        return self._draw(self.render_px, self._trail)


class BilliardsVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` episodes stepped together: one batched simulation and scoring of the pushes
    and batched renders per step, each episode's table drawn once under both its observations,
    and the next episodes drawn together (:func:`cueball.tasks.sample_trials`: one-ball reach and
    bank on rectangle families skip the general world sampler) -- the same worlds, pushes,
    rewards and observations as ``num_envs``
    :class:`BilliardsEnv` instances; sub-environment i reset with seed ``s + i`` -- or the i-th
    of a list of seeds -- behaves exactly as ``BilliardsEnv`` reset with that seed).

    Episodes are one push long, so every step ends every episode, and the vector environment
    resets them in the same step (``AutoresetMode.SAME_STEP``): ``step`` returns the first
    observation of the next episodes, and its ``info`` is laid out as Gymnasium's
    ``SyncVectorEnv`` lays it out: ``info["final_obs"]`` an object array of each ended episode's
    own last observation, ``info["final_info"]`` their infos batched key by key, every key with
    its ``"_key"`` mask (``target_px`` too). (With NEXT_STEP, every
    second step of a one-step environment would be a reset with reward 0.)"""

    metadata = {"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP,
                "render_modes": ["rgb_array"]}

    def __init__(self, num_envs: int = 1, family: str = "rect", balls: int | None = None,
                 horizon: int | None = None, image_px: int = 64,
                 physics: PhysicsConfig | None = None, task: str = "reach",
                 obs: str = "pixels", render_mode: str | None = None,
                 render_px: int = 256) -> None:
        from gymnasium.vector.utils import batch_space

        if isinstance(num_envs, bool) or int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.num_envs = int(num_envs)
        self._proto = BilliardsEnv(family=family, balls=balls, horizon=horizon,
                                   image_px=image_px, physics=physics, task=task, obs=obs,
                                   render_mode=render_mode, render_px=render_px)
        self.render_mode, self.render_px = render_mode, self._proto.render_px
        self.cfg, self.physics, self.obs = self._proto.cfg, self._proto.physics, obs
        self.balls, self.image_px = self._proto.balls, self._proto.image_px
        self.single_action_space = self._proto.action_space
        self.single_observation_space = self._proto.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs: list[np.random.Generator] | None = None
        self._trials: list[Trial] = []
        self._layer = None  # the episodes' tables as drawn (pixels), under every observation
        self._batch = None  # and their worlds' WorldBatch

    def _new_episodes(self) -> tuple[dict | np.ndarray, dict]:
        self._trials = sample_trials(self.cfg, self._rngs, self.balls)
        self._batch = WorldBatch.of([t.world for t in self._trials])  # physics and drawing
        pos, vel = self._batch.positions, self._batch.velocities  # one ball count: no padding
        if self.obs == "pixels":  # each episode's table is drawn once, under both observations
            self._layer = table_layers(self._batch, self.image_px)
        obs = observe_trials(self.cfg.task, self._trials, pos, vel, self.obs, self.image_px,
                             layer=self._layer, batch=self._batch)
        info: dict = {}
        for i, target in enumerate(target_points(self.cfg.task, self._trials, pos)):
            info = self._add_info(info, {"target_px": target}, i)  # as SyncVectorEnv's
        return obs, info

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None
              ) -> tuple[dict | np.ndarray, dict]:
        from gymnasium.utils import seeding

        check_options(options)
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"need {self.num_envs} seeds, got {len(seeds)}")
        if seed is not None or self._rngs is None:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        return self._new_episodes()

    def step(self, actions: npt.ArrayLike
             ) -> tuple[dict | np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        if not self._trials:
            raise RuntimeError("call reset() before step()")
        a = check_actions(actions, (self.num_envs, 2))
        forces = force_of(np.stack([a[:, 0], (a[:, 1] + 1) / 2], -1), self.cfg)
        outcomes = execute_all(self.cfg, self._trials, list(forces), self.physics, self._batch)
        trails = [o.pop("true_trajectory") for o in outcomes]
        final_vel = np.stack([o.pop("true_velocities") for o in outcomes])
        final_obs = observe_trials(self.cfg.task, self._trials,
                                   np.stack([tr[-1] for tr in trails]), final_vel, self.obs,
                                   self.image_px, before=False, layer=self._layer,
                                   batch=self._batch, overwrite_layer=True)  # its last use
        rewards = np.array([_reward(t, o) for t, o in zip(self._trials, outcomes, strict=True)])
        obs, info = self._new_episodes()
        for i, (o, force, trail) in enumerate(zip(outcomes, forces, trails, strict=True)):
            # As SyncVectorEnv: final_obs an object array of each episode's own observation,
            # final_info the single envs' infos batched, each key with its "_key" mask.
            info = self._add_info(info, {"final_obs": _index(final_obs, i), "final_info": {
                **_info(o), "force": force, "trajectory": trail}}, i)
        done = np.ones(self.num_envs, bool)
        return obs, rewards, done, np.zeros(self.num_envs, bool), info

    def aim_actions(self) -> np.ndarray:
        """:func:`aim_action` of every current episode, ``(num_envs, 2)``."""
        if not self._trials:
            raise RuntimeError("call reset() before aim_actions()")
        return np.stack([aim_action(self.cfg, t) for t in self._trials])

    EPISODE_METHODS = ("reset", "step", "render", "close", "aim_action")
    """What :meth:`call` refuses: the sub-environments' episodes are this env's own."""

    def call(self, name: str, *args, **kwargs) -> tuple:
        """As ``SyncVectorEnv.call``, for what every sub-environment shares -- its configuration
        and methods of it (``cfg``, ``balls``, ``obs``, ``image_px``, the spaces, ``force``): one
        result per sub-environment. Episode methods (:attr:`EPISODE_METHODS`) are refused: the
        episodes are stepped here, together."""
        if name in self.EPISODE_METHODS:
            raise ValueError(f"call({name!r}): the native vector env steps its episodes "
                             f"together; use its own {name}()")
        value = getattr(self._proto, name)
        return tuple(value(*args, **kwargs) if callable(value) else value
                     for _ in range(self.num_envs))

    def get_attr(self, name: str) -> tuple:
        """As ``SyncVectorEnv.get_attr``: the attribute of every sub-environment."""
        return self.call(name)

    SETTABLE = ("render_px",)
    """What :meth:`set_attr` may change: settings that change neither the spaces nor the
    episodes (the rest are fixed when the vector env is made)."""

    def set_attr(self, name: str, values: object) -> None:
        """As ``SyncVectorEnv.set_attr`` (one value for every sub-environment, or a list of
        ``num_envs``), for :attr:`SETTABLE`; the sub-environments share one configuration, so a
        list must hold one value. Anything else is refused with one line (make a new vector
        env with other settings)."""
        if name not in self.SETTABLE:
            raise ValueError(f"set_attr({name!r}): the native vector env's sub-environments share "
                             "one configuration, fixed when it is made; make a new vector env "
                             f"with other settings (settable: {', '.join(self.SETTABLE)})")
        if isinstance(values, list | tuple):
            if len(values) != self.num_envs:
                raise ValueError(f"set_attr({name!r}) needs {self.num_envs} values, got "
                                 f"{len(values)}")
            if any(v != values[0] for v in values):
                raise ValueError(f"set_attr({name!r}): the sub-environments share one "
                                 f"configuration; got different values {list(values)!r}")
            values = values[0]
        check_int(name, values, 8, 4096)
        self._proto.render_px = self.render_px = int(values)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Every sub-environment's current state as :meth:`BilliardsEnv.render` draws it (the
        episodes begun by the last step or reset: no trail yet), a tuple as Gymnasium's
        ``SyncVectorEnv.render`` gives; None without ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array" or not self._trials:
            return None
        return tuple(draw_state(t.world, t.world.positions, self.render_px)
                     for t in self._trials)


gymnasium.register(id=ENV_ID, entry_point="cueball.env:BilliardsEnv",
                   vector_entry_point="cueball.env:BilliardsVectorEnv")
