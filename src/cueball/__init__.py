"""cueball: visual predictive models of physics for billiards.

The package's public face, one import away (each name is loaded on first use, so ``import
cueball`` stays light and imports no torch):

>>> import numpy as np
>>> import cueball
>>> world = cueball.sample_world("rect", 2, np.random.default_rng(0))  # a table, 2 pushed balls
>>> cueball.simulate(world, 30).positions.shape  # (worlds, frames + 1, balls, xy), exact
(1, 31, 2, 2)
>>> model = cueball.load("shipped:oc-rect-1b")  # any name the command line takes
>>> model.kind, model.learned
('oc', True)
>>> cueball.imagine(model, [world], 10).shape  # imagined from the push on
(1, 11, 2, 2)
>>> cfg = cueball.PlanConfig(task="reach", population=6, generations=2)
>>> force, record = cueball.plan_shot(cueball.load("cv"), cfg, cueball.make_trial(cfg, 0, 0), 0, 0)
>>> force.shape
(2,)

``cueball.make_env(...)`` makes the Gymnasium environment (``cueball/Billiards-v0``; the ``gym``
extra). The command line (``cueball --help``) does the same work from a shell.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import gymnasium

__version__ = "0.1.0"

_PUBLIC = {
    "load": ("cueball.predictors", "get"),
    "simulate": ("cueball.physics", "simulate"),
    "sample_world": ("cueball.families", "sample_world"),
    "World": ("cueball.world", "World"),
    "Table": ("cueball.world", "Table"),
    "imagine": ("cueball.imagination", "imagine"),
    "PlanConfig": ("cueball.plan", "PlanConfig"),
    "plan_shot": ("cueball.plan", "plan_shot"),
    "make_trial": ("cueball.tasks", "make_trial"),
    "TASKS": ("cueball.tasks", "TASKS"),
}
"""Public name -> (module, attribute): ``load`` is :func:`cueball.predictors.get` (a checkpoint
file or folder, ``shipped:NAME``, ``cv`` or ``oracle``, any of them after ``rollout:`` -> a
predictor)."""

__all__ = ["__version__", "make_env", *_PUBLIC]


def make_env(**kwargs: Any) -> gymnasium.Env:
    """``gymnasium.make("cueball/Billiards-v0", **kwargs)`` (needs the ``gym`` extra): the
    planning tasks as one-push episodes (``cueball.env``)."""
    import gymnasium

    import cueball.env  # noqa: F401 (registers the id)

    return gymnasium.make("cueball/Billiards-v0", **kwargs)


def __getattr__(name: str) -> Any:
    if name in _PUBLIC:
        module, attr = _PUBLIC[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cueball' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
