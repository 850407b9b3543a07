"""cueball.service, the core of ``cueball serve`` without the web: it imports no web framework
(run in a fresh interpreter with them blocked, it still validates and plans), and its answers
are the library's and the server's (tests/test_serve.py drives the same functions over HTTP)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cueball.service import BadRequest, Limits, Predictors, parse_world, plan_push, sample
from cueball.world import World

WEB = ("fastapi", "starlette", "pydantic", "pydantic_core", "uvicorn", "httpx")
SERVICE = Path(__file__).resolve().parents[1] / "src" / "cueball" / "service.py"

CORE_ALONE = f"""
import json, sys
for name in {WEB!r}:
    sys.modules[name] = None  # any import of them now raises ImportError
from cueball.service import BadRequest, Limits, Predictors, parse_world, plan_push, sample
from cueball.world import World

try:
    parse_world({{"positions": [[1, 2]]}}, Limits())
    bad = None
except BadRequest as exc:
    bad = [str(exc), exc.status]
world = World.from_dict(sample("rect", 1, 11, Limits())["world"])
lo, hi = world.table.bounds
target = [float(lo[0] + hi[0]) / 2, float(lo[1] + hi[1]) / 2]
shot = plan_push(Predictors([]), world, "reach", 0, target, None, "cv", 0)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in {WEB!r}
                and sys.modules[m] is not None)
print(json.dumps({{"bad": bad, "world": world.to_dict(), "target": target, "loaded": loaded,
                  "force": shot["force"], "score": shot["score"]}}))
"""


def test_the_core_imports_no_web_framework_anywhere():
    tree = ast.parse(SERVICE.read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert names and not [n for n in names if n.split(".")[0] in WEB]


def test_the_core_validates_and_plans_with_the_web_frameworks_blocked():
    run = subprocess.run([sys.executable, "-c", CORE_ALONE], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout.splitlines()[-1])
    message, status = out["bad"]
    assert message.startswith("bad world: ") and "\n" not in message and status == 400
    assert out["loaded"] == []
    # the shot is the one planned here, with everything importable (plans are seeded)
    world = World.from_dict(out["world"])
    here = plan_push(Predictors([]), world, "reach", 0, out["target"], None, "cv", 0)
    assert out["force"] == here["force"] and out["score"] == here["score"]
    assert out["score"]["hit_25"] and out["score"]["min_distance"] <= 25


def test_limits_and_requests_are_checked_without_a_server():
    limits = Limits(max_balls=2)
    with pytest.raises(BadRequest, match="balls must be in 1..2"):
        sample("rect", 3, 0, limits)
    world = World.from_dict(sample("rect", 2, 5, limits)["world"])
    crowd = {**world.to_dict(), "positions": [[100.0, 100.0]] * 3}
    with pytest.raises(BadRequest, match="too many balls: 3 > 2"):
        parse_world(crowd, limits)
    preds = Predictors([])
    with pytest.raises(BadRequest, match="unknown model") as exc:
        preds["nope"]  # noqa: B018
    assert exc.value.status == 404
    with pytest.raises(BadRequest, match="not a learned model"):
        preds.learned("cv")
    with pytest.raises(BadRequest, match="differ"):
        plan_push(preds, world, "intercept", 0, None, 0, "cv", 0)
    assert np.array_equal(parse_world(world.to_dict(), limits).positions, world.positions)


def test_a_pot_request_names_the_object_ball_and_the_target():
    """The task's needs decide what a request must name; a pot shot planned with the Oracle on a
    hand-made straight pot sends the object ball to the target."""
    from cueball.tasks import TASKS

    world = World.from_dict({"table": {"vertices": [[0, 0], [600, 0], [600, 400], [0, 400]]},
                             "positions": [[100, 200], [300, 200]], "radii": [25, 25]})
    preds = Predictors([])
    with pytest.raises(BadRequest, match="pot needs target_ball"):
        plan_push(preds, world, "pot", 0, [450, 230], None, "oracle", 0)
    with pytest.raises(BadRequest, match="pot needs a target point"):
        plan_push(preds, world, "pot", 0, None, 1, "oracle", 0)
    shot = plan_push(preds, world, "pot", 0, [450, 230], 1, "oracle", 0)
    assert shot["score"]["contact_frame"] is not None and shot["score"]["hit_10"]
    assert shot["outcome"].startswith("object ball closest")
    assert set(TASKS["pot"].needs) == {"target", "target_ball"}


def test_a_cancelled_plan_stops_before_it_starts_and_between_generations():
    """Issue 30, item 11: the planner polls the cancel flag once per CMA-ES generation."""
    from cueball.service import Cancel, Cancelled

    world = World.from_dict(sample("rect", 1, 3, Limits())["world"])
    target = list(np.mean(world.table.bounds, axis=0))
    gone = Cancel()
    gone.set()
    with pytest.raises(Cancelled):
        plan_push(Predictors([]), world, "reach", 0, target, None, "cv", 0, cancel=gone)

    class AfterThree(Cancel):
        polls = 0

        def update(self, n=1):
            self.polls += 1
            if self.polls == 3:
                self.set()
            super().update(n)

    late = AfterThree()
    with pytest.raises(Cancelled):
        plan_push(Predictors([]), world, "reach", 0, target, None, "cv", 0, cancel=late)
    assert late.polls == 3  # stopped at the third generation of ten
    whole = plan_push(Predictors([]), world, "reach", 0, target, None, "cv", 0, cancel=Cancel())
    assert whole == plan_push(Predictors([]), world, "reach", 0, target, None, "cv", 0) | {
        "seconds": whole["seconds"]}


def test_a_plan_too_costly_for_the_server_is_refused():
    from cueball.service import check_plan

    ring = [[600 + 540 * np.cos(a), 600 + 540 * np.sin(a)]
            for a in np.linspace(0, 2 * np.pi, 64, endpoint=False)]
    spots = [[600 + 250 * np.cos(a), 600 + 250 * np.sin(a)] for a in np.linspace(0, 6, 6)]
    world = World.from_dict({"table": {"vertices": ring}, "positions": spots})
    with pytest.raises(BadRequest, match="too costly to plan: 6 balls x 64 table vertices"):
        check_plan(world, 0, 0, Limits())
    check_plan(world.replace(positions=world.positions[:1], radii=world.radii[:1],
                             masses=world.masses[:1], velocities=world.velocities[:1],
                             forces=world.forces[:1], ball_colors=world.ball_colors[:1]),
               0, 0, Limits())  # one ball: 64 <= 96
