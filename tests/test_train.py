"""Models and training on the debug preset: the real entry points, a few steps each."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from cueball.checkpoint import (
    load,
    read_checkpoint,
    shipped_checkpoint,
    split_data,
    split_sequences,
)
from cueball.cli import main
from cueball.dataset import BilliardsData
from cueball.generate import GenerateConfig, generate
from cueball.models import DisplacementNet, ModelConfig, load_alexnet
from cueball.train import (
    PRESETS,
    _Run,
    horizon_weights,
    prediction_loss,
    resolve,
    train,
)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    generate(GenerateConfig(family="rect", balls=1, sequences=24, seed=3, min_frames=20,
                            max_frames=40), out / "1b", workers=1)
    generate(GenerateConfig(family="rect", balls=2, sequences=24, seed=4, min_frames=20,
                            max_frames=40), out / "2b", workers=1)
    return out


def weights(model) -> dict:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


# -- models -------------------------------------------------------------------------------------
@pytest.mark.parametrize("preset", list(PRESETS))
@pytest.mark.parametrize("kind", ["oc", "fc"])
def test_models_have_the_shapes_of_their_preset(preset, kind):
    run = resolve(kind, preset, "unused")
    model = DisplacementNet(run.model)
    w = run.window
    x = torch.zeros(2, 3, *w.input_shape()[1:])
    pred, (h, c) = model(x, torch.zeros(2, 3, 2))
    assert pred.shape == (2, 3, w.horizon, 2)
    assert h.shape == (run.model.lstm_layers, 2, run.model.lstm)
    # The recurrent state carries on: two halves equal one whole sequence.
    x = torch.rand(1, 4, *w.input_shape()[1:])
    f = torch.rand(1, 4, 2) * 1e4
    with torch.no_grad():
        whole, _ = model(x, f)
        a, state = model(x[:, :2], f[:, :2])
        b, _ = model(x[:, 2:], f[:, 2:], state)
    assert torch.allclose(torch.cat([a, b], 1), whole, atol=1e-5)


def test_model_config_round_trip_and_errors():
    cfg = resolve("oc", "cpu", "x").model
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="kind"):
        ModelConfig(kind="xx")
    with pytest.raises(ValueError, match="leave nothing"):
        DisplacementNet(ModelConfig(image_px=8))
    with pytest.raises(ValueError, match="norm must be one of"):
        ModelConfig(norm="batch")
    # A checkpoint's config from before the norm field reads as the paper's network.
    old = {k: v for k, v in cfg.to_dict().items() if k != "norm"}
    assert ModelConfig.from_dict(old).norm == "none"


def test_fc_presets_normalise_their_convs_and_oc_keeps_the_papers_network():
    for preset in ("cpu", "paper"):
        fc, oc = resolve("fc", preset, "x").model, resolve("oc", preset, "x").model
        assert fc.norm == "group" and oc.norm == "none"
    net = DisplacementNet(resolve("fc", "cpu", "x").model)
    norms = [m for m in net.backbone.features if isinstance(m, torch.nn.GroupNorm)]
    assert [(m.num_groups, m.num_channels) for m in norms] == [
        (8, 32), (8, 64), (8, 96), (8, 128)]
    # Each conv is followed by its norm, then the ReLU.
    kinds = [type(m).__name__ for m in net.backbone.features]
    assert kinds == ["Conv2d", "GroupNorm", "ReLU"] * 4
    # GroupNorm makes each sample's features independent of the image's brightness offset and
    # scale before the first ReLU: an affine change of the input leaves conv1's output alone.
    first = torch.nn.Sequential(*list(net.backbone.features)[:2]).eval()
    x = torch.rand(3, *resolve("fc", "cpu", "x").window.input_shape()[1:])
    torch.nn.init.zeros_(net.backbone.convs[0].bias)
    with torch.no_grad():
        assert torch.allclose(first(x), first(2.0 * x), atol=2e-3)
    from cueball.models import _groups
    assert [_groups(c) for c in (8, 12, 7, 1, 30)] == [8, 6, 7, 1, 6]


def test_alexnet_weights_load_into_conv2_and_conv3(tmp_path):
    model = DisplacementNet(resolve("oc", "paper", "x").model)
    g = torch.Generator().manual_seed(0)
    state = {  # torchvision's AlexNet layout, written by the test (nothing is downloaded)
        "features.0.weight": torch.randn(64, 3, 11, 11, generator=g),
        "features.0.bias": torch.randn(64, generator=g),
        "features.3.weight": torch.randn(192, 64, 5, 5, generator=g),
        "features.3.bias": torch.randn(192, generator=g),
        "features.6.weight": torch.randn(384, 192, 3, 3, generator=g),
        "features.6.bias": torch.randn(384, generator=g),
    }
    path = tmp_path / "alexnet.pth"
    torch.save(state, path)
    assert load_alexnet(model, path) == ["conv2", "conv3"]
    convs = model.backbone.convs
    assert torch.equal(convs[1].weight, state["features.3.weight"])
    assert torch.equal(convs[2].bias, state["features.6.bias"])
    with pytest.raises(ValueError, match="shape"):
        load_alexnet(DisplacementNet(resolve("oc", "cpu", "x").model), path)
    torch.save({"features.3.weight": state["features.3.weight"]}, path)
    with pytest.raises(ValueError, match="features.3.bias"):
        load_alexnet(model, path)
    path.write_text("not a state dict")
    with pytest.raises(ValueError, match="cannot read"):
        load_alexnet(model, path)


# -- loss ---------------------------------------------------------------------------------------
def test_loss_weights_and_mask():
    w = horizon_weights(20)
    assert torch.allclose(w, torch.exp(-torch.arange(1, 21, dtype=torch.float32) ** 0.25))
    target = torch.zeros(1, 1, 3, 2)
    pred = torch.zeros(1, 1, 3, 2)
    mask = torch.tensor([[[True, True, False]]])
    assert prediction_loss(target, target, mask, 10.0) == 0
    pred[0, 0, 2] = 100.0  # masked: ignored
    assert prediction_loss(pred, target, mask, 10.0) == 0
    pred[0, 0, 1] = torch.tensor([10.0, 0.0])  # error 1 (in units of 10 px) at k = 2
    expect = w[1] / (w[0] + w[1])
    assert torch.isclose(prediction_loss(pred, target, mask, 10.0), expect)


def test_split_holds_out_the_last_sequences():
    tr, va = split_sequences(100, 0.05)
    assert tr.tolist() == list(range(95)) and va.tolist() == list(range(95, 100))
    assert len(split_sequences(3, 0.05)[1]) == 1


def test_joined_datasets_each_hold_out_their_last_sequences(data):
    """Joined datasets keep each its own tail for validation; one dataset's split is the
    whole's (so runs on one folder hold out what they always did)."""
    one = BilliardsData(data / "2b")
    tr, va = split_data(one, 0.25)
    ref = split_sequences(one.n_sequences, 0.25)
    assert tr.tolist() == ref[0].tolist() and va.tolist() == ref[1].tolist()
    joined = BilliardsData([data / "1b", data / "2b"])
    n1 = BilliardsData(data / "1b").n_sequences
    tr, va = split_data(joined, 0.25)
    v1, v2 = split_sequences(n1, 0.25)[1], n1 + ref[1]
    assert va.tolist() == [*v1.tolist(), *v2.tolist()]
    assert sorted([*tr.tolist(), *va.tolist()]) == list(range(joined.n_sequences))


def test_a_dataset_in_shards_splits_as_one(tmp_path):
    """The shards of one generation are one dataset to the split: its last sequences, not each
    shard's."""
    cfg = GenerateConfig(family="rect", balls=1, sequences=40, seed=9, min_frames=20,
                         max_frames=30)
    for i in range(2):
        generate(cfg, tmp_path / "d", workers=1, shard=(i, 2))
    tr, va = split_data(BilliardsData(tmp_path / "d"), 0.05)
    assert va.tolist() == [38, 39] and tr.tolist() == list(range(38))


# -- training -----------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["oc", "fc"])
def test_train_command_writes_a_self_describing_run(tmp_path, data, kind):
    out = tmp_path / kind
    assert main(["train", "--kind", kind, "--data", str(data / "1b"), "--preset", "debug",
                 "--out", str(out)]) == 0
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["step"] == PRESETS["debug"].train.steps and "val_loss" in rows[-1]
    assert all(np.isfinite(r["loss"]) for r in rows if "loss" in r)
    vals = [r["val_loss"] for r in rows if "val_loss" in r]
    assert len(vals) == 2 and all(np.isfinite(vals))
    config = json.loads((out / "config.json").read_text())
    assert config["model"]["kind"] == kind and config["preset"] == "debug"
    model = load(out / "model.safetensors")  # needs nothing but the file
    ckpt = read_checkpoint(out / "ckpt.pt")
    assert ckpt["step"] == 12 and ckpt["optimizer"] is not None
    assert ckpt["cueball_version"] and ckpt["run_config"]["train"]["seed"] == 0
    for k, v in model.state_dict().items():
        assert torch.equal(v, ckpt["model"][k])
    assert list((out / "tb").iterdir()), "TensorBoard scalars"
    # A second run into the same folder is refused without --resume.
    assert main(["train", "--kind", kind, "--data", str(data / "1b"), "--preset", "debug",
                 "--out", str(out)]) == 2


def test_any_config_field_can_be_set_and_a_run_started_from_another_runs_config(tmp_path,
                                                                                  data):
    out = tmp_path / "a"
    assert main(["train", "--kind", "oc", "--data", str(data / "1b"), "--preset", "debug",
                 "--set", "train.lr=3e-4", "--set", "window.glimpse_px=24", "--set",
                 "model.lstm=12", "--set", "train.bf16=false", "--steps", "3",
                 "--out", str(out)]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["train"]["lr"] == 3e-4 and cfg["train"]["steps"] == 3
    assert cfg["window"]["glimpse_px"] == 24 and cfg["model"]["image_px"] == 24
    assert cfg["model"]["lstm"] == 12
    assert load(out / "model.safetensors").config.lstm == 12
    # the same run again from its config.json, with one change: everything else equal
    assert main(["train", "--config", str(out / "config.json"), "--set", "train.seed=5",
                 "--out", str(tmp_path / "b")]) == 0
    again = json.loads((tmp_path / "b" / "config.json").read_text())
    assert again["train"]["seed"] == 5
    assert {**again, "train": {**again["train"], "seed": 0}} == cfg


def test_training_lowers_the_validation_loss(tmp_path):
    """It learns: over 60 debug steps on 40 sequences the loss on the fixed validation windows
    ends more than 3 % below its first value and is lowest at the end (measured: 0.719 ->
    0.679, falling at each of the 10 validations)."""
    generate(GenerateConfig(family="rect", balls=1, sequences=40, seed=5, min_frames=20,
                            max_frames=60), tmp_path / "d", workers=1)
    out = train(resolve("oc", "debug", tmp_path / "d", steps=60), tmp_path / "r",
                progress=False)
    rows = [json.loads(x) for x in (out.parent / "metrics.jsonl").read_text().splitlines()]
    vals = [r["val_loss"] for r in rows if "val_loss" in r]
    assert len(vals) == 10 and vals[-1] < 0.97 * vals[0] and vals[-1] == min(vals), vals


def test_sigkilled_run_resumes_to_the_same_weights(tmp_path, data):
    common = [sys.executable, "-m", "cueball", "train", "--kind", "oc", "--data",
              str(data / "1b"), "--preset", "debug"]
    # One thread: multi-threaded CPU kernels may round differently when the machine is busy
    # (seen in CI), which no checkpoint can pin down; resuming itself must add no difference.
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    killed = subprocess.run([*common, "--out", str(tmp_path / "a")],
                            env={**env, "CUEBALL_TEST_SIGKILL_AT": "7"},
                            capture_output=True, text=True)
    assert killed.returncode == -9, killed.stderr
    assert read_checkpoint(tmp_path / "a" / "ckpt.pt")["step"] == 4  # the last one before 7
    killed_at = read_checkpoint(tmp_path / "a" / "ckpt.pt")["seconds"]
    assert not (tmp_path / "a" / "model.safetensors").exists()
    subprocess.run([*common, "--out", str(tmp_path / "a"), "--resume"], check=True,
                   capture_output=True, env=env)
    subprocess.run([*common, "--out", str(tmp_path / "b")], check=True, capture_output=True,
                   env=env)
    a, b = load(tmp_path / "a" / "model.safetensors"), load(tmp_path / "b" / "model.safetensors")
    for k, v in a.state_dict().items():
        assert torch.equal(v, b.state_dict()[k]), k
    rows_a = [json.loads(r) for r in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    rows_b = [json.loads(r) for r in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()]
    clocks = ("windows_per_s", "seconds")
    assert [{k: v for k, v in r.items() if k not in clocks} for r in rows_a] == [
        {k: v for k, v in r.items() if k not in clocks} for r in rows_b]
    # The training time runs on across the kill from the checkpoint's: rows rise throughout,
    # and the last is at least the time the killed process had trained up to step 4.
    assert killed_at > 0 and [r["step"] for r in rows_a if "seconds" in r] == [2, 4, 6, 8, 10, 12]
    seconds = [r["seconds"] for r in rows_a if "seconds" in r]
    assert seconds == sorted(seconds) and seconds[2] >= round(killed_at, 1)
    assert read_checkpoint(tmp_path / "a" / "ckpt.pt")["seconds"] >= seconds[-1] - 0.05


def test_init_starts_from_another_checkpoint(tmp_path, data):
    first = train(resolve("oc", "debug", data / "1b"), tmp_path / "1b", progress=False)
    run = resolve("oc", "debug", data / "2b", init=str(first))
    r = _Run(run, tmp_path / "2b", resume=False)
    src = load(first)
    for k, v in r.model.state_dict().items():
        assert torch.equal(v, src.state_dict()[k])
    bad = resolve("fc", "debug", data / "2b", init=str(first))
    with pytest.raises(ValueError, match="does not match"):
        _Run(bad, tmp_path / "bad", resume=False)


def test_bad_train_arguments(tmp_path, data, capsys):
    assert main(["train", "--kind", "oc", "--data", str(tmp_path / "nope"), "--preset", "debug",
                 "--out", str(tmp_path / "o")]) == 2
    assert "no such dataset" in capsys.readouterr().err
    assert main(["train", "--kind", "oc", "--data", str(data / "1b"), "--preset", "debug",
                 "--out", str(tmp_path / "o"), "--init", str(tmp_path / "missing.pt")]) == 2
    assert "does not exist" in capsys.readouterr().err
    # --init takes shipped:NAME like every other checkpoint argument: an unknown name is one
    # line; a shipped one is found (and then refused: the debug network is another shape).
    assert main(["train", "--kind", "oc", "--data", str(data / "1b"), "--preset", "debug",
                 "--out", str(tmp_path / "o2"), "--init", "shipped:nope"]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["train", "--kind", "oc", "--data", str(data / "1b"), "--preset", "debug",
                 "--out", str(tmp_path / "o3"), "--init", "shipped:oc-rect-1b"]) == 2
    err = capsys.readouterr().err
    assert "does not match" in err and "oc-rect-1b.safetensors" in err


def test_torchrun_two_processes_match_one(tmp_path, data):
    """DDP on 2 CPU processes (gloo) follows the single-process loss trajectory."""
    one = train(resolve("oc", "debug", data / "1b"), tmp_path / "one", progress=False)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "cueball", "train", "--kind", "oc", "--data", str(data / "1b"), "--preset",
           "debug", "--out", str(tmp_path / "two")]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "GLOO_SOCKET_IFNAME": "lo"}
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]

    def losses(folder):
        rows = [json.loads(x) for x in (folder / "metrics.jsonl").read_text().splitlines()]
        return [r["loss"] for r in rows if "loss" in r], [r["val_loss"] for r in rows
                                                         if "val_loss" in r]

    (a, va), (b, vb) = losses(tmp_path / "one"), losses(tmp_path / "two")
    assert len(a) == len(b) and np.allclose(a, b, rtol=1e-4, atol=1e-6), (a, b)
    assert np.allclose(va, vb, rtol=1e-4, atol=1e-6)
    wa, wb = load(one).state_dict(), load(tmp_path / "two" / "model.safetensors").state_dict()
    for k in wa:
        assert torch.allclose(wa[k], wb[k], atol=1e-4), k


def test_presets_hide_walls_from_object_centric_glimpses_only():
    for preset in ("cpu", "paper"):
        oc, fc = resolve("oc", preset, "x"), resolve("fc", preset, "x")
        assert oc.window.hide_share == 0.75 and fc.window.hide_share == 0.0
        assert oc.window.contact_share == fc.window.contact_share == 0.25
    assert resolve("oc", "cpu", "x").train.steps == 4000
    assert resolve("fc", "cpu", "x").train.steps == 5000
    assert resolve("oc", "cpu", "x", steps=7).train.steps == 7


@pytest.mark.parametrize("native", [True, False])
def test_cpu_preset_autocasts_to_bf16_only_where_the_device_has_it(monkeypatch, native):
    """OC's bf16 autocast resolves to float32 on hardware that would emulate bf16; FC stays in
    float32 either way, the paper preset does not autocast, and ``--set`` wins over the rule."""
    import cueball.train as train_module

    seen = []
    monkeypatch.setattr(train_module, "native_bf16", lambda d: seen.append(d) or native)
    assert resolve("oc", "cpu", "x").train.bf16 is native
    assert resolve("oc", "cpu", "x", device="cuda:1").train.bf16 is native
    # the CLI's --device comes as a run-field --set
    assert resolve("oc", "cpu", "x", sets={"": {"device": "cuda:2"}}).train.bf16 is native
    assert seen == ["cpu", "cuda:1", "cuda:2"]
    assert resolve("fc", "cpu", "x").train.bf16 is False
    assert resolve("oc", "paper", "x").train.bf16 is False
    for forced in (resolve("oc", "cpu", "x", sets={"train": {"bf16": True}}),
                   resolve("oc", "cpu", "x", bf16=True)):
        assert forced.train.bf16 is True
    assert resolve("oc", "cpu", "x", sets={"train": {"bf16": False}}).train.bf16 is False
    assert len(seen) == 3  # a chosen precision asks nothing of the device


def test_native_bf16_reads_the_cpu_features(monkeypatch):
    from cueball.train import native_bf16

    for amx, avx in [(False, False), (True, False), (False, True)]:
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda a=amx: a, raising=False)
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda a=avx: a,
                            raising=False)
        assert native_bf16("cpu") is (amx or avx)
    assert native_bf16("meta") is False


@pytest.mark.parametrize("name,family,balls", [
    ("oc-rect-1b", "rect", 1), ("oc-rect-3b", "rect", 3),
    ("oc-rect-1b", "rect-large", 1),  # tables twice the training size: memory, not the view
    ("oc-small-rect-1b", "rect", 1), ("oc-small-rect-1b", "rect-large", 1),
    ("oc-mixed-1b", "polygon", 1)])
def test_shipped_checkpoint_beats_cv_on_unseen_worlds(tmp_path, name, family, balls):
    """The shipped OC models, on freshly sampled worlds (seed disjoint from training), beat
    constant velocity at t+5 and t+20, overall and near collisions -- the 1-ball rect model on
    tables bigger than any it was trained on too."""
    from cueball.dataset import BilliardsData
    from cueball.evaluate import evaluate
    from cueball.predictors import ConstantVelocity, ModelPredictor
    from cueball.train import RunConfig

    path = shipped_checkpoint(name)
    ckpt = read_checkpoint(path)
    run = RunConfig.from_dict(ckpt["run_config"])
    assert run.preset == "cpu" and run.model.kind == "oc"
    generate(GenerateConfig(family=family, balls=balls, sequences=24 // balls, seed=987_654),
             tmp_path, workers=1)
    data = BilliardsData(tmp_path)
    oc = evaluate(ModelPredictor.load(path), data)
    cv = evaluate(ConstantVelocity(), data)
    for group in ("overall", "near_collision"):
        for k in (5, 20):
            assert oc[group]["angle_deg"][k - 1] < cv[group]["angle_deg"][k - 1], (group, k)
    with pytest.raises(ValueError, match="no shipped checkpoint"):
        shipped_checkpoint("nope")


@pytest.mark.parametrize("name", ["oc-rect-1b", "oc-rect-3b", "oc-mixed-1b", "oc-small-rect-1b"])
def test_shipped_checkpoint_predicts_the_push_at_frame_0(name):
    """At the push (frame 0, balls at rest) the shipped models predict the push's velocity F / m
    (training windows start at the push a quarter of the time; with uniform starts the model
    predicted about half of it)."""
    from cueball.evaluate import angle_error_deg
    from cueball.families import sample_world
    from cueball.predictors import ModelPredictor

    rng = np.random.default_rng(4321)
    worlds = [sample_world("rect", 1, rng) for _ in range(16)]
    pred = ModelPredictor.load(shipped_checkpoint(name))
    pos = np.stack([w.positions for w in worlds])  # (B, 1, 2)
    forces = np.stack([w.forces for w in worlds])
    u, _ = pred.step(pred.reset(worlds), pos, forces)
    true = forces[:, 0] / np.stack([w.masses for w in worlds])[:, :1]  # (B, 2) px/frame
    got = u[:, 0, 0]
    rel = np.abs(np.linalg.norm(got, axis=1) / np.linalg.norm(true, axis=1) - 1)
    assert np.median(rel) < 0.15, rel
    assert np.median(angle_error_deg(got, true)) < 10


def test_a_run_saved_with_the_old_field_names_resumes(tmp_path, data):
    """A 0.1.0 run wrote ``window.model`` and ``window.window``; resuming it is not 'another
    configuration'."""
    out = tmp_path / "old"
    argv = ["train", "--kind", "oc", "--data", str(data / "1b"), "--preset", "debug",
            "--steps", "4", "--set", "train.ckpt_every=2", "--out", str(out)]
    assert main(argv) == 0
    state = torch.load(out / "ckpt.pt", weights_only=True)
    win = state["run_config"]["window"]
    win["model"], win["window"] = win.pop("kind"), win.pop("length")
    torch.save(state, out / "ckpt.pt")
    assert main([*argv, "--resume"]) == 0  # the same arguments: it resumes (at its end)
    assert read_checkpoint(out / "ckpt.pt")["step"] == 4
