"""Model inputs: the OC glimpse stacks and the FC frames (with the queried ball's mask) drawn from
window states, the same for training (:mod:`cueball.windows` samples the windows) and inference
(:mod:`cueball.predictors`, :mod:`cueball.evaluate`), in one renderer call; and what configures
them, :class:`WindowConfig` (what a window holds and how its inputs are drawn)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from cueball.checks import check_int, check_number
from cueball.models import KINDS, Group
from cueball.outcomes import after_push
from cueball.render import COLORS, FrameRenderer, GlimpseRenderer, render_frames, render_glimpses
from cueball.scene import SCENE_FIELDS, Scene

__all__ = ["MODELS", "STATE_KEYS", "StepInputs", "WindowConfig", "render_inputs", "window_group"]

MODELS = KINDS
"""What a window is drawn for: the model kinds, :data:`cueball.models.KINDS`."""


@dataclass(frozen=True)
class WindowConfig:
    """What a training window holds and how its inputs are drawn."""

    kind: str = "oc"
    """The model kind the window is drawn for (:data:`cueball.models.KINDS`, the same name as
    ``ModelConfig.kind``): ``"oc"``: glimpses centred on the ball; ``"fc"``: whole frames plus a
    ball mask; ``"ioc"``: OC's glimpses of every ball of a world in one item (a *world window*)."""
    length: int = 20
    """Consecutive frames per window (W)."""
    horizon: int = 20
    """Future displacements per frame (h)."""
    history: int = 4
    """Images per input stack: the current frame and ``history - 1`` previous ones (K)."""
    glimpse_world: float = 600.0
    """Side of a glimpse in world px (OC)."""
    glimpse_px: int = 64
    """Side of a glimpse in pixels (OC)."""
    frame_world: float = 640.0
    """Side of the square world extent of a whole frame, centred on the table (FC)."""
    frame_px: int = 64
    """Side of a whole frame in pixels (FC)."""
    color: str = "grey"
    """``"grey"`` (1 channel per image) or ``"rgb"`` (3)."""
    first_frame_share: float = 0.0
    """Share of sampled windows that start at frame 0 (the push), the rest uniform over start
    frames. Uniform starts put ~1 % of windows at the push, so the force input is barely
    trained; a larger share teaches the push -> velocity mapping that imagination starts from."""
    contact_share: float = 0.0
    """Share of sampled windows drawn around a ball-ball contact of their ball: uniform over the
    dataset's (contact, ball) pairs, the contact at a uniform step of the window. Uniform starts
    put few ball-ball contacts in a batch; the multi-ball models are judged near them. A dataset
    without ball-ball contacts (one ball) draws every window uniformly."""
    hide_share: float = 0.0
    """OC only: share of windows in which walls leave the glimpse for stretches (see
    :func:`cueball.windows.hidden_walls`). On a 300-550 px table a 600-px glimpse always shows
    walls of both axes, so the whole velocity can be read off the stack and the LSTM never has
    to remember it; on bigger tables it must (``docs/generalisation.md``)."""
    hide_margin: int = 20
    """A hidden wall comes back into view this many frames either side of the ball's contact
    with it, so a blank view never hides a bounce within the prediction horizon (as on a big
    table, where a wall is in view for >= 27 frames before and after a contact); at least
    ``horizon``. A non-rectangular table is one wall group: it hides in ``hide_share / 2`` of the
    windows (a rectangle's sides in ``hide_share * 15/16``)."""

    def __post_init__(self) -> None:
        if self.kind not in MODELS:
            raise ValueError(f"kind must be one of {MODELS}, got {self.kind!r}")
        if self.color not in COLORS:
            raise ValueError(f"color must be one of {COLORS}, got {self.color!r}")
        for name, high in (("length", 1000), ("horizon", 200), ("history", 64),
                           ("glimpse_px", 1024), ("frame_px", 1024)):
            check_int(name, getattr(self, name), 1, high)
        for name in ("first_frame_share", "contact_share", "hide_share"):
            share = getattr(self, name)
            if (isinstance(share, bool) or not isinstance(share, int | float)
                    or not 0 <= share <= 1):
                raise ValueError(f"{name} must lie in [0, 1], got {share!r}")
        check_int("hide_margin", self.hide_margin, 0, 1000)
        if self.hide_share > 0 and not self.object_centric:
            raise ValueError("hide_share applies to object-centric glimpses only (kind 'oc' "
                             "or 'ioc')")
        if self.kind == "ioc" and self.history < 2 and self.n_frames > 1:  # 1: one step
            raise ValueError("an ioc window needs history >= 2 (each ball's displacement since "
                             "the frame before)")
        if self.hide_share > 0 and self.hide_margin < self.horizon:
            raise ValueError(f"hide_margin ({self.hide_margin}) must be >= horizon "
                             f"({self.horizon}): a hidden wall must not hide a bounce that the "
                             "targets hold")
        for name in ("glimpse_world", "frame_world"):
            check_number(name, getattr(self, name), 0, 1e6, low_open=True)  # world px

    @property
    def object_centric(self) -> bool:
        """Glimpses centred on each ball (``oc``, ``ioc``), not whole frames (``fc``)."""
        return self.kind != "fc"

    @property
    def world_windows(self) -> bool:
        """An item holds every ball of a world (``ioc``), not one ball."""
        return self.kind == "ioc"

    @property
    def channels(self) -> int:
        """Colour channels per image (1 grey, 3 rgb)."""
        return 1 if self.color == "grey" else 3

    @property
    def n_frames(self) -> int:
        """Distinct frames a window draws: ``length + history - 1``."""
        return self.length + self.history - 1

    def input_shape(self) -> tuple[int, int, int, int]:
        """Shape of one item's ``inputs``: ``(W, channels, side, side)``."""
        if self.object_centric:
            return (self.length, self.history * self.channels, self.glimpse_px, self.glimpse_px)
        return (self.length, self.history * self.channels + 1, self.frame_px, self.frame_px)

    RENAMED = {"model": "kind", "window": "length"}
    """Fields of configs written before the names were made one (cueball 0.1.0 runs and
    checkpoints): old name -> new."""

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> WindowConfig:
        """A window config from its dict, older field names (:attr:`RENAMED`) read too."""
        d = dict(d)
        for old, new in cls.RENAMED.items():
            if old in d:
                if new in d:
                    raise ValueError(f"a window config names both {old!r} and {new!r} "
                                     f"(its old name)")
                d[new] = d.pop(old)
        return cls(**d)


STATE_KEYS = (*SCENE_FIELDS, "ball", "frame_center")
"""What a batch of window states holds (:func:`cueball.windows.window_states` makes them)."""


def _scene(st: dict, positions: torch.Tensor, n_f: int, put) -> Scene:
    """The scene of ``st``'s B tables and balls, each repeated for its F frames (item b * F + f),
    with the balls at ``positions`` ``(B * F, N, 2)``; ``put(x, dtype)`` moves a state tensor."""

    def per_frame(x, dt=None):  # (B, ...) -> (B * F, ...), item b * F + f
        x = put(x) if dt is None else put(x, dt)
        return x if n_f == 1 else x.repeat_interleave(n_f, 0)

    verts = st["vertices"]  # (B, V, 2), or (B, F, V, 2) for per-frame views (hide_share)
    verts = put(verts).flatten(0, 1) if verts.dim() == 4 else per_frame(verts)
    return Scene(verts, per_frame(st["vertex_mask"], torch.bool), positions,
                 per_frame(st["radii"]), per_frame(st["ball_mask"], torch.bool),
                 per_frame(st["ball_colors"]), per_frame(st["wall_color"]))


def _mask_scene(vertices: torch.Tensor, positions: torch.Tensor, radii: torch.Tensor,
                one: torch.Tensor) -> Scene:
    """FC's mask scene: the balls ``one`` ``(M, N)`` (the queried one) black on white, no table
    (its vertices kept but masked); drawn, then inverted into the mask channel."""
    n_m, n_n = one.shape
    opts = {"dtype": radii.dtype, "device": radii.device}
    return Scene(vertices, torch.zeros(vertices.shape[:2], dtype=torch.bool, device=radii.device),
                 positions, radii, one, torch.zeros((n_m, n_n, 3), **opts),
                 torch.ones((n_m, 3), **opts))


def _joined(a: Scene, b: Scene) -> Scene:
    """One scene of ``a``'s items, then ``b``'s (drawn in one renderer call)."""
    return Scene(*(torch.cat([getattr(a, f), getattr(b, f)]) for f in SCENE_FIELDS))


def render_inputs(batch: dict, config: WindowConfig, device: str | torch.device | None = None,
                  dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Draw the inputs ``(B, *config.input_shape())`` of a collated batch of ``render=False``
    items (the batch dict, or its ``"states"``) on ``device`` (default: where the states are),
    in one renderer call. Identical to what ``render=True`` items hold (on the same device)."""
    st = batch["states"] if "states" in batch else batch
    missing = [k for k in STATE_KEYS if k not in st]
    if missing:
        raise ValueError(f"batch has no window states {missing}; make the dataset with "
                         "render=False")
    dev = torch.device(device) if device is not None else st["positions"].device

    def put(x, dt=dtype):
        return x.to(device=dev, dtype=dt)

    pos64 = st["positions"].to(dev)
    n_b, n_f, n_n = pos64.shape[:3]
    n_w, n_k = config.length, config.history
    if n_f != config.n_frames:
        raise ValueError(f"states hold {n_f} frames per window, but the config needs "
                         f"length + history - 1 = {config.n_frames}")
    positions = put(pos64)  # (B, F, N, 2)
    ball = st["ball"].to(dev, torch.long).reshape(n_b)

    scene = _scene(st, positions.reshape(n_b * n_f, n_n, 2), n_f, put)

    def stacks(imgs):  # (B, F, C, H, W) -> (B, W, K * C, H, W): step w holds frames w .. w+K-1
        return torch.cat([imgs[:, k:k + n_w] for k in range(n_k)], 2)  # (a copy: cat is fastest)

    if config.object_centric:
        centers = positions[torch.arange(n_b, device=dev), :, ball]  # (B, F, 2)
        imgs = render_glimpses(scene, centers.reshape(-1, 2), config.glimpse_world,
                               config.glimpse_px, color=config.color)
        return stacks(imgs.view(n_b, n_f, *imgs.shape[1:]))  # (B, W, K * C, G, G)
    # FC: the F frames of each window, then the queried ball alone (no table) at its W frames.
    one = torch.zeros((n_b, n_n), dtype=torch.bool, device=dev)
    one[torch.arange(n_b, device=dev), ball] = True
    per_step = n_b * n_w

    def per_w(x):  # (B, ...) -> (B * W, ...)
        return x.repeat_interleave(n_w, 0)

    masks = _mask_scene(per_w(scene.vertices[::n_f]),
                        positions[:, n_k - 1:].reshape(per_step, n_n, 2),
                        per_w(scene.radii[::n_f]), per_w(one))
    both = _joined(scene, masks)
    half = config.frame_world / 2
    origin = put(st["frame_center"], torch.float64) - half  # (B, 2)
    origin = torch.cat([origin.repeat_interleave(n_f, 0), origin.repeat_interleave(n_w, 0)])
    imgs = render_frames(both, config.frame_world / config.frame_px, origin=origin,
                         size=(config.frame_world, config.frame_world), color=config.color)
    frames = stacks(imgs[: n_b * n_f].view(n_b, n_f, *imgs.shape[1:]))
    mask = 1 - imgs[n_b * n_f:, :1].view(n_b, n_w, 1, *imgs.shape[2:])
    return torch.cat([frames, mask], 2)  # (B, W, K * C + 1, P, P)


def window_group(states: dict, history: int, worlds: torch.Tensor, n_worlds: int,
                 forces: torch.Tensor | None = None) -> Group:
    """The :class:`cueball.models.Group` of M rows of window states (``positions`` ``(M, F, N,
    2)``, ``ball``, ``radii``, ``ball_mask``): row m is ball ``ball[m]`` of world ``worlds[m]``
    ``(M,)`` of ``n_worlds``; its centre at step w is its position at frame ``w + history - 1``
    and its displacement the step from the frame before (zero where the window's frames before
    0 repeat frame 0, as at a sequence's first frame), its ``before`` the motion it left the
    step before with: that step's displacement plus its push (``forces`` ``(M, W, 2)`` N,
    the contract's ``F / m``; zero at the first step with a history of 2, where it is not
    seen). A row whose ball is padded (``ball_mask`` False) is not real. The worlds' tables are
    ``table`` where the glimpses see per-frame views of it (``vertices`` ``(M, F, V, 2)``),
    else ``vertices``."""
    if history < 2:
        raise ValueError("grouping rows needs history >= 2 (the frame before each step)")
    pos = states["positions"]
    n_m, n_f, n_n = pos.shape[:3]
    rows = torch.arange(n_m, device=pos.device)
    ball = states["ball"].to(pos.device, torch.long).reshape(n_m)
    track = pos[rows, :, ball]  # (M, F, 2)
    centers = track[:, history - 1:]  # (M, W, 2)
    displacements = centers - track[:, history - 2: n_f - 1]
    # The step before each: the window's own steps, and before its first the history's.
    first = (track[:, history - 2: history - 1] - track[:, history - 3: history - 2]
             if history >= 3 else torch.zeros_like(displacements[:, :1]))  # (M, 1, 2)
    before = torch.cat([first, displacements[:, :-1]], 1)  # (M, W, 2)
    if forces is not None:  # and the push at it: F / m
        r = states["radii"].to(pos.device)[rows, ball]  # (M,)
        before[:, 1:] = after_push(before[:, 1:], forces[:, :-1].to(before.device), r[:, None])
    worlds = worlds.to(pos.device, torch.long).reshape(n_m)
    table = states.get("table", states["vertices"])  # the true table, not a glimpse's view
    if table.dim() != 3:
        raise ValueError("grouping rows needs each row's table: vertices (M, V, 2) or table")
    tables, table_mask = Group.world_tables(worlds, int(n_worlds), table.to(pos.device),
                                            states["vertex_mask"].to(pos.device, torch.bool))
    return Group(worlds * n_n + ball, int(n_worlds), n_n, centers, displacements,
                 states["radii"].to(pos.device)[rows, ball],
                 states["ball_mask"].to(pos.device, torch.bool)[rows, ball], tables, table_mask,
                 before)


class StepInputs:
    """The newest input of M (world, ball) pairs, drawn again at every frame of an imagination
    (:class:`cueball.predictors.ModelPredictor`): :func:`render_inputs` of a one-frame window
    at new positions, the same bits. ``states`` are window states without ``positions`` (the
    tables, balls and queried ball of each pair). The tables are prepared once: for OC their
    sorted edges and colours (:class:`cueball.render.GlimpseRenderer`), for FC, whose frames do
    not move, the table layer of each pair's frame and of its mask
    (:class:`cueball.render.FrameRenderer`); ``renderer`` is one already prepared for these
    states."""

    def __init__(self, states: dict, config: WindowConfig,
                 device: str | torch.device | None = None,
                 renderer: GlimpseRenderer | FrameRenderer | None = None) -> None:
        if config.n_frames != 1:
            raise ValueError("StepInputs draws one frame: the config needs length = history = 1")
        if states["vertices"].dim() != 3:
            raise ValueError("StepInputs needs one table per pair: vertices (M, V, 2)")
        self.states, self.config = states, config
        dev = self.device = (torch.device(device) if device is not None
                             else states["radii"].device)
        n_m = len(states["ball"])
        ball = states["ball"].to(dev, torch.long)
        self.ball = (torch.arange(n_m, device=dev), ball)
        if renderer is None:
            def put(x, dt=torch.float32):
                return x.to(device=dev, dtype=dt)

            scene = _scene(states, torch.zeros((n_m, states["radii"].shape[1], 2), device=dev),
                           1, put)
            if config.object_centric:
                renderer = GlimpseRenderer(scene, config.glimpse_world, config.glimpse_px,
                                           color=config.color)
            else:  # the frames of the pairs, then their masks: as render_inputs draws them
                one = torch.zeros_like(scene.ball_mask)
                one[self.ball] = True
                both = _joined(scene, _mask_scene(scene.vertices, scene.positions,
                                                  scene.radii, one))
                origin = put(states["frame_center"], torch.float64) - config.frame_world / 2
                renderer = FrameRenderer(both, config.frame_world / config.frame_px,
                                         origin=torch.cat([origin, origin]),
                                         size=(config.frame_world, config.frame_world),
                                         color=config.color)
        self.renderer = renderer

    def take(self, index: torch.Tensor) -> StepInputs:
        """The inputs of pairs ``index`` ``(M',)``, what was prepared gathered (as
        :meth:`cueball.predictors.ModelPredictor.select` narrows its state)."""
        i = index.to(self.device)
        if not self.config.object_centric:  # frames and masks
            i = torch.cat([i, i + len(self.states["ball"])])
        return StepInputs({k: v[index] for k, v in self.states.items()}, self.config,
                          self.device, renderer=self.renderer.take(i))

    def __call__(self, positions: torch.Tensor) -> torch.Tensor:
        """Every pair's balls at ``positions`` ``(M, N, 2)`` -> ``(M, C (+1 FC mask), P, P)``."""
        n_m, n_n = self.states["radii"].shape
        if tuple(positions.shape) != (n_m, n_n, 2):
            raise ValueError(f"positions must be ({n_m}, {n_n}, 2), got {tuple(positions.shape)}")
        p = positions.to(device=self.device, dtype=torch.float32)
        if self.config.object_centric:
            return self.renderer(p, p[self.ball])
        imgs = self.renderer(torch.cat([p, p]))  # (2M, C, P, P): frames, then masks
        return torch.cat([imgs[: len(p)], 1 - imgs[len(p):, :1]], 1)
