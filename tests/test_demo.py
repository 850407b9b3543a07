"""`cueball demo` on the shipped checkpoints (tiny planning budget), and its error messages."""

from __future__ import annotations

import json
import re

from cueball.cli import main
from cueball.demo import DemoConfig, run_demo


def test_demo_writes_videos_figures_and_a_summary_that_links_them(tmp_path, monkeypatch):
    import cueball.demo
    import cueball.plan

    loaded, planned = {}, []
    load, plan = cueball.demo.load_predictor, cueball.plan.run_plan

    def spy_load(path, device="cpu"):
        loaded[path] = load(path, device)
        return loaded[path]

    def spy_plan(method, pc, trials, seed, pred, **kw):
        planned.append((pc.task, pred))
        return plan(method, pc, trials, seed, pred, **kw)

    monkeypatch.setattr(cueball.demo, "load_predictor", spy_load)
    monkeypatch.setattr(cueball.plan, "run_plan", spy_plan)
    cfg = DemoConfig(frames=6, reach_shots=2, population=4, generations=2)
    s = run_demo(cfg, tmp_path, log=lambda _: None, progress=False)
    small = loaded["shipped:oc-small-rect-1b"]  # reach plans with the small 1-ball network
    one = loaded["shipped:oc-rect-1b"]  # intercept with the paper's 1-ball OC
    two = loaded["shipped:ioc-rect-3b"]  # pot with the interaction model
    assert [(task, pred is small, pred is one, pred is two) for task, pred in planned] == [
        ("reach", True, False, False), ("intercept", False, True, False),
        ("pot", False, False, True)]
    assert [sh["task"] for sh in s["shots"]] == ["reach", "reach", "intercept", "pot"]
    for sh in s["shots"]:
        assert (tmp_path / sh["video"]).stat().st_size > 0
        assert sh["min_distance_px"] >= 0 and isinstance(sh["hit_25"], bool)
    md = (tmp_path / "summary.md").read_text()
    for link in re.findall(r"\]\(([^)]+)\)", md):
        assert (tmp_path / link).is_file(), link
    page = (tmp_path / "index.html").read_text()  # the summary as a page, videos inline
    assert "<table>" not in md or "<table>" in page
    assert '<video controls preload="metadata" src="imagination/imagination.mp4">' in page
    assert 'src="imagination/trajectories.png"' in page and "<script" not in page
    assert json.loads((tmp_path / "summary.json").read_text())["seed"] == 20_000
    assert set(s["imagination_error_px"]) == {"5"}  # frames 5, 20, 60 that exist
    assert s["models"] == {"reach": "shipped:oc-small-rect-1b",
                           "imagination": "shipped:ioc-rect-3b",
                           "intercept": "shipped:oc-rect-1b", "pot": "shipped:ioc-rect-3b"}
    # Each shot's outcome is its push executed in the simulator: re-checked from the record
    import numpy as np

    from cueball.plan import PlanConfig
    from cueball.tasks import execute, make_trial

    for sh in s["shots"]:
        pc = PlanConfig(task=sh["task"], family=cfg.family)
        out = execute(pc, make_trial(pc, s["seed"], sh["index"]), np.array(sh["force_newtons"]))
        # (the record rounds the force to 1 N: a few hundredths of a px at most)
        assert np.isclose(out["min_distance"], sh["min_distance_px"], atol=0.05)
        assert [out[f"hit_{p}"] for p in (10, 25, 50)] == [sh[f"hit_{p}"] for p in (10, 25, 50)]
        assert out["collided"] == sh["collided"]
        assert all(out[f] == sh[f] for f in pc.spec.outcome_fields)
        assert 30_000 - 1e-6 <= np.linalg.norm(sh["force_newtons"]) <= 80_000 + 1e-6


def test_demo_without_reach_shots_links_only_what_it_wrote(tmp_path):
    cfg = DemoConfig(family="polygon", balls=1, frames=3, reach_shots=0, population=4,
                     generations=1)
    s = run_demo(cfg, tmp_path, log=lambda _: None, progress=False)
    assert [sh["task"] for sh in s["shots"]] == ["intercept"]
    assert not (tmp_path / "reach.png").exists()
    assert "pot" not in s["models"]  # the pot shot is shot on rectangular tables only
    assert s["models"]["intercept"] == "shipped:oc-mixed-1b"  # one ball on polygons: nothing else
    md = (tmp_path / "summary.md").read_text()
    for link in re.findall(r"\]\(([^)]+)\)", md):
        assert (tmp_path / link).is_file(), link
    assert s["models"]["imagination"] == "shipped:oc-mixed-1b"  # polygon tables: the mixed model


def test_demo_on_a_missing_or_wrong_checkpoint_says_how_to_train_one(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert main(["demo", "--out", str(tmp_path / "file")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["demo", "--model", str(tmp_path / "nope.pt"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "cueball train --kind oc" in err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["demo", "--model", str(bad), "--out", str(tmp_path)]) == 2
    assert "cueball train --kind oc" in capsys.readouterr().err


def test_demo_refuses_a_frame_centric_model(tmp_path, capsys):
    from cueball.models import DisplacementNet
    from cueball.train import resolve, save_checkpoint

    run = resolve("fc", "debug", tmp_path)
    path = save_checkpoint(tmp_path / "fc.safetensors", DisplacementNet(run.model), run, 0)
    assert main(["demo", "--model", str(path), "--out", str(tmp_path / "d")]) == 2
    assert "is a fc model" in capsys.readouterr().err


def test_the_missing_checkpoint_hint_names_a_readme_section_that_exists():
    import re
    from pathlib import Path

    from cueball.demo import TRAIN_HINT

    section = re.search(r"README, section '(.+?)'", TRAIN_HINT).group(1)
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert f"## {section}" in readme
