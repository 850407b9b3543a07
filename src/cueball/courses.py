"""Courses of ball pairs, as IOC's locality reads them: when two discs going straight on would
meet, directly (:func:`contact_frames`) or after one of them bounces off one wall of the table
(:func:`cushion_courses`, ``RelationConfig.cushion``).

A bounce off a wall is a reflection in the line a radius inside it, so a ball that bounces
before it meets another meets it as its mirror image would have, had it gone straight on; and a
pair's image is the same whichever of its balls is mirrored (a reflection preserves distances).
So each course through one cushion is the other ball's image relative to the receiving one,
valid where the ball that bounces reaches its line, within the wall's extent, before the meeting.
Torch only, batched over worlds, balls, steps and walls; no gradient flows through it.
"""

from __future__ import annotations

import torch

from cueball.scene import edge_ends

__all__ = ["CONTACT_FRAMES", "CUSHION_GEOMETRY", "IMPACT_GEOMETRY", "REST_SPEED",
           "resting", "contact_frames", "cushion_courses", "impact", "reflect", "rest_frames",
           "wall_frames", "wall_hits", "walls"]

CONTACT_FRAMES = 40.0
"""Frames to contact are clipped to this (a pair not on course to meet gets it) and divided."""
CUSHION_GEOMETRY = 8
"""Pair features of the earliest course through one cushion: the other ball's image relative to
the receiving ball, its position (2) and motion (2), the frames until they meet (1, divided by
:data:`CONTACT_FRAMES`), the wall's inward normal (2), and 1 if the receiving ball is the one
that bounces (1); a pair with no such course gets zeros and frames :data:`CONTACT_FRAMES`."""


def contact_frames(d: torch.Tensor, du: torch.Tensor, reach: torch.Tensor) -> torch.Tensor:
    """Frames until two discs meet if both go straight on: ``d`` ``(..., 2)`` the centre of
    one from the other's (px), ``du`` ``(..., 2)`` its motion relative to the other (px per
    frame), ``reach`` ``(..., 1)`` the sum of the radii -> ``(..., 1)``; 0 where they overlap,
    :data:`CONTACT_FRAMES` where they never meet (or not so soon)."""
    a = (du * du).sum(-1, keepdim=True)
    b = 2 * (d * du).sum(-1, keepdim=True)
    c = (d * d).sum(-1, keepdim=True) - reach * reach
    disc = b * b - 4 * a * c
    t = (-b - disc.clamp_min(0).sqrt()) / (2 * a).clamp_min(1e-9)
    meet = (a > 1e-9) & (disc >= 0) & (t >= 0)
    t = torch.where(meet, t, torch.full_like(t, CONTACT_FRAMES))
    return torch.where(c <= 0, torch.zeros_like(t), t).clamp_max(CONTACT_FRAMES)


REST_SPEED = 1e-6
"""A ball that moves at most this many px per frame, and is not pushed, is at rest
(:func:`rest_frames`)."""


def resting(u: torch.Tensor, forces: torch.Tensor) -> torch.Tensor:
    """``(B, N, W)`` bool: the balls that do not move (``u`` ``(B, N, W, 2)`` px/frame, at most
    :data:`REST_SPEED`) and are not pushed (``forces`` ``(B, N, W, 2)``)."""
    return (u.norm(dim=-1) <= REST_SPEED) & ~(forces != 0).any(-1)


def rest_frames(frames: torch.Tensor, links: torch.Tensor, u: torch.Tensor,
                forces: torch.Tensor) -> torch.Tensor:
    """How many frames each ball at rest stays so (``RelationConfig.rest``): a ball that does
    not move (``u`` ``(B, N, W, 2)`` px/frame, at most :data:`REST_SPEED`) and is not pushed
    (``forces`` ``(B, N, W, 2)``) moves only once another ball meets it, so it rests up to the
    earliest contact ``frames`` ``(B, N, N, W, 1)`` of its pairs with the other real balls
    (``links`` ``(B, N, N)`` bool; for a pushed ball, the frames of its course after the
    push) -> ``(B, N, W)``: 0 for a ball that moves, is pushed or touches another;
    :data:`CONTACT_FRAMES` for one that no course meets. A chain (a ball struck first by
    another, then sent into this one) is not foreseen."""
    none = torch.full_like(frames, CONTACT_FRAMES)
    earliest = torch.where(links[..., None, None], frames, none).amin(2)[..., 0]  # (B, N, W)
    return torch.where(resting(u, forces), earliest, torch.zeros_like(earliest))


IMPACT_GEOMETRY = 4
"""Pair features of the predicted impact (``RelationConfig.impact``): the unit normal from the
receiving ball's centre to the other's at the moment they would meet on straight courses (2),
and the receiving ball's velocity change of an elastic contact there, ``2 m_j / (m_i + m_j)
((u_j - u_i) . n) n`` with masses as the area of the disc (2); both zero for a pair not on
course to meet within :data:`CONTACT_FRAMES`, the change zero for a touching pair already
parting. The other features hold all
this, but only through a quadratic's root and a projection that a small MLP learns poorly."""


def impact(d: torch.Tensor, du: torch.Tensor, frames: torch.Tensor, r_other: torch.Tensor,
           r_self: torch.Tensor, velocity_scale: float) -> torch.Tensor:
    """:data:`IMPACT_GEOMETRY` features ``(..., 4)`` of a pair: ``d``, ``du`` as for
    :func:`contact_frames` (the other ball from the receiving one), ``frames`` its result,
    ``r_other`` / ``r_self`` the radii (broadcastable to ``frames``), the velocity change
    divided by ``velocity_scale``."""
    meet = frames < CONTACT_FRAMES  # (..., 1)
    at = d + du * frames  # the other's centre at the meeting, from this one
    normal = at / at.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    towards = (du * normal).sum(-1, keepdim=True).clamp_max(0)  # < 0 while closing
    m_other, m_self = r_other**2, r_self**2
    change = 2 * m_other / (m_other + m_self) * towards * normal  # px/frame
    keep = meet.to(d.dtype)
    return torch.cat([normal * keep, change * keep / velocity_scale], -1)


def reflect(v: torch.Tensor, normal: torch.Tensor) -> torch.Tensor:
    """Vectors ``v`` ``(..., 2)`` mirrored in lines of unit ``normal`` ``(..., 2)``: a
    bounce's change of motion."""
    return v - 2 * (v * normal).sum(-1, keepdim=True) * normal


def walls(vertices: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The walls of B tables, vertices ``(B, V, 2)`` px with ``mask`` ``(B, V)`` (valid ones
    first, in order around the table either way): per edge its start ``(B, V, 2)``, unit
    direction ``(B, V, 2)``, length ``(B, V)``, inward unit normal ``(B, V, 2)`` and whether
    it is a wall ``(B, V)`` (edge i joins vertex i to the next valid one)."""
    v, mask = vertices.float(), mask.bool()
    end = edge_ends(v, mask)
    edge = torch.where(mask[..., None], end - v, torch.zeros_like(v))
    length = edge.norm(dim=-1)  # (B, V)
    tangent = edge / length[..., None].clamp_min(1e-9)
    cross = v[..., 0] * end[..., 1] - end[..., 0] * v[..., 1]
    area = torch.where(mask, cross, torch.zeros_like(cross)).sum(1, keepdim=True)  # 2x signed
    side = torch.where(area >= 0, 1.0, -1.0)  # counter-clockwise: the interior is on the left
    normal = side[..., None] * torch.stack([-tangent[..., 1], tangent[..., 0]], -1)
    return v, tangent, length, normal, mask & (length > 1e-9)


def _reaches(p, u, radius, start, tangent, length, normal, ok):
    """Frames until a disc at ``p`` ``(..., W, 2)`` moving ``u`` reaches the line ``radius``
    ``(..., 1, 1)`` inside each wall (walls ``(..., 1, E, 2)`` after broadcasting) within the
    wall's extent -> ``(..., W, E)``; inf where it moves away or passes beside the wall."""
    gap = ((p[..., None, :] - start) * normal).sum(-1) - radius  # (..., W, E)
    speed = -(u[..., None, :] * normal).sum(-1)  # towards the wall, px/frame
    t = gap / speed.clamp_min(1e-9)
    hit = p[..., None, :] + u[..., None, :] * t[..., None]
    along = ((hit - start) * tangent).sum(-1)
    inside = ok & (speed > 1e-9) & (gap >= 0) & (along >= 0) & (along <= length)
    return torch.where(inside, t, torch.full_like(t, float("inf")))


@torch.no_grad()
def wall_hits(p: torch.Tensor, u: torch.Tensor, radius: torch.Tensor, vertices: torch.Tensor,
              mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Frames until each disc going straight reaches a wall (its line ``radius`` inside), and
    that wall's inward unit normal: centres ``p`` ``(B, ..., 2)``, motions ``u`` alike,
    ``radius`` broadcastable to ``p`` without its last axis, tables as for
    :func:`cushion_courses` -> ``(B, ...)`` (inf where none is reached) and ``(B, ..., 2)``
    (that of the table's first wall where none is)."""
    lead = p.dim() - 2
    w5 = [x.view(x.shape[0], *([1] * lead), *x.shape[1:]) for x in walls(vertices, mask)]
    t = _reaches(p.float(), u.float(), radius.float()[..., None], *w5)  # (B, ..., E)
    frames, which = t.min(-1)
    normal = w5[3].expand(*t.shape, 2)  # (B, ..., E, 2)
    return frames, torch.gather(normal, -2, which[..., None, None].expand(*which.shape, 1, 2)
                                ).squeeze(-2)


def wall_frames(p: torch.Tensor, u: torch.Tensor, radius: torch.Tensor, vertices: torch.Tensor,
                mask: torch.Tensor) -> torch.Tensor:
    """The frames of :func:`wall_hits` alone."""
    return wall_hits(p, u, radius, vertices, mask)[0]


@torch.no_grad()
def cushion_courses(p: torch.Tensor, u: torch.Tensor, r: torch.Tensor, vertices: torch.Tensor,
                    mask: torch.Tensor, position_scale: float, velocity_scale: float
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """The earliest course through one cushion of every ordered pair of balls: centres ``p``
    ``(B, N, W, 2)`` px, motions ``u`` ``(B, N, W, 2)`` px/frame, radii ``r`` ``(B, N)``, the
    tables ``vertices`` ``(B, V, 2)`` and ``mask`` ``(B, V)`` -> the pairs'
    :data:`CUSHION_GEOMETRY` features ``(B, N, N, W, 8)`` (what ball i, dim 1, sees of ball j,
    dim 2; positions divided by ``position_scale``, motions by ``velocity_scale``) and their
    frames to meet ``(B, N, N, W, 1)`` (:data:`CONTACT_FRAMES` where no course meets)."""
    p, u, r = p.float(), u.float(), r.float()
    start, tangent, length, normal, ok = walls(vertices, mask)  # (B, E, ...)
    w5 = [x[:, None, None] for x in (start, tangent, length, normal, ok)]  # (B, 1, 1, E, ...)
    first = _reaches(p, u, r[:, :, None, None], *w5)  # (B, N, W, E): ball to its own line
    n_hat = w5[3]  # (B, 1, 1, E, 2)
    gap = ((p[..., None, :] - w5[0]) * n_hat).sum(-1)  # (B, N, W, E): centre to the wall
    u_img = reflect(u[..., None, :], n_hat)  # (B, N, W, E, 2): each ball's motion bounced
    du = u_img[:, None] - u[:, :, None, :, None]  # (B, N, N, W, E, 2): j's image from ball i
    reach = (r[:, :, None] + r[:, None, :])[..., None, None, None]  # (B, N, N, 1, 1, 1)
    wall = normal[:, None, None, None].expand(*du.shape)  # (B, N, N, W, E, 2)
    courses = []
    for mine in (False, True):  # the other ball bounces (its line) / this one does (its own)
        line = r[:, :, None] if mine else r[:, None, :]  # (B, N, 1) / (B, 1, N)
        offset = gap[:, None] - line[..., None, None]  # (B, N, N, W, E): j's centre to the line
        img = p[:, None, :, :, None] - 2 * offset[..., None] * n_hat[:, None]
        d = img - p[:, :, None, :, None]  # (B, N, N, W, E, 2)
        frames = contact_frames(d, du, reach)[..., 0]  # (B, N, N, W, E)
        bounce = first[:, :, None] if mine else first[:, None]  # the bouncing ball's frames
        valid = (bounce < frames) & (frames < CONTACT_FRAMES)
        courses.append((torch.where(valid, frames, torch.full_like(frames, CONTACT_FRAMES)),
                        d, wall, torch.full_like(frames, float(mine)), valid))
    frames, d, wall, mine, valid = (torch.cat(x, 4) for x in zip(*courses, strict=True))
    du = torch.cat([du, du], 4)
    best = frames.argmin(4, keepdim=True)  # (B, N, N, W, 1): the earliest course

    def pick(x):  # (B, N, N, W, 2E, ...) -> (B, N, N, W, ...)
        idx = best.view(*best.shape, *([1] * (x.dim() - 5))).expand(*best.shape, *x.shape[5:])
        return torch.gather(x, 4, idx).squeeze(4)

    keep = pick(valid)[..., None].float()  # (B, N, N, W, 1)
    t = pick(frames)[..., None]
    feats = torch.cat([pick(d) * keep / position_scale, pick(du) * keep / velocity_scale,
                       t / CONTACT_FRAMES, pick(wall) * keep, pick(mine)[..., None] * keep], -1)
    return feats, t
