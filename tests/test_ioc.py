"""The interaction OC model (IOC): world windows equal their per-ball construction; the
interaction module is equivariant under a permutation of a world's balls and ignores padded
balls; stepping equals the teacher-forced pass; an OC checkpoint starts it exactly."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from cueball import checkpoint
from cueball.checkpoint import read_checkpoint
from cueball.cli import main
from cueball.dataset import BilliardsData
from cueball.evaluate import evaluate
from cueball.generate import GenerateConfig, generate
from cueball.inputs import render_inputs, window_group
from cueball.models import (
    Group,
    InteractionNet,
    ModelConfig,
    RelationConfig,
    build,
    contact_frames,
    impact,
)
from cueball.predictors import ModelPredictor
from cueball.train import (
    _Run,
    configure,
    flatten_worlds,
    init_from,
    resolve,
    save_checkpoint,
    train,
)
from cueball.windows import WindowDataset
from cueball.world import mass_for_radius


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("ioc")
    generate(GenerateConfig(family="rect", balls=3, sequences=8, seed=4, min_frames=30,
                            max_frames=50), out / "3b", workers=1)
    generate(GenerateConfig(family="rect", balls=2, sequences=4, seed=5, min_frames=30,
                            max_frames=50), out / "2b", workers=1)
    return out


def _stir(net: InteractionNet, seed: int = 0) -> InteractionNet:
    """Random non-zero weights in the interaction's last layers (they start at zero)."""
    g = torch.Generator().manual_seed(seed)
    outcome = net.interaction.outcome
    with torch.no_grad():
        for p in [*net.interaction.effect.parameters(),
                  *(outcome.out.parameters() if outcome is not None else ())]:
            p.copy_(torch.randn(p.shape, generator=g) * 0.2)
    return net


def _sent(inter, *args) -> torch.Tensor:
    """What the interaction module sends each row ``(M, ...)``: its effects, with ``outcome``
    its per-horizon corrections (to a forecast of zero) and with ``rest`` the frames it rests."""
    effect, pending, rest = inter(*args)
    corr = None if pending is None else inter.correct(pending, torch.zeros(
        (effect.shape[0], effect.shape[1], inter.outcome.horizon, 2)), args[2])
    parts = [effect.flatten(1), *(() if corr is None else (corr.flatten(1),)),
             *(() if rest is None else (rest.flatten(1),))]
    return torch.cat(parts, 1)


def test_a_world_window_is_its_balls_windows(data):
    run = resolve("ioc", "debug", "x", sets={"window": {"hide_share": 0.5, "hide_margin": 5,
                                                        "contact_share": 0.5}})
    ds = WindowDataset(BilliardsData(data / "3b"), run.window, 8, seed=3, render=True)
    oc = WindowDataset(ds.data, dataclasses.replace(run.window, kind="oc"), 8, seed=3)
    for i in range(8):
        item = ds[i]
        seq, _, t0 = ds.draw(i)
        assert item["inputs"].shape == (3, *run.window.input_shape())
        assert item["ball_mask"].all()
        for b in range(3):
            ref = oc.window(seq, b, t0, hide=ds.draw_hide(i))
            for k in ("inputs", "forces", "targets", "target_mask", "velocities", "index"):
                assert torch.equal(item[k][b], ref[k]), (i, b, k)
    # A batch drawn in one renderer call holds the same inputs as item by item.
    batch = ds.__getitems__(list(range(8)))
    for i, it in enumerate(batch):
        assert torch.equal(it["inputs"], ds[i]["inputs"])


def test_a_smaller_world_is_padded_and_its_padding_is_never_scored(data):
    """A 2-ball world among bigger ones (here: the dataset told it holds 3 balls at most): its
    third slot has no targets, no force, and is not a real ball; a training batch drops it,
    and its rows are those of the same worlds unpadded."""
    run = resolve("ioc", "debug", "x")
    ds = WindowDataset(BilliardsData(data / "2b"), run.window, 4, render=False)
    plain = [ds.world_window(0, 0), ds.world_window(1, 3)]
    ds.max_balls = 3
    item = ds.world_window(0, 0)
    assert item["ball_mask"].tolist() == [True, True, False]
    assert not item["target_mask"][2].any() and not item["forces"][2].any()
    assert int(item["states"]["ball"][2]) == 2
    batch = torch.utils.data.default_collate([item, ds.world_window(1, 3)])
    rows, group = flatten_worlds(batch, run.window.history, "cpu")
    assert group.real.all() and group.index.tolist() == [0, 1, 3, 4] and group.n_balls == 3
    ref, ref_group = flatten_worlds(torch.utils.data.default_collate(plain),
                                    run.window.history, "cpu")
    for k in ("forces", "targets", "target_mask", "index"):
        assert torch.equal(rows[k], ref[k]), k
    assert torch.equal(group.centers, ref_group.centers)
    x, y = render_inputs(rows, run.window), render_inputs(ref, run.window)
    assert torch.equal(x, y)
    # The interaction sees the same worlds: a stirred network predicts the same.
    torch.manual_seed(0)
    net = _stir(build(run.model))
    with torch.no_grad():
        a, _ = net(x, rows["forces"], group=group)
        b, _ = net(y, ref["forces"], group=ref_group)
    torch.testing.assert_close(a, b)


def test_training_joins_datasets_of_several_ball_counts(data, tmp_path):
    """``--data`` may name several datasets (here 2- and 3-ball worlds): their world windows
    share batches, the run's config saves the list, and the run resumes under it."""
    both = [str(data / "2b"), str(data / "3b")]
    out = tmp_path / "mixed"
    assert main(["train", "--kind", "ioc", "--data", *both, "--preset", "debug", "--steps",
                 "4", "--out", str(out), "-q"]) == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["data"] == both
    assert read_checkpoint(out / "model.safetensors")["run_config"]["data"] == both
    run = checkpoint.RunConfig.from_dict(saved)
    assert run.data == tuple(both) and run == resolve("ioc", "debug", both, steps=4)
    assert _Run(run, out, resume=True).step == 4  # the saved config is this run's
    ds = WindowDataset(BilliardsData(run.data), run.window, 40, render=False)
    drawn = {int(ds.n_balls[ds.draw(i)[0]]) for i in range(40)}
    assert drawn == {2, 3} and ds.max_balls == 3
    one = resolve("ioc", "debug", [both[0]])
    assert one.data == both[0] and one.to_dict()["data"] == both[0]  # one stays a string
    with pytest.raises(ValueError, match="twice"):
        resolve("ioc", "debug", [both[0], both[0]])
    with pytest.raises(ValueError, match="list of them"):
        resolve("ioc", "debug", [])


TABLE = torch.tensor([[-3000.0, -3000.0], [3000.0, -3000.0], [3000.0, 3000.0], [-3000.0, 3000.0]])


def _group(pos, disp, radii, real):
    """A Group of one step for worlds ``pos`` ``(B, N, 2)``, every slot a row, on tables 6000
    px wide (the walls for a model that follows courses through a cushion)."""
    b, n = real.shape
    return Group(torch.arange(b * n), b, n, torch.as_tensor(pos).reshape(b * n, 1, 2).float(),
                 torch.as_tensor(disp).reshape(b * n, 1, 2).float(),
                 torch.as_tensor(radii).reshape(-1).float(), torch.as_tensor(real).reshape(-1),
                 TABLE[None].expand(b, -1, -1), torch.ones((b, 4), dtype=torch.bool))


@pytest.mark.parametrize("relation", [{}, {"impact": True}, {"cushion": True},
                                      {"cushion": True, "reach_frames": 30.0}, {"outcome": True},
                                      {"cushion": True, "outcome": True},
                                      {"cushion": True, "outcome": True, "trust": True},
                                      {"cushion": True, "outcome": True, "trust": True,
                                       "own": True},
                                      {"cushion": True, "outcome": True, "trust": True,
                                       "own": True, "push": True},
                                      {"cushion": True, "outcome": True, "trust": True,
                                       "own": True, "push": True, "rest": True}])
def test_the_interaction_is_equivariant_and_ignores_padded_balls(relation):
    torch.manual_seed(0)
    cfg = ModelConfig(kind="ioc", encoder=16, lstm=16, image_px=16, in_channels=4,
                      conv=({"out": 8, "kernel": 3, "stride": 2, "padding": 1},),
                      relation=RelationConfig(**relation))
    net = _stir(build(cfg))
    inter = net.interaction
    rng = np.random.default_rng(1)
    b, n = 2, 4
    pos = rng.uniform(0, 90, (b, n, 2))  # close together: within each other's reach
    disp = rng.normal(0, 4, (b, n, 2))
    radii = rng.uniform(15, 30, (b, n))
    real = np.ones((b, n), bool)
    z = torch.randn(b * n, 1, 16)
    f = torch.randn(b * n, 1, 2) * 5e4
    if relation.get("rest"):  # ball 1 at rest, unpushed, apart; ball 0, unpushed, heads for it
        pos[:, 1] = [220.0, 40.0]
        disp[:, 1], f[1::n], f[0::n] = 0.0, 0.0, 0.0
        disp[:, 0] = (pos[:, 1] - pos[:, 0]) / 20
    out = _sent(inter, z, f, _group(pos, disp, radii, real))
    assert out.abs().max() > 1e-3  # it does something
    if relation.get("rest"):  # ball 1 rests until ball 0 meets it, within 20 frames
        assert (0 < out[1::n, -1]).all() and (out[1::n, -1] < 20).all()
    perm = np.array([2, 0, 3, 1])
    rows = torch.as_tensor((np.arange(b)[:, None] * n + perm[None]).reshape(-1))
    out_p = _sent(inter, z[rows], f[rows],
                  _group(pos[:, perm], disp[:, perm], radii[:, perm], real))
    assert torch.allclose(out_p, out[rows], atol=1e-5)
    # A padded ball (real False), wherever it is and whatever it holds, changes nothing.
    real_pad = real.copy()
    real_pad[:, 3] = False
    pos2, z2 = pos.copy(), z.clone()
    pos2[:, 3] += 1000 * rng.normal(size=(b, 2))
    z2[3::n] = 100
    base = _sent(inter, z, f, _group(pos, disp, radii, real_pad))
    moved = _sent(inter, z2, f, _group(pos2, disp, radii, real_pad))
    keep = torch.as_tensor(real_pad.reshape(-1))
    assert torch.allclose(base[keep], moved[keep], atol=1e-6)
    # ... and is the same as that world without the padded ball.
    three = _sent(inter, z.view(b, n, 1, -1)[:, :3].reshape(b * 3, 1, -1),
                  f.view(b, n, 1, -1)[:, :3].reshape(b * 3, 1, -1),
                  _group(pos[:, :3], disp[:, :3], radii[:, :3], real[:, :3]))
    assert torch.allclose(base[keep], three, atol=1e-5)
    # A ball far from the others, not on course to meet them, sends nothing: the others
    # receive what they receive without it.
    far_pos = pos.copy()
    far_pos[:, 3] = [[2000.0, 2000.0], [-2000.0, 500.0]]
    far_disp = disp.copy()
    far_disp[:, 3] = [[5.0, 5.0], [-5.0, 0.0]]  # moving away
    with_far = _sent(inter, z, f, _group(far_pos, far_disp, radii, real))
    assert torch.allclose(with_far[keep], three, atol=1e-5)
    # A ball alone in its world receives nothing (with ``own``, its own course pulls it:
    # tests/test_outcomes.py).
    alone = _sent(inter, z[:1], f[:1],
                  _group(pos[:1, :1], disp[:1, :1], radii[:1, :1], real[:1, :1]))
    assert alone.abs().max() == 0 or relation.get("own")


@pytest.mark.parametrize("relation", [{"cushion": False, "reach_frames": 20.0, "outcome": False},
                                      {"cushion": True, "reach_frames": 30.0, "outcome": False},
                                      {"cushion": True, "reach_frames": 24.0, "outcome": True},
                                      {"cushion": True, "outcome": True, "trust": True},
                                      {"cushion": True, "outcome": True, "trust": True,
                                       "own": True, "push": True},
                                      {"cushion": True, "outcome": True, "trust": True,
                                       "own": True, "push": True, "rest": True},
                                      {"cushion": True, "outcome": True, "trust": True,
                                       "own": True, "push": True, "rest": True,
                                       "steady": True},
                                      {"cushion": True, "outcome": True, "trust": True,
                                       "own": True, "push": True, "rest": True,
                                       "steady": True, "exact": True},
                                      {"cushion": True, "outcome": True, "trust": True,
                                       "own": True, "push": True, "rest": True,
                                       "steady": True, "exact": True, "recover": True}])
def test_stepping_equals_the_teacher_forced_pass(data, relation):
    """evaluate's fast path (whole sequences, rows grouped by world) and stepping through the
    predictor interface (pairs grouped by world each frame) give the same scores."""
    torch.manual_seed(1)
    run = configure(resolve("ioc", "debug", "x"), {"model": {"relation": relation}})
    pred = ModelPredictor(_stir(build(run.model)), run.window)
    d = BilliardsData(data / "3b")
    fast = evaluate(pred, d, sequences=range(5), fast=True, batch=6)  # chunks of 2 worlds
    slow = evaluate(pred, d, sequences=range(5), fast=False)
    for g in ("overall", "near_collision"):
        np.testing.assert_allclose(fast[g]["angle_deg"], slow[g]["angle_deg"], atol=1e-3)
    # The rows' worlds matter: one world's rows in another's change the predictions.
    with pytest.raises(ValueError, match="worlds"):
        pred.observe_sequences({}, torch.zeros(3, 4, 2))


def test_a_training_batch_groups_what_stepping_groups(data):
    """window_group of a world window holds each ball's glimpse centre and the step from the
    frame before (zero at a sequence's first frame)."""
    run = resolve("ioc", "debug", "x")
    ds = WindowDataset(BilliardsData(data / "3b"), run.window, 1, render=False)
    item = ds.world_window(2, 0)
    batch = torch.utils.data.default_collate([item])
    rows, group = flatten_worlds(batch, run.window.history, "cpu")
    pos = ds.data.shards[0].frames(2)
    w = run.window.length
    np.testing.assert_allclose(group.centers.numpy(), pos[:w].transpose(1, 0, 2), atol=1e-9)
    disp = np.diff(pos[:w], axis=0, prepend=pos[:1]).transpose(1, 0, 2)
    np.testing.assert_allclose(group.displacements.numpy(), disp, atol=1e-9)
    # the motion each ball left the step before with: that step's displacement and push
    before = np.concatenate([np.zeros_like(disp[:, :1]), disp[:, :-1]], 1)
    mass = mass_for_radius(group.radii.numpy().astype(np.float64))
    before[:, 1] += rows["forces"][:, 0].numpy() / mass[:, None]  # the push at frame 0
    assert np.abs(rows["forces"][:, 0].numpy()).max() > 0
    np.testing.assert_allclose(group.before.numpy(), before, rtol=1e-5, atol=1e-6)
    # the push's F / m is the motion the balls then took (nothing meets them in frame 1)
    np.testing.assert_allclose(before[:, 1], disp[:, 1], atol=1e-4)
    assert group.index.tolist() == [0, 1, 2] and group.n_worlds == 1
    x = render_inputs(rows, run.window)
    assert x.shape == (3, *run.window.input_shape())
    same = window_group(rows["states"], run.window.history, torch.zeros(3), 1)
    assert torch.equal(same.centers, group.centers)
    # A history of 2 sees no step before the window's first, but every one after it.
    short = window_group(rows["states"], 2, torch.zeros(3), 1)
    assert (short.before[:, 0] == 0).all()
    torch.testing.assert_close(short.before[:, 1:], short.displacements[:, :-1])
    # The group's table is the world's true one, also where the glimpses see walls moved out
    # of view (per-frame views, hide_share).
    hidden = dataclasses.replace(run.window, hide_share=1.0)
    ds = WindowDataset(BilliardsData(data / "3b"), hidden, 1, render=False)
    batch = torch.utils.data.default_collate([ds.world_window(2, 0)])
    rows, group = flatten_worlds(batch, run.window.history, "cpu")
    table = ds.data.shards[0].table(2)
    assert rows["states"]["vertices"].dim() == 4  # per-frame views
    np.testing.assert_allclose(group.tables[0, :len(table)].numpy(), table, atol=1e-4)
    assert group.table_mask[0].sum() == len(table)


def test_an_oc_checkpoint_starts_an_ioc_model_exactly(data, tmp_path):
    oc_run = resolve("oc", "debug", data / "3b")
    oc_path = train(oc_run, tmp_path / "oc", progress=False)
    # (the trusting head starts half open after a contact, by design: without it, exactly)
    ioc_run = resolve("ioc", "debug", data / "3b", init=str(oc_path),
                      sets={"model": {"relation": {"trust": False}}})
    net = build(ioc_run.model)
    init_from(net, str(oc_path))
    oc = ModelPredictor.load(oc_path)
    ioc = ModelPredictor(net, ioc_run.window)
    d = BilliardsData(data / "3b")
    a = evaluate(oc, d, sequences=range(4), fast=False)
    b = evaluate(ioc, d, sequences=range(4), fast=False)
    np.testing.assert_allclose(a["overall"]["angle_deg"], b["overall"]["angle_deg"], atol=1e-4)
    # Training from it writes an ioc checkpoint that loads alone.
    out = train(dataclasses.replace(ioc_run, train=dataclasses.replace(ioc_run.train, steps=4)),
                tmp_path / "ioc", progress=False)
    ckpt = read_checkpoint(out)
    assert ckpt["model_config"]["kind"] == "ioc" and "relation" in ckpt["model_config"]
    assert "relation" not in read_checkpoint(oc_path)["model_config"]
    assert ModelPredictor.load(out).kind == "ioc"
    # An fc checkpoint does not start an ioc model.
    fc = save_checkpoint(tmp_path / "fc.safetensors", build(resolve("fc", "debug", "x").model),
                         resolve("fc", "debug", "x"), 0)
    with pytest.raises(ValueError, match="does not match"):
        init_from(build(ioc_run.model), str(fc))


def test_frames_to_contact_of_straight_courses():
    """Head on from 100 px at 10 px/frame with radii summing to 50: 5 frames; a course that
    passes 60 px wide never meets; overlapping discs: 0."""
    d = torch.tensor([[100.0, 0.0], [100.0, 60.0], [30.0, 0.0], [100.0, 0.0]])
    du = torch.tensor([[-10.0, 0.0], [-10.0, 0.0], [1.0, 0.0], [10.0, 0.0]])
    t = contact_frames(d, du, torch.full((4, 1), 50.0))[:, 0]
    assert t[0] == pytest.approx(5.0) and t[2] == 0
    assert t[1] == t[3] == 40.0  # never (clipped)


def test_the_predicted_impact_of_straight_courses():
    """The other ball 100 px ahead, coming at 10 px/frame, radii 25 + 25: head on it meets in 5
    frames along (1, 0) and hands all its motion over (equal masses); 30 px off the line it
    meets in 6 frames at (40, 30), normal (0.8, 0.6), and hands over the normal part of the
    motion, -8 px/frame along it; a disc of twice the radius (4x the mass) hands over 1.6x; a
    pair that never meets, or touches while parting, gets no change."""
    d = torch.tensor([[100.0, 0.0], [100.0, 30.0], [100.0, 0.0], [100.0, 60.0], [50.0, 0.0]])
    du = torch.tensor([[-10.0, 0.0], [-10.0, 0.0], [-10.0, 0.0], [-10.0, 0.0], [3.0, 0.0]])
    r_self = torch.tensor([25.0, 25.0, 25.0 / 3, 25.0, 25.0])
    r_other = torch.tensor([25.0, 25.0, 50.0 - 25.0 / 3, 25.0, 25.0])
    # the shapes of Interaction.geometry: pairs (B, N, N, W, 2), radii (B, N, N, 1, 1)
    d, du = d[:, None, None, None], du[:, None, None, None]
    r_self, r_other = r_self[:, None, None, None, None], r_other[:, None, None, None, None]
    frames = contact_frames(d, du, r_self + r_other)
    got = impact(d, du, frames, r_other, r_self, velocity_scale=2.0).reshape(5, 4)
    assert frames.flatten()[:3].tolist() == pytest.approx([5.0, 6.0, 5.0])
    np.testing.assert_allclose(got[0].numpy(), [1, 0, -5, 0], atol=1e-6)
    np.testing.assert_allclose(got[1].numpy(), [0.8, 0.6, -6.4 / 2, -4.8 / 2], atol=1e-6)
    m_self, m_other = (25.0 / 3) ** 2, (50.0 - 25.0 / 3) ** 2
    factor = 2 * m_other / (m_self + m_other)
    np.testing.assert_allclose(got[2].numpy(), [1, 0, -10 * factor / 2, 0], atol=1e-5)
    np.testing.assert_allclose(got[3].numpy(), 0, atol=0)  # never meets
    np.testing.assert_allclose(got[4].numpy(), [1, 0, 0, 0], atol=1e-6)  # touching, parting


def test_an_ioc_checkpoint_starts_one_that_sees_the_impact_exactly(data, tmp_path):
    """The impact features enter with zero weights: the same predictions, and training goes on
    from there; a checkpoint saved before the field existed reads as impact False."""
    run = resolve("ioc", "debug", data / "3b")
    path = save_checkpoint(tmp_path / "ioc.safetensors", _stir(build(run.model)), run, 0)
    seeing = configure(run, {"model": {"relation": {"impact": True}}})
    assert seeing.model.relation.impact and not run.model.relation.impact
    net = build(seeing.model)
    init_from(net, str(path))
    d = BilliardsData(data / "3b")
    a = evaluate(ModelPredictor.load(path), d, sequences=range(4), fast=False)
    b = evaluate(ModelPredictor(net, seeing.window), d, sequences=range(4), fast=False)
    np.testing.assert_allclose(a["overall"]["angle_deg"], b["overall"]["angle_deg"], atol=1e-5)
    out = train(dataclasses.replace(seeing, init=str(path), train=dataclasses.replace(
        seeing.train, steps=3)), tmp_path / "seeing", progress=False)
    assert read_checkpoint(out)["model_config"]["relation"]["impact"] is True
    assert ModelPredictor.load(out).model.config.relation.impact
    # The reverse is refused: the impact columns have nowhere to go.
    with pytest.raises(ValueError, match="does not match"):
        init_from(build(run.model), str(out))
    # A config saved before the field existed (the relation of the first shipped IOC-3b)
    # reads as impact False.
    shipped = read_checkpoint(checkpoint.shipped_checkpoint("ioc-rect-3b"))["model_config"]
    old = {**shipped, "relation": {"hidden": 128, "position_scale": 100.0}}
    assert ModelConfig.from_dict(old).relation.impact is False
