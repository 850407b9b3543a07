"""Checkpoints are data: safetensors + JSON round trip, no code runs on load, bad files get one
clear line, identical weights give identical bytes."""

import json
import pickle

import pytest
import torch

from cueball.checkpoint import (
    MODEL_FILE,
    convert,
    load,
    read_checkpoint,
    save_model,
    save_state,
    shipped_checkpoint,
)
from cueball.cli import main
from cueball.models import DisplacementNet, ModelConfig
from cueball.train import RunConfig, resolve, save_checkpoint


class _Evil:
    """Unpickling this runs code: it writes a marker file (what an attacker's shell command
    would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from cueball.generate import GenerateConfig, generate

    out = tmp_path_factory.mktemp("data")
    generate(GenerateConfig(family="rect", balls=1, sequences=4, seed=77, min_frames=30,
                            max_frames=40), out, workers=1)
    return out


def _model(seed=0):
    torch.manual_seed(seed)
    run = resolve("oc", "debug", "x")
    return run, DisplacementNet(run.model)


def test_a_model_checkpoint_round_trips_and_is_deterministic(tmp_path):
    run, model = _model()
    a = save_checkpoint(tmp_path / "a.safetensors", model, run, 12)
    b = save_checkpoint(tmp_path / "b.safetensors", model, run, 12)
    assert a.read_bytes() == b.read_bytes()  # same weights, same bytes
    ckpt = read_checkpoint(a)
    assert ckpt["step"] == 12 and RunConfig.from_dict(ckpt["run_config"]) == run
    assert ModelConfig.from_dict(ckpt["model_config"]) == run.model
    back = load(a)
    for k, v in model.state_dict().items():
        assert torch.equal(v, back.state_dict()[k]), k
    # the metadata is plain JSON in the header: readable without torch or trust
    n = int.from_bytes(a.read_bytes()[:8], "little")
    header = json.loads(a.read_bytes()[8: 8 + n])
    assert json.loads(header["__metadata__"]["cueball"])["format"] == 1
    # a run folder stands for its model.safetensors
    (tmp_path / "run").mkdir()
    save_model(tmp_path / "run" / MODEL_FILE, model, run.model.to_dict(), run.to_dict(), 3)
    assert read_checkpoint(tmp_path / "run")["step"] == 3
    # resume states: identical bytes too (no temporary name inside)
    s1 = save_state(tmp_path / "s1.pt", {"model": model.state_dict(), "step": 1})
    s2 = save_state(tmp_path / "s2.pt", {"model": model.state_dict(), "step": 1})
    assert s1.read_bytes() == s2.read_bytes()


@pytest.mark.parametrize("command", [
    ["evaluate", "--data", "{data}", "--out", "{out}/e.json"],
    ["imagine", "--out", "{out}/im"],
    ["plan", "--trials", "1", "--out", "{out}/p.json"],
    ["demo", "--out", "{out}/d"],
    ["train", "--kind", "oc", "--data", "{data}", "--preset", "debug", "--out", "{out}/t"],
])
def test_a_malicious_pickle_checkpoint_is_refused_and_runs_nothing(tmp_path, capsys, command,
                                                                    data):
    marker = tmp_path / "pwned"
    evil = tmp_path / "model.pt"
    run, model = _model()
    torch.save({"model_config": run.model.to_dict(), "run_config": run.to_dict(),
                "model": model.state_dict(), "payload": _Evil(marker)}, evil)
    args = [a.format(data=data, out=tmp_path) for a in command]
    flag = "--init" if command[0] == "train" else "--model"
    code = main([*args, flag, str(evil)])
    err = capsys.readouterr().err
    assert code == 2 and not marker.exists(), err
    assert "unpickling can run code" in err and "Traceback" not in err
    with pytest.raises(ValueError, match="unpickling can run code"):
        read_checkpoint(evil)
    assert not marker.exists()
    # the same payload through pickle directly would have run (the test's premise)
    pickle.loads(pickle.dumps(_Evil(tmp_path / "premise")))
    assert (tmp_path / "premise").exists()


def test_bad_checkpoints_get_one_clear_line(tmp_path):
    run, model = _model()
    good = save_checkpoint(tmp_path / "g.safetensors", model, run, 0)
    cases = {}
    (tmp_path / "junk.safetensors").write_bytes(b"\x00" * 3)
    cases["junk.safetensors"] = "not a readable safetensors"
    from safetensors.torch import save_file

    save_file({"w": torch.zeros(2)}, tmp_path / "plain.safetensors")
    cases["plain.safetensors"] = "without cueball's metadata"
    (tmp_path / "x.bin").write_bytes(b"x")
    cases["x.bin"] = "expected a .safetensors or .pt"
    torch.save({"model": model.state_dict()}, tmp_path / "noconfig.pt")
    cases["noconfig.pt"] = "no model_config"
    for name, msg in cases.items():
        with pytest.raises(ValueError, match=msg):
            read_checkpoint(tmp_path / name)
    # config and weights that disagree; weights that are not finite
    other = resolve("fc", "debug", "x")
    save_model(tmp_path / "mismatch.safetensors", model, other.model.to_dict(),
               other.to_dict(), 0)
    with pytest.raises(ValueError, match="does not match its weights"):
        load(tmp_path / "mismatch.safetensors")
    with torch.no_grad():
        next(model.parameters()).fill_(float("nan"))
    save_checkpoint(tmp_path / "nan.safetensors", model, run, 0)
    with pytest.raises(ValueError, match="non-finite weights"):
        load(tmp_path / "nan.safetensors")
    assert load(good) is not None


def test_an_older_pt_checkpoint_loads_safely_and_converts(tmp_path):
    run, model = _model(1)
    old = tmp_path / "model.pt"
    torch.save({"cueball_version": "0.1.0", "model_config": run.model.to_dict(),
                "run_config": run.to_dict(), "model": model.state_dict(), "step": 5,
                "optimizer": None, "scheduler": None,
                "rng": {"torch": torch.get_rng_state()}}, old)
    assert read_checkpoint(old)["step"] == 5
    new = convert(old, tmp_path / "model.safetensors")
    a, b = load(old).state_dict(), load(new).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert main(["evaluate", "--model", str(new), "--data", str(tmp_path / "none"),
                 "--out", str(tmp_path / "e.json")]) == 2  # no data: but the model was fine


def test_shipped_checkpoints_are_safetensors():
    for name in ("oc-rect-1b", "oc-rect-3b", "oc-mixed-1b", "oc-small-rect-1b"):
        path = shipped_checkpoint(name)
        assert path.suffix == ".safetensors"
        assert read_checkpoint(path)["model_config"]["kind"] == "oc"


# -- headers checked as strictly as weights (issue 30, items 3, 6 and 9) ------------------------
def _debug(tmp_path, name="m.safetensors", **model_changes):
    run = resolve("oc", "debug", "x")
    torch.manual_seed(0)
    net = DisplacementNet(run.model)
    cfg = {**run.model.to_dict(), **model_changes}
    return save_model(tmp_path / name, net, cfg, run.to_dict(), 0), net, run


@pytest.mark.parametrize(("change", "message"), [
    ({"force_scale": float("nan")}, "force_scale must be a finite number"),
    ({"velocity_scale": 1e308}, "velocity_scale must be a finite number"),
    ({"lstm": 7000}, "does not match its weights"),  # refused before a 7000-wide LSTM exists
    ({"lstm_layers": 10**6}, "lstm_layers must be an integer in"),
])
def test_a_header_that_does_not_hold_is_refused(tmp_path, change, message):
    import time

    path, _, _ = _debug(tmp_path, **change)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=message):
        load(path)
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize("dtype", [torch.int8, torch.bool, torch.int64])
def test_weights_of_another_dtype_are_refused_not_cast(tmp_path, dtype):
    from safetensors.torch import save_file

    path, net, run = _debug(tmp_path)
    ckpt = read_checkpoint(path)
    weights = {k: v.to(dtype) for k, v in ckpt["model"].items()}
    meta = {"cueball": json.dumps({k: v for k, v in ckpt.items() if k != "model"})}
    save_file(weights, tmp_path / "cast.safetensors", metadata=meta)
    with pytest.raises(ValueError, match="weights of the wrong dtype"):
        load(tmp_path / "cast.safetensors")
    half = {k: v.to(torch.float16) for k, v in ckpt["model"].items()}  # a float: loaded
    save_file(half, tmp_path / "half.safetensors", metadata=meta)
    assert load(tmp_path / "half.safetensors") is not None


def test_a_huge_sparse_checkpoint_is_refused_from_its_header(tmp_path):
    """8 GB declared (a sparse file): refused from the header, no tensor read."""
    import struct
    import time

    header = json.dumps({"w": {"dtype": "F32", "shape": [2 * 1024**3],
                               "data_offsets": [0, 8 * 1024**3]},
                         "__metadata__": {"cueball": "{}"}}).encode()
    path = tmp_path / "huge.safetensors"
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(header)) + header)
        f.truncate(8 + len(header) + 8 * 1024**3)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="declares 8192 MB of weights"):
        read_checkpoint(path)
    assert time.perf_counter() - t0 < 1.0


def test_convert_refuses_what_a_loader_refuses_and_keeps_files(tmp_path, capsys):
    from cueball.checkpoint import _main

    good, _, _ = _debug(tmp_path, "good.safetensors")
    bad, _, _ = _debug(tmp_path, "bad.safetensors", force_scale=float("nan"))
    assert _main([str(bad), "--to", str(tmp_path / "out.safetensors")]) == 2
    assert "force_scale" in capsys.readouterr().err and not (tmp_path / "out.safetensors").exists()
    assert _main([str(bad)]) == 2  # printing it refuses it too
    (tmp_path / "dir.safetensors").mkdir()
    assert _main([str(good), "--to", str(tmp_path / "dir.safetensors")]) == 2
    assert "not a file" in capsys.readouterr().err
    target = tmp_path / "t.safetensors"
    target.write_bytes(b"keep me")
    assert _main([str(good), "--to", str(target)]) == 2
    assert "--force" in capsys.readouterr().err and target.read_bytes() == b"keep me"
    assert _main([str(good), "--to", str(target), "--force"]) == 0 and load(target) is not None
    link = tmp_path / "l.safetensors"
    link.symlink_to(target)
    assert _main([str(good), "--to", str(link), "--force"]) == 2
    assert "symbolic link" in capsys.readouterr().err and link.is_symlink()
    assert _main([str(good), "--to", str(tmp_path / "afile" / "x.safetensors")]) == 0


def test_printing_a_checkpoint_into_a_closed_pipe_is_no_error(tmp_path):
    import subprocess
    import sys

    good, _, _ = _debug(tmp_path)
    done = subprocess.run(f"{sys.executable} -m cueball.checkpoint {good} | head -3",
                          shell=True, capture_output=True, text=True)
    assert len(done.stdout.splitlines()) == 3 and "Traceback" not in done.stderr, done.stderr
