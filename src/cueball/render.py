"""The one renderer: antialiased, deterministic, batched drawing of billiards worlds in torch.

Frames, glimpses, videos and figures all draw through :func:`render_frames` and
:func:`render_glimpses`; the same code runs on CPU and GPU (every tensor is made on the device of
the :class:`cueball.scene.Scene`).

Antialiasing is by coverage from signed distance: a pixel whose centre lies at signed distance
``sd`` (world px, negative inside) from a shape is covered ``clamp(0.5 - sd / pixel_size, 0, 1)``,
a one-pixel linear ramp, so rendered mass and centroids track sub-pixel motion. Layers, back to
front: white background (1.0), the wall band (``WALL_BAND`` px thick, outside the table interior),
optional trails, then the balls "over" in index order.

Speed comes from separability: pixel centres form a regular grid, so every per-edge and per-ball
term is a sum of a per-column and a per-row term, computed once per chunk of images and broadcast.
Axis-aligned edges (rectangles, L, T, U and notched tables) reduce to one broadcast add per edge;
the inside test counts edge crossings per row with a scatter and a cumulative sum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch

from cueball.scene import Scene, TensorLike, to_tensor
from cueball.world import WALL_BAND

__all__ = ["COLORS", "LUMA", "MAX_FRAME_PX", "FrameRenderer", "GlimpseRenderer", "frame_view",
           "render_ball_glimpses", "render_frames", "render_glimpses", "to_uint8"]

LUMA = (0.299, 0.587, 0.114)
"""Greyscale weights (ITU-R BT.601 luma) applied to RGB colours."""
COLORS = ("rgb", "grey")
MAX_FRAME_PX = 8192
_CHUNK_PIXELS = {"cpu": 1 << 19, "cuda": 1 << 25}
"""Pixels rendered per chunk (bounds memory; the CPU value keeps temporaries near cache size)."""


# -- public rendering functions -------------------------------------------------------------------
def frame_view(scene: Scene, pixel_size: float = 1.0,
                 margin: float = WALL_BAND) -> tuple[np.ndarray, np.ndarray]:
    """The default frame view ``(origin, size)`` in world px: the union bounding box of the
    tables grown by ``margin`` plus one pixel (room for the antialiasing ramp)."""
    lo, hi = scene.bounds()
    pad = margin + pixel_size
    return lo - pad, (hi - lo) + 2 * pad


def render_frames(scene: Scene, pixel_size: float = 1.0, *, origin: TensorLike | None = None,
                  size: TensorLike | None = None, color: str = "rgb",
                  trails: TensorLike | None = None, trail_alpha: TensorLike | None = None,
                  trail_colors: TensorLike | None = None, trail_width: float = 3.0,
                  chunk_pixels: int | None = None, background: torch.Tensor | None = None,
                  overwrite_background: bool = False) -> torch.Tensor:
    """Render whole frames ``(B, C, H, W)`` (C = 3 for ``"rgb"``, 1 for ``"grey"``).

    The view has top-left corner ``origin`` (``(2,)`` or per item ``(B, 2)``, world px) and
    extent ``size`` = (width, height) in world px, default :func:`frame_view`; pixel (i, j)
    has centre ``origin + ((j + 0.5), (i + 0.5)) * pixel_size``.

    ``trails`` ``(B, L, K, 2)`` are L polylines of K points per item (e.g. each ball's recent
    positions), drawn ``trail_width`` world px wide under the balls with opacity interpolated
    from ``trail_alpha`` ``(B, L, K)`` (default 1; 0 hides a point, e.g. padding) in
    ``trail_colors`` ``(B, L, 3)`` (default the ball colours, which needs L == N).

    ``background`` ``(B, C, H, W)``: the table layer of these very frames (the same tables,
    wall colours, view and colour mode), e.g. frames rendered earlier with no ball in the
    scene's ``ball_mask``; the walls are then not drawn again: trails and balls go over a copy of
    it, and the frames equal those drawn in full (a test says so). For many frames of one table.
    With ``overwrite_background`` the frames are drawn into ``background`` itself (returned),
    which saves the copy when the layer is not needed again.
    """
    _check_color(color)
    pixel_size, ref, xs, ys = _frame_grid(scene, pixel_size, origin, size)
    n_h, n_w = len(ys), len(xs)
    tr = None
    if trails is not None:
        tr = _prepare_trails(scene, ref, trails, trail_alpha, trail_colors, trail_width,
                             pixel_size, color)
    items = torch.arange(scene.n_worlds, device=scene.device)
    if background is not None:
        want = (scene.n_worlds, 3 if color == "rgb" else 1, n_h, n_w)
        if not isinstance(background, torch.Tensor) or tuple(background.shape) != want:
            raise ValueError(f"background must be a tensor of shape {want}, got "
                             f"{getattr(background, 'shape', type(background).__name__)}")
        same = (background.device == scene.device and background.dtype == scene.dtype
                and background.is_contiguous())
        if overwrite_background and not same:
            raise ValueError("overwrite_background needs a contiguous background of the scene's "
                             f"device and dtype ({scene.device}, {scene.dtype})")
        background = background.to(device=scene.device, dtype=scene.dtype)
    elif overwrite_background:
        raise ValueError("overwrite_background needs a background")
    return _render(scene, items, ref, xs, ys, 0.5, pixel_size, color, tr, chunk_pixels,
                   background, overwrite_background)


def _frame_grid(scene: Scene, pixel_size: float, origin, size
                ) -> tuple[float, torch.Tensor, torch.Tensor, torch.Tensor]:
    """A frame view's pixel size, top-left corners ``(B, 2)`` and pixel-centre offsets
    ``xs`` ``(W,)``, ``ys`` ``(H,)`` (``origin`` / ``size`` None: :func:`frame_view`)."""
    pixel_size = float(pixel_size)
    if not pixel_size > 0:
        raise ValueError(f"pixel_size must be > 0, got {pixel_size}")
    if origin is None or size is None:
        d_origin, d_size = frame_view(scene, pixel_size)
        origin = d_origin if origin is None else origin
        size = d_size if size is None else size
    size = np.asarray(size, dtype=np.float64).reshape(2)
    n_w, n_h = (max(1, math.ceil(s / pixel_size - 1e-9)) for s in size)
    if max(n_w, n_h) > MAX_FRAME_PX:
        raise ValueError(f"a {n_w} x {n_h}-px frame; at most {MAX_FRAME_PX} px a side")
    ref = scene.per_item(origin, "origin")  # (B, 2)
    return pixel_size, ref, _grid(n_w, 0.5, pixel_size, scene), _grid(n_h, 0.5, pixel_size, scene)


class FrameRenderer:
    """Frames of one scene's items, each through its own fixed view, drawn again and again
    at new ball positions (as FC imagination draws every (world, ball) pair once per frame).
    The table layer does not move, so it is drawn once; a call copies it and draws the balls
    over it: the same bits as ``render_frames(scene.with_positions(positions), pixel_size,
    origin=origin, size=size, color=color)`` (the ``background`` path of
    :func:`render_frames`)."""

    def __init__(self, scene: Scene, pixel_size: float = 1.0, *, origin: TensorLike | None = None,
                 size: TensorLike | None = None, color: str = "rgb",
                 prepared: tuple | None = None) -> None:
        _check_color(color)
        self.scene, self.color = scene, color
        if prepared is None:
            grid = _frame_grid(scene, pixel_size, origin, size)
            empty = replace(scene, ball_mask=torch.zeros_like(scene.ball_mask))
            step, ref, xs, ys = grid
            layer = _render(empty, None, ref, xs, ys, 0.5, step, color, None,
                            None)  # (B, C, H, W): the walls alone (no ball)
            prepared = (*grid, layer, _Static.of(scene, color, edges=False))
        self.prepared = prepared

    def take(self, index: torch.Tensor) -> FrameRenderer:
        """The renderer of items ``index`` ``(M,)`` (what it keeps, gathered: no redrawing);
        each item keeps its view (the default one too: that of the whole scene)."""
        step, ref, xs, ys, layer, static = self.prepared
        return FrameRenderer(self.scene.take(index), color=self.color,
                             prepared=(step, ref[index], xs, ys, layer[index],
                                       static.take(index)))

    def __call__(self, positions: torch.Tensor) -> torch.Tensor:
        """Item b's balls at ``positions[b]`` ``(B, N, 2)`` (moved to the scene's device and
        dtype) -> ``(B, C, H, W)``."""
        scene = self.scene.with_positions(positions)  # converted, its shape checked
        step, ref, xs, ys, layer, static = self.prepared
        return _render(scene, None, ref, xs, ys, 0.5, step, self.color, None, None,
                       layer.clone(), in_place=True, static=static)


def render_glimpses(scene: Scene, centers: TensorLike, glimpse_world: float = 600.0,
                    glimpse_px: int = 64, *, color: str = "rgb", items: TensorLike | None = None,
                    chunk_pixels: int | None = None) -> torch.Tensor:
    """Render square glimpses ``(M, C, G, G)`` of ``glimpse_world`` world px centred exactly on
    ``centers`` ``(M, 2)``, at ``G = glimpse_px`` pixels.

    Pixel (i, j) has centre ``center + ((j + 0.5) - G/2, (i + 0.5) - G/2) * glimpse_world / G``
    (row i is y), so a ball at the centre is symmetric about the image centre. Glimpse m shows
    scene item ``items[m]`` (default m, with M = B): many glimpses of one scene need no copies.
    """
    _check_color(color)
    c0, step, grid = _glimpse_grid(scene, glimpse_world, glimpse_px)
    if items is not None:
        items = to_tensor(items, scene.device, torch.long).reshape(-1)
    m = scene.n_worlds if items is None else len(items)
    ref = to_tensor(centers, scene.device, scene.dtype)
    if ref.shape != (m, 2):
        raise ValueError(f"centers must have shape ({m}, 2), got {tuple(ref.shape)}")
    return _render(scene, items, ref, grid, grid, c0, step, color, None, chunk_pixels)


def _glimpse_grid(scene: Scene, glimpse_world: float, glimpse_px: int
                  ) -> tuple[float, float, torch.Tensor]:
    """A glimpse's ``c0``, pixel size and pixel-centre offsets ``(G,)`` (symmetric about 0)."""
    g = int(glimpse_px)
    if g < 1 or not glimpse_world > 0:
        raise ValueError(f"need glimpse_px >= 1 and glimpse_world > 0, got {glimpse_px}, "
                         f"{glimpse_world}")
    step = float(glimpse_world) / g
    c0 = 0.5 - g / 2
    return c0, step, _grid(g, c0, step, scene)


class GlimpseRenderer:
    """Glimpses of one scene's items drawn again and again at new ball positions, as
    imagination draws every (world, ball) pair once per frame. What does not depend on the
    positions -- the sorted edges, the colours, the pixel grid -- is computed once; a call draws
    the same bits as ``render_glimpses(scene.with_positions(positions), centers, ...)``."""

    def __init__(self, scene: Scene, glimpse_world: float = 600.0, glimpse_px: int = 64, *,
                 color: str = "rgb", static: _Static | None = None) -> None:
        _check_color(color)
        self.scene, self.color = scene, color
        self.glimpse_world, self.glimpse_px = glimpse_world, glimpse_px
        self.c0, self.step, self.grid = _glimpse_grid(scene, glimpse_world, glimpse_px)
        self.static = _Static.of(scene, color) if static is None else static

    def take(self, index: torch.Tensor) -> GlimpseRenderer:
        """The renderer of items ``index`` ``(M,)`` (what it keeps, gathered: no recomputing)."""
        return GlimpseRenderer(self.scene.take(index), self.glimpse_world, self.glimpse_px,
                               color=self.color, static=self.static.take(index))

    def __call__(self, positions: torch.Tensor, centers: torch.Tensor) -> torch.Tensor:
        """Item m's balls at ``positions[m]`` ``(B, N, 2)``, glimpse m centred on ``centers[m]``
        ``(B, 2)`` (moved to the scene's device and dtype) -> ``(B, C, G, G)``."""
        sc = self.scene
        positions = to_tensor(positions, sc.device, sc.dtype)
        centers = to_tensor(centers, sc.device, sc.dtype)
        if positions.shape != sc.positions.shape or centers.shape != (sc.n_worlds, 2):
            raise ValueError(f"positions must be {tuple(sc.positions.shape)} and centers "
                             f"({sc.n_worlds}, 2), got {tuple(positions.shape)}, "
                             f"{tuple(centers.shape)}")
        return _render(sc.with_positions(positions), None, centers, self.grid, self.grid,
                       self.c0, self.step, self.color, None, None, static=self.static)


def render_ball_glimpses(scene: Scene, ball: TensorLike | None = None, glimpse_world: float = 600.0,
                         glimpse_px: int = 64, *, color: str = "rgb",
                         chunk_pixels: int | None = None) -> torch.Tensor:
    """Glimpses centred on balls: ``ball`` an int or ``(B,)`` ints -> ``(B, C, G, G)``, each
    item fixating its ball ``ball[b]``; ``ball=None`` -> every ball, ``(B, N, C, G, G)``, where
    padded balls get blank (1.0) images."""
    n_b, n_n = scene.n_worlds, scene.n_balls
    if ball is not None:
        k = to_tensor(ball, scene.device, torch.long).expand(n_b)
        centers = scene.positions[torch.arange(n_b, device=scene.device), k]  # (B, 2)
        return render_glimpses(scene, centers, glimpse_world, glimpse_px, color=color,
                               chunk_pixels=chunk_pixels)
    flat = scene.ball_mask.reshape(-1)  # (B * N,)
    which = torch.nonzero(flat).squeeze(1)  # valid (b, n) pairs
    imgs = render_glimpses(scene, scene.positions.reshape(-1, 2)[which], glimpse_world,
                           glimpse_px, color=color, items=which // n_n,
                           chunk_pixels=chunk_pixels)  # (M, C, G, G)
    out = imgs.new_ones((n_b * n_n, *imgs.shape[1:]))
    out[which] = imgs
    return out.reshape(n_b, n_n, *imgs.shape[1:])


def to_uint8(images: torch.Tensor, overwrite: bool = False) -> np.ndarray:
    """Images ``(B, C, H, W)`` in [0, 1] as ``(B, H, W, C)`` uint8 numpy (for video writers);
    ``overwrite``: the conversion may use ``images`` as its scratch space (no temporary)."""
    x = images.detach()
    x = (x.clamp_(0, 1) if overwrite else x.clamp(0, 1)).mul_(255).add_(0.5).to(torch.uint8)
    return x.permute(0, 2, 3, 1).cpu().numpy()


# -- core: one chunk of images at a time ----------------------------------------------------------
def _check_color(color: str) -> None:
    if color not in COLORS:
        raise ValueError(f"color must be one of {COLORS}, got {color!r}")


def _grid(n: int, c0: float, step: float, scene: Scene) -> torch.Tensor:
    """Pixel-centre offsets ``(j + c0) * step`` for j < n, ``(n,)`` (computed in float64)."""
    j = torch.arange(n, dtype=torch.float64, device=scene.device)
    return ((j + c0) * step).to(scene.dtype)


def _colors(scene: Scene, color: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Ball colours ``(B, N, C)`` and wall colours ``(B, C)`` in the output colour space."""
    if color == "rgb":
        return scene.ball_colors, scene.wall_color
    return _luma(scene.ball_colors), _luma(scene.wall_color)


def _luma(rgb: torch.Tensor) -> torch.Tensor:
    """Grey ``(..., 1)`` of RGB ``(..., 3)``, elementwise: a matrix product would round
    differently with the batch size (BLAS kernels), and a batch must equal single renders."""
    r, g, b = rgb.unbind(-1)
    return (r * LUMA[0] + g * LUMA[1] + b * LUMA[2])[..., None]


@dataclass(frozen=True, eq=False)
class _Static:
    """What :func:`_render` derives from a scene's tables and colours alone: its edges sorted
    (:meth:`Scene.sorted_edges`) and the colours in the output colour space (:func:`_colors`)."""

    edges: tuple[torch.Tensor, torch.Tensor] | None  # (B, V, 2) each; None: not needed
    ball_c: torch.Tensor  # (B, N, C)
    wall_c: torch.Tensor  # (B, C)

    @classmethod
    def of(cls, scene: Scene, color: str, edges: bool = True) -> _Static:
        return cls(scene.sorted_edges() if edges else None, *_colors(scene, color))

    def take(self, index: torch.Tensor) -> _Static:
        """The same of items ``index`` (as :meth:`Scene.take`)."""
        edges = None if self.edges is None else (self.edges[0][index], self.edges[1][index])
        return _Static(edges, self.ball_c[index], self.wall_c[index])


def _render(scene: Scene, items: torch.Tensor | None, ref: torch.Tensor, xs: torch.Tensor,
            ys: torch.Tensor, c0: float, step: float, color: str, trails: _Trails | None,
            chunk_pixels: int | None, background: torch.Tensor | None = None,
            in_place: bool = False, static: _Static | None = None) -> torch.Tensor:
    """Images ``(M, C, H, W)``: item ``items[m]`` on the grid ``ref[m] + (xs[j], ys[i])``,
    where ``xs = (j + c0) * step`` (needed by the row-crossing inside test); over
    ``background`` ``(M, C, H, W)`` instead of a newly drawn table layer when given (into it,
    ``in_place``). ``items=None``: image m shows item m (no gathers). ``static``: the scene's
    :class:`_Static`, when the caller keeps it across renders of the same tables."""
    if items is None and trails is not None:
        items = torch.arange(len(ref), device=scene.device)
    m_total, n_h, n_w = len(ref), len(ys), len(xs)
    if static is None:  # the walls are drawn here, unless they come with the background
        static = _Static.of(scene, color, edges=background is None)
    ball_c, wall_c = static.ball_c, static.wall_c  # (B, N, C), (B, C)
    n_c = wall_c.shape[1]
    if chunk_pixels is None:
        chunk_pixels = _CHUNK_PIXELS.get(scene.device.type, _CHUNK_PIXELS["cuda"])
    chunk = max(1, chunk_pixels // (n_h * n_w))
    out = background if in_place else torch.empty((m_total, n_c, n_h, n_w),
                                                  device=scene.device, dtype=scene.dtype)
    for lo in range(0, m_total, chunk):
        sl = slice(lo, lo + chunk)
        it, r = (sl if items is None else items[sl]), ref[sl][:, None, :]  # (M,), (M, 1, 2)
        # Shapes relative to each image's reference point (exact zero for a fixated ball).
        if background is None:
            a, b = static.edges[0][it] - r, static.edges[1][it] - r  # (M, V, 2)
            sd = _polygon_sd(a, b, xs, ys, c0, step)  # (M, H, W)
            img = _wall_layer(sd, wall_c[it], step, out[sl])  # (M, C, H, W), a view of out
        else:
            img = out[sl] if in_place else out[sl].copy_(background[sl])
        if trails is not None:
            cov, cols = _trail_cover(trails, it, n_h, n_w), trails.colors[it]  # (M, L, H, W)
            for k in range(cov.shape[1]):
                img.lerp_(cols[:, k, :, None, None], cov[:, k, None])
        mask = scene.ball_mask[it]  # (M, N)
        pos = torch.where(mask[..., None], scene.positions[it] - r, 0)  # (M, N, 2)
        cols = torch.where(mask[..., None], ball_c[it], 0)  # (M, N, C)
        _draw_balls(img, pos, scene.radii[it], mask, cols, xs, ys, c0, step)
    return out


def _polygon_sd(a: torch.Tensor, b: torch.Tensor, xs: torch.Tensor, ys: torch.Tensor,
                c0: float, step: float) -> torch.Tensor:
    """Signed distance ``(M, H, W)`` from pixel centres ``(xs[j], ys[i])`` to polygons with edges
    ``a -> b`` ``(M, V, 2)``: the minimum distance to the edges, negative inside."""
    dist2 = _edge_dist2(a, b, xs, ys)  # (M, H, W)
    inside = _inside(a, b, ys, len(xs), c0, step)  # (M, H, W)
    dist = dist2.sqrt_()
    return torch.where(inside, -dist, dist)


def _edge_dist2(a: torch.Tensor, b: torch.Tensor, xs: torch.Tensor,
                ys: torch.Tensor) -> torch.Tensor:
    """Squared distance ``(M, H, W)`` to the nearest edge.

    Each edge is a centre ``m``, unit direction ``u`` and half-length ``h``; with ``w`` the
    pixel's coordinate along ``u`` and ``q`` across it, ``d^2 = max(|w| - h, 0)^2 + q^2``, and
    both ``w`` and ``q`` are column term + row term. For an axis-aligned edge one term of each
    vanishes exactly, so ``d^2`` is itself column term + row term (same bits as the full form).
    """
    d = b - a
    dx, dy = d[..., 0], d[..., 1]  # (M, V)
    length = torch.where(dy == 0, dx.abs(), torch.where(dx == 0, dy.abs(), torch.hypot(dx, dy)))
    pos = length > 0
    ux = torch.where(pos, dx / torch.where(pos, length, 1), 1)  # degenerate: u = (1, 0)
    uy = torch.where(pos, dy / torch.where(pos, length, 1), 0)
    h = (length * 0.5)[..., None]  # (M, V, 1)
    mid = (a + b) * 0.5
    px, py = xs - mid[..., 0:1], ys - mid[..., 1:2]  # (M, V, W), (M, V, H)
    wx, wy = px * ux[..., None], py * uy[..., None]  # along: (M, V, W), (M, V, H)
    qx, qy = px * uy[..., None], py * ux[..., None]  # across: q = qx - qy
    # Separable terms, valid where the edge is axis-aligned (uy == 0 or ux == 0).
    horiz = (uy == 0)[..., None]
    col = torch.where(horiz, _shrink2(wx, h), qx * qx)  # (M, V, W)
    row = torch.where(horiz, qy * qy, _shrink2(wy, h))  # (M, V, H)
    fast = ((ux == 0) | (uy == 0)).all(0).tolist()  # (V,) slots axis-aligned in every item
    best = None
    for v, is_fast in enumerate(fast):
        if is_fast:
            d2 = col[:, v, None, :] + row[:, v, :, None]  # (M, H, W)
        else:
            e = (wx[:, v, None, :] + wy[:, v, :, None]).abs_()  # (M, H, W)
            e = e.sub_(h[:, v, :, None]).clamp_min_(0)
            q = qx[:, v, None, :] - qy[:, v, :, None]
            d2 = e.mul_(e).add_(q.mul_(q))
        best = d2 if best is None else torch.minimum(best, d2, out=best)
    return best


def _shrink2(w: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """``max(|w| - h, 0)^2``: squared distance along an edge beyond its half-length."""
    e = (w.abs() - h).clamp_min_(0)
    return e * e


def _inside(a: torch.Tensor, b: torch.Tensor, ys: torch.Tensor, n_w: int, c0: float,
            step: float) -> torch.Tensor:
    """Even-odd inside test ``(M, H, W)``: per row, count the edge crossings left of each pixel.

    A crossing at ``x`` toggles every column j with ``(j + c0) * step > x``; scattering +1 at
    the first such column and summing along the row gives each pixel's count.
    """
    y = ys[:, None]  # (H, 1)
    ay, by, ax, bx = a[:, None, :, 1], b[:, None, :, 1], a[:, None, :, 0], b[:, None, :, 0]
    crosses = (ay > y) != (by > y)  # (M, H, V)
    den = torch.where(by != ay, by - ay, 1)
    x_at = ax + (y - ay) * (bx - ax) / den  # (M, H, V)
    first = torch.floor(x_at / step - c0) + 1  # first column right of the crossing
    first = torch.where(crosses, first.clamp(0, n_w), n_w).to(torch.long)
    m, n_h = a.shape[0], len(ys)
    counts = torch.zeros((m, n_h, n_w + 1), dtype=torch.int32, device=a.device)
    counts.scatter_add_(2, first, torch.ones_like(first, dtype=torch.int32))
    return (counts[..., :n_w].cumsum(2, dtype=torch.int32) & 1).bool()


def _wall_layer(sd: torch.Tensor, wall_c: torch.Tensor, step: float,
                out: torch.Tensor) -> torch.Tensor:
    """Background plus wall band into ``out`` ``(M, C, H, W)``: the wall's coverage is
    ``cov(sd >= 0) * cov(sd <= WALL_BAND)``, each a one-pixel ramp."""
    s = sd.mul_(1.0 / step)  # (M, H, W) signed distance in pixels
    inner = s + 0.5  # ramp in at the table's edge
    outer = s.neg_().add_(WALL_BAND / step + 0.5)  # ramp out at the band's far side
    if WALL_BAND >= step:  # ramps cannot overlap: one factor is exactly 1, the product a min
        alpha = torch.minimum(inner, outer, out=outer).clamp_(0, 1)
    else:
        alpha = inner.clamp_(0, 1).mul_(outer.clamp_(0, 1))
    return torch.addcmul(torch.ones((), dtype=sd.dtype, device=sd.device), alpha[:, None],
                         (wall_c - 1)[:, :, None, None], out=out)  # lerp(1, wall, alpha)


def _draw_balls(img: torch.Tensor, pos: torch.Tensor, radii: torch.Tensor, mask: torch.Tensor,
                cols: torch.Tensor, xs: torch.Tensor, ys: torch.Tensor, c0: float,
                step: float) -> None:
    """Composite discs "over" ``img`` ``(M, C, H, W)`` in index order (in place).

    ``pos`` ``(M, N, 2)`` is relative to the image reference; masked balls get coverage 0.
    Only a square patch around each disc is evaluated: outside it the coverage is exactly 0.
    """
    m, n_c, n_h, n_w = img.shape
    inv = 1.0 / step
    dx2 = ((xs - pos[..., 0:1]) * inv).square_()  # (M, N, W), pixels^2
    dy2 = ((ys - pos[..., 1:2]) * inv).square_()  # (M, N, H)
    k = torch.where(mask, radii * inv + 0.5, -1.0)  # (M, N): alpha = clamp(k - dist, 0, 1)
    reach = float(k.max()) if k.numel() else 0.0  # alpha > 0 only within this many pixels
    size = math.ceil(2 * reach) + 2
    p_h, p_w = min(size, n_h), min(size, n_w)
    centre = pos * inv - c0  # (M, N, 2) in pixel indices
    corner = torch.floor(centre - reach)  # (M, N, 2)
    cj = corner[..., 0].clamp(0, n_w - p_w).to(torch.long)[..., None] + torch.arange(
        p_w, device=img.device)  # (M, N, Pw) columns
    ci = corner[..., 1].clamp(0, n_h - p_h).to(torch.long)[..., None] + torch.arange(
        p_h, device=img.device)  # (M, N, Ph) rows
    flat = img.view(m, n_c, n_h * n_w)
    for n in range(pos.shape[1]):
        ex = torch.gather(dx2[:, n], 1, cj[:, n])  # (M, Pw)
        ey = torch.gather(dy2[:, n], 1, ci[:, n])  # (M, Ph)
        dist = (ex[:, None, :] + ey[:, :, None]).sqrt_()  # (M, Ph, Pw)
        alpha = dist.neg_().add_(k[:, n, None, None]).clamp_(0, 1).reshape(m, 1, -1)
        idx = (ci[:, n, :, None] * n_w + cj[:, n, None, :]).reshape(m, 1, -1).expand(-1, n_c, -1)
        patch = torch.gather(flat, 2, idx)  # (M, C, Ph * Pw)
        flat.scatter_(2, idx, patch.lerp_(cols[:, n, :, None], alpha))


# -- trails: thin fading polylines, drawn on small patches around each segment --------------------
@dataclass(frozen=True, eq=False)
class _Trails:
    """Trails in pixel coordinates of the output grid (pixel (i, j) has centre (j, i))."""

    points: torch.Tensor  # (B, L, K, 2)
    alpha: torch.Tensor  # (B, L, K) opacity per point
    colors: torch.Tensor  # (B, L, C)
    half: float  # half width, pixels


def _prepare_trails(scene: Scene, ref: torch.Tensor, trails, trail_alpha, trail_colors,
                    width: float, step: float, color: str) -> _Trails:
    """Check and convert the trail arguments of :func:`render_frames`."""
    dev, dt = scene.device, scene.dtype
    pts = to_tensor(trails, dev, dt)  # (B, L, K, 2)
    n_b = scene.n_worlds
    if pts.ndim != 4 or pts.shape[0] != n_b or pts.shape[3] != 2:
        raise ValueError(f"trails must have shape ({n_b}, L, K, 2), got {tuple(pts.shape)}")
    alpha = (torch.ones(pts.shape[:3], device=dev, dtype=dt) if trail_alpha is None
             else to_tensor(trail_alpha, dev, dt))  # (B, L, K)
    if alpha.shape != pts.shape[:3]:
        raise ValueError(f"trail_alpha must have shape {tuple(pts.shape[:3])}")
    if trail_colors is None:
        if pts.shape[1] != scene.n_balls:
            raise ValueError("trail_colors is needed unless there is one trail per ball")
        cols = _colors(scene, color)[0]  # (B, L, C)
    else:
        cols = to_tensor(trail_colors, dev, dt)  # (B, L, 3)
        if cols.shape != (*pts.shape[:2], 3):
            raise ValueError(f"trail_colors must have shape {(*pts.shape[:2], 3)}")
        if color == "grey":
            cols = _luma(cols)
    points = (pts - ref[:, None, None, :]) / step - 0.5
    return _Trails(points, alpha, cols, 0.5 * width / step)


def _trail_cover(tr: _Trails, items: torch.Tensor, n_h: int, n_w: int) -> torch.Tensor:
    """Coverage ``(M, L, H, W)`` of each polyline of the trails of ``items``.

    A pixel at distance ``d`` (pixels) from a segment is covered ``clamp(0.5 + half - d)``
    times the opacity interpolated along the segment; a polyline takes the maximum over its
    segments (no darker joints). Only a patch around each segment is evaluated.
    """
    p, alpha = tr.points[items], tr.alpha[items]  # (M, L, K, 2), (M, L, K)
    m, n_l, n_k = alpha.shape
    cov = torch.zeros((m * n_l * n_h * n_w,), device=p.device, dtype=p.dtype)
    if n_k >= 2:
        a, b = p[:, :, :-1].reshape(-1, 2), p[:, :, 1:].reshape(-1, 2)  # (S, 2)
        al, bl = alpha[:, :, :-1].reshape(-1), alpha[:, :, 1:].reshape(-1)  # (S,)
        base = torch.arange(m * n_l, device=p.device).repeat_interleave(n_k - 1)  # image
        keep = (al > 0) | (bl > 0)
        a, b, al, bl, base = a[keep], b[keep], al[keep], bl[keep], base[keep]
        reach = tr.half + 1.0
        if len(a):
            span = float((torch.maximum(a, b) - torch.minimum(a, b)).max())
            n_p = int(min(math.ceil(span + 2 * reach) + 2, max(n_h, n_w)))
            _trail_patches(cov, a, b, al, bl, base, tr.half, reach, n_p, n_h, n_w)
    return cov.view(m, n_l, n_h, n_w)


def _trail_patches(cov: torch.Tensor, a: torch.Tensor, b: torch.Tensor, al: torch.Tensor,
                   bl: torch.Tensor, base: torch.Tensor, half: float, reach: float, n_p: int,
                   n_h: int, n_w: int) -> None:
    """Max-accumulate segment coverage into flat ``cov`` over ``n_p x n_p`` pixel patches."""
    offs = torch.arange(n_p, device=a.device)
    per = max(1, (1 << 20) // (n_p * n_p))
    for lo in range(0, len(a), per):
        sl = slice(lo, lo + per)
        sa, sb, sal, sbl, sbase = a[sl], b[sl], al[sl], bl[sl], base[sl]
        corner = torch.floor(torch.minimum(sa, sb) - reach).to(torch.long)  # (S, 2)
        jj, ii = corner[:, 0:1] + offs, corner[:, 1:2] + offs  # (S, P): columns, rows
        x, y = jj.to(a.dtype), ii.to(a.dtype)
        d = sb - sa
        l2 = (d * d).sum(1)
        inv = torch.where(l2 > 0, 1 / torch.where(l2 > 0, l2, 1), 0)  # (S,)
        rx, ry = x - sa[:, 0:1], y - sa[:, 1:2]  # (S, P)
        t = ((rx * d[:, 0:1])[:, None, :] + (ry * d[:, 1:2])[:, :, None]) * inv[:, None, None]
        t = t.clamp_(0, 1)  # (S, P, P)
        ex = rx[:, None, :] - t * d[:, 0, None, None]
        ey = ry[:, :, None] - t * d[:, 1, None, None]
        dist = (ex * ex + ey * ey).sqrt_()
        c = (half + 0.5 - dist).clamp_(0, 1) * (sal[:, None, None] + t * (sbl - sal)[:, None, None])
        ok = ((ii >= 0) & (ii < n_h))[:, :, None] & ((jj >= 0) & (jj < n_w))[:, None, :]
        flat = (sbase[:, None, None] * n_h + ii[:, :, None]) * n_w + jj[:, None, :]
        cov.scatter_reduce_(0, torch.where(ok, flat, 0).reshape(-1),
                            torch.where(ok, c, 0).reshape(-1), reduce="amax")
