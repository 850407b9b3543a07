"""Bad inputs and faults, as a hostile user would try them: each case is a command and the one-line
error it must print (exit status 2, no traceback), checked before any work is done where the
input is an output path. Dataset contents and checkpoints have their own files
(test_dataset.py, test_checkpoint.py)."""

import json
import os
import signal

import numpy as np
import pytest
import torch

from cueball.cli import main

WORLD = {"table": {"vertices": [[0, 0], [300, 0], [300, 200], [0, 200]]},
         "positions": [[50.0, 50.0]], "forces": [[30000.0, 0.0]]}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny dataset, a debug checkpoint of each kind, a world file, a plain file."""
    from cueball.generate import GenerateConfig, generate
    from cueball.models import DisplacementNet
    from cueball.train import resolve, save_checkpoint

    root = tmp_path_factory.mktemp("tiny")
    generate(GenerateConfig(family="rect", balls=1, sequences=4, seed=9, min_frames=30,
                            max_frames=40), root / "data", workers=1)
    run = resolve("oc", "debug", root / "data")
    torch.manual_seed(0)
    model = DisplacementNet(run.model)
    save_checkpoint(root / "oc.safetensors", model, run, 0)
    torch.save({"model_config": run.model.to_dict(), "model": model.state_dict()},
               root / "noconfig.pt")
    fc = resolve("fc", "debug", root / "data")
    from cueball.checkpoint import save_model

    save_model(root / "mismatch.safetensors", model, fc.model.to_dict(), fc.to_dict(), 0)
    with torch.no_grad():
        for p in model.parameters():
            p.fill_(float("nan"))
    save_checkpoint(root / "nan.safetensors", model, run, 0)
    (root / "world.json").write_text(json.dumps(WORLD))
    (root / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    ring = [[200 + 150 * np.cos(a), 200 + 150 * np.sin(a)]
            for a in np.linspace(0, 2 * np.pi, 300, endpoint=False)]
    (root / "many-vertices.json").write_text(json.dumps({**WORLD, "table": {"vertices": ring}}))
    grid = [[20.0 + 30 * (i % 10), 20.0 + 30 * (i // 10)] for i in range(100)]
    (root / "many-balls.json").write_text(json.dumps({
        "table": {"vertices": [[0, 0], [400, 0], [400, 400], [0, 400]]}, "positions": grid}))
    (root / "inf-config.json").write_text(json.dumps(run.to_dict()).replace(
        '"lr": 0.001', '"lr": Infinity'))
    (root / "afile").write_text("not a folder")
    big = {**WORLD, "positions": [[1e300, 50.0]]}
    (root / "huge.json").write_text(json.dumps(big))
    (root / "digits.json").write_text(json.dumps(WORLD).replace("300, 0]", "3" + "0" * 400
                                                                + ", 0]"))
    return root


def _args(template, root):
    return [a.format(r=root) for a in template]


UNDER_A_FILE = "{r}/afile/out"  # a path whose parent is a regular file: cannot be written

CASES = [
    # unwritable outputs, refused before the work
    ("simulate-out", ["simulate", "--frames", "5", "--out", UNDER_A_FILE + ".mp4"],
     "is not a folder"),
    ("generate-out", ["generate", "--sequences", "2", "--out", UNDER_A_FILE], "is not a folder"),
    ("train-out", ["train", "--kind", "oc", "--data", "{r}/data", "--preset", "debug",
                   "--out", UNDER_A_FILE], "is not a folder"),
    ("evaluate-out", ["evaluate", "--model", "cv", "--data", "{r}/data",
                      "--out", UNDER_A_FILE + ".json"], "is not a folder"),
    ("suite-out", ["evaluate", "--suite", "paper", "--out", UNDER_A_FILE], "is not a folder"),
    ("imagine-out", ["imagine", "--model", "cv", "--frames", "5", "--out", UNDER_A_FILE],
     "is not a folder"),
    ("plan-out", ["plan", "--model", "cv", "--trials", "1", "--out", UNDER_A_FILE + ".json"],
     "is not a folder"),
    ("plan-figure", ["plan", "--model", "cv", "--trials", "1", "--out", "{r}/p.json",
                     "--figure", UNDER_A_FILE + ".png"], "is not a folder"),
    ("demo-out", ["demo", "--out", UNDER_A_FILE], "is not a folder"),
    ("reproduce-out", ["reproduce", "--preset", "debug", "--out", UNDER_A_FILE],
     "is not a folder"),
    ("imagine-existing-file", ["imagine", "--model", "cv", "--out", "{r}/afile"],
     "exists and is not a folder"),
    # simulate's own
    ("simulate-over-its-world", ["simulate", "--world", "{r}/world.json",
                                 "--out", "{r}/world.mp4"], "over the input world"),
    ("simulate-fps-inf", ["simulate", "--fps", "inf", "--out", "{r}/s.mp4"],
     "expected a finite number > 0"),
    ("simulate-fps-nan", ["simulate", "--fps", "nan", "--out", "{r}/s.mp4"],
     "expected a finite number > 0"),
    ("simulate-scale-huge", ["simulate", "--scale", "1e6", "--out", "{r}/s.mp4"],
     "at most 8192 px"),
    ("world-1e300", ["simulate", "--world", "{r}/huge.json", "--out", "{r}/h.mp4"],
     "magnitude 1e+300"),
    ("world-400-digits", ["simulate", "--world", "{r}/digits.json", "--out", "{r}/d.mp4"],
     "must be numeric, of magnitude"),
    # caps on world size (issue 30, item 4)
    ("simulate-10000-balls", ["simulate", "--balls", "10000", "--out", "{r}/b.mp4"],
     "n_balls must be an integer in [1, 64]"),
    ("world-300-vertices", ["simulate", "--world", "{r}/many-vertices.json", "--out",
                            "{r}/v.mp4"], "3 to 256 vertices"),
    ("world-100-balls", ["simulate", "--world", "{r}/many-balls.json", "--out", "{r}/mb.mp4"],
     "1 to 64 balls"),
    ("simulate-frames-huge", ["simulate", "--frames", "10000000", "--out", "{r}/f.mp4"],
     "in [0, 100000]"),
    ("generate-balls-huge", ["generate", "--balls", "65", "--sequences", "2", "--out",
                             "{r}/g65"], "[1, 64]"),
    # checkpoints that are not what they claim
    ("checkpoint-no-run-config", ["evaluate", "--model", "{r}/noconfig.pt", "--data",
                                  "{r}/data", "--out", "{r}/e.json"], "no run_config"),
    ("checkpoint-config-mismatch", ["imagine", "--model", "{r}/mismatch.safetensors",
                                    "--out", "{r}/im"], "does not match its weights"),
    ("demo-nan-weights", ["demo", "--model", "{r}/nan.safetensors", "--out", "{r}/demo"],
     "non-finite weights"),
    ("train-into-its-data", ["train", "--kind", "oc", "--data", "{r}/data", "--preset",
                             "debug", "--out", "{r}/data/run"], "inside the dataset folder"),
    ("train-missing-data", ["train", "--kind", "oc", "--data", "{r}/nodata", "--preset",
                            "debug", "--out", "{r}/never-made"], "no such dataset"),
    # --set and --config
    ("set-unknown-field", ["train", "--kind", "oc", "--data", "{r}/data", "--preset", "debug",
                           "--set", "train.lrr=1", "--out", "{r}/t1"], "unknown field train.lrr"),
    ("set-bad-kind", ["train", "--kind", "oc", "--data", "{r}/data", "--preset", "debug",
                      "--set", "window.glimpse_px=4.5", "--out", "{r}/t2"], "takes an integer"),
    ("set-bad-value", ["train", "--kind", "oc", "--data", "{r}/data", "--preset", "debug",
                       "--set", "train.lr=-1", "--out", "{r}/t3"], "lr > 0"),
    ("set-derived", ["train", "--kind", "oc", "--data", "{r}/data", "--preset", "debug",
                     "--set", "model.image_px=40", "--out", "{r}/t4"], "follows the window"),
    ("set-no-equals", ["train", "--kind", "oc", "--data", "{r}/data", "--set", "train.lr",
                       "--out", "{r}/t5"], "FIELD=VALUE"),
    ("set-lr-inf", ["train", "--kind", "oc", "--data", "{r}/data", "--preset", "debug",
                    "--set", "train.lr=1e999", "--out", "{r}/t8"], "train lr must be a finite"),
    ("set-steps-huge", ["train", "--kind", "oc", "--data", "{r}/data", "--preset", "debug",
                        "--set", "train.steps=1e30", "--out", "{r}/t9"], "takes an integer"),
    ("set-steps-int-huge", ["train", "--kind", "oc", "--data", "{r}/data", "--preset", "debug",
                            "--set", "train.steps=1000000000000", "--out", "{r}/t9"],
     "in [1, 100000000]"),
    ("set-history-huge", ["train", "--kind", "oc", "--data", "{r}/data", "--preset", "debug",
                          "--set", "window.history=1000000", "--out", "{r}/t10"],
     "history must be an integer in [1, 64]"),
    ("set-and-flag-twice", ["train", "--kind", "oc", "--data", "{r}/data", "--preset", "debug",
                            "--set", "train.steps=true", "--steps", "2", "--out", "{r}/t11"],
     "train.steps is given twice"),
    ("set-force-scale-nan", ["train", "--kind", "oc", "--data", "{r}/data", "--preset",
                             "debug", "--set", "model.force_scale=NaN", "--out", "{r}/t12"],
     "force_scale must be a finite number"),
    ("config-infinity", ["train", "--config", "{r}/inf-config.json", "--out", "{r}/t13"],
     "train lr must be a finite"),
    ("config-dev-zero", ["train", "--config", "/dev/zero", "--out", "{r}/t14"],
     "is not a regular file"),
    ("config-deep", ["train", "--config", "{r}/deep.json", "--out", "{r}/t15"],
     "nests deeper than 64 levels"),
    ("world-deep", ["simulate", "--world", "{r}/deep.json", "--out", "{r}/deepw.mp4"],
     "nests deeper than 64 levels"),
    ("config-missing", ["train", "--config", "{r}/none.json", "--out", "{r}/t6"],
     "does not exist"),
    ("config-not-a-run", ["train", "--config", "{r}/world.json", "--out", "{r}/t7"],
     "is not a run's config.json"),
    ("plan-set-unknown", ["plan", "--model", "cv", "--set", "popsize=3", "--out", "{r}/p.json"],
     "unknown field plan.popsize"),
    ("plan-set-bad", ["plan", "--model", "cv", "--set", "population=1", "--out", "{r}/p.json"],
     "population of at least 2"),
]


@pytest.mark.parametrize(("name", "argv", "message"), CASES, ids=[c[0] for c in CASES])
def test_bad_input_gets_one_clear_line(tiny, capsys, name, argv, message):
    before = sorted(p.name for p in tiny.iterdir())
    world_before = (tiny / "world.json").read_bytes()
    usage = False
    try:
        code = main(_args(argv, tiny))
    except SystemExit as exc:  # argparse's own errors: usage, then the error line
        code, usage = exc.code, True
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err, err
    assert "Traceback" not in err
    assert usage or len(err.strip().splitlines()) == 1, err
    assert (tiny / "world.json").read_bytes() == world_before  # never overwritten
    if name != "imagine-existing-file":
        made = sorted(p.name for p in tiny.iterdir())
        assert made == before, f"{name} wrote {set(made) - set(before)}"  # before any work


def test_a_simulation_error_inside_generate_is_one_line(tmp_path, capsys, monkeypatch):
    import cueball.generate as gen
    from cueball.physics import SimulationError

    def boom(cfg, indices):
        raise SimulationError("world(s) [0] exceeded 100000 collisions; inelastic collapse?")

    monkeypatch.setattr(gen, "generate_sequences", boom)
    assert main(["generate", "--sequences", "2", "--workers", "1", "--out",
                 str(tmp_path / "g")]) == 2
    err = capsys.readouterr().err
    assert "exceeded 100000 collisions" in err and "Traceback" not in err


def test_the_collision_cap_suggests_restitution_only_for_inelastic_worlds():
    from cueball.physics import PhysicsConfig, SimulationError, simulate
    from cueball.world import Table, World

    w = World(Table.rectangle(200, 200), [[50.0, 100.0], [150.0, 100.0]],
              velocities=[[20.0, 0.0], [-20.0, 0.0]])
    with pytest.raises(SimulationError) as elastic:
        simulate(w, 60, PhysicsConfig(max_events=3))
    assert "restitution" not in str(elastic.value) and "max_events" in str(elastic.value)
    with pytest.raises(SimulationError) as inelastic:
        simulate(w, 60, PhysicsConfig(max_events=3, restitution=0.5))
    assert "restitution nearer 1" in str(inelastic.value)


_PARENT: dict = {}


def _dying_work(args):
    """generate's unit of work, but a worker process kills itself (SIGKILL, as the OOM killer
    would) instead."""
    import cueball.generate as gen

    if os.getpid() != _PARENT["pid"]:
        os.kill(os.getpid(), signal.SIGKILL)
    return gen.generate_sequences(*args)


def test_a_dead_generate_worker_is_an_error_not_a_hang(tmp_path, monkeypatch):
    """A worker killed (as the OOM killer would) ends generate with a clear error."""
    import multiprocessing as mp

    import cueball.generate as gen

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("needs fork to hand the patched worker to the children")
    monkeypatch.setattr(gen, "_work", _dying_work)
    monkeypatch.setitem(_PARENT, "pid", os.getpid())
    cfg = gen.GenerateConfig(family="rect", balls=1, sequences=6, seed=1, min_frames=20,
                             max_frames=30)
    with pytest.raises(ValueError, match="worker process died"):
        gen.generate(cfg, tmp_path, workers=2, chunk=2)
    assert not list(tmp_path.glob("shard-*.h5"))


def test_killed_writes_leave_no_temp_files_behind(tmp_path):
    from cueball.generate import GenerateConfig, generate

    stale = tmp_path / ".shard-00000-of-00001.h5.x1y2.tmp.h5"
    stale.write_bytes(b"half a shard")
    other = tmp_path / ".shard-00001-of-00002.h5.zz.tmp.h5"  # another shard's: left alone
    other.write_bytes(b"another writer's")
    generate(GenerateConfig(family="rect", balls=1, sequences=2, seed=1, min_frames=20,
                            max_frames=30), tmp_path, workers=1)
    assert not stale.exists() and other.exists()


def test_a_torn_last_metrics_line_does_not_block_resume(tmp_path, tiny, capsys):
    out = tmp_path / "run"
    common = ["train", "--kind", "oc", "--data", str(tiny / "data"), "--preset", "debug",
              "--steps", "4", "--out", str(out)]
    assert main(common) == 0
    rows = (out / "metrics.jsonl").read_text()
    (out / "metrics.jsonl").write_text(rows + '{"step": 3, "lo')  # the kill tore this write
    assert main([*common, "--resume"]) == 0
    text = (out / "metrics.jsonl").read_text()
    assert all(json.loads(line)["step"] <= 4 for line in text.splitlines())
    # a damaged line before the last is not the kill's doing: refused, clearly
    (out / "metrics.jsonl").write_text("garbage\n" + rows)
    assert main([*common, "--resume"]) == 2
    assert "line 1 is not a metrics row" in capsys.readouterr().err


def test_video_memory_does_not_grow_with_the_frames(tmp_path):
    """simulate streams frames to the encoder: 10x the frames take about the same peak
    memory (numpy's allocations, which tracemalloc sees)."""
    import tracemalloc

    def peak(frames):
        tracemalloc.start()
        try:
            assert main(["simulate", "--frames", str(frames), "--seed", "2", "--out",
                         str(tmp_path / f"v{frames}.mp4")]) == 0
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    small, large = peak(30), peak(300)
    assert large < 2 * small, (small, large)
    assert (tmp_path / "v300.mp4").stat().st_size > 0


def test_world_numbers_are_bounded():
    from cueball.world import World

    for bad in ([[1e300, 50.0]], [[float("inf"), 50.0]], [[10**400, 50.0]]):
        with pytest.raises(ValueError, match="magnitude|non-finite"):
            World.from_dict({**WORLD, "positions": bad})
    assert np.allclose(World.from_dict(WORLD).positions, [[50.0, 50.0]])


# -- one writer per output (issue 30, item 2) ---------------------------------------------------
def test_a_locked_run_folder_refuses_a_second_training(tiny, tmp_path, capsys):
    from cueball.fileio import locked_folder

    out = tmp_path / "dup"
    argv = ["train", "--kind", "oc", "--data", str(tiny / "data"), "--preset", "debug",
            "--steps", "2", "--out", str(out)]
    with locked_folder(out, "training"):  # as the first training holds it
        assert main(argv) == 2
        assert list(out.iterdir()) == []  # the second wrote nothing
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is in use: another cueball training" in err[0]
    assert not out.exists()  # the empty folder the lock made is gone with it
    assert main(argv) == 0  # released: it runs


def test_a_locked_shard_refuses_a_second_generate_but_not_another_shard(tmp_path, capsys):
    from cueball.dataformat import shard_name
    from cueball.fileio import locked_output

    argv = ["generate", "--sequences", "4", "--min-frames", "30", "--max-frames", "40",
            "--workers", "1", "--out", str(tmp_path)]
    with locked_output(tmp_path / shard_name(0, 2), "generate"):
        assert main([*argv, "--shard", "0/2"]) == 2
        assert "is in use: another cueball generate" in capsys.readouterr().err
        assert main([*argv, "--shard", "1/2"]) == 0  # another shard of the folder: no wait
    assert sorted(p.name for p in tmp_path.iterdir()) == [shard_name(1, 2)]  # no lock file left


def test_a_locked_reproduction_refuses_a_second(tmp_path, capsys):
    from cueball.fileio import locked_folder

    with locked_folder(tmp_path / "repro", "reproduce"):
        assert main(["reproduce", "--preset", "debug", "--stages", "data",
                     "--out", str(tmp_path / "repro")]) == 2
    assert "is in use: another cueball reproduce" in capsys.readouterr().err
    assert not (tmp_path / "repro" / "stages.json").exists()


def test_two_trainings_started_together_one_wins(tiny, tmp_path):
    """The race itself: two processes into one folder; one trains, the other gets one line."""
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "cueball", "train", "--kind", "oc", "--data",
           str(tiny / "data"), "--preset", "debug", "--steps", "3", "--out", str(tmp_path / "d")]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    done = [(p.wait(120), p.stderr.read()) for p in procs]
    assert sorted(rc for rc, _ in done) == [0, 2], done
    err = next(e for rc, e in done if rc == 2).strip().splitlines()[-1]
    assert "is in use" in err or "already holds a run" in err, err
    from cueball.checkpoint import load

    load(tmp_path / "d" / "model.safetensors")  # the winner's run is whole


def test_a_non_finite_loss_stops_training_and_keeps_the_last_checkpoint(tiny, tmp_path, capsys,
                                                                       monkeypatch):
    from cueball import train as tr
    from cueball.checkpoint import read_checkpoint

    real = tr._Run.forward

    def diverging(self, batch):  # the loss blows up at step 7 (debug checkpoints every 5)
        loss, whole = real(self, batch)
        return (loss * float("nan"), whole) if self.step == 6 else (loss, whole)

    monkeypatch.setattr(tr._Run, "forward", diverging)
    out = tmp_path / "nan"
    assert main(["train", "--kind", "oc", "--data", str(tiny / "data"), "--preset", "debug",
                 "--steps", "20", "--set", "train.ckpt_every=5", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "the loss is not finite at step 7" in err and "(step 5)" in err
    assert read_checkpoint(out / "ckpt.pt")["step"] == 5
    assert not (out / "model.safetensors").exists()


def test_the_env_and_the_renderer_bound_image_sizes():
    from cueball.env import BilliardsEnv
    from cueball.render import render_frames
    from cueball.scene import Scene
    from cueball.world import Table, World

    with pytest.raises(ValueError, match=r"image_px must be an integer in \[8, 1024\]"):
        BilliardsEnv(image_px=5000)
    with pytest.raises(ValueError, match="balls must be an integer in"):
        BilliardsEnv(balls=65)
    w = World(Table(np.array([[0, 0], [300, 0], [300, 200], [0, 200]], float)),
              np.array([[50.0, 50.0]]))
    with pytest.raises(ValueError, match="at most 8192 px a side"):
        render_frames(Scene.from_worlds([w]), pixel_size=0.01)


def test_deeply_nested_json_is_one_line_everywhere():
    from cueball.fileio import parse_json
    from cueball.world import World

    for text in ("[" * 10**6, '{"a":' * 10**5 + "1" + "}" * 10**5):
        with pytest.raises(ValueError, match="nests deeper"):
            World.from_json(text)
    assert parse_json('{"s": "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[["}')
    with pytest.raises(ValueError, match="not valid JSON"):
        parse_json("{nope")
