"""The simulator against analytic solutions, conservation laws and the degenerate cases."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cueball.families import FAMILIES, sample_world
from cueball.physics import (
    PhysicsConfig,
    SimulationError,
    kinetic_energy,
    momentum,
    pack,
    simulate,
)
from cueball.world import Table, World

L_TABLE = Table(np.array([[0, 0], [400, 0], [400, 200], [200, 200], [200, 400], [0, 400]], float))


def fold(x, lo, hi):
    """Unfolded reflection: the position of a point bouncing elastically between lo and hi."""
    span = hi - lo
    y = np.mod(x - lo, 2 * span)
    return lo + np.where(y <= span, y, 2 * span - y)


def one_ball(table, pos, vel, **kw):
    return World(table, np.array([pos], float), velocities=np.array([vel], float), **kw)


def check_valid_states(rollout, worlds, tol=1e-6):
    """No ball outside its table, no two balls overlapping by more than ``tol``, at any frame."""
    for b, w in enumerate(worlds):
        n = w.n_balls
        pos = rollout.positions[b, :, :n]  # (T+1, n, 2)
        flat = pos.reshape(-1, 2)
        r = np.tile(w.radii, len(pos))
        assert w.table.contains(flat).all(), f"world {b}: a ball left the table"
        gap = w.table.distance_to_walls(flat) - r
        assert gap.min() >= -tol, f"world {b}: a ball overlaps a wall by {-gap.min()}"
        for i in range(n):
            for j in range(i + 1, n):
                d = np.linalg.norm(pos[:, i] - pos[:, j], axis=1) - w.radii[i] - w.radii[j]
                assert d.min() >= -tol, f"world {b}: balls {i},{j} overlap by {-d.min()}"


# -- analytic -----------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(5))
def test_one_ball_rectangle_matches_unfolded_reflection(seed):
    rng = np.random.default_rng(seed)
    w_, h_ = rng.uniform(300, 550, 2)
    pos = rng.uniform([25, 25], [w_ - 25, h_ - 25])
    vel = rng.uniform(-10, 10, 2)
    r = simulate(one_ball(Table.rectangle(w_, h_), pos, vel), 1000)
    t = np.arange(1001)
    expect = np.stack([fold(pos[0] + vel[0] * t, 25, w_ - 25),
                       fold(pos[1] + vel[1] * t, 25, h_ - 25)], axis=1)
    assert np.abs(r.positions[0, :, 0] - expect).max() < 1e-6
    # Velocities are the analytic ones: same magnitudes, sign flips at each bounce.
    assert np.allclose(np.abs(r.velocities[0, :, 0]), np.abs(vel), atol=1e-9)


def test_event_frames_match_analytic_bounce_times():
    # x: 100 -> wall at x = 25 after (100 - 25) / 7 = 10.71 frames, i.e. in frame 11.
    r = simulate(one_ball(Table.rectangle(500, 500), (100, 250), (-7, 0)), 30)
    assert r.events.tolist() == [[0, 11, 0, -1]]
    assert r.velocities[0, 10, 0, 0] == -7 and r.velocities[0, 11, 0, 0] == 7


def test_high_speed_does_not_tunnel():
    table = Table.rectangle(300, 320)
    r = simulate(one_ball(table, (150, 160), (100.0, 37.0)), 500)
    t = np.arange(501)
    expect = np.stack([fold(150 + 100.0 * t, 25, 275), fold(160 + 37.0 * t, 25, 295)], axis=1)
    assert np.abs(r.positions[0, :, 0] - expect).max() < 1e-6
    # Several bounces per frame are all recorded (at most one row per frame and partner).
    assert len(r.events) > 150
    rng = np.random.default_rng(1)
    worlds = [sample_world(f, 4, rng) for f in ("rect", "polygon") for _ in range(10)]
    worlds = [w.replace(forces=None, velocities=rng.uniform(-100, 100, (4, 2))) for w in worlds]
    check_valid_states(simulate(worlds, 200), worlds)


# -- conservation -------------------------------------------------------------------------------
@pytest.mark.parametrize("family", FAMILIES)
def test_elastic_runs_conserve_energy(family):
    rng = np.random.default_rng(2)
    worlds = [sample_world(family, n, rng) for n in (1, 2, 3, 6) for _ in range(10)]
    packed = pack(worlds)
    r = simulate(worlds, 300)
    e = kinetic_energy(r, packed.masses * packed.ball_mask)
    rel = np.abs(e - e[:, :1]) / e[:, :1]
    assert rel.max() < 1e-9
    assert len(r.events) > 100


def test_ball_ball_only_runs_conserve_momentum():
    rng = np.random.default_rng(3)
    table = Table.rectangle(5000, 5000)
    worlds = []
    while len(worlds) < 20:
        pos = rng.uniform(2300, 2700, (5, 2))
        try:
            vel = (2500 - pos) / 40 + rng.normal(0, 1, (5, 2))
            worlds.append(World(table, pos, velocities=vel))
        except ValueError:
            continue
    packed = pack(worlds)
    r = simulate(worlds, 150)
    assert (r.events[:, 3] >= 0).all() and len(r.events) > 20, "want ball-ball events only"
    mom = momentum(r, packed.masses)
    scale = np.sum(packed.masses[:, None, :] * np.abs(r.velocities).sum(-1), -1)  # (B, T+1)
    assert (np.abs(mom - mom[:, :1]).max(axis=-1) / scale[:, :1]).max() < 1e-12


def test_unequal_masses_conserve_energy_and_momentum():
    table = Table.rectangle(3000, 3000)
    w = World(table, [[1000, 1500], [1200, 1510]], radii=[20, 40], velocities=[[6, 0], [-2, 0]])
    r = simulate(w, 60)
    m = w.masses[None]
    assert len(r.events) == 1
    e = kinetic_energy(r, m)
    p = momentum(r, m)
    assert np.allclose(e, e[0, 0], rtol=1e-12) and np.allclose(p, p[0, 0], rtol=1e-12, atol=1e-9)


def test_time_reversal_returns_to_start():
    rng = np.random.default_rng(4)
    for family in FAMILIES:
        for _ in range(10):
            w = sample_world(family, 1, rng)
            T = 200
            fwd = simulate(w, T)
            back = World(w.table, fwd.positions[0, T], velocities=-fwd.velocities[0, T])
            rev = simulate(back, T)
            assert np.abs(rev.positions[0, T] - w.positions).max() < 1e-6
            assert np.abs(rev.positions[0, ::-1] - fwd.positions[0]).max() < 1e-6


def test_friction_is_exact_drag():
    f = 0.02
    cfg = PhysicsConfig(friction=f)
    w = one_ball(Table.rectangle(5000, 500), (100, 250), (8, 0))
    r = simulate(w, 100, cfg)
    t = np.arange(101)
    k = -np.log(1 - f)
    assert np.allclose(r.velocities[0, :, 0, 0], 8 * (1 - f) ** t, rtol=1e-12)
    assert np.allclose(r.positions[0, :, 0, 0], 100 + 8 * (1 - (1 - f) ** t) / k, rtol=1e-12)
    # With walls and balls, elastic collisions keep KE(t) = KE(0) (1 - f)^(2t).
    rng = np.random.default_rng(5)
    worlds = [sample_world("polygon", 3, rng) for _ in range(10)]
    r = simulate(worlds, 200, cfg)
    e = kinetic_energy(r, pack(worlds).masses)
    assert len(r.events) > 10
    assert np.allclose(e, e[:, :1] * (1 - f) ** (2 * np.arange(201)), rtol=1e-9)
    check_valid_states(r, worlds)


def test_restitution_scales_normal_speed():
    """Walls and balls take their own coefficient: a wall keeps e_wall of the normal speed (the
    tangential untouched); a head-on hit of equal masses leaves (1 -+ e) / 2 of the speed."""
    cfg = PhysicsConfig(wall_restitution=0.5, restitution=0.8)
    r = simulate(one_ball(Table.rectangle(500, 500), (100, 250), (-5, 3)), 40, cfg)
    assert np.allclose(r.velocities[0, -1, 0], [2.5, 3.0])  # 0.5 of 5 back, 3 kept
    w = World(Table.rectangle(3000, 3000), [[1000, 1500], [1100, 1500]],
              velocities=[[4, 0], [0, 0]])
    r = simulate(w, 40, cfg)
    assert np.allclose(r.velocities[0, -1], [[0.4, 0], [3.6, 0]])  # (1 -+ 0.8) / 2 of 4


@pytest.mark.parametrize("e", [1.0, 0.6])
def test_unequal_masses_follow_the_textbook_impulse(e):
    """Head-on, masses 5120 and 20480 kg (radii 20, 40): v1 = (m1 u1 + m2 u2 - m2 e (u1 - u2)) /
    (m1 + m2), v2 = (m1 u1 + m2 u2 + m1 e (u1 - u2)) / (m1 + m2)."""
    w = World(Table.rectangle(3000, 3000), [[1000, 1500], [1200, 1500]], radii=[20, 40],
              velocities=[[6, 0], [-2, 0]])
    m1, m2 = w.masses
    assert np.allclose([m1, m2], [5120.0, 20480.0])
    u1, u2 = 6.0, -2.0
    r = simulate(w, 60, PhysicsConfig(restitution=e))
    assert len(r.events) == 1
    v1 = (m1 * u1 + m2 * u2 - m2 * e * (u1 - u2)) / (m1 + m2)
    v2 = (m1 * u1 + m2 * u2 + m1 * e * (u1 - u2)) / (m1 + m2)
    assert np.allclose(r.velocities[0, -1], [[v1, 0], [v2, 0]], rtol=1e-12, atol=1e-12)


def test_inelastic_collapse_is_a_clear_error():
    w = World(Table.rectangle(3000, 3000), [[1000, 1500], [1050, 1500], [1100, 1500]],
              velocities=[[4, 0], [0, 0], [-4, 0]])
    with pytest.raises(SimulationError, match="collisions"):
        simulate(w, 50, PhysicsConfig(restitution=0.01, max_events=50))


# -- degenerate cases ---------------------------------------------------------------------------
def test_exact_corner_hit_is_one_bounce_and_stays_on_table():
    table = Table.rectangle(400, 300)
    # The centre reaches (25, 25), touching both walls at once, at t = 20 exactly.
    r = simulate(one_ball(table, (125, 125), (-5, -5)), 40)
    assert r.events.tolist() == [[0, 20, 0, -1]]
    assert np.allclose(r.velocities[0, 20:, 0], [5, 5])
    assert np.abs(r.positions[0, 40, 0] - [125, 125]).max() < 1e-9
    assert np.abs(r.positions[0, 20, 0] - [25, 25]).max() < 1e-9
    check_valid_states(r, [one_ball(table, (125, 125), (-5, -5))])


def test_two_walls_in_the_same_instant_non_integer_time():
    table = Table.rectangle(400, 300)
    # Reaches (25, 25) at t = 12.5, hitting both walls at once at an angle.
    w = one_ball(table, (25 + 3 * 12.5, 25 + 7 * 12.5), (-3, -7))
    r = simulate(w, 30)
    assert r.events.tolist() == [[0, 13, 0, -1]]
    assert np.allclose(r.velocities[0, 13, 0], [3, 7])
    assert np.allclose(r.positions[0, 25, 0], [25 + 3 * 12.5, 25 + 7 * 12.5])
    # Two balls hitting two different walls in the same instant.
    w = World(table, [[100, 150], [300, 150]], velocities=[[-5, 0], [5, 0]])
    r = simulate(w, 20)
    assert r.events.tolist() == [[0, 15, 0, -1], [0, 15, 1, -1]]


def test_newtons_cradle_three_balls_at_once():
    table = Table.rectangle(3000, 3000)
    # A moves right into B, which touches C: A and B stop, C leaves with A's velocity.
    w = World(table, [[1000, 1500], [1100, 1500], [1150, 1500]],
              velocities=[[5, 0], [0, 0], [0, 0]])
    r = simulate(w, 30)
    assert np.allclose(r.velocities[0, -1], [[0, 0], [0, 0], [5, 0]], atol=1e-12)
    assert set(map(tuple, r.events[:, 2:].tolist())) == {(0, 1), (1, 2)}
    check_valid_states(r, [w])


def test_symmetric_three_ball_collision():
    table = Table.rectangle(3000, 3000)
    # A -> B <- C all meet at t = 10 (gaps of 50 px close at 5 px/frame).
    w = World(table, [[950, 1500], [1050, 1500], [1150, 1500]],
              velocities=[[5, 0], [0, 0], [-5, 0]])
    r = simulate(w, 20)
    assert np.allclose(r.velocities[0, -1], [[-5, 0], [0, 0], [5, 0]], atol=1e-12)
    assert (r.events[:, 1] == 10).all()
    m = w.masses[None]
    assert np.allclose(kinetic_energy(r, m), kinetic_energy(r, m)[0, 0], rtol=1e-12)
    check_valid_states(r, [w])


def test_balls_that_start_touching():
    table = Table.rectangle(3000, 3000)
    # Touching and approaching: they collide at frame 0, so v_0 is already exchanged.
    w = World(table, [[1000, 1500], [1050, 1500]], velocities=[[3, 0], [0, 0]])
    r = simulate(w, 10)
    assert r.events.tolist() == [[0, 0, 0, 1]]
    assert np.allclose(r.velocities[0, 0], [[0, 0], [3, 0]])
    # Touching and separating: nothing happens.
    w = World(table, [[1000, 1500], [1050, 1500]], velocities=[[-3, 0], [0, 0]])
    r = simulate(w, 10)
    assert len(r.events) == 0 and np.allclose(r.positions[0, 10, 0], [970, 1500])
    # A ball that starts touching a wall and moves into it bounces at frame 0.
    r = simulate(one_ball(table, (25, 1500), (-2, 1)), 5)
    assert r.events.tolist() == [[0, 0, 0, -1]] and np.allclose(r.velocities[0, 0, 0], [2, 1])


def test_grazing_contact():
    table = Table.rectangle(3000, 3000)
    # Exactly tangent: centres pass at distance 50 = r1 + r2; nothing is exchanged.
    w = World(table, [[1000, 1450], [1200, 1500]], velocities=[[5, 0], [0, 0]])
    r = simulate(w, 80)
    assert np.allclose(r.velocities[0, -1], [[5, 0], [0, 0]], atol=1e-9)
    check_valid_states(r, [w], tol=1e-9)
    # Nearly tangent: a tiny deflection, energy and momentum conserved, no overlap.
    w = World(table, [[1000, 1450.001], [1200, 1500]], velocities=[[5, 0], [0, 0]])
    r = simulate(w, 80)
    assert len(r.events) == 1
    m = w.masses[None]
    assert np.allclose(kinetic_energy(r, m)[0], kinetic_energy(r, m)[0, 0], rtol=1e-12)
    assert np.allclose(momentum(r, m)[0], momentum(r, m)[0, 0], atol=1e-6)
    assert 0 < np.abs(r.velocities[0, -1, 1]).max() < 0.05
    check_valid_states(r, [w], tol=1e-9)


def test_ball_at_rest_stays_put():
    w = World(Table.rectangle(400, 300), [[200, 150], [100, 100]],
              velocities=[[0, 0], [0, 0]])
    r = simulate(w, 100)
    assert len(r.events) == 0
    assert (r.positions[0] == w.positions).all() and (r.velocities == 0).all()


def test_reflex_corner_of_l_table():
    # Head-on at the reflex vertex (200, 200) from the upper-left: straight back.
    s = np.sqrt(0.5)
    start = np.array([200 - 25 * s - 50, 200 - 25 * s - 50])
    r = simulate(one_ball(L_TABLE, start, (5, 5)), 20)
    assert r.events.tolist() == [[0, 10, 0, -1]]
    assert np.allclose(r.velocities[0, 10, 0], [-5, -5], atol=1e-9)
    assert np.abs(r.positions[0, 20, 0] - start).max() < 1e-9
    # Off-centre (impact parameter ~10 px): reflection about the analytic contact normal.
    p0, v = np.array([100.0, 190.0]), np.array([5.0, 0.3])
    w = one_ball(L_TABLE, p0, v)
    r = simulate(w, 40)
    q = np.array([200.0, 200.0])
    b, c = np.dot(p0 - q, v), np.dot(p0 - q, p0 - q) - 25**2
    t_hit = (-b - np.sqrt(b * b - np.dot(v, v) * c)) / np.dot(v, v)
    n = (p0 + v * t_hit - q) / 25
    v_after = v - 2 * np.dot(v, n) * n
    assert r.events.tolist() == [[0, int(np.ceil(t_hit)), 0, -1]]
    assert np.allclose(r.velocities[0, -1, 0], v_after, atol=1e-12)
    expect = p0 + v * t_hit + v_after * (40 - t_hit)
    assert np.abs(r.positions[0, -1, 0] - expect).max() < 1e-9
    d = np.linalg.norm(r.positions[0, :, 0] - q, axis=1)
    assert d.min() >= 25 - 1e-9
    check_valid_states(r, [w])


def test_straight_angle_vertex_does_not_leak():
    # A collinear vertex (180 degrees) between two edges: a ball aimed at it must bounce.
    table = Table(np.array([[0, 0], [200, 0], [400, 0], [400, 300], [0, 300]], float))
    r = simulate(one_ball(table, (200, 150), (0, -5)), 40)
    assert np.allclose(r.velocities[0, -1, 0], [0, 5])
    check_valid_states(r, [one_ball(table, (200, 150), (0, -5))])


# -- batching -----------------------------------------------------------------------------------
def test_batched_equals_one_world_at_a_time():
    rng = np.random.default_rng(6)
    worlds = [sample_world(f, n, rng) for f in FAMILIES for n in (1, 3, 6, 2)]
    batch = simulate(worlds, 200)
    for i, w in enumerate(worlds):
        alone = simulate(w, 200)
        one = batch.world(i)
        assert np.array_equal(one.positions, alone.positions)
        assert np.array_equal(one.velocities, alone.velocities)
        assert np.array_equal(one.events, alone.events)
    # Padded balls stay zero.
    assert (batch.positions[~np.broadcast_to(batch.ball_mask[:, None], batch.positions.shape[:3])]
            == 0).all()


def test_a_world_simulates_the_same_whatever_its_batch():
    """A world alone, and padded among others with more balls and vertices, at another batch
    position: bit-identical states and events (and twin seeds give twin worlds)."""
    rng = np.random.default_rng(7)
    w = sample_world("polygon", 2, rng)
    others = [sample_world("polygon", 4, rng), sample_world("rect", 1, rng)]
    alone = simulate(w, 100)
    batch = simulate([others[0], w, others[1]], 100).world(1)
    assert np.array_equal(alone.positions, batch.positions)
    assert np.array_equal(alone.velocities, batch.velocities)
    assert np.array_equal(alone.events, batch.events)
    twin = [sample_world("polygon", 3, np.random.default_rng(7)) for _ in range(2)]
    assert twin[0] == twin[1]


def test_near_collision_mask():
    r = simulate(one_ball(Table.rectangle(500, 500), (100, 250), (-7, 0)), 30)  # event frame 11
    near = r.near_collision()[0, :, 0]
    assert near.tolist() == [7 <= t <= 15 for t in range(31)]


def test_bad_arguments():
    w = sample_world("rect", 1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="frames"):
        simulate(w, -1)
    with pytest.raises(ValueError, match="friction"):
        PhysicsConfig(friction=1.0)
    with pytest.raises(ValueError, match="restitution"):
        PhysicsConfig(restitution=0.0)
    with pytest.raises(ValueError, match="World"):
        simulate([w, "not a world"], 5)


# -- the property test --------------------------------------------------------------------------
@pytest.mark.parametrize("family", FAMILIES)
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n_balls=st.integers(1, 6))
def test_property_no_escape_no_overlap(family, seed, n_balls):
    """64 random worlds per example, 20 examples: 1280 worlds per family, every frame checked."""
    rng = np.random.default_rng(seed)
    worlds = [sample_world(family, int(rng.integers(1, n_balls + 1)), rng) for _ in range(64)]
    check_valid_states(simulate(worlds, 200), worlds)
