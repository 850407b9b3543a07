"""The runnable examples (``>>>``) in the docstrings of the public entry points: a newcomer's
first steps (sample and simulate a world, load a shipped model and imagine, plan a shot, make
the Gymnasium environment) run as written and print what they say."""

from __future__ import annotations

import doctest
import importlib

import pytest

FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE

EXAMPLES = {
    "cueball": [None],  # the package's public face
    "cueball.families": ["sample_world"],
    "cueball.physics": ["simulate"],
    "cueball.predictors": ["get"],
    "cueball.imagination": ["imagine"],
    "cueball.tasks": ["make_trial"],
    "cueball.plan": ["plan_shot", "run_plan"],
    "cueball.env": [None],  # the module docstring
    "cueball.sb3": [None],
}
"""Module -> the objects whose docstrings must hold an example (None: the module's own)."""


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_the_examples_run_as_written(name):
    if name == "cueball.env":
        pytest.importorskip("gymnasium")
    if name == "cueball.sb3":
        from test_rl import require_sb3

        require_sb3()
    module = importlib.import_module(name)
    for attr in EXAMPLES[name]:
        doc = (getattr(module, attr) if attr else module).__doc__ or ""
        assert ">>>" in doc, f"{name}.{attr or '__doc__'} has no example"
    failed, attempted = doctest.testmod(module, optionflags=FLAGS, report=True)
    assert attempted >= len(EXAMPLES[name]), f"{name}: {attempted} examples"
    assert failed == 0, f"{name}: {failed} of {attempted} examples failed (output above)"


def test_the_public_names_are_what_they_name_whatever_was_imported_before():
    """A submodule imported under a public name would shadow it (``cueball.imagine`` was one):
    every name of the public face is its object after all the package's modules are imported."""
    import cueball

    for module in ("imagination", "plan", "physics", "families", "predictors", "tasks", "world"):
        importlib.import_module(f"cueball.{module}")
    for name, (module, attr) in cueball._PUBLIC.items():
        assert getattr(cueball, name) is getattr(importlib.import_module(module), attr), name
