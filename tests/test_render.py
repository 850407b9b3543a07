"""Properties of the renderer that would break if the drawing were wrong."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cueball.families import sample_world
from cueball.geometry import distance_to_boundary, points_in_polygon
from cueball.render import (
    FrameRenderer,
    GlimpseRenderer,
    frame_view,
    render_ball_glimpses,
    render_frames,
    render_glimpses,
    to_uint8,
)
from cueball.scene import Scene
from cueball.world import WALL_BAND, Table, World

BLACK, WHITE = [[0.0, 0.0, 0.0]], [1.0, 1.0, 1.0]
R = 25.0


def lone_ball(pos, size=1200.0, wall=WHITE) -> World:
    """A black ball in a big square table; a white wall makes the ball the only ink."""
    return World(Table.rectangle(size, size), [pos], ball_colors=BLACK, wall_color=wall)


def ink_centroid(img: torch.Tensor) -> tuple[float, np.ndarray]:
    """Mass and centroid (x, y in pixel-centre units) of ``1 - intensity`` of ``(1, H, W)``."""
    ink = (1 - img[0]).double().numpy()
    n_h, n_w = ink.shape
    mass = ink.sum()
    x = (ink.sum(0) * (np.arange(n_w) + 0.5)).sum() / mass
    y = (ink.sum(1) * (np.arange(n_h) + 0.5)).sum() / mass
    return mass, np.array([x, y])


def mixed_worlds(seed=0) -> list[World]:
    """Worlds with different vertex counts (4 to 8) and ball counts (1 to 4)."""
    rng = np.random.default_rng(seed)
    return [sample_world("rect", 1, rng), sample_world("polygon", 3, rng, shape="U"),
            sample_world("polygon", 2, rng, shape="vnotch"),
            sample_world("polygon", 4, rng, shape="convex"),
            sample_world("polygon", 3, rng, shape="L")]


# -- mass and centroid ------------------------------------------------------------------------
@pytest.mark.parametrize("pixel_size", [1.0, 2.0])
def test_ball_mass_in_frames(pixel_size):
    rng = np.random.default_rng(1)
    for _ in range(5):
        w = lone_ball(rng.uniform(550, 650, 2), wall=[0.3, 0.3, 0.3])
        img = render_frames(Scene.from_worlds([w]), pixel_size, origin=(450, 450),
                            size=(300, 300), color="grey")[0]  # no wall in this view
        mass, _ = ink_centroid(img)
        assert mass * pixel_size**2 == pytest.approx(np.pi * R**2, rel=0.01)


@pytest.mark.parametrize(("glimpse_world", "glimpse_px"), [(600.0, 128), (300.0, 64)])
def test_ball_mass_in_glimpses(glimpse_world, glimpse_px):
    rng = np.random.default_rng(2)
    centre = np.array([600.0, 600.0])
    for _ in range(3):
        w = lone_ball(centre + rng.uniform(-40, 40, 2))
        sc = Scene.from_worlds([w])
        # Fixated and off-centre (ball seen from a centre that is not its own).
        for c in (w.positions, centre[None]):
            img = render_glimpses(sc, c, glimpse_world, glimpse_px, color="grey")[0]
            mass, _ = ink_centroid(img)
            area = np.pi * R**2 / (glimpse_world / glimpse_px) ** 2
            assert mass == pytest.approx(area, rel=0.01)


@pytest.mark.parametrize("pixel_size", [1.0, 2.0])
def test_quarter_pixel_shift_moves_centroid(pixel_size):
    rng = np.random.default_rng(3)
    for _ in range(4):
        p = rng.uniform(580, 620, 2)
        cents = []
        for d in ([0, 0], [0.25, 0], [0, 0.25]):
            sc = Scene.from_worlds([lone_ball(p + d)])
            img = render_frames(sc, pixel_size, origin=(500, 500), size=(200, 200),
                                color="grey")[0]
            cents.append(ink_centroid(img)[1] * pixel_size)  # world px
        np.testing.assert_allclose(cents[1] - cents[0], [0.25, 0], atol=0.02)
        np.testing.assert_allclose(cents[2] - cents[0], [0, 0.25], atol=0.02)


def test_fixated_ball_sits_at_glimpse_centre():
    rng = np.random.default_rng(4)
    worlds = [lone_ball(rng.uniform(100, 1100, 2) + rng.uniform(0, 1, 2)) for _ in range(8)]
    for g in (64, 63):
        imgs = render_ball_glimpses(Scene.from_worlds(worlds), 0, 600.0, g, color="grey")
        for img in imgs:
            _, c = ink_centroid(img)
            np.testing.assert_allclose(c, [g / 2, g / 2], atol=1e-3)
            assert torch.allclose(img, img.flip(-1), atol=1e-6)  # symmetric about the centre
            assert torch.allclose(img, img.flip(-2), atol=1e-6)


def test_glimpse_pixel_grid_matches_frames():
    """A glimpse is the frame renderer on the stated grid: centre + ((j+.5) - G/2) * step."""
    w = mixed_worlds()[1]
    sc = Scene.from_worlds([w], dtype=torch.float64)
    g, gw = 16, 160.0
    c = w.positions[0]
    glimpse = render_glimpses(sc, c[None], gw, g)
    frame = render_frames(sc, gw / g, origin=c - gw / 2, size=(gw, gw))
    assert frame.shape == glimpse.shape
    assert torch.allclose(glimpse, frame, atol=1e-9)


# -- determinism and batching -----------------------------------------------------------------
def test_a_world_renders_the_same_in_a_batch_and_in_another_thread():
    """Frames and glimpses of world 0 drawn in a batch of mixed worlds equal those drawn alone,
    and a render in another thread equals this one (no hidden shared state)."""
    import threading

    worlds = mixed_worlds()
    sc = Scene.from_worlds(worlds)
    origin, size = frame_view(sc)
    batch = render_frames(sc, origin=origin, size=size)
    alone_scene = Scene.from_worlds(worlds[:1])
    alone = render_frames(alone_scene, origin=origin, size=size)
    assert torch.equal(batch[:1], alone)
    g = render_ball_glimpses(sc, None, color="grey")
    g0 = render_ball_glimpses(alone_scene, None, color="grey")
    assert torch.equal(g[:1, : worlds[0].n_balls], g0)
    box = {}
    t = threading.Thread(target=lambda: box.update(f=render_frames(sc, origin=origin,
                                                                     size=size)))
    t.start()
    t.join()
    assert torch.equal(box["f"], batch)


@pytest.mark.parametrize("color", ["rgb", "grey"])
def test_batch_equals_single_renders(color):
    worlds = mixed_worlds()
    assert len({w.table.n_vertices for w in worlds}) > 2 and len({w.n_balls for w in worlds}) > 2
    sc = Scene.from_worlds(worlds)
    origin, size = frame_view(sc)
    frames = render_frames(sc, 2.0, origin=origin, size=size, color=color)
    glimpses = render_ball_glimpses(sc, 0, color=color, chunk_pixels=3 * 64 * 64)
    for i, w in enumerate(worlds):
        one = Scene.from_worlds([w])
        f = render_frames(one, 2.0, origin=origin, size=size, color=color)[0]
        g = render_ball_glimpses(one, 0, color=color)[0]
        assert (frames[i] - f).abs().max() <= 1e-6
        assert (glimpses[i] - g).abs().max() <= 1e-6


@pytest.mark.parametrize("color", ["rgb", "grey"])
def test_a_prepared_glimpse_renderer_draws_the_same_bits_as_render_glimpses(color):
    """Imagination's renderer keeps the tables' sorted edges and colours across frames: at new
    positions (balls moved, glimpses on other balls, a chunked reference) every glimpse equals
    render_glimpses of the moved scene, bit for bit."""
    sc = Scene.from_worlds(mixed_worlds())
    prepared = GlimpseRenderer(sc, 500.0, 24, color=color)
    rng = np.random.default_rng(3)
    for k in range(3):
        pos = sc.positions + torch.from_numpy(rng.normal(0, 20.0, sc.positions.shape)).float()
        which = torch.from_numpy(rng.integers(0, sc.ball_mask.sum(1).numpy()))  # (B,)
        centers = pos[torch.arange(sc.n_worlds), which]
        ref = render_glimpses(sc.with_positions(pos), centers, 500.0, 24, color=color,
                              chunk_pixels=None if k else 2 * 24 * 24)
        assert torch.equal(prepared(pos, centers), ref)
    assert torch.equal(prepared(pos.double().numpy(), centers.double()), ref)  # converted
    idx = torch.tensor([3, 0, 3])  # take gathers (and may repeat) items
    assert torch.equal(prepared.take(idx)(pos[idx], centers[idx]), ref[idx])
    with pytest.raises(ValueError, match="positions must be"):
        prepared(sc.positions[:2], centers[:2])


@pytest.mark.parametrize("color", ["rgb", "grey"])
def test_a_prepared_frame_renderer_draws_the_same_bits_as_render_frames(color):
    """FC imagination's renderer draws each item's table layer once (its view does not move)
    and the balls over a copy of it at every call: at new positions every frame equals
    render_frames of the moved scene, bit for bit, with one view per item or one for all."""
    sc = Scene.from_worlds(mixed_worlds())
    rng = np.random.default_rng(4)
    origins = torch.from_numpy(rng.uniform(-40, 40, (sc.n_worlds, 2)))
    for origin, size in ((origins, (700.0, 700.0)), (None, None)):
        prepared = FrameRenderer(sc, 12.0, origin=origin, size=size, color=color)
        for k in range(3):
            pos = sc.positions + torch.from_numpy(rng.normal(0, 30.0, sc.positions.shape)).float()
            ref = render_frames(sc.with_positions(pos), 12.0, origin=origin, size=size,
                                color=color, chunk_pixels=None if k else 2 * 60 * 60)
            assert torch.equal(prepared(pos), ref)
            assert not torch.equal(prepared(pos), prepared(sc.positions))  # the balls moved
    assert torch.equal(prepared(pos.double().numpy()), ref)  # converted
    idx = torch.tensor([3, 0, 3])  # take gathers (and may repeat) items
    assert torch.equal(prepared.take(idx)(pos[idx]), ref[idx])
    with pytest.raises(ValueError, match="positions must have shape"):
        prepared(sc.positions[:2])


def test_padded_balls_and_edges_do_not_change_image():
    worlds = mixed_worlds()
    sc = Scene.from_worlds(worlds)
    assert not bool(sc.vertex_mask.all()) and not bool(sc.ball_mask.all())
    nan = float("nan")
    vm, bm = sc.vertex_mask[..., None], sc.ball_mask[..., None]
    garbage = Scene(  # NaNs in every padded slot
        torch.where(vm, sc.vertices, nan), sc.vertex_mask, torch.where(bm, sc.positions, nan),
        torch.where(sc.ball_mask, sc.radii, nan), sc.ball_mask,
        torch.where(bm, sc.ball_colors, nan), sc.wall_color)
    for color in ("rgb", "grey"):
        assert torch.equal(render_frames(sc, 3.0, color=color),
                           render_frames(garbage, 3.0, color=color))
        assert torch.equal(render_ball_glimpses(sc, None, color=color),
                           render_ball_glimpses(garbage, None, color=color))


def test_all_ball_glimpses_and_positions_override():
    worlds = mixed_worlds()
    sc = Scene.from_worlds(worlds)
    allg = render_ball_glimpses(sc, None, glimpse_px=32)  # (B, N, 3, 32, 32)
    assert allg.shape == (len(worlds), 4, 3, 32, 32)
    for k in range(4):
        has = sc.ball_mask[:, k]
        one = render_ball_glimpses(sc, k, glimpse_px=32)
        assert torch.equal(allg[has, k], one[has])
        assert bool((allg[~has, k] == 1).all())  # padded balls: blank
    # Overriding positions equals building the worlds at those positions.
    moved = [w.replace(positions=w.positions + [[3.25, -1.5]]) for w in worlds]
    new_pos = [w.positions for w in moved]
    a = render_frames(Scene.from_worlds(worlds, positions=new_pos), 2.0)
    b = render_frames(Scene.from_worlds(moved), 2.0)
    assert torch.equal(a, b)
    frames = sc.frames(torch.stack([sc.positions, sc.positions + 1.0], 1))  # (B*2) items
    assert torch.equal(render_frames(frames, 2.0)[1::2],
                       render_frames(sc.with_positions(sc.positions + 1.0), 2.0))


# -- walls, colours ---------------------------------------------------------------------------
def test_wall_band():
    wall = np.array([0.2, 0.4, 0.6])
    w = World(Table.rectangle(400.0, 300.0), [[200.0, 150.0]], wall_color=wall)
    img = render_frames(Scene.from_worlds([w]), 1.0, origin=(-100, -100), size=(600, 500))[0]

    def at(x, y):  # the pixel whose centre is (x, y): x, y at half-integers
        return img[:, int(y + 100), int(x + 100)].numpy()

    for x, y in [(-15.5, 100.5), (415.5, 200.5), (300.5, -2.5), (100.5, 328.5), (-10.5, -10.5)]:
        np.testing.assert_allclose(at(x, y), wall, atol=1e-6)  # in the band
    for x, y in [(5.5, 100.5), (100.5, 5.5), (390.5, 290.5)]:
        np.testing.assert_allclose(at(x, y), 1.0, atol=1e-6)  # inside the table
    for x, y in [(-33.5, 100.5), (100.5, 335.5), (-25.5, -25.5)]:
        np.testing.assert_allclose(at(x, y), 1.0, atol=1e-6)  # beyond the band (corner round)


@pytest.mark.parametrize("ps", [4.0, 45.0])  # 45: ramps wider than the band overlap
def test_wall_coverage_matches_reference_on_nonconvex_tables(ps):
    rng = np.random.default_rng(5)
    worlds = [sample_world("polygon", 1, rng, shape=s) for s in ("T", "vnotch", "convex")]
    worlds = [w.replace(ball_colors=[WHITE], wall_color=[0.0, 0.0, 0.0]) for w in worlds]
    sc = Scene.from_worlds(worlds, dtype=torch.float64)
    origin, size = frame_view(sc, ps)
    img = render_frames(sc, ps, origin=origin, size=size, color="grey")[:, 0]  # (B, H, W)
    n_h, n_w = img.shape[1:]
    xx, yy = np.meshgrid(origin[0] + (np.arange(n_w) + 0.5) * ps,
                         origin[1] + (np.arange(n_h) + 0.5) * ps)
    pts = np.stack([xx, yy], -1)
    for i, w in enumerate(worlds):
        v = w.table.vertices
        sd = np.where(points_in_polygon(pts, v), -1, 1) * distance_to_boundary(pts, v)
        cov = np.clip(0.5 + sd / ps, 0, 1) * np.clip(0.5 + (WALL_BAND - sd) / ps, 0, 1)
        np.testing.assert_allclose(1 - img[i].numpy(), cov, atol=1e-9)


def test_grey_is_luminance_of_rgb():
    sc = Scene.from_worlds(mixed_worlds())
    luma = torch.tensor([0.299, 0.587, 0.114])
    for rgb, grey in [(render_frames(sc, 2.0), render_frames(sc, 2.0, color="grey")),
                      (render_ball_glimpses(sc, 1), render_ball_glimpses(sc, 1, color="grey"))]:
        assert grey.shape[1] == 1
        assert torch.allclose(torch.einsum("bchw,c->bhw", rgb, luma), grey[:, 0], atol=1e-6)


def test_balls_drawn_over_in_index_order():
    t = Table.rectangle(400.0, 400.0)
    w = World(t, [[100.0, 200.0], [300.0, 200.0]], ball_colors=[[1, 0, 0], [0, 0, 1]])
    sc = Scene.from_worlds([w])
    # Put ball 1 on top of ball 0 (renderer needs no physical validity).
    sc = sc.with_positions(torch.tensor([[[200.0, 200.0], [210.0, 200.0]]]))
    img = render_frames(sc, 1.0, origin=(0, 0), size=(400, 400))[0]
    np.testing.assert_allclose(img[:, 200, 205].numpy(), [0, 0, 1], atol=1e-6)  # both: top
    np.testing.assert_allclose(img[:, 200, 180].numpy(), [1, 0, 0], atol=1e-6)  # ball 0 only


# -- trails, output helpers -------------------------------------------------------------------
def test_trails():
    w = lone_ball([600.0, 600.0], wall=[0.3, 0.3, 0.3])
    sc = Scene.from_worlds([w])
    pts = torch.tensor([[[[450.0, 500.0], [500.0, 500.0], [550.0, 500.0]]]])  # (1, 1, 3, 2)
    kw = dict(origin=(400, 400), size=(300, 300), color="grey")
    plain = render_frames(sc, 1.0, **kw)
    hidden = render_frames(sc, 1.0, trails=pts, trail_alpha=torch.zeros(1, 1, 3), **kw)
    assert torch.equal(plain, hidden)
    drawn = render_frames(sc, 1.0, trails=pts, trail_width=4.0, **kw)
    ink = float((drawn - plain).abs().sum())
    assert ink == pytest.approx(100 * 4 + np.pi * 2**2, rel=0.03)  # capsule area
    fading = render_frames(sc, 1.0, trails=pts, trail_width=4.0,
                           trail_alpha=torch.tensor([[[1.0, 0.5, 0.0]]]), **kw)
    assert float((fading - plain).abs().sum()) == pytest.approx(ink / 2, rel=0.05)


@pytest.mark.parametrize("color", ["rgb", "grey"])
def test_frames_over_a_table_layer_equal_frames_drawn_in_full(color):
    worlds = mixed_worlds()
    sc = Scene.from_worlds(worlds)
    bare = Scene(sc.vertices, sc.vertex_mask, sc.positions, sc.radii,
                 torch.zeros_like(sc.ball_mask), sc.ball_colors, sc.wall_color)
    pts = sc.positions[:, :, None].repeat(1, 1, 3, 1) + torch.tensor([0.0, 30.0, 60.0])[:, None]
    kw = dict(origin=(-20, -20), size=(700, 700), color=color, chunk_pixels=3000)
    layer = render_frames(bare, 4.0, **kw)
    for extra in ({}, {"trails": pts.to(sc.dtype), "trail_width": 5.0}):
        full = render_frames(sc, 4.0, **kw, **extra)
        over = render_frames(sc, 4.0, background=layer, **kw, **extra)
        assert torch.equal(full, over)
    assert not torch.equal(layer, full)  # the balls are drawn over it
    spare = layer.clone()
    into = render_frames(sc, 4.0, background=spare, overwrite_background=True, **kw, **extra)
    assert into.data_ptr() == spare.data_ptr() and torch.equal(into, full)
    with pytest.raises(ValueError, match="background must be a tensor of shape"):
        render_frames(sc, 4.0, background=layer[:1], **kw)
    with pytest.raises(ValueError, match="needs a background"):
        render_frames(sc, 4.0, overwrite_background=True, **kw)
    with pytest.raises(ValueError, match="contiguous background"):
        render_frames(sc, 4.0, background=layer.double(), overwrite_background=True, **kw)
    # to_uint8 may convert in the images' own memory: the same bytes.
    assert np.array_equal(to_uint8(full.clone(), overwrite=True), to_uint8(full))


def test_to_uint8_and_errors():
    sc = Scene.from_worlds(mixed_worlds()[:2])
    frames = render_frames(sc, 4.0)
    out = to_uint8(frames)
    assert out.dtype == np.uint8 and out.shape == (2, *frames.shape[2:], 3)
    # values: [0, 1] to 0..255, rounded half up, clamped; channels last, pixel for pixel
    assert np.array_equal(out, np.floor(np.clip(frames.permute(0, 2, 3, 1).numpy(), 0, 1)
                                        * 255 + 0.5).astype(np.uint8))
    probe = torch.tensor([0.0, 0.2, 0.5, 1.0, -0.5, 1.5, 0.998]).view(1, 1, 1, 7)
    assert to_uint8(probe)[0, 0, :, 0].tolist() == [0, 51, 128, 255, 0, 255, 254]
    from cueball.video import _rgb_uint8  # video frames (T, H, W, 1|3) go through it too

    grey = probe.permute(0, 2, 3, 1).numpy()  # (1, 1, 7, 1)
    assert np.array_equal(_rgb_uint8(grey)[0, 0, :, 2], to_uint8(probe)[0, 0, :, 0])
    with pytest.raises(ValueError):
        render_frames(sc, color="hsv")
    with pytest.raises(ValueError):
        render_glimpses(sc, np.zeros((3, 2)))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu():
    sc = Scene.from_worlds(mixed_worlds())
    cpu = render_ball_glimpses(sc, None, color="grey")
    gpu = render_ball_glimpses(sc.to("cuda"), None, color="grey")
    assert gpu.device.type == "cuda"
    assert (gpu.cpu() - cpu).abs().max() <= 1e-4
