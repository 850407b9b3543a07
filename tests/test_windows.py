"""Training windows: sampling, targets, masks, glimpse centring, loaders and both render paths."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, default_collate

from cueball.dataset import BilliardsData
from cueball.generate import GenerateConfig, generate
from cueball.inputs import WindowConfig, render_inputs
from cueball.render import render_glimpses
from cueball.scene import Scene
from cueball.windows import WindowDataset

OC = WindowConfig(kind="oc")
FC = WindowConfig(kind="fc")


@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    out = {}
    for name, family, balls, seqs, seed in (("two", "rect", 2, 30, 0), ("one", "rect", 1, 20, 1),
                                            ("poly", "polygon", 2, 12, 2)):
        d = tmp_path_factory.mktemp(name)
        generate(GenerateConfig(family=family, balls=balls, sequences=seqs, seed=seed,
                                min_frames=20, max_frames=60), d, workers=1)
        out[name] = d
    return out


@pytest.fixture(scope="module")
def two(dirs):
    return BilliardsData(dirs["two"])


@pytest.fixture(scope="module")
def one(dirs):
    return BilliardsData(dirs["one"])


@pytest.fixture(scope="module")
def mixed(dirs):
    """One 2-ball shard and one 1-ball shard read as one dataset."""
    return BilliardsData([next(dirs[k].glob("shard-*.h5")) for k in ("two", "one")])


def windows_of(ds: WindowDataset, n: int = 12) -> list[dict]:
    return [ds[i] for i in range(n)]


# -- targets, masks, forces -------------------------------------------------------------------
def test_targets_are_finite_differences_of_stored_positions(mixed):
    ds = WindowDataset(mixed, OC, samples=40, seed=3, render=False)
    for item in windows_of(ds, 40):
        seq, ball, t0 = item["index"].tolist()
        shard, j = mixed.locate(seq)
        length = int(shard.lengths[j])
        u = np.diff(shard.frames(j)[:, ball], axis=0).astype(np.float32)  # u[m] = u_{m+1}
        tgt, mask = item["targets"].numpy(), item["target_mask"].numpy()
        assert tgt.shape == (20, 20, 2) and tgt.dtype == np.float32
        for w in range(20):
            for k in range(1, 21):
                t = t0 + w + k
                if t <= length - 1:
                    assert mask[w, k - 1] and np.array_equal(tgt[w, k - 1], u[t - 1])
                else:
                    assert not mask[w, k - 1] and np.all(tgt[w, k - 1] == 0)
        vel = shard.frames(j, t0, t0 + 20, "velocities")[:, ball].astype(np.float32)
        assert np.array_equal(item["velocities"].numpy(), vel)


def test_masks_at_sequence_ends_and_forces(two):
    ds = WindowDataset(two, OC, samples=1, render=False)
    shard = two.shards[0]
    for seq in range(5):
        length = int(shard.lengths[seq])
        for t0 in (0, 1, length - 20 - 1, length - 20):
            if t0 < 0:
                continue
            item = ds.window(seq, 1, t0)
            t = t0 + np.arange(20)[:, None] + np.arange(1, 21)[None, :]
            assert np.array_equal(item["target_mask"].numpy(), t <= length - 1)
            forces = item["forces"].numpy()
            if t0 == 0:
                assert np.array_equal(forces[0], shard.forces[seq, 1].astype(np.float32))
                assert np.any(forces[0] != 0)
                assert np.all(forces[1:] == 0)
            else:
                assert np.all(forces == 0)
    with pytest.raises(IndexError):
        ds.window(0, 0, int(shard.lengths[0]) - 19)


def test_sampling_is_uniform_over_windows(mixed):
    ds = WindowDataset(mixed, OC, samples=6000, seed=0, render=False)
    draws = np.array([ds.draw(i) for i in range(len(ds))])
    lengths, balls = ds.lengths[draws[:, 0]], ds.n_balls[draws[:, 0]]
    assert np.all((draws[:, 1] >= 0) & (draws[:, 1] < balls))
    assert np.all((draws[:, 2] >= 0) & (draws[:, 2] <= lengths - 20))
    expected = ds.starts * ds.n_balls / ds.n_windows  # per sequence
    freq = np.bincount(draws[:, 0], minlength=len(expected)) / len(draws)
    # Binomial standard error per sequence; 5 sigma.
    assert np.all(np.abs(freq - expected) <= 5 * np.sqrt(expected / len(draws)) + 1e-9)
    one_ball = draws[:, 0] >= mixed.offsets[1]  # the second shard has 1 ball
    assert 0 < one_ball.mean() < 0.5


def test_a_share_of_windows_starts_at_the_push(mixed):
    import dataclasses

    cfg = dataclasses.replace(OC, first_frame_share=0.3)
    ds = WindowDataset(mixed, cfg, samples=4000, seed=0, render=False)
    draws = np.array([ds.draw(i) for i in range(len(ds))])
    at_zero = (draws[:, 2] == 0).mean()
    uniform = WindowDataset(mixed, OC, samples=4000, seed=0, render=False)
    base = np.mean([uniform.draw(i)[2] == 0 for i in range(len(uniform))])
    # 0.3 of draws forced to frame 0, plus the uniform draws that land there anyway.
    expected = 0.3 + 0.7 * base
    assert abs(at_zero - expected) < 5 * np.sqrt(expected * (1 - expected) / len(draws))
    assert np.all((draws[:, 1] >= 0) & (draws[:, 1] < ds.n_balls[draws[:, 0]]))
    assert np.all(ds.starts[draws[:, 0]] > 0)  # only sequences long enough for a window
    item = ds[int(np.flatnonzero(draws[:, 2] == 0)[0])]
    assert item["forces"][0].abs().sum() > 0  # the push is in the window


def test_a_share_of_windows_holds_a_ball_contact(two, one):
    import dataclasses

    cfg = dataclasses.replace(OC, contact_share=0.5)
    ds = WindowDataset(two, cfg, samples=3000, seed=2, render=False)
    uniform = WindowDataset(two, OC, samples=3000, seed=2, render=False)
    shard = two.shards[0]

    def holds_contact(seq, ball, t0) -> bool:
        ev = shard.seq_events(seq)
        mine = ev[(ev[:, 2] >= 0) & ((ev[:, 1] == ball) | (ev[:, 2] == ball)), 0]
        return bool(np.any((mine >= t0) & (mine < t0 + cfg.length)))

    draws = [ds.draw(i) for i in range(len(ds))]
    share = np.mean([holds_contact(*d) for d in draws])
    base = np.mean([holds_contact(*uniform.draw(i)) for i in range(len(uniform))])
    # Half the draws hold one by construction, the other half as often as uniform draws do.
    expected = 0.5 + 0.5 * base
    assert abs(share - expected) < 5 * np.sqrt(expected * (1 - expected) / len(draws))
    assert base < 0.5 < share
    assert all(0 <= t0 <= int(shard.lengths[s]) - cfg.length for s, _, t0 in draws)
    # Every listed contact is a ball-ball event of that ball.
    for seq, ball, frame in ds.contacts[:50]:
        ev = shard.seq_events(int(seq))
        assert any(f == frame and ball in (i, j) and j >= 0 for f, i, j in ev)
    # A zero share draws exactly what the uniform sampler draws.
    zero = WindowDataset(two, dataclasses.replace(OC, contact_share=0.0), samples=50, seed=2)
    assert [zero.draw(i) for i in range(50)] == [uniform.draw(i) for i in range(50)]
    # A share of 1: every window holds a contact of its ball.
    every = WindowDataset(two, dataclasses.replace(OC, contact_share=1.0), samples=200, seed=5)
    assert all(holds_contact(*every.draw(i)) for i in range(200))
    # One ball: no ball-ball contact, so every window is drawn uniformly.
    lone = WindowDataset(one, cfg, samples=50, seed=2)
    assert [lone.draw(i) for i in range(50)] == [
        WindowDataset(one, OC, samples=50, seed=2).draw(i) for i in range(50)]


# -- glimpses -----------------------------------------------------------------------------------
def ink_centroid(img: np.ndarray) -> tuple[float, np.ndarray]:
    ink = 1 - img
    n = ink.shape[0]
    c = np.arange(n) + 0.5
    mass = ink.sum()
    return mass, np.array([(ink.sum(0) * c).sum() / mass, (ink.sum(1) * c).sum() / mass])


def test_glimpses_are_centred_on_the_ball_in_their_own_frame(one):
    ds = WindowDataset(one, OC, samples=1, render=True)
    shard = one.shards[0]
    checked = 0
    for seq in range(6):
        length = int(shard.lengths[seq])
        table = shard.table(seq)
        lo, hi = table.min(0), table.max(0)
        world = shard.world(seq)
        for t0 in (0, 2, length - 20):
            x = ds.window(seq, 0, t0)["inputs"].numpy()  # (20, 4, 64, 64)
            frames = np.maximum(t0 - 3 + np.arange(23), 0)
            pos = shard.frames(seq)[frames, 0]  # (23, 2)
            # Every glimpse, against the renderer on the World at that frame.
            sc = Scene.from_worlds([world] * 23, positions=pos[:, None])
            ref = render_glimpses(sc, pos, 600.0, 64, color="grey").numpy()[:, 0]
            for w in range(20):
                for k in range(4):
                    g = x[w, k]
                    np.testing.assert_allclose(g, ref[w + k], atol=1e-5)
                    f = w + k
                    if np.min(np.concatenate([pos[f] - lo, hi - pos[f]])) < 80:
                        continue  # a wall inside the measured square
                    mass, c = ink_centroid(g[27:37, 27:37].astype(np.float64))
                    assert mass > 5
                    np.testing.assert_allclose(c, [5.0, 5.0], atol=1e-3)
                    checked += 1
            # Stacks shift by one glimpse per frame.
            assert np.array_equal(x[1:, :3], x[:-1, 1:])
            if t0 == 0:  # history before frame 0 repeats the frame-0 glimpse
                for k in range(3):
                    assert np.array_equal(x[0, k], x[0, 3])
                assert np.array_equal(x[1, 2], x[0, 3]) and not np.array_equal(x[1, 3], x[0, 3])
    assert checked > 200


def test_rgb_glimpses_have_three_channels_per_frame(two):
    cfg = WindowConfig(color="rgb", length=5, history=2, glimpse_px=32)
    x = WindowDataset(two, cfg, samples=2)[0]["inputs"]
    assert x.shape == (5, 6, 32, 32) and x.dtype == torch.float32
    assert not torch.equal(x[:, 0], x[:, 1])  # colour, not grey


# -- loaders and the two render paths ----------------------------------------------------------
def collect(loader) -> list[dict]:
    return list(loader)


def assert_same_batches(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            assert torch.equal(x[k], y[k]), k


def test_loaders_are_deterministic_across_workers(two):
    small = WindowConfig(length=6, horizon=5, glimpse_px=32)
    make = lambda seed: WindowDataset(two, small, samples=20, seed=seed)  # noqa: E731
    a = collect(DataLoader(make(5), batch_size=10, num_workers=0))
    b = collect(DataLoader(make(5), batch_size=10, num_workers=0))
    c = collect(DataLoader(make(5), batch_size=10, num_workers=2))
    assert_same_batches(a, b)
    assert_same_batches(a, c)
    assert a[0]["inputs"].shape == (10, 6, 4, 32, 32)
    d = collect(DataLoader(make(6), batch_size=10, num_workers=0))
    assert not torch.equal(a[0]["index"], d[0]["index"])
    ds = make(5)
    ds.set_epoch(1)
    e = collect(DataLoader(ds, batch_size=10, num_workers=0))
    assert not torch.equal(a[0]["index"], e[0]["index"])
    # A DataLoader batch (rendered in one call) equals the items rendered one by one.
    single = default_collate([make(5)[i] for i in range(10)])
    assert_same_batches(a[:1], [single])


@pytest.mark.parametrize(("data", "cfg"), [
    ("mixed", OC), ("mixed", FC), ("mixed", WindowConfig(kind="fc", color="rgb", frame_px=48)),
    ("poly", OC), ("poly", FC),
    ("mixed", WindowConfig(kind="oc", hide_share=1.0, hide_margin=2, horizon=2,
                           contact_share=0.5)),
    ("poly", WindowConfig(kind="oc", hide_share=1.0, hide_margin=2, horizon=2)),
], ids=["oc", "fc", "fc-rgb", "polygon-oc", "polygon-fc", "oc-hidden", "polygon-oc-hidden"])
def test_render_paths_agree(request, dirs, data, cfg):
    source = request.getfixturevalue("mixed") if data == "mixed" else BilliardsData(dirs[data])
    rendered = WindowDataset(source, cfg, samples=8, seed=2, render=True, render_batches=False)
    states = WindowDataset(source, cfg, samples=8, seed=2, render=False)
    a = default_collate(windows_of(rendered, 8))
    b = default_collate(windows_of(states, 8))
    assert set(b["states"]) >= {"positions", "vertices", "ball"}
    x = render_inputs(b, cfg, device="cpu")
    assert x.shape == (8, *cfg.input_shape()) and x.dtype == torch.float32
    assert torch.equal(a["inputs"], x)
    for k in ("forces", "targets", "target_mask", "velocities", "index"):
        assert torch.equal(a[k], b[k])
    with pytest.raises(ValueError, match="frames per window"):
        render_inputs(b, WindowConfig(kind=cfg.kind, history=2), device="cpu")


def test_fc_mask_channel(two):
    cfg = WindowConfig(kind="fc", frame_px=128)
    ds = WindowDataset(two, cfg, samples=4, seed=4)
    pixel = cfg.frame_world / cfg.frame_px
    for item in windows_of(ds, 4):
        seq, ball, t0 = item["index"].tolist()
        shard, j = two.locate(seq)
        table = shard.table(j)
        origin = (table.min(0) + table.max(0)) / 2 - cfg.frame_world / 2
        pos = shard.frames(j, t0, t0 + 20)[:, ball]
        r = shard.radii[j, ball]
        x = item["inputs"].numpy()
        assert x.shape == (20, 5, 128, 128)
        for w in range(20):
            m = x[w, 4].astype(np.float64)
            assert m.min() >= 0 and m.max() == 1
            mass, c = ink_centroid(1 - m)
            assert mass == pytest.approx(np.pi * r**2 / pixel**2, rel=0.01)
            # Within 5 % of a pixel: the linear coverage ramp biases a 2.5 px disc slightly.
            np.testing.assert_allclose(origin + c * pixel, pos[w], atol=0.05 * pixel)
        # The frame channels are the grey whole frames of frames t-3 .. t.
        assert np.array_equal(x[1:, :3], x[:-1, 1:4])


# -- walls that leave the view (hide_share) ----------------------------------------------------
HIDE = WindowConfig(kind="oc", glimpse_px=32, hide_share=1.0, hide_margin=3, horizon=3)


def _side_contacts(track: np.ndarray, vel: np.ndarray) -> list[set[int]]:
    """Reference: frames of a lone ball's contacts with the left, right, top, bottom side of a
    rectangle, from its stored velocities (elastic, frictionless: a side flips one component)."""
    out: list[set[int]] = [set(), set(), set(), set()]
    for c in range(1, len(vel)):
        for axis in (0, 1):
            before, after = vel[c - 1, axis], vel[c, axis]
            if before < 0 < after:
                out[2 * axis].add(c)  # moving to smaller x (y): the left (top) side
            elif before > 0 > after:
                out[2 * axis + 1].add(c)
    return out


def test_hidden_walls_glimpse_a_bigger_table(one):
    """Each glimpse of a window with hidden walls is the glimpse of the same ball on the
    rectangle with those sides moved out, and a side hides only from its drawn start and away
    from the ball's contacts with it (found here from velocity flips)."""
    from cueball.windows import HIDE_FAR

    ds = WindowDataset(one, HIDE, samples=300, seed=0, render=True)
    hidden_frames = checked = 0
    for i in range(0, 300, 5):
        seq, ball, t0 = ds.draw(i)
        starts = ds.draw_hide(i)
        x = ds[i]["inputs"].numpy()[:, -1]  # (W, G, G): each step's newest glimpse
        shard, j = one.locate(seq)
        track, vel = shard.frames(j)[:, 0], shard.frames(j, field="velocities")[:, 0]
        contacts = _side_contacts(track, vel)
        table = shard.table(j)
        lo, hi = table.min(0), table.max(0)
        for w in range(HIDE.length):
            f = t0 + w
            lo_f, hi_f = lo.copy(), hi.copy()
            for side in range(4):
                hide = (starts[side] >= 0 and w >= starts[side]
                        and all(abs(c - f) > HIDE.hide_margin for c in contacts[side]))
                if hide:
                    hidden_frames += 1
                    axis, end = divmod(side, 2)
                    if end == 0:
                        lo_f[axis] -= HIDE_FAR
                    else:
                        hi_f[axis] += HIDE_FAR
            rect = np.array([[lo_f[0], lo_f[1]], [hi_f[0], lo_f[1]], [hi_f[0], hi_f[1]],
                             [lo_f[0], hi_f[1]]])
            from cueball.world import Table

            world = shard.world(j).replace(table=Table(rect), positions=track[f][None])
            ref = render_glimpses(Scene.from_worlds([world]), track[f][None], 600.0, 32,
                                  color="grey").numpy()[0, 0]
            np.testing.assert_allclose(x[w], ref, atol=1e-5)
            checked += 1
    assert checked == 60 * HIDE.length and hidden_frames > 100


def test_hiding_draws_its_own_stream_and_share(two):
    import dataclasses

    plain = WindowDataset(two, OC, samples=2000, seed=4, render=False)
    cfg = dataclasses.replace(OC, hide_share=0.3)
    ds = WindowDataset(two, cfg, samples=2000, seed=4, render=False)
    assert [plain.draw(i) for i in range(50)] == [ds.draw(i) for i in range(50)]
    assert plain.draw_hide(0) is None
    draws = np.array([ds.draw_hide(i) for i in range(len(ds))])  # (S, 4)
    on = (draws >= 0).any(1).mean()
    expected = 0.3 * (1 - 0.5 ** 4)  # a window hides, and at least one side is picked
    assert abs(on - expected) < 5 * np.sqrt(expected * (1 - expected) / len(draws))
    assert draws.max() < cfg.length and draws.min() == -1
    # Items collate whether they hide or not, and the windows' targets are unchanged.
    a, b = plain[7], ds[7]
    assert np.array_equal(a["targets"], b["targets"])
    assert b["states"]["vertices"].shape == (cfg.n_frames, *a["states"]["vertices"].shape)
    with pytest.raises(ValueError, match="object-centric"):
        WindowConfig(kind="fc", hide_share=0.5)
    with pytest.raises(ValueError, match="hide_margin"):  # would hide bounces in the targets
        WindowConfig(hide_share=0.5, hide_margin=5)


def test_hidden_polygon_leaves_only_the_balls(dirs):
    """A non-rectangular table leaves the view as a whole: the glimpse is that of the balls on
    an unbounded table (a huge square), and comes back near the ball's wall contacts."""
    data = BilliardsData(dirs["poly"])
    cfg = WindowConfig(kind="oc", glimpse_px=32, hide_share=1.0, hide_margin=2, horizon=2)
    ds = WindowDataset(data, cfg, samples=400, seed=1, render=True)
    hidden = shown = 0
    for i in range(400):
        starts = ds.draw_hide(i)
        if starts[0] < 0:
            continue
        seq, ball, t0 = ds.draw(i)
        shard, j = data.locate(seq)
        ev = shard.seq_events(j)
        walls = ev[(ev[:, 1] == ball) & (ev[:, 2] == -1), 0]
        x = ds[i]["inputs"].numpy()[:, -1]
        pos = shard.frames(j)
        big = 1e5 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)
        for w in range(starts[0], cfg.length):
            f = t0 + w
            if np.any(np.abs(walls - f) <= cfg.hide_margin):
                shown += 1
                continue
            from cueball.world import Table

            world = shard.world(j).replace(table=Table(big + pos[f, ball]), positions=pos[f])
            ref = render_glimpses(Scene.from_worlds([world]), pos[f, ball][None], 600.0, 32,
                                  color="grey").numpy()[0, 0]
            np.testing.assert_allclose(x[w], ref, atol=1e-5)
            hidden += 1
        if hidden > 60 and shown > 5:
            break
    assert hidden > 60 and shown > 5


# -- errors --------------------------------------------------------------------------------------
def test_old_field_names_are_read():
    """Configs written by cueball 0.1.0 named the kind ``model`` and the length ``window``."""
    new = WindowConfig(kind="fc", length=7)
    assert WindowConfig.from_dict(new.to_dict()) == new
    old = {("model" if k == "kind" else "window" if k == "length" else k): v
           for k, v in new.to_dict().items()}
    assert WindowConfig.from_dict(old) == new
    with pytest.raises(ValueError, match="both 'model' and 'kind'"):
        WindowConfig.from_dict({"model": "oc", "kind": "oc"})


@pytest.mark.parametrize(("field", "value", "match"), [
    ("kind", "cnn", "kind"), ("color", "gray", "color"), ("length", 0, "length"),
    ("horizon", -1, "horizon"), ("history", 2.5, "history"), ("glimpse_px", 0, "glimpse_px"),
    ("frame_px", True, "frame_px"), ("glimpse_world", 0.0, "glimpse_world"),
    ("frame_world", float("nan"), "frame_world"), ("glimpse_world", "600", "glimpse_world"),
    ("first_frame_share", 1.5, "first_frame_share"), ("hide_share", -0.1, "hide_share"),
    ("contact_share", 2, "contact_share"),
    ("hide_margin", -1, "hide_margin"),
])
def test_bad_config_values(field, value, match):
    with pytest.raises(ValueError, match=match):
        WindowConfig(**{field: value})


def test_bad_dataset_arguments(two, dirs, tmp_path):
    with pytest.raises(ValueError, match="samples"):
        WindowDataset(two, OC, samples=0)
    with pytest.raises(ValueError, match="seed"):
        WindowDataset(two, OC, samples=1, seed=-1)
    with pytest.raises(ValueError, match="long enough"):
        WindowDataset(two, WindowConfig(length=61), samples=1)
    with pytest.raises(TypeError):
        WindowDataset(two, {"model": "oc"}, samples=1)
    ds = WindowDataset(dirs["two"], OC, samples=3)  # a path opens the dataset
    with pytest.raises(IndexError):
        ds[3]
    with pytest.raises(ValueError, match="epoch"):
        ds.set_epoch(-1)
    with pytest.raises(ValueError, match="render=False"):
        render_inputs({"targets": torch.zeros(1)}, OC)
    assert WindowConfig().to_dict()["glimpse_world"] == 600.0
