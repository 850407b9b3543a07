"""`cueball reproduce`: the whole pipeline on the debug preset, resumption and stage selection."""

from __future__ import annotations

import dataclasses
import json

import pytest

import cueball.evaluate as ev
from cueball import reproduce as rp
from cueball.checkpoint import read_checkpoint
from cueball.cli import main
from cueball.dataset import BilliardsData
from cueball.stages import sha256


@pytest.fixture(scope="module")
def tiny_test_sets():
    saved = dict(ev.TEST_SETS)
    for name, ts in saved.items():
        ev.TEST_SETS[name] = dataclasses.replace(ts, sequences=3)
    yield
    ev.TEST_SETS.clear()
    ev.TEST_SETS.update(saved)


@pytest.fixture(scope="module")
def done(tmp_path_factory, tiny_test_sets):
    out = tmp_path_factory.mktemp("repro")
    log: list[str] = []
    res = rp.reproduce(out, "debug", progress=False, log=log.append)
    return out, res["stages"], log


def test_every_stage_runs_and_the_report_has_the_papers_numbers(done):
    out, records, log = done
    assert list(records) == [s.name for s in rp.stages(rp.PRESETS["debug"])]
    assert not any("skipped" in line for line in log)
    for rec in records.values():
        for rel, digest in rec["outputs"].items():
            assert sha256(out / rel) == digest
    # the curriculum: 2 balls start from the 1-ball run, 3 from the 2-ball run
    for kind in ("oc", "fc"):
        for n in (2, 3):
            cfg = json.loads((out / "runs" / f"{kind}-{n}b" / "config.json").read_text())
            assert cfg["init"].endswith(f"runs/{kind}-{n - 1}b/model.safetensors")
            assert cfg["data"].endswith(f"data/rect-{n}b")
    # the table-shape models start from the 1-ball rect run, on their own families' data
    for name, data in (("oc-mixed-1b", "mixed-1b"), ("oc-mixed-convex-1b", "mixed-convex-1b")):
        cfg = json.loads((out / "runs" / name / "config.json").read_text())
        assert cfg["init"].endswith("runs/oc-1b/model.safetensors") and cfg["data"].endswith(data)
        assert BilliardsData(out / "data" / data).attrs["family"] == data.removesuffix("-1b")
    from cueball.suite import MODELS

    assert rp.RUNS == MODELS  # the suite reads every run a reproduction trains
    suite = json.loads((out / "suite" / "results.json").read_text())
    assert {"oc-mixed-1b@polygon-1b", "oc-mixed-convex-1b@polygon-concave-1b",
            "oc-1b@polygon-concave-1b"} <= set(suite["results"])
    assert not suite["missing"] and all("checkpoints" not in p for p in suite["models"].values())
    report = (out / "report.md").read_text()
    page = (out / "index.html").read_text()
    assert "<table>" in page and 'src="imagine/oc-1b-rect-large/imagination.gif"' in page
    assert "Table 1" in report and "(5.1°/0.03)" in report  # the paper's OC t+1, beside ours
    assert "(95 / 100 / 100)" in report and "| intercept | rect | oc |" in report
    assert "| bank | rect | oc |" in report and "| reach | polygon | oc |" in report
    assert "| reach | rect-large | oc |" in report
    assert "imagine/oc-1b-rect-large/imagination.gif" in report
    assert "imagine/oc-mixed-1b-polygon/imagination.gif" in report
    assert "imagination.mp4)" not in report  # MP4s are not published: the report links GIFs
    for link in ("imagine/oc-1b-rect-large/imagination.gif",
                 "imagine/oc-mixed-1b-polygon/trajectories.png"):
        assert (out / link).stat().st_size > 0
    assert "oc-mixed-convex-1b@polygon-concave-1b" in report
    for method in rp.METHODS:
        doc = json.loads((out / "plan" / f"reach-{method}.json").read_text())
        assert doc["task"] == "reach" and doc["summary"]["trials"] == 2
    assert {f"plan/{spec.file}" for spec in rp.PLANS} <= {
        str(p.relative_to(out)) for p in (out / "plan").glob("*.json")}
    poly = json.loads((out / "plan" / "reach-polygon-oc.json").read_text())
    assert poly["model"] == "oc-mixed-1b" and poly["config"]["family"] == "polygon"
    assert (out / "plan" / "pot-ioc.png").stat().st_size > 0  # the new model's pot, drawn
    bank = json.loads((out / "plan" / "bank-oc.json").read_text())
    assert bank["task"] == "bank" and "wall_contact" in bank["summary"]


def test_a_rerun_skips_everything_and_a_lost_file_reruns_its_stage_only(done):
    out, _, _ = done
    log: list[str] = []
    res = rp.reproduce(out, "debug", progress=False, log=log.append)
    assert all("skipped" in line for line in log) and not res["ran"]
    (out / "plan" / "reach-cv.json").unlink()
    log.clear()
    rp.reproduce(out, "debug", progress=False, log=log.append)
    ran = [line.split("] ")[1].split(" ")[0] for line in log if line.endswith("...")]
    assert ran[0] == "plan-reach-cv" and set(ran) <= {"plan-reach-cv", "report"}
    assert (out / "plan" / "reach-cv.json").is_file()


def test_a_changed_preset_reruns_what_depends_on_it(done, monkeypatch):
    out, _, _ = done
    steps = {**rp.PRESETS["debug"].steps, "oc-2b": 5}
    monkeypatch.setitem(rp.PRESETS, "debug", dataclasses.replace(rp.PRESETS["debug"],
                                                                steps=steps))
    log: list[str] = []
    res = rp.reproduce(out, "debug", ["train"], progress=False, log=log.append)
    # oc-2b changed, and oc-3b starts from it: both retrain from scratch, not "resume" the
    # finished checkpoints they hold
    assert res["ran"] == ["train-oc-2b", "train-oc-3b"]
    assert sum("starting it afresh" in line for line in log) == 2
    for name, steps in (("oc-2b", 5), ("oc-3b", 4)):
        rows = (out / "runs" / name / "metrics.jsonl").read_text().splitlines()
        assert json.loads(rows[0])["step"] <= 2 and json.loads(rows[-1])["step"] == steps
    # the evaluation used the old models: it is stale now, and a selected later stage says so
    with pytest.raises(ValueError, match="needs evaluate"):
        rp.reproduce(out, "debug", ["report"], progress=False, log=lambda _: None)


def test_an_interrupted_training_stage_resumes_its_own_checkpoint(tmp_path, tiny_test_sets,
                                                                   monkeypatch):
    rp.reproduce(tmp_path, "debug", ["data-rect-1b"], progress=False, log=lambda _: None)
    stage = next(s for s in rp.stages(rp.PRESETS["debug"]) if s.name == "train-oc-1b")
    import cueball.train as tr

    calls = []
    real = tr.train

    def spy(run, out, resume=False, progress=True):
        calls.append(resume)
        return real(run, out, resume=resume, progress=progress)

    monkeypatch.setattr(tr, "train", spy)
    rp.reproduce(tmp_path, "debug", ["train-oc-1b"], progress=False, log=lambda _: None)
    state = json.loads((tmp_path / "stages.json").read_text())
    # pretend the process died after training: the stage is not recorded as finished
    del state["stages"]["train-oc-1b"]
    (tmp_path / "stages.json").write_text(json.dumps(state))
    log: list[str] = []
    rp.reproduce(tmp_path, "debug", ["train-oc-1b"], progress=False, log=log.append)
    assert calls == [False, True] and any("resuming" in line for line in log)
    rec = json.loads((tmp_path / "stages.json").read_text())["stages"][stage.name]
    assert rec["attempts"] == 1
    # The record counts the training the first attempt did, which the resumed checkpoint holds
    # (the second attempt trained no step more).
    trained = read_checkpoint(tmp_path / "runs" / "oc-1b" / "ckpt.pt")["seconds"]
    assert trained > 0 and abs(rec["carried"] - trained) < 0.5
    assert rec["seconds"] >= rec["carried"]  # and this attempt's own time (both to 0.1 s)


def test_stage_selection_errors(tmp_path, tiny_test_sets):
    with pytest.raises(ValueError, match="unknown stage"):
        rp.reproduce(tmp_path, "debug", ["trian"], progress=False)
    with pytest.raises(ValueError, match="needs data-rect-1b"):
        rp.reproduce(tmp_path, "debug", ["train-oc-1b"], progress=False)
    with pytest.raises(ValueError, match="unknown preset"):
        rp.reproduce(tmp_path, "huge")
    with pytest.raises(ValueError, match="no stage named"):
        rp.reproduce(tmp_path, "debug", [])
    with pytest.raises(ValueError, match="unknown device"):
        rp.reproduce(tmp_path, "debug", device="bogus")
    (tmp_path / "stages.json").write_text("{not json")
    with pytest.raises(ValueError, match="stages.json is damaged"):
        rp.reproduce(tmp_path, "debug", ["data-rect-1b"], progress=False)


def test_cli_runs_a_stage_and_reports_errors(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["reproduce", "--preset", "debug", "--out", str(out),
                 "--stages", "data-rect-1b"]) == 0
    assert (out / "data" / "rect-1b").is_dir() and "ran 1 stages" in capsys.readouterr().err
    assert main(["reproduce", "--preset", "cpu", "--out", str(out)]) == 2
    assert "preset 'debug'" in capsys.readouterr().err
    assert main(["reproduce", "--preset", "debug", "--out", str(out), "--stages", "x"]) == 2
    assert "unknown stage x" in capsys.readouterr().err


def test_every_method_is_compared_from_a_broad_start():
    """The reproduction compares imaginations, so no plan stage starts at a task's geometric
    aim: executed alone, that aim hits 96-99 % within 10 px on reach, bank and pot (seed 0,
    docs/planning.md), and every method planned from it would inherit that."""
    for preset in ("cpu", "paper"):
        plans = [s for s in rp.stages(rp.PRESETS[preset]) if s.group == "plan"]
        assert plans and all(s.config["start"] == "broad" for s in plans), preset


def test_the_report_says_which_models_plan_each_task(monkeypatch):
    """The planning paragraph follows the tasks' ``model_balls``, the rule the stages use."""
    from cueball.report import _planned_with
    from cueball.tasks import TASKS

    assert _planned_with() == ("Reach, intercept and bank plan with the 1-ball models, "
                               "pot with the 3-ball ones and IOC")
    assert rp._learned_run(TASKS["pot"], "ioc") == "ioc-3b"
    monkeypatch.setattr(type(TASKS["bank"]), "model_balls", 2)
    assert _planned_with() == ("Reach and intercept plan with the 1-ball models, bank with the "
                               "2-ball ones and IOC, pot with the 3-ball ones and IOC")
