"""The network of the object-centric (OC) and frame-centric (FC) models (paper, figure 2).

OC and FC share one network, :class:`DisplacementNet`, sized entirely by :class:`ModelConfig`
(constant velocity needs none: :class:`cueball.predictors.ConstantVelocity`):

    images (B, W, C, P, P) --CNN--> features --rescale--> [features, force / force_scale]
        --encoder (FC layer)--> 2 LSTM layers --decoder--> (B, W, h, 2) future displacements

OC sees the 4-glimpse stack centred on one ball; FC sees whole frames plus a mask channel of
the queried ball. The same network serves every ball of every world (batch over balls x worlds).
Displacements are predicted in units of ``velocity_scale`` px/frame (a recorded scale).

IOC (interaction OC, :class:`InteractionNet`) is OC whose balls see each other: before the
LSTM, each ball's encoded glimpse is added the sum of pairwise messages from the other balls of
its world (:class:`Interaction`), computed from both balls' encodings and their geometry -- the
glimpse centres (which the OC model knows: it tracks every ball), their recent displacements,
radii and pushes. The messages' last layer starts at zero, so an IOC network initialised from an
OC checkpoint predicts exactly what OC does until it learns otherwise. With
``RelationConfig.outcome`` each pair also adds to the decoder's displacements, horizon by
horizon, what its contact would do (:mod:`cueball.outcomes`; also zero at the start).
"""

from __future__ import annotations

import contextlib
from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from cueball.alexnet import ALEXNET_KEYS, load_alexnet
from cueball.checks import check_int, check_number
from cueball.courses import (
    CONTACT_FRAMES,
    CUSHION_GEOMETRY,
    IMPACT_GEOMETRY,
    contact_frames,
    cushion_courses,
    impact,
    rest_frames,
    resting,
)
from cueball.group import Group
from cueball.outcomes import (
    Outcome,
    after_push,
    at_contact,
    chain_meets,
    contact_outcome,
    first_contacts,
    own_course,
    recovered,
    steady,
    walls_first,
)

__all__ = ["ALEXNET_KEYS", "Backbone", "build", "CONTACT_FRAMES", "contact_frames", "ConvLayer",
           "CUSHION_GEOMETRY", "DisplacementNet", "GEOMETRY", "Group", "IMPACT_GEOMETRY", "impact",
           "Interaction", "InteractionNet", "KINDS", "load_alexnet", "MODEL_LIMITS", "ModelConfig",
           "NORMS", "REACH_FRAMES", "REACH_PX", "RelationConfig"]

REACH_FRAMES = 20.0
"""A pair sends messages only while it is on course to meet within this many frames (the
prediction horizon; ``RelationConfig.reach_frames``) or its rims are within :data:`REACH_PX`;
the weight falls linearly to 0."""
REACH_PX = 20.0


@dataclass(frozen=True)
class ConvLayer:
    """One conv layer: ``out`` channels, ``kernel`` x ``kernel``, then ReLU, optional max-pool."""

    out: int
    kernel: int
    stride: int = 1
    padding: int = 0
    pool: int = 0
    """Max-pool kernel after the ReLU (stride 2); 0 for none."""

    def __post_init__(self) -> None:
        check_int("conv out", self.out, 1, 8192)
        for name, low in (("kernel", 1), ("stride", 1), ("padding", 0), ("pool", 0)):
            check_int(f"conv {name}", getattr(self, name), low, 64)


def _alexnet_layers(conv1: int = 64) -> tuple[ConvLayer, ...]:
    """conv1 adapted to the stack, conv2 and conv3 with AlexNet's shapes, conv4 = 128 3x3."""
    return (ConvLayer(conv1, 11, 4, 2, pool=3), ConvLayer(192, 5, 1, 2, pool=3),
            ConvLayer(384, 3, 1, 1), ConvLayer(128, 3, 1, 1, pool=3))


MODEL_LIMITS = {"in_channels": 256, "image_px": 1024, "encoder": 8192, "lstm": 8192,
                "lstm_layers": 8, "horizon": 200}
"""Bounds of the integer model fields: far beyond any model here, short of one that cannot be
allocated (a header or ``--set`` asking for more is refused, not built)."""
NORMS = ("none", "group")
KINDS = ("oc", "fc", "ioc")
"""The learned model kinds: object-centric, frame-centric, interaction object-centric."""


def _groups(channels: int) -> int:
    """The largest group count <= 8 that divides ``channels`` (GroupNorm needs a divisor)."""
    return next(g for g in range(min(8, channels), 0, -1) if channels % g == 0)


@dataclass(frozen=True)
class RelationConfig:
    """The interaction module of an ``ioc`` model."""

    hidden: int = 128
    """Width of the pairwise message network."""
    position_scale: float = 100.0
    """World px per unit of the relative positions and gaps the messages see."""
    impact: bool = False
    """The messages also see the predicted impact (:data:`IMPACT_GEOMETRY`): where two balls on
    straight courses would meet, and the velocity change an elastic contact there would give the
    receiving ball. False in every checkpoint saved before the field existed."""
    cushion: bool = False
    """A pair is also heard while it is on course to meet after one of its balls bounces off
    one wall (:func:`cueball.courses.cushion_courses`), and the messages see that course
    (:data:`CUSHION_GEOMETRY`). The table's walls are then part of what a model sees."""
    reach_frames: float = REACH_FRAMES
    """How many frames ahead a course to meet is heard (the locality weight falls linearly
    from 1 at contact to 0 here), at most :data:`CONTACT_FRAMES`."""
    outcome: bool = False
    """Each pair also adds to the forecast, horizon by horizon, a learned share of the velocity
    change its contact would give (:class:`cueball.outcomes.Outcome`), instead of leaving the
    step at the contact's frame to the decoder."""
    trust: bool = False
    """With ``outcome``: each pair whose contact comes first instead pulls the forecast toward
    what its contact gives on that course (the ball's motion now, plus the change from the
    contact's frame on), by a learned gate per pair and horizon that starts half open after the
    contact, nearly shut before it (:data:`cueball.outcomes.TRUST_AFTER`). Needs ``outcome``."""
    own: bool = False
    """With ``trust``: also pull toward each ball's own course (:func:`cueball.outcomes.own_course`,
    its push included) up to its earliest heard contact. False without ``trust``."""
    push: bool = False
    """With ``own``: a ball pushed now follows its own course, ungated, at t+1 (the push's
    effect, the contract's ``F / m``, up to a heard contact in that frame). Needs ``own``."""
    rest: bool = False
    """A ball at rest and not pushed stays at rest, at every horizon, until its earliest
    course (straight, or with ``cushion`` through one cushion) meets another ball, the pushed
    balls' courses taken after the push (:func:`cueball.outcomes.after_push`,
    :func:`cueball.courses.rest_frames`): no ball of the training data is ever at rest after
    the push, and the object ball of a pot shot crept toward the cue ball before they met. No
    weights."""
    steady: bool = False
    """With ``own``: a ball whose displacement is the motion it left its last step with (no
    contact and no wall in it: :func:`cueball.outcomes.steady`; ``Group.before``, the push of
    that step included) follows its own course, ungated, at every horizon up to its earliest
    heard contact and its second wall -- exact in the contract's frictionless world. A ball
    just after a contact or a bounce is left to the learned gate (unless ``recover``): its last
    displacement spans the event, so its straight course is off. No weights."""
    exact: bool = False
    """With ``steady``: where the contract's courses are exact the forecast is them, nothing
    learned added -- a steady ball's own course up to its earliest heard contact, and from a
    first contact of two steady balls (:func:`cueball.outcomes.first_contacts`) its outcome,
    ungated, bounced in the next wall, up to the second wall -- until an outcome meets a third
    ball (:func:`cueball.outcomes.chain_meets`). Needs ``steady``; no weights."""
    recover: bool = False
    """With ``steady``: a ball whose last step or the step before held one wall bounce or one
    elastic contact, and which moved as the contract says through it, counts as steady too, at
    its motion after the event (:func:`cueball.outcomes.recovered`: its displacement spans the
    event, so without this it is off its course for two steps after each). That motion replaces
    its displacement in everything the interaction module reads. Needs ``steady``; no
    weights."""

    def __post_init__(self) -> None:
        check_int("relation hidden", self.hidden, 1, 8192)
        for name in ("impact", "cushion", "outcome", "trust", "own", "push", "rest", "steady",
                     "exact", "recover"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"relation {name} must be true or false, "
                                 f"got {getattr(self, name)!r}")
        # each head needs the one before it (so "outcome": false alone turns all three off)
        for name, needs in (("trust", "outcome"), ("own", "trust"), ("push", "own"),
                            ("steady", "own"), ("exact", "steady"),
                            ("recover", "steady")):
            object.__setattr__(self, name, getattr(self, name) and getattr(self, needs))
        check_number("relation position_scale", self.position_scale, 0, 1e6, low_open=True)
        check_number("relation reach_frames", self.reach_frames, 0, CONTACT_FRAMES,
                     low_open=True)

    @property
    def features(self) -> tuple[tuple[str, int], ...]:
        """The blocks of pair features the messages see, in their order: ``(name, width)``."""
        return (("geometry", GEOMETRY), *((("impact", IMPACT_GEOMETRY),) if self.impact else ()),
                *((("cushion", CUSHION_GEOMETRY),) if self.cushion else ()))


ADDED_RELATION = {"cushion": False, "reach_frames": REACH_FRAMES, "outcome": False,
                  "trust": False, "own": False, "push": False, "rest": False, "steady": False,
                  "exact": False, "recover": False}
"""Relation fields added after models were shipped: left out of a saved config at these
values, so that every config saved before reads, and checksums, as it always did."""


@dataclass(frozen=True)
class ModelConfig:
    """Everything that shapes a model; saved in every checkpoint."""

    kind: str = "oc"
    """``"oc"``, ``"fc"`` or ``"ioc"`` (:data:`KINDS`)."""
    in_channels: int = 4
    """Image channels: history x colour channels (+ 1 mask channel for FC)."""
    image_px: int = 64
    conv: tuple[ConvLayer, ...] = field(default_factory=_alexnet_layers)
    encoder: int = 256
    lstm: int = 256
    lstm_layers: int = 2
    horizon: int = 20
    force_scale: float = 80_000.0
    """Forces (N) are divided by this: the paper's maximum maps to 1."""
    velocity_scale: float = 10.0
    """Displacements (px/frame) are predicted in this unit: the paper's top speed maps to 1."""
    norm: str = "none"
    """Normalisation after each conv layer, before its ReLU: ``"none"`` (the paper's network)
    or ``"group"`` (GroupNorm, 8 groups or fewer), which gets FC off its no-motion plateau."""
    relation: RelationConfig | None = None
    """``ioc`` only (its default :class:`RelationConfig` if None); absent from the configs of
    ``oc`` and ``fc``, whose saved form is thus what it always was."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"model kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        rel = self.relation
        if isinstance(rel, dict):
            rel = RelationConfig(**rel)
        if self.kind == "ioc" and rel is None:
            rel = RelationConfig()
        if self.kind != "ioc" and rel is not None:
            raise ValueError(f"a relation module belongs to 'ioc' models, not {self.kind!r}")
        object.__setattr__(self, "relation", rel)
        conv = tuple(c if isinstance(c, ConvLayer) else ConvLayer(**c) for c in self.conv)
        object.__setattr__(self, "conv", conv)
        for name, high in MODEL_LIMITS.items():
            check_int(name, getattr(self, name), 1, high)
        if not conv or len(conv) > 16:
            raise ValueError(f"the CNN needs 1 to 16 conv layers, got {len(conv)}")
        check_number("force_scale", self.force_scale, 0, 1e9, low_open=True)  # N
        check_number("velocity_scale", self.velocity_scale, 0, 1e4, low_open=True)  # px/frame
        if self.norm not in NORMS:
            raise ValueError(f"norm must be one of {', '.join(NORMS)}, got {self.norm!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        if d["relation"] is None:
            del d["relation"]
        else:  # the fields added since, at their old values, left out
            d["relation"] = {k: v for k, v in d["relation"].items()
                             if k not in ADDED_RELATION or ADDED_RELATION[k] != v}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        d = dict(d)
        d["conv"] = tuple(ConvLayer(**c) for c in d.get("conv", ()))
        return cls(**d)


@contextlib.contextmanager
def _onednn(enabled: bool):
    """oneDNN (mkldnn) kernels on or off for the block; only that flag is touched. The flag is
    process-wide: threads stepping models at once may see each other's setting (which changes
    speed, and rounding in the last bits, not what is computed)."""
    before = torch.backends.mkldnn.enabled
    torch.backends.mkldnn.enabled = enabled
    try:
        yield
    finally:
        torch.backends.mkldnn.enabled = before


class Backbone(nn.Module):
    """The CNN: conv layers from the config, flattened, rescaled per sample to [-1, 1].

    The paper rescales conv4's output "to match the value range of the applied forces"; dividing
    each sample's features by their largest magnitude does that without a learned scale.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = cfg.in_channels
        for spec in cfg.conv:
            layers.append(nn.Conv2d(c, spec.out, spec.kernel, spec.stride, spec.padding))
            if cfg.norm == "group":
                layers.append(nn.GroupNorm(_groups(spec.out), spec.out))
            layers.append(nn.ReLU(inplace=True))
            if spec.pool:
                layers.append(nn.MaxPool2d(spec.pool, 2))
            c = spec.out
        self.features = nn.Sequential(*layers)
        try:
            with torch.no_grad():
                probe = self.features(torch.zeros(1, cfg.in_channels, cfg.image_px, cfg.image_px))
        except RuntimeError:
            probe = torch.zeros(0)
        if probe.numel() == 0:
            raise ValueError(f"the conv layers leave nothing of a {cfg.image_px}-px image")
        self.out_features = probe.numel()

    @property
    def convs(self) -> list[nn.Conv2d]:
        return [m for m in self.features if isinstance(m, nn.Conv2d)]

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, C, P, P) -> (B, D)
        f = self.features(x).flatten(1)
        return f / f.abs().amax(dim=1, keepdim=True).clamp_min(1e-6)


class DisplacementNet(nn.Module):
    """OC or FC: images and forces of W frames -> displacements for h frames at each frame (the
    network; :class:`cueball.predictors.Predictor` is the forward-model interface around it)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.config = cfg
        self.backbone = Backbone(cfg)
        self.encoder = nn.Sequential(nn.Linear(self.backbone.out_features + 2, cfg.encoder),
                                     nn.ReLU(inplace=True))
        self.lstm = nn.LSTM(cfg.encoder, cfg.lstm, cfg.lstm_layers, batch_first=True)
        self.decoder = nn.Linear(cfg.lstm, 2 * cfg.horizon)

    def forward(self, images: torch.Tensor, forces: torch.Tensor,
                state: tuple[torch.Tensor, torch.Tensor] | None = None, group: Group | None = None
                ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """``images`` (B, W, C, P, P), ``forces`` (B, W, 2) newtons, ``state`` the LSTM's
        ``(h, c)`` or None -> (displacements (B, W, h, 2) px/frame, new state). ``group`` (the
        rows' worlds, :class:`Group`) is for :class:`InteractionNet`; OC and FC ignore it."""
        return self._decode(self._encode(images, forces), state)

    def _encode(self, images: torch.Tensor, forces: torch.Tensor) -> torch.Tensor:
        """Images ``(B, W, C, P, P)`` and forces ``(B, W, 2)`` -> encoded rows ``(B, W, E)``."""
        b, w = images.shape[:2]
        feats = self.backbone(images.flatten(0, 1)).view(b, w, -1)  # (B, W, D)
        f = (forces / self.config.force_scale).to(feats.dtype)  # (B, W, 2)
        return self.encoder(torch.cat([feats, f], dim=-1))  # (B, W, E)

    def _decode(self, z: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None
                ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Encoded rows ``(B, W, E)`` -> LSTM -> (displacements (B, W, h, 2), new state)."""
        b, w = z.shape[:2]
        # One frame per call on CPU (imagination, planning): ATen's LSTM kernel takes about half
        # the time of oneDNN's there (measured on a 2-core CPU: 1.0 vs 2.3 ms per step of 16).
        one_frame = w == 1 and z.device.type == "cpu"
        with _onednn(enabled=False) if one_frame else contextlib.nullcontext():
            out, state = self.lstm(z, state)  # (B, W, L)
        u = self.decoder(out).view(b, w, self.config.horizon, 2)  # (B, W, h, 2)
        return u * self.config.velocity_scale, state

    @torch.no_grad()
    def column_major_(self) -> DisplacementNet:
        """Store the weight matrices of the LSTM and the linear layers column-major, in place
        (the same values; returns self). ``x @ W.t()`` then reads ``W.t()`` contiguous, which
        MKL multiplies much faster when x has few rows (measured in docs/planning.md, "Speed",
        "Weight matrices stored column-major"). The products agree to float rounding (MKL may
        choose another kernel: the same bits at 16 and 1600 rows here, not at 5).
        :class:`cueball.predictors.ModelPredictor` does this on CPU; training keeps the default
        layout."""
        for m in self.modules():
            if isinstance(m, nn.LSTM | nn.Linear):
                for p in m.parameters(recurse=False):
                    if p.dim() == 2 and p.is_contiguous():
                        p.data = p.detach().t().contiguous().t()
        return self


GEOMETRY = 12
"""Pair features: relative position (2), relative displacement (2), gap between the discs at two
scales (2), the other ball's push (2), the unit vector from one centre to the other (2), the
closing speed (1) and the frames to contact (1). No absolute motion of the receiving ball: what a
contact changes depends on the relative motion only."""


class Interaction(nn.Module):
    """Pairwise messages between the balls of each world (an interaction network's relation
    step): ball i receives ``sum_j k_ij g_ij phi([z_i, z_j, geometry_ij])`` over the other real
    balls j of its world, mapped to the encoder's width by a linear layer without bias that
    starts at zero. ``k_ij`` is a fixed locality weight, 1 for a pair in contact and falling
    to exactly 0 for a pair that is neither on course to meet within ``reach_frames`` frames
    (:data:`REACH_FRAMES`; with ``cushion`` also after one bounce) nor within
    :data:`REACH_PX` px (so that however many balls a world holds, those far from a contact
    say nothing, and a ball alone receives nothing, as in training); ``g_ij`` a learned gate in
    (0, 1). Equivariant under any permutation of a world's balls; padded balls are ignored."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        rel = cfg.relation  # set for every ioc config
        self.config = cfg
        features = sum(width for _, width in rel.features)
        self.message = nn.Sequential(nn.Linear(2 * cfg.encoder + features, rel.hidden),
                                     nn.ReLU(inplace=True), nn.Linear(rel.hidden, rel.hidden),
                                     nn.ReLU(inplace=True))
        self.gate = nn.Linear(rel.hidden, 1)
        self.effect = nn.Linear(rel.hidden, cfg.encoder, bias=False)  # no message: no effect
        nn.init.zeros_(self.effect.weight)
        self.outcome = (Outcome(rel.hidden, cfg.horizon, cfg.velocity_scale, rel.trust, rel.own,
                                rel.push, rel.steady, rel.exact) if rel.outcome else None)

    def geometry(self, group: Group, forces: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, N, N, W, G)``: what ball i (dim 1) sees of ball j (dim 2) per step (``G`` is
        :data:`GEOMETRY`, plus :data:`IMPACT_GEOMETRY` with ``impact`` and
        :data:`CUSHION_GEOMETRY` with ``cushion``), and the locality weights ``k``
        ``(B, N, N, W, 1)``."""
        geo, k, *_ = self._geometry(group, forces)
        return geo, k

    def _geometry(self, group: Group, forces: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """:meth:`geometry`, with ``outcome`` the pairs' :func:`contact_outcome`, with ``rest``
        the frames each ball rests ``(B, N, W)`` (:func:`rest_frames`; else None), and each
        ball's motion now ``(B, N, W, 2)`` (its displacement, or ``recovered``'s)."""
        cfg, rel = self.config, self.config.relation
        scale = rel.position_scale
        p = group.grid(group.centers.float())  # (B, N, W, 2)
        u = group.grid(group.displacements.float())  # px/frame
        r = group.grid(group.radii.float())  # (B, N)
        if rel.trust and group.tables is None:  # (recover and walls_first read the walls)
            raise ValueError("an ioc model with trust=True needs the worlds' tables "
                             "(Group.tables)")
        known = None
        if rel.recover and group.before is not None:  # each ball's motion, past a last event
            u, known = recovered(p, u, group.grid(group.before.float()), r, group.tables,
                                 group.table_mask, group.links())
        f = group.grid(forces.float()) / cfg.force_scale  # (B, N, W, 2)
        d = p[:, None] - p[:, :, None]  # (B, N, N, W, 2): p_j - p_i
        dist = d.norm(dim=-1, keepdim=True)  # (B, N, N, W, 1)
        r_other, r_self = r[:, None, :, None, None], r[:, :, None, None, None]  # (B, N, N, 1, 1)
        reach = (r_other + r_self).expand_as(dist)
        gap = dist - reach
        n = p.shape[1]
        du = u[:, None] - u[:, :, None]  # (B, N, N, W, 2): u_j - u_i, px/frame
        normal = d / dist.clamp_min(1e-6)
        closing = -(normal * du).sum(-1, keepdim=True)  # px/frame
        frames = contact_frames(d, du, reach)
        k = torch.maximum((1 - frames / rel.reach_frames).clamp_min(0),
                          (1 - gap / REACH_PX).clamp(0, 1))
        geo = torch.cat([d / scale, du / cfg.velocity_scale, gap / scale,
                         (gap / 10).clamp(-1, 5), f[:, None].expand(-1, n, -1, -1, -1), normal,
                         closing / cfg.velocity_scale, frames / CONTACT_FRAMES], -1)
        if rel.impact:
            geo = torch.cat([geo, impact(d, du, frames, r_other, r_self, cfg.velocity_scale)], -1)
        if rel.cushion:
            if group.tables is None:
                raise ValueError("an ioc model with cushion=True needs the worlds' tables "
                                 "(Group.tables)")
            via, t = cushion_courses(p, u, r, group.tables, group.table_mask, scale,
                                     cfg.velocity_scale)
            k = torch.maximum(k, (1 - t / rel.reach_frames).clamp_min(0))
            geo = torch.cat([geo, via], -1)
        rest = None
        if rel.rest:
            meets = torch.minimum(frames, t) if rel.cushion else frames
            still = (resting(u, f) & group.grid(group.real)[..., None]).any()
            if still and (f != 0).any():  # a pushed ball's course is the one after the push
                v = after_push(u, f * cfg.force_scale, r[:, :, None])
                meets = contact_frames(d, v[:, None] - v[:, :, None], reach)
                if rel.cushion:
                    meets = torch.minimum(meets, cushion_courses(
                        p, v, r, group.tables, group.table_mask, scale, cfg.velocity_scale)[1])
            rest = rest_frames(meets, group.links(), u, f)
        course = None
        if rel.outcome:
            course = contact_outcome(d, du, frames, r_other, r_self,
                                     *((via, t) if rel.cushion else (None, None)), scale,
                                     cfg.velocity_scale,
                                     u[:, :, None].expand_as(du) if rel.trust else None)
            if rel.trust:  # when either ball meets a wall, but the bounce of the course
                own = None
                if rel.own:
                    own = (*own_course(p, u, r, f * cfg.force_scale, group.tables,
                                       group.table_mask),
                           self._steady(group, u) if known is None else known)
                cushioned, vs = (via, t) if rel.cushion else (None, None), cfg.velocity_scale
                # exact: the receiving balls at contact, once, for walls_first and chain_meets
                at, t_at, bounced = (at_contact(p, u, frames, *cushioned, scale, vs)
                                     if rel.exact else (None, None, None))
                walls = walls_first(p, u, r, group.tables, group.table_mask, frames, course[1],
                                    *cushioned, scale, vs, at=at)
                chain = (chain_meets(p, u, r, at, t_at, course[1], *walls[1:], group.links()),
                         bounced) if rel.exact else None
                course = (*course, *walls, own, chain)
        return geo, k, course, rest, u

    def _steady(self, group: Group, u: torch.Tensor) -> torch.Tensor | None:
        """With ``steady``: ``(B, N, W)`` bool, the balls whose displacement ``u`` ``(B, N, W,
        2)`` equals the step before's (``Group.before``; none where that is not known)."""
        if not self.config.relation.steady:
            return None
        if group.before is None:
            return torch.zeros(u.shape[:-1], dtype=torch.bool, device=u.device)
        return steady(u, group.grid(group.before.float()))

    def forward(self, z: torch.Tensor, forces: torch.Tensor, group: Group
                ) -> tuple[torch.Tensor, tuple | None, torch.Tensor | None]:
        """``z`` ``(M, W, E)`` encoded rows, ``forces`` ``(M, W, 2)`` N -> the effects to add
        to them ``(M, W, E)``, with ``outcome`` what :meth:`correct` needs and with ``rest``
        the frames each row rests ``(M, W)`` (else None)."""
        zg = group.grid(z)  # (B, N, W, E)
        n = zg.shape[1]
        geo, k, course, rest, now = self._geometry(group, forces)  # (B, N, N, W, G), (.., 1)
        geo, k = geo.to(z.dtype), k.to(z.dtype)
        pair = torch.cat([zg[:, :, None].expand(-1, -1, n, -1, -1),
                          zg[:, None].expand(-1, n, -1, -1, -1), geo], -1)
        raw = self.message(pair)  # (B, N, N, W, H)
        m = raw * (k * torch.sigmoid(self.gate(raw)))  # local, and gated
        links = group.links()[..., None, None].to(m.dtype)  # (B, N, N, 1, 1)
        e = (m * links).sum(2)  # (B, N, W, H)
        if self.config.relation.trust:  # the pairs that meet first, of those heard
            course = (*course[:2], first_contacts(course[0], course[2], k * links > 0),
                      *course[3:])  # (frames, change, first, after, normal, until, own, chain)
        pending = None if course is None else (now, raw, *course[:2], k * links, *course[2:])
        return group.rows(self.effect(e)), pending, None if rest is None else group.rows(rest)

    def correct(self, pending: tuple, u: torch.Tensor, group: Group) -> torch.Tensor:
        """The outcome's corrections ``(M, W, h, 2)`` px/frame to the decoder's forecast ``u``
        ``(M, W, h, 2)``, from what :meth:`forward` returned."""
        now, *pending = pending  # (B, N, W, 2): each ball's motion now
        return group.rows(self.outcome(*pending, forecast=group.grid(u), now=now.to(u.dtype)))


class InteractionNet(DisplacementNet):
    """IOC: :class:`DisplacementNet` with :class:`Interaction` between encoder and LSTM; the
    same weights as OC plus ``interaction.*`` (an OC checkpoint initialises it)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__(cfg)
        self.interaction = Interaction(cfg)

    def forward(self, images: torch.Tensor, forces: torch.Tensor,
                state: tuple[torch.Tensor, torch.Tensor] | None = None, group: Group | None = None
                ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """As :meth:`DisplacementNet.forward`, the rows grouped into worlds by ``group``."""
        if group is None:
            raise ValueError("an ioc model needs its rows grouped into worlds (group=...)")
        z = self._encode(images, forces)  # (M, W, E)
        effect, pending, rest = self.interaction(z, forces, group)
        u, state = self._decode(z + effect, state)  # (M, W, h, 2)
        if pending is not None:
            u = u + self.interaction.correct(pending, u, group).to(u.dtype)
        if rest is not None:  # a ball at rest moves in no frame before a ball meets it
            k = torch.arange(1, u.shape[2] + 1, device=u.device, dtype=rest.dtype)
            u = u.masked_fill((k <= rest[..., None])[..., None], 0.0)
        return u, state


def build(cfg: ModelConfig) -> DisplacementNet:
    """The network of ``cfg``: :class:`InteractionNet` for ``ioc``, else
    :class:`DisplacementNet`."""
    return InteractionNet(cfg) if cfg.kind == "ioc" else DisplacementNet(cfg)
