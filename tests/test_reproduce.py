"""`cueball reproduce`: the whole pipeline on the debug preset, resumption and stage selection."""

from __future__ import annotations

import dataclasses
import json

import pytest

import cueball.evaluate as ev
from cueball import reproduce as rp
from cueball.cli import main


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
    records = rp.reproduce(out, "debug", progress=False, log=log.append)
    return out, records, log


def test_every_stage_runs_and_the_report_has_the_papers_numbers(done):
    out, records, log = done
    assert list(records) == [s.name for s in rp.stages(rp.PRESETS["debug"])]
    assert not any("skipped" in line for line in log)
    for rec in records.values():
        for rel, digest in rec["outputs"].items():
            assert rp.sha256(out / rel) == digest
    # the curriculum: 2 balls start from the 1-ball run, 3 from the 2-ball run
    for kind in ("oc", "fc"):
        for n in (2, 3):
            cfg = json.loads((out / "runs" / f"{kind}-{n}b" / "config.json").read_text())
            assert cfg["init"].endswith(f"runs/{kind}-{n - 1}b/model.pt")
            assert cfg["data"].endswith(f"data/rect-{n}b")
    suite = json.loads((out / "suite" / "results.json").read_text())
    assert not suite["missing"] and all("checkpoints" not in p for p in suite["models"].values())
    report = (out / "report.md").read_text()
    assert "Table 1" in report and "(5.1°/0.03)" in report  # the paper's OC t+1, beside ours
    assert "(95 / 100 / 100)" in report and "| hit | oc |" in report
    assert "imagine/oc-1b-rect-large/imagination.mp4" in report
    for method in rp.METHODS:
        doc = json.loads((out / "plan" / f"reach-{method}.json").read_text())
        assert doc["task"] == "reach" and doc["summary"]["trials"] == 2


def test_a_rerun_skips_everything_and_a_lost_file_reruns_its_stage_only(done):
    out, _, _ = done
    log: list[str] = []
    rp.reproduce(out, "debug", progress=False, log=log.append)
    assert all("skipped" in line for line in log)
    (out / "plan" / "reach-cv.json").unlink()
    log.clear()
    rp.reproduce(out, "debug", progress=False, log=log.append)
    ran = [line.split("] ")[1].split(" ")[0] for line in log if line.endswith("...")]
    assert ran[0] == "plan-reach-cv" and set(ran) <= {"plan-reach-cv", "report"}
    assert (out / "plan" / "reach-cv.json").is_file()


def test_a_changed_preset_reruns_what_depends_on_it(done, monkeypatch):
    out, before, _ = done
    before = json.loads(json.dumps(before))
    steps = {**rp.PRESETS["debug"].steps, "oc-3b": 5}
    monkeypatch.setitem(rp.PRESETS, "debug", dataclasses.replace(rp.PRESETS["debug"],
                                                                steps=steps))
    log: list[str] = []
    rp.reproduce(out, "debug", ["train"], progress=False, log=log.append)
    ran = [line.split("] ")[1].split(" ")[0] for line in log if line.endswith("...")]
    assert ran == ["train-oc-3b"]
    ckpt = json.loads((out / "runs" / "oc-3b" / "config.json").read_text())
    assert ckpt["train"]["steps"] == 5
    # the evaluation used the old oc-3b: it is stale now, and a selected later stage says so
    with pytest.raises(ValueError, match="train-oc-3b|evaluate"):
        rp.reproduce(out, "debug", ["report"], progress=False, log=lambda _: None)


def test_stage_selection_errors(tmp_path, tiny_test_sets):
    with pytest.raises(ValueError, match="unknown stage"):
        rp.reproduce(tmp_path, "debug", ["trian"], progress=False)
    with pytest.raises(ValueError, match="needs data-rect-1b"):
        rp.reproduce(tmp_path, "debug", ["train-oc-1b"], progress=False)
    with pytest.raises(ValueError, match="unknown preset"):
        rp.reproduce(tmp_path, "huge")


def test_cli_runs_a_stage_and_reports_errors(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["reproduce", "--preset", "debug", "--out", str(out),
                 "--stages", "data-rect-1b"]) == 0
    assert (out / "data" / "rect-1b").is_dir() and "1 stages done" in capsys.readouterr().out
    assert main(["reproduce", "--preset", "cpu", "--out", str(out)]) == 2
    assert "preset 'debug'" in capsys.readouterr().err
    assert main(["reproduce", "--preset", "debug", "--out", str(out), "--stages", "x"]) == 2
    assert "unknown stage x" in capsys.readouterr().err
