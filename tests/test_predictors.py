"""The predictor interface: stepping equals whole-sequence runs; the Oracle is exact; CV."""

import numpy as np
import pytest
import torch

from cueball.dataset import BilliardsData
from cueball.families import sample_world
from cueball.generate import GenerateConfig, generate
from cueball.imagination import imagine
from cueball.inputs import render_inputs
from cueball.models import DisplacementNet, build
from cueball.predictors import ConstantVelocity, ModelPredictor, Oracle, RolloutForecast, get
from cueball.train import resolve
from cueball.windows import WindowDataset
from cueball.world import Table, World


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("pred")
    generate(GenerateConfig(family="polygon", balls=2, sequences=3, seed=7, min_frames=40,
                            max_frames=60), out, workers=1)
    return BilliardsData(out)


def _run(pred, data, seqs):
    """Step ``pred`` along sequences ``seqs`` together (shorter ones hold their last frame)."""
    shard = data.shards[0]
    lengths = [int(shard.lengths[j]) for j in seqs]
    state = pred.reset([shard.world(j) for j in seqs])
    out = []
    for t in range(max(lengths)):
        pos = np.stack([shard.frames(j)[min(t, n - 1)] for j, n in zip(seqs, lengths, strict=True)])
        u, state = pred.step(state, pos, shard.forces[seqs] if t == 0 else None)
        out.append(u)
    return np.stack(out, 1), lengths  # (B, T, N, h, 2)


@pytest.mark.parametrize("kind", ["oc", "fc"])
def test_stepping_a_model_equals_running_it_on_the_whole_sequence(data, kind):
    torch.manual_seed(0)
    run = resolve(kind, "debug", "x")
    net = DisplacementNet(run.model)
    pred = ModelPredictor(net, run.window)
    seqs = [0, 1, 2]
    stepped, lengths = _run(pred, data, seqs)
    ds = WindowDataset(data, run.window, 1, render=True)
    for b, (seq, n) in enumerate(zip(seqs, lengths, strict=True)):
        for ball in range(2):
            item = ds.window(seq, ball, 0, length=n)
            with torch.no_grad():
                ref, _ = net(item["inputs"][None], item["forces"][None])
            np.testing.assert_allclose(stepped[b, :n, ball], ref[0].numpy(), atol=2e-5)


@pytest.mark.parametrize("kind", ["oc", "fc"])
def test_step_inputs_draw_what_render_inputs_draws(kind):
    """A step's inputs come from tables prepared at reset (and again at select): the same bits
    as render_inputs of a one-frame window, for every (world, ball) pair, after narrowing too."""
    run = resolve(kind, "debug", "x")
    pred = ModelPredictor(DisplacementNet(run.model), run.window)
    rng = np.random.default_rng(5)
    worlds = [sample_world("rect", 1, rng), sample_world("polygon", 3, rng, shape="L"),
              sample_world("polygon", 2, rng, shape="convex")]
    state = pred.reset(worlds)
    for keep in (None, [True, False, True]):
        if keep is not None:
            state = pred.select(state, np.array(keep))
        b_idx, _ = state["pairs"]
        for _ in range(2):
            pos = state["padded"].positions + rng.normal(0, 15.0, state["padded"].positions.shape)
            p = torch.from_numpy(pos[b_idx])
            ref = render_inputs({**state["static"], "positions": p[:, None]}, pred.one)[:, 0]
            assert torch.equal(state["inputs"](p), ref)
    assert len(b_idx) == 1 + 2
    with pytest.raises(ValueError, match=r"positions must be \(3, 3, 2\), got \(2, 3, 2\)"):
        state["inputs"](p[:2])


def test_column_major_weights_compute_the_same_bits():
    """On CPU a predictor stores the LSTM's and linear layers' matrices column-major (faster
    products of few rows): the same values, so the same outputs frame by frame and over a
    window, and the weights saved from it are unchanged."""
    torch.manual_seed(1)
    net = DisplacementNet(resolve("oc", "debug", "x").model).eval()
    before = {k: v.clone() for k, v in net.state_dict().items()}
    c, p = net.config.in_channels, net.config.image_px
    x, f = torch.rand(5, 6, c, p, p), torch.rand(5, 6, 2) * 5e4

    def run():
        with torch.no_grad():
            whole = net(x, f)
            state, outs = None, []
            for t in range(6):
                u, state = net(x[:, t:t + 1], f[:, t:t + 1], state)
                outs.append(u)
        return whole, torch.cat(outs, 1), state

    ref = run()
    ModelPredictor(net, resolve("oc", "debug", "x").window)
    w = net.lstm.weight_hh_l0
    assert w.stride() == (1, w.shape[0]) and net.encoder[0].weight.t().is_contiguous()
    new = run()
    # MKL may pick another kernel for the other layout (here: the same bits at 16 and 1600
    # rows, not at 5), so the outputs agree to float rounding; the weights are the same values.
    torch.testing.assert_close(new[0][0], ref[0][0], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(new[1], ref[1], atol=1e-5, rtol=1e-5)
    for a, b in zip(new[2], ref[2], strict=True):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-5)
    assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items())


def test_the_oracle_predicts_the_data_exactly(data):
    stepped, lengths = _run(Oracle(horizon=20), data, [0, 1, 2])
    shard = data.shards[0]
    for b, n in enumerate(lengths):
        pos = shard.frames(b)
        for t in range(n - 20):
            true = np.diff(pos[t: t + 21], axis=0).transpose(1, 0, 2)  # (N, h, 2)
            np.testing.assert_allclose(stepped[b, t], true, atol=1e-6)
    assert len(shard.seq_events(0)) > 0  # collisions happened on the way


def test_cv_repeats_the_last_displacement_and_adds_a_push():
    w = World(Table.rectangle(1000, 800), [[300.0, 300.0], [700.0, 500.0]],
              forces=[[16000.0, 0.0], [0.0, 0.0]])
    cv = ConstantVelocity(horizon=3)
    s = cv.reset([w])
    u, s = cv.step(s, w.positions[None], w.forces[None])
    assert np.allclose(u[0, 0], [[2.0, 0.0]] * 3) and np.allclose(u[0, 1], 0)
    u, s = cv.step(s, (w.positions + [[1.0, 0.5], [0.0, -2.0]])[None], None)
    assert np.allclose(u[0, 0], [[1.0, 0.5]] * 3) and np.allclose(u[0, 1], [[0.0, -2.0]] * 3)


def test_worlds_with_fewer_balls_are_padded():
    a = World(Table.rectangle(600, 500), [[200.0, 200.0]], forces=[[40000.0, 0.0]])
    b = World(Table.rectangle(500, 400), [[100.0, 100.0], [300.0, 250.0]],
              forces=[[0.0, 30000.0], [0.0, 0.0]])
    pos = np.zeros((2, 2, 2))
    pos[0, :1], pos[1] = a.positions, b.positions
    forces = np.zeros((2, 2, 2))
    forces[0, :1], forces[1] = a.forces, b.forces
    run = resolve("oc", "debug", "x")
    net = ModelPredictor(DisplacementNet(run.model), run.window)
    for pred in (Oracle(5), ConstantVelocity(5), net):
        u, _ = pred.step(pred.reset([a, b]), pos, forces)
        assert u.shape == (2, 2, 5, 2) and np.all(u[0, 1] == 0), pred.kind
    with pytest.raises(ValueError, match="shape"):
        Oracle().step(Oracle().reset([a, b]), pos[:, :1], None)


def test_a_rollout_forecast_is_its_predictors_own_imagination(data):
    """``rollout:SPEC``: the Oracle's and CV's rollouts are their direct forecasts (exact
    physics and constant motion compose); a model's forecast at the push is its imagination
    of the frames after it (the same steps, a frame at a time), t+1 its direct forecast; and
    along a sequence each frame's rollout starts from the true observations."""
    oracle, rolled = _run(Oracle(horizon=20), data, [0, 1])[0], _run(get("rollout:oracle"),
                                                                       data, [0, 1])[0]
    np.testing.assert_allclose(rolled, oracle, atol=1e-6)
    cv = get("rollout:cv", horizon=7)
    assert (cv.kind, cv.horizon, cv.learned) == ("rollout-cv", 7, False)
    np.testing.assert_allclose(_run(cv, data, [2])[0], _run(ConstantVelocity(7), data, [2])[0],
                               atol=1e-9)
    run = resolve("ioc", "debug", "x")
    torch.manual_seed(0)
    net = ModelPredictor(build(run.model), run.window)
    shard = data.shards[0]
    worlds = [shard.world(j) for j in (0, 1)]
    pred = RolloutForecast(net, 12)
    u, _ = pred.step(pred.reset(worlds), np.stack([w.positions for w in worlds]),
                     np.stack([w.forces for w in worlds]))
    im = imagine(net, worlds, 12)  # (B, 13, N, 2)
    np.testing.assert_allclose(u, np.diff(im, axis=1).transpose(0, 2, 1, 3), atol=1e-5)
    direct, _ = net.step(net.reset(worlds), np.stack([w.positions for w in worlds]),
                         np.stack([w.forces for w in worlds]))
    np.testing.assert_allclose(u[:, :, 0], direct[:, :, 0], atol=1e-6)
    stepped = _run(RolloutForecast(net, 3), data, [0])[0]
    np.testing.assert_allclose(stepped[..., 0, :], _run(net, data, [0])[0][..., 0, :], atol=1e-6)
    assert RolloutForecast(net, 2).window is net.window  # what serve reads of a learned one
    with pytest.raises(ValueError, match="rollout of a rollout"):
        get("rollout:rollout:cv")


def test_get_and_bad_specs(tmp_path):
    assert get("cv").kind == "cv" and get("oracle").kind == "oracle"
    with pytest.raises(ValueError, match="does not exist"):
        get(str(tmp_path / "missing.pt"))
    with pytest.raises(ValueError, match="at least one world"):
        Oracle().reset([])


def test_shipped_spec_names_a_shipped_checkpoint():
    from cueball.checkpoint import load, read_checkpoint, resolve_spec, shipped_checkpoint
    from cueball.predictors import ModelPredictor, get

    assert resolve_spec("shipped:oc-rect-1b") == str(shipped_checkpoint("oc-rect-1b"))
    assert resolve_spec("runs/x/model.safetensors") == "runs/x/model.safetensors"
    assert isinstance(get("shipped:oc-rect-1b"), ModelPredictor)
    with pytest.raises(ValueError, match="no shipped checkpoint 'nope'"):
        get("shipped:nope")
    # every name the command line takes loads from Python too (issue 32)
    net = load("shipped:oc-rect-3b")
    assert net.config.kind == "oc"
    assert read_checkpoint("shipped:ioc-rect-3b")["model_config"]["kind"] == "ioc"
    with pytest.raises(ValueError, match="no shipped checkpoint 'nope'"):
        load("shipped:nope")


def test_a_shipped_checkpoint_predicts_in_float32_on_cpu_and_agrees_with_bf16():
    """bf16-trained checkpoints default to float32 on CPU (faster there for small batches); the
    two precisions predict the same push to within bf16 rounding."""
    from cueball.checkpoint import read_checkpoint, shipped_checkpoint
    from cueball.families import sample_world

    path = shipped_checkpoint("oc-rect-1b")
    assert read_checkpoint(path)["run_config"]["train"]["bf16"]  # trained with autocast
    fp32, bf16 = ModelPredictor.load(path), ModelPredictor.load(path, bf16=True)
    assert not fp32.bf16 and bf16.bf16
    rng = np.random.default_rng(7)
    worlds = [sample_world("rect", 1, rng) for _ in range(8)]
    pos, forces = np.stack([w.positions for w in worlds]), np.stack([w.forces for w in worlds])
    a, _ = fp32.step(fp32.reset(worlds), pos, forces)
    b, _ = bf16.step(bf16.reset(worlds), pos, forces)
    assert not np.array_equal(a, b)  # the precision really changed
    scale = np.abs(a[:, :, :5]).max()
    np.testing.assert_allclose(a[:, :, :5], b[:, :, :5], atol=0.05 * scale)
