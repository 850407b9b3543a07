"""What a contact does to the forecast at each horizon (``RelationConfig.outcome``).

IOC's messages enter before the LSTM, and its decoder maps one state to all h future
displacements at once, so a contact k frames ahead must turn into a step at horizon k through a
linear layer: measured on rect-3b (``scripts/heard_contacts.py --model``), the shipped model's
t+20 forecast at a ball-ball contact was 10-16 degrees off before it and 42-68 after, the pair
heard or not. Yet on the courses a locality reads, the contact's frames and its velocity change
are known (:func:`contact_outcome`); what is left to learn is how far to trust them.
:class:`Outcome` therefore adds to ball i's forecast for frame t+k, for every other ball j,
``w_ij (a_ijk du_ij + b_ijk)``: ``du_ij`` the elastic change of that course, ``a`` and ``b``
learned from the pair's message and ``k - frames`` (the share of frame t+k after the contact,
and the signed frames from it), ``w_ij`` the locality weight. Its last layer starts at zero, so
a model grown with it predicts what it did before.

That head learns its share of ``du`` on top of a decoder that had already learned a blurred step
of its own: on rect-3b, for contacts it hears on straight courses with nothing between, correctly
timed, its t+20 forecast after the contact was 23 degrees off where the course's own outcome
(the motion now plus ``du``, folded in the walls) was 6.5 (ad hoc, 60 sequences). With
``RelationConfig.trust`` the head instead pulls the forecast ``u_ik`` toward that outcome,
``u_ik + sum_j s_ijk (o_ijk - u_ik) / max(1, sum_j s_ijk)``, where ``o_ijk`` is ball i's
motion now plus the share of frame t+k after the contact times ``du_ij`` -- mirrored in the
wall the ball meets after the contact, for the share of the frame past it -- and the gate
``s_ijk = sigmoid(g_ijk + share TRUST_AFTER + (1 - share) TRUST_BEFORE)`` for the pairs whose
contact comes first (:func:`first_contacts`; a ball's bounce on the pair's own course through
a cushion does not count) up to the frame the ball meets a second wall after the contact
(:func:`walls_first`), 0 for the others; ``g`` is learned from zero. With
``RelationConfig.own`` each ball is also pulled toward its own course (:func:`own_course`: its
motion after its push, mirrored in its next wall) until its earliest heard contact or its
second wall, by a gate learned from the frames to those, the horizon, how much it hears and
whether it moves; without it, a ball that no pair's course reaches keeps the decoder's forecast.
With ``RelationConfig.exact`` the courses are taken as they are where the contract makes them
exact (:func:`_exact`): a steady ball's own course before its earliest heard contact, and a first
contact of two steady balls from its frame to the receiving ball's second wall, ungated, the own
course stepping aside -- with no learned term added there -- each only until a contact's outcome
meets a third ball (:func:`chain_meets`), where the learned part takes over again.
"""

from __future__ import annotations

import torch
from torch import nn

from cueball.courses import (
    CONTACT_FRAMES,
    contact_frames,
    impact,
    reflect,
    wall_frames,
    wall_hits,
)
from cueball.world import mass_for_radius

__all__ = ["OUTCOME_HIDDEN", "STEADY_PX", "TRUST_AFTER", "TRUST_BEFORE", "TRUST_OWN", "Outcome",
           "after_push", "at_contact", "chain_meets", "contact_outcome", "earliest_heard",
           "first_contacts", "own_course", "recovered", "steady", "walls_first"]

OUTCOME_HIDDEN = 64
"""Width of the per-horizon layer of :class:`Outcome`."""
TRUST_AFTER, TRUST_BEFORE = 0.0, -5.0
"""The trusting gate's starting logits after a contact and before it (sigmoid 0.5 and 0.007).
The cushion model's validation loss on rect-3b (4 batches) with a trusting head at these
logits, against 0.0337 without one: 0.0303 as it is (0.0308, 0.0315 and 0.0333 at sigmoid
0.27, 0.73 and 0.88 after the contact); 0.0330 stopping at the first wall after the contact
and leaving out receiving balls that bounce first (the first version; 0.0361 at 0.9); 0.082
pulling every pair on course with no wall limit (0.034 at 0.12)."""
TRUST_OWN = 0.0
"""The starting logit of the gate toward a ball's own course (``RelationConfig.own``)."""


@torch.no_grad()
def contact_outcome(d: torch.Tensor, du: torch.Tensor, frames: torch.Tensor,
                    r_other: torch.Tensor, r_self: torch.Tensor,
                    via: torch.Tensor | None = None, via_frames: torch.Tensor | None = None,
                    position_scale: float = 1.0, velocity_scale: float = 1.0,
                    motion: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The earliest contact of each pair and the receiving ball's velocity change there: on
    straight courses (``d``, ``du``, ``frames`` as for :func:`cueball.courses.impact`) or,
    given ``via`` / ``via_frames`` (:func:`cueball.courses.cushion_courses`' features, scaled by
    ``position_scale`` / ``velocity_scale``, and frames), through one cushion -- the change
    of an elastic contact with the other's mirror image, reflected back in the wall where the
    receiving ball is the one that bounced -> frames ``(..., 1)``
    (:data:`cueball.courses.CONTACT_FRAMES` where none) and change ``(..., 2)`` px/frame
    (zero where none). Given the receiving ball's ``motion`` now ``(..., 2)`` px/frame, the
    change is from that motion: where it bounces first, the bounce's change is added."""
    change = impact(d, du, frames, r_other, r_self, 1.0)[..., 2:]
    if via is None:
        return frames, change
    d_img, du_img = via[..., 0:2] * position_scale, via[..., 2:4] * velocity_scale
    wall, mine = via[..., 5:7], via[..., 7:8]
    bounced = impact(d_img, du_img, via_frames, r_other, r_self, 1.0)[..., 2:]
    bounced = torch.where(mine > 0.5, reflect(bounced, wall), bounced)
    if motion is not None:
        bounced = bounced + torch.where(mine > 0.5, reflect(motion, wall) - motion, 0.0)
    sooner = via_frames < frames  # the course through a cushion meets first
    return torch.where(sooner, via_frames, frames), torch.where(sooner, bounced, change)


@torch.no_grad()
def walls_first(p: torch.Tensor, u: torch.Tensor, r: torch.Tensor, tables: torch.Tensor,
                table_mask: torch.Tensor, frames: torch.Tensor, change: torch.Tensor,
                via: torch.Tensor | None = None, via_frames: torch.Tensor | None = None,
                position_scale: float = 1.0, velocity_scale: float = 1.0,
                at: torch.Tensor | None = None) -> tuple[torch.Tensor, ...]:
    """When walls come, for the trusting head, per pair: the frames until either ball meets
    a wall going straight, but the bounce of the pair's course through a cushion where that
    course meets first (``via`` / ``via_frames`` as for :func:`contact_outcome`); from the
    contact of the course that meets first, the frames until the receiving ball, going on
    with its ``change``, meets a wall, that wall's inward normal, and the frames until it
    meets the next wall after that bounce. Centres ``p``, motions ``u`` ``(B, N, W, 2)``,
    radii ``r`` ``(B, N)``, the tables -> ``(B, N, N, W, 1)``, ``(B, N, N, W, 1)``,
    ``(B, N, N, W, 2)``, ``(B, N, N, W, 1)``. ``at``: the receiving balls' centres at contact
    where the caller has them already (:func:`at_contact`'s first tensor, for the same
    arguments); computed here otherwise."""
    hit, hit_normal = wall_hits(p, u, r[:, :, None], tables, table_mask)  # (B, N, W), (.., 2)
    w_i, w_j = hit[:, :, None, :, None], hit[:, None, :, :, None]  # (B, N, N, W, 1) each
    if via is not None:
        sooner, mine, wall = via_frames < frames, via[..., 7:8] > 0.5, via[..., 5:7]
        # a bouncing ball's first wall must be its course's: then that bounce is no wall first
        own_i = (hit_normal[:, :, None] * wall).sum(-1, keepdim=True) > 0.999
        own_j = (hit_normal[:, None] * wall).sum(-1, keepdim=True) > 0.999
        w_i = torch.where(sooner & mine & own_i, torch.full_like(w_i, torch.inf), w_i)
        w_j = torch.where(sooner & ~mine & own_j, torch.full_like(w_j, torch.inf), w_j)
    if at is None:
        at = at_contact(p, u, frames, via, via_frames, position_scale, velocity_scale)[0]
    v = u[:, :, None] + change  # (B, N, N, W, 2): the receiving ball after the contact
    after, normal, until = _two_walls(at, v, r[:, :, None, None], tables, table_mask)
    return torch.minimum(w_i, w_j), after[..., None], normal, until[..., None]


def at_contact(p: torch.Tensor, u: torch.Tensor, frames: torch.Tensor,
               via: torch.Tensor | None = None, via_frames: torch.Tensor | None = None,
               position_scale: float = 1.0, velocity_scale: float = 1.0
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per pair, at the contact of its course that meets first (straight, ``frames``, or
    through one cushion, ``via`` / ``via_frames`` as for :func:`contact_outcome`): the
    receiving ball's centre ``(B, N, N, W, 2)``, the frames to it ``(B, N, N, W, 1)`` and
    whether the receiving ball bounced on the way ``(B, N, N, W, 1)``."""
    if via is None:
        return (p[:, :, None] + u[:, :, None] * frames, frames,
                torch.zeros_like(frames, dtype=torch.bool))
    sooner, mine, wall = via_frames < frames, via[..., 7:8] > 0.5, via[..., 5:7]
    t = torch.where(sooner, via_frames, frames)
    # where it bounced, the other's centre at contact less their offset, mirrored back
    offset = via[..., 0:2] * position_scale + via[..., 2:4] * velocity_scale * t
    bounced = p[:, None] + u[:, None] * t - reflect(offset, wall)
    return (torch.where(sooner & mine, bounced, p[:, :, None] + u[:, :, None] * t), t,
            sooner & mine)


@torch.no_grad()
def chain_meets(p: torch.Tensor, u: torch.Tensor, r: torch.Tensor, at: torch.Tensor,
                t: torch.Tensor, change: torch.Tensor, after: torch.Tensor,
                normal: torch.Tensor, until: torch.Tensor, links: torch.Tensor) -> torch.Tensor:
    """Where a contact's outcome meets a third ball (``RelationConfig.exact`` holds it exact
    only up to there): per pair (ball i receiving from j, at ``at`` ``(B, N, N, W, 2)`` after
    ``t`` frames, its motion then ``u_i + change``) and per other real ball k, the frames from
    now until ball i's course after the contact -- straight to its next wall (``after`` frames
    on, of inward ``normal``), then mirrored there, up to the next (``until``) -- meets ball k
    going straight from ``p`` with ``u`` -> ``(B, N, N, K, W, 1)`` (:data:`CONTACT_FRAMES`
    where it does not, and for k = i or j)."""
    v = (u[:, :, None] + change)[:, :, :, None]  # (B, N, N, 1, W, 2)
    at, t = at[:, :, :, None], t[:, :, :, None]
    after, until = after[:, :, :, None], until[:, :, :, None]  # (B, N, N, 1, W, 1)
    reach = r[:, :, None, None, None, None] + r[:, None, None, :, None, None]  # (B, N, 1, K, 1, 1)
    pk, uk = p[:, None, None], u[:, None, None]  # (B, 1, 1, K, W, 2)
    first = contact_frames(pk + uk * t - at, uk - v, reach)  # (B, N, N, K, W, 1)
    met = torch.isfinite(after)
    to_wall = torch.where(met, after, torch.zeros_like(after))
    second = contact_frames(pk + uk * (t + to_wall) - (at + v * to_wall),
                            uk - reflect(v, normal[:, :, :, None]), reach)
    meet = torch.where(first < after, t + first,
                       torch.where(met & (second < until - after), t + after + second,
                                   torch.full_like(first, CONTACT_FRAMES)))
    n = p.shape[1]
    eye = torch.eye(n, dtype=torch.bool, device=p.device)
    third = links[:, :, None, :] & ~eye[None, None]  # (B, N, N, K): k is real, not i, not j
    return torch.where(third[..., None, None], meet, torch.full_like(meet, CONTACT_FRAMES))


def _two_walls(at: torch.Tensor, v: torch.Tensor, radius: torch.Tensor, tables: torch.Tensor,
               table_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Discs from ``at`` moving ``v`` ``(B, ..., 2)``: the frames until they meet a wall, its
    inward normal, and the frames until they meet the next one after bouncing there."""
    after, normal = wall_hits(at, v, radius, tables, table_mask)  # (B, ...), (B, ..., 2)
    met = torch.isfinite(after)
    there = at + v * torch.where(met, after, torch.zeros_like(after))[..., None]
    again = wall_frames(there, reflect(v, normal), radius, tables, table_mask)
    return after, normal, torch.where(met, after + again, after)


def after_push(u: torch.Tensor, forces: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """Each ball's motion once pushed: ``u`` px/frame and ``forces`` N ``(..., 2)``, radii
    ``r`` px broadcastable to ``u[..., 0]`` -> ``u + F / m`` ``(..., 2)`` (the contract's mass
    for its radius)."""
    return u + forces.to(u.dtype) / (float(mass_for_radius(1.0)) * r[..., None] ** 2)


@torch.no_grad()
def own_course(p: torch.Tensor, u: torch.Tensor, r: torch.Tensor, forces: torch.Tensor,
               tables: torch.Tensor, table_mask: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Each ball's own course, for ``RelationConfig.own``: centres ``p``, motions ``u`` px/frame
    and ``forces`` N ``(B, N, W, 2)``, radii ``r`` ``(B, N)`` -> its motion after the push
    (``u + F / m``, the contract's mass for its radius) ``(B, N, W, 2)``, the frames until it
    meets a wall ``(B, N, W)``, that wall's inward normal ``(B, N, W, 2)``, the frames until
    the next wall ``(B, N, W)`` and whether it is pushed now ``(B, N, W)`` bool."""
    v = after_push(u, forces, r[:, :, None])
    return (v, *_two_walls(p, v, r[:, :, None], tables, table_mask), (forces != 0).any(-1))


STEADY_PX = 1e-3
"""px/frame: a ball whose displacement changed by less than this over its last step had no
contact and no bounce in it (``RelationConfig.steady``); friction changes it by more."""


def steady(u: torch.Tensor, before: torch.Tensor) -> torch.Tensor:
    """``(B, N, W)`` bool: the balls whose displacement ``u`` ``(B, N, W, 2)`` px/frame is the
    step before's ``before`` to within :data:`STEADY_PX`: nothing met them in that step, so
    their straight course from ``u`` is exact."""
    return (u - before).norm(dim=-1) < STEADY_PX


@torch.no_grad()
def recovered(p: torch.Tensor, u: torch.Tensor, before: torch.Tensor, r: torch.Tensor,
              tables: torch.Tensor, table_mask: torch.Tensor, links: torch.Tensor
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """Each ball's motion now where the contract gives it exactly (``RelationConfig.recover``):
    centres ``p``, displacements ``u`` and the motions the balls left their last step with
    ``before`` ``(B, N, W, 2)``, radii ``r`` ``(B, N)``, the tables, which pairs are real
    ``links`` ``(B, N, N)`` -> the motion ``(B, N, W, 2)`` px/frame and whether it is known
    ``(B, N, W)``. Known: a :func:`steady` ball (its motion ``u``); a ball whose displacement is
    the chord of one wall bounce within its last step, from where it was (``p - u``) with
    ``before`` (its motion then mirrored in that wall); or that of one elastic contact in it
    with another ball whose displacement is that contact's chord too (``before`` plus the
    contact's change); or a ball whose step before held one such event, followed back against
    ``u``, and whose last step was clean (its motion ``u``). Elsewhere ``u``, not known."""
    q = p - u  # (B, N, W, 2): where each ball was a step ago
    d = q[:, None] - q[:, :, None]  # (B, N, N, W, 2): j from i, a step ago
    known = steady(u, before)
    wall, bounced, one, after = _one_event(q, d, before, u, r, tables, table_mask, links)
    one = one & ~known & ~wall
    motion = torch.where(wall[..., None] & ~known[..., None], bounced, u)
    motion = torch.where(one[..., None], after, motion)
    # the step before, followed back against u (time reversed): its chord is -before
    wall_before, _, one_before, _ = _one_event(q, d, -u, -before, r, tables, table_mask, links)
    return motion, known | wall | one | wall_before | one_before


def _one_event(q: torch.Tensor, d: torch.Tensor, v: torch.Tensor, chord: torch.Tensor,
               r: torch.Tensor, tables: torch.Tensor, table_mask: torch.Tensor,
               links: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """For :func:`recovered`: balls leaving ``q`` ``(B, N, W, 2)`` (``d`` each other ball from
    this one there) with motions ``v``, whose step is to be ``chord``: where one wall bounce
    within the step gives that chord ``(B, N, W)`` and the motion after it; where one elastic
    contact with a ball whose step is that contact's chord too does ``(B, N, W)``, and the
    motion after it ``(B, N, W, 2)``."""
    t, normal = wall_hits(q, v, r[:, :, None], tables, table_mask)  # (B, N, W), (.., 2)
    bounced = reflect(v, normal)
    share = t.clamp(0, 1)[..., None]  # of the step before the wall
    wall = (t < 1) & ((share * v + (1 - share) * bounced - chord).norm(dim=-1) < STEADY_PX)
    dv = v[:, None] - v[:, :, None]
    r_other, r_self = r[:, None, :, None, None], r[:, :, None, None, None]
    frames = contact_frames(d, dv, (r_other + r_self).expand(*d.shape[:-1], 1))
    change = impact(d, dv, frames, r_other, r_self, 1.0)[..., 2:]  # (B, N, N, W, 2)
    fits = ((frames < 1) & links[..., None, None] & (change.norm(dim=-1, keepdim=True) > 0)
            & ((v[:, :, None] + (1 - frames.clamp(0, 1)) * change - chord[:, :, None])
               .norm(dim=-1, keepdim=True) < STEADY_PX))
    met = fits & fits.transpose(1, 2)  # (B, N, N, W, 1): both chords are this contact's
    return wall, bounced, (met.sum(2) == 1)[..., 0], (met * (v[:, :, None] + change)).sum(2)


def earliest_heard(frames: torch.Tensor, heard: torch.Tensor) -> torch.Tensor:
    """Each ball's earliest heard contact: pairs' contact ``frames`` ``(B, N, N, W, 1)``
    where ``heard`` -> ``(B, N, 1, W, 1)`` (:data:`CONTACT_FRAMES` where none is)."""
    return torch.where(heard, frames, torch.full_like(frames, CONTACT_FRAMES)).amin(2, True)


def _past_wall(v: torch.Tensor, normal: torch.Tensor, bounce: torch.Tensor) -> torch.Tensor:
    """Motion ``v`` mirrored in a wall of ``normal`` for the share ``bounce`` of a frame past
    it."""
    return v + bounce * (reflect(v, normal) - v)


def first_contacts(frames: torch.Tensor, walls_first: torch.Tensor, heard: torch.Tensor
                   ) -> torch.Tensor:
    """``(B, N, N, W, 1)`` bool: the heard pairs whose contact (``frames``) comes before
    either ball meets a wall (``walls_first``) and is the earliest heard contact of both."""
    earliest = earliest_heard(frames, heard)  # (B, N, 1, W, 1)
    return (heard & (frames < CONTACT_FRAMES) & (frames < walls_first) & (frames <= earliest)
            & (frames <= earliest.transpose(1, 2)))


def _exact(still: torch.Tensor, first: torch.Tensor, on: torch.Tensor, rel: torch.Tensor,
           frames: torch.Tensor, w: torch.Tensor, k: torch.Tensor, until: torch.Tensor,
           chain: tuple[torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, ...]:
    """Where :class:`Outcome`'s courses are exact (``RelationConfig.exact``), from which balls
    are ``still`` per horizon ``(B, N, W, h)`` (steady, and not pushed now but at t+1, where
    the push is all there is) and the ``chain`` (:func:`chain_meets`, and which receiving balls
    bounced before their contact): per pair and horizon ``(B, N, N, W, h)`` the first contacts
    of two such balls, and whether its outcome holds (after the contact -- after the frame of
    it where the receiving ball bounced first -- up to the second wall, ``on``, and the frame
    its course meets a third ball); per ball and horizon ``(B, N, W, h)``, whether such an
    outcome is taken and whether the ball's own course holds (up to its earliest heard contact,
    its second wall, ``until``, and the frame a contact's outcome meets it)."""
    meets, bounced = chain
    pair = first & still[:, :, None] & still[:, None]  # (B, N, N, W, h)
    # where the receiving ball bounced first, the frame of the contact mixes the motion before
    # it, which the outcome's goal does not hold: no claim there
    holds = pair & on & (rel > 0) & (k <= meets.amin(3)) & ~(bounced & (rel < 1))
    taken = holds.any(2)
    contact = earliest_heard(frames.to(k.dtype), w[..., 0, :] > 0)[:, :, 0, :, 0]  # (B, N, W)
    struck = torch.where(first[:, :, :, None], meets, CONTACT_FRAMES).amin(2).amin(1)[..., 0]
    free = (still & (k <= contact[..., None]) & (k - 1 < until[..., None])
            & (k <= struck[..., None]))
    return pair, holds, taken, free & ~taken


class Outcome(nn.Module):
    """Per-horizon corrections from each pair's contact (module docstring): messages ``m``
    ``(B, N, N, W, H)``, the pairs' contact ``frames`` ``(B, N, N, W, 1)`` and ``change``
    ``(B, N, N, W, 2)`` px/frame, weights ``w`` ``(B, N, N, W, 1)`` (zero for a ball itself
    and padded balls) -> ``(B, N, W, h, 2)`` px/frame, summed over the other balls."""

    def __init__(self, hidden: int, horizon: int, velocity_scale: float,
                 trust: bool = False, own: bool = False, push: bool = False,
                 steady: bool = False, exact: bool = False) -> None:
        super().__init__()
        self.horizon, self.velocity_scale, self.trust = horizon, velocity_scale, trust
        self.push = push  # a ball pushed now: its own course, ungated, at t+1 (RelationConfig)
        self.steady = steady  # a ball steady over its last step: its own course, ungated
        self.exact = exact  # where the courses are exact: them, and no learned term
        self.pair = nn.Linear(hidden + 2, OUTCOME_HIDDEN)
        self.step = nn.Linear(2, OUTCOME_HIDDEN, bias=False)
        self.out = nn.Linear(OUTCOME_HIDDEN, 3)  # a (1) and b (2)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)
        self.own = None
        if own:  # the gate toward a ball's own course, from 5 features per horizon
            self.own = nn.Sequential(nn.Linear(5, OUTCOME_HIDDEN // 4), nn.ReLU(),
                                     nn.Linear(OUTCOME_HIDDEN // 4, 1))
            nn.init.zeros_(self.own[2].weight)
            nn.init.constant_(self.own[2].bias, TRUST_OWN)

    def forward(self, m: torch.Tensor, frames: torch.Tensor, change: torch.Tensor,
                w: torch.Tensor, first: torch.Tensor | None = None,
                after: torch.Tensor | None = None, normal: torch.Tensor | None = None,
                until: torch.Tensor | None = None, own: tuple | None = None,
                chain: tuple | None = None, forecast: torch.Tensor | None = None,
                now: torch.Tensor | None = None) -> torch.Tensor:
        """With ``trust``, also which pairs meet ``first`` ``(B, N, N, W, 1)`` (before a wall
        or another ball: :func:`first_contacts`; only they pull); the frames ``after`` the
        contact until the receiving ball meets a wall, that wall's ``normal``
        ``(B, N, N, W, 2)`` (the course's outcome bounces there) and the frames ``until``
        the next wall (no pull beyond; all :func:`walls_first`); the decoder's ``forecast``
        ``(B, N, W, h, 2)`` and the balls' motion ``now`` ``(B, N, W, 2)``, px/frame. With
        ``own``, each ball's :func:`own_course` too, which pulls up to the frame of its
        earliest heard contact or its second wall; with ``exact``, the ``chain``
        (:func:`chain_meets` and which receiving balls bounced first: :func:`at_contact`)."""
        vs = self.velocity_scale
        k = torch.arange(1, self.horizon + 1, device=m.device, dtype=m.dtype)  # (h,)
        rel = k - frames.to(m.dtype)  # (B, N, N, W, h): frames of t+k after the contact
        steps = torch.stack([rel.clamp(0, 1), (rel / 10).clamp(-2, 2)], -1)  # (..., h, 2)
        change = change.to(m.dtype)
        x = self.pair(torch.cat([m, change / vs], -1))[..., None, :] + self.step(steps)
        o = self.out(torch.relu(x))  # (B, N, N, W, h, 3)
        w = w.to(m.dtype)[..., None, :]  # (B, N, N, W, 1, 1)
        if self.trust:
            share = rel.clamp(0, 1)  # (B, N, N, W, h)
            on = first & (rel <= until)  # (B, N, N, W, h): on course, to the second wall
            logit = TRUST_AFTER * share + TRUST_BEFORE * (1 - share)
            s = torch.sigmoid(o[..., 0] + logit) * on.to(m.dtype)  # (B, N, N, W, h)
            learned = o[..., 1:] * vs * w  # (B, N, N, W, h, 2): the learned term
            taken = None
            if self.exact:  # a first contact of two steady balls: its outcome, all the way
                still = own[5][..., None] & (~own[4][..., None] | (k == 1))  # (B, N, W, h)
                pair, holds, taken, free = _exact(still, first, on, rel, frames, w, k, own[3],
                                                  chain)
                s = torch.where(holds, 1.0, torch.where(pair & (rel <= 0), 0.0, s))
                drop = holds | (taken | free)[:, :, None]  # (B, N, N, W, h)
                learned = learned.masked_fill(drop[..., None], 0.0)
            v = now.to(m.dtype)[:, :, None, :, None] + change[..., None, :]  # (.., 1, 2): after
            bounce = (rel - after).clamp(0, 1)[..., None]  # (B, N, N, W, h, 1): past the wall
            goal = (_past_wall(v, normal.to(m.dtype)[..., None, :], bounce)
                    - (1 - share[..., None]) * change[..., None, :])
            forecast = forecast.to(m.dtype)
            pull, gates = (s[..., None] * (goal - forecast[:, :, None])).sum(2), s.sum(2)
            if self.own is not None:
                pull_own, s_own = self._own(own, frames, w, k, forecast)
                if taken is not None:  # the own course steps aside for an exact outcome
                    pull_own, s_own = pull_own.masked_fill(taken[..., None], 0.0), s_own * ~taken
                pull, gates = pull + pull_own, gates + s_own
            return pull / gates.clamp_min(1)[..., None] + learned.sum(2)
        corr = o[..., :1] * change[..., None, :] + o[..., 1:] * vs  # (B, N, N, W, h, 2)
        return (corr * w).sum(2)

    def _own(self, own: tuple, frames: torch.Tensor, w: torch.Tensor, k: torch.Tensor,
             forecast: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The pull toward each ball's own course ``(B, N, W, h, 2)`` and its gate
        ``(B, N, W, h)``: the course is the motion after the push, mirrored in the next wall
        past it; it holds up to the earliest heard contact (``w`` > 0) and the second wall."""
        *course, pushed, still = own  # the four course fields, which balls are pushed now
        # and which were steady over their last step (None without steady)
        v, after, normal, until = (x.to(forecast.dtype) for x in course)
        contact = earliest_heard(frames.to(forecast.dtype), w[..., 0, :] > 0)[:, :, 0, :, 0]
        to_contact = contact[..., None] - k  # (B, N, W, h): frames from t+k to the contact
        on = (1 - (-to_contact).clamp(0, 1)) * (k - 1 < until[..., None])  # (B, N, W, h)
        feats = torch.stack([(to_contact / 10).clamp(-2, 2),
                             ((after[..., None] - k) / 10).clamp(-2, 2),
                             (k / self.horizon).expand_as(to_contact),
                             (w[..., 0, 0].sum(2)[..., None]).expand_as(to_contact),
                             (v.norm(dim=-1) > 0)[..., None].expand_as(to_contact)  # moving
                             .to(forecast.dtype)], -1)  # (B, N, W, h, 5)
        s = torch.sigmoid(self.own(feats)[..., 0]) * on
        if self.push:  # pushed now: the next frame is u + F / m, unless a contact is in it
            s = torch.where(pushed[..., None] & (k == 1), on, s)
        if self.steady:  # nothing met it in its last step: its course is exact until one does
            s = torch.where(still[..., None], on, s)
        bounce = (k - after[..., None]).clamp(0, 1)[..., None]  # (B, N, W, h, 1)
        goal = _past_wall(v[..., None, :], normal[..., None, :], bounce)  # (B, N, W, h, 2)
        return s[..., None] * (goal - forecast), s

