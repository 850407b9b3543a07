"""A Gymnasium environment over the simulator: ``cueball/Billiards-v0`` (needs the ``gym`` extra).

Importing this module registers the id, so::

    import gymnasium
    import cueball.env  # registers cueball/Billiards-v0
    env = gymnasium.make("cueball/Billiards-v0", family="rect", balls=2)
    # or, without the import: gymnasium.make("cueball.env:cueball/Billiards-v0")

One episode is one push, the paper's reach task (section 6): ``reset`` samples a world of
``family`` with ``balls`` balls at rest and a target point > 50 px from the pushed ball; the
action is the force on ball 0 (the balls of a sampled world are exchangeable), a
``Box(-1, 1, (2,))`` read as ``(angle / pi, magnitude)`` with the magnitude mapped linearly from
[-1, 1] onto the force range [30 000, 80 000] N (the planner's own parametrisation); ``step``
simulates ``horizon`` frames
exactly and ends the episode. The reward is minus the closest distance (px) of the ball's true
trajectory to the target, divided by 100; ``info`` has that distance, the 10/25/50 px hit flags
and the trajectory.

Observations are dicts: ``frame`` -- the table rendered by the one renderer as an
``(image_px, image_px, 3)`` uint8 image, the table's bounding square fitted to the image -- and
``target`` -- the target's position in that image, in [0, 1]^2 (x right, y down). Every random
draw comes from the generator ``reset(seed=...)`` seeds, so twin episodes from one seed are
identical. ``render()`` (``render_mode="rgb_array"``) draws the current state larger, with the
last push's trail.
"""

from __future__ import annotations

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ModuleNotFoundError as exc:  # an optional extra
    raise ModuleNotFoundError("cueball.env needs gymnasium: pip install 'cueball[gym]' (or "
                              "pip install gymnasium)") from exc

from cueball.physics import PhysicsConfig
from cueball.plan import PlanConfig
from cueball.tasks import Trial, execute, force_of, sample_trial

ENV_ID = "cueball/Billiards-v0"


class BilliardsEnv(gymnasium.Env):
    """The reach task as a one-step episode (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(self, family: str = "rect", balls: int = 1, horizon: int = 65,
                 image_px: int = 64, render_px: int = 256, render_mode: str | None = None,
                 physics: PhysicsConfig | None = None) -> None:
        if int(balls) < 1:
            raise ValueError(f"need balls >= 1, got {balls}")
        if int(horizon) < 1:
            raise ValueError(f"horizon must be >= 1 frame, got {horizon}")
        if int(image_px) < 8 or int(render_px) < 8:
            raise ValueError("image_px and render_px must be >= 8")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.family, self.balls = family, int(balls)
        self.cfg = PlanConfig(task="reach", family=family, horizon=int(horizon))
        self.physics = physics or PhysicsConfig()
        self.image_px, self.render_px = int(image_px), int(render_px)
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = spaces.Dict({
            "frame": spaces.Box(0, 255, (self.image_px, self.image_px, 3), dtype=np.uint8),
            "target": spaces.Box(0.0, 1.0, (2,), dtype=np.float32),
        })
        self._trial: Trial | None = None
        self._positions: np.ndarray | None = None  # current ball centres (N, 2)
        self._trail: np.ndarray | None = None  # the last push's trajectory (T+1, N, 2)

    # -- helpers ----------------------------------------------------------------------------
    def _window(self) -> tuple[np.ndarray, float]:
        """Top-left corner and side (world px) of the square the table is fitted into."""
        v = self._trial.world.table.vertices
        lo, hi = v.min(0), v.max(0)
        side = float((hi - lo).max()) * 1.04 + 8.0
        return (lo + hi) / 2 - side / 2, side

    def _draw(self, px: int, trail: np.ndarray | None = None) -> np.ndarray:
        import torch

        from cueball.render import Scene, render_frames, to_uint8

        origin, side = self._window()
        scene = Scene.from_worlds([self._trial.world], positions=self._positions[None])
        kw = {}
        if trail is not None:
            kw = {"trails": torch.as_tensor(np.transpose(trail, (1, 0, 2))[None]),
                  "trail_alpha": torch.full((1, trail.shape[1], trail.shape[0]), 0.6,
                                            dtype=torch.float64)}
        img = render_frames(scene, side / px, origin=origin, size=(side, side), **kw)
        return to_uint8(img[:, :, :px, :px])[0]

    def _obs(self) -> dict:
        origin, side = self._window()
        target = np.clip((self._trial.target - origin) / side, 0.0, 1.0)
        return {"frame": self._draw(self.image_px), "target": target.astype(np.float32)}

    def force(self, action) -> np.ndarray:
        """The force (N) an action means: ``(angle / pi, magnitude in [-1, 1])``."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"an action is 2 finite numbers in [-1, 1], got {action!r}")
        a = np.clip(a, -1.0, 1.0)
        return force_of(np.array([a[0], (a[1] + 1) / 2]), self.cfg)

    # -- the Gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._trial = sample_trial(self.cfg, self.np_random, self.balls)
        self._positions = self._trial.world.positions.copy()
        self._trail = None
        return self._obs(), {"target_px": self._trial.target.copy()}

    def step(self, action):
        if self._trial is None:
            raise RuntimeError("call reset() before step()")
        if self._trail is not None:
            raise RuntimeError("the episode has ended (one push per episode); call reset()")
        force = self.force(action)
        outcome = execute(self.cfg, self._trial, force, self.physics)
        self._trail = outcome.pop("true_trajectory")
        self._positions = self._trail[-1].copy()
        reward = -float(outcome["min_distance"]) / 100.0
        info = {**outcome, "force": force, "trajectory": self._trail}
        return self._obs(), reward, True, False, info

    def render(self):
        if self.render_mode != "rgb_array" or self._trial is None:
            return None
        return self._draw(self.render_px, self._trail)


gymnasium.register(id=ENV_ID, entry_point="cueball.env:BilliardsEnv")
