"""WorldBatch: the one padding of a list of worlds, as every user of it reads it."""

import numpy as np
import torch

from cueball.batch import WorldBatch
from cueball.families import sample_world
from cueball.physics import pack
from cueball.scene import Scene


def test_a_batch_pads_worlds_as_documented_and_feeds_physics_and_the_renderer():
    rng = np.random.default_rng(2)
    worlds = [sample_world("polygon", 3, rng), sample_world("rect", 1, rng)]
    b = WorldBatch.of(worlds)
    assert b.positions.shape == (2, 3, 2) and b.n_worlds == 2 and b.n_balls == 3
    assert b.ball_mask.tolist() == [[True] * 3, [True, False, False]]
    assert np.array_equal(b.radii[1, 1:], [1.0, 1.0]) and np.array_equal(b.masses[1, 1:], [1, 1])
    assert not b.positions[1, 1:].any() and not b.forces[1, 1:].any()
    for i, w in enumerate(worlds):
        k, v = w.n_balls, w.table.n_vertices
        assert np.array_equal(b.positions[i, :k], w.positions)
        assert np.array_equal(b.initial_velocities[i, :k], w.initial_velocities())
        assert np.array_equal(b.vertices[i, :v], w.table.vertices)
        v_ = w.table.vertices
        assert np.array_equal(b.centers[i], (v_.min(axis=0) + v_.max(axis=0)) / 2)
    assert np.array_equal(pack(worlds).initial_velocities, b.initial_velocities)
    a = Scene.from_batch(b, dtype=torch.float64)
    c = Scene.from_worlds(worlds, dtype=torch.float64)
    assert all(torch.equal(getattr(a, f), getattr(c, f)) for f in ("vertices", "positions",
                                                                     "radii", "ball_mask"))
    one = b.take(np.array([False, True]))
    assert one.n_worlds == 1 and np.array_equal(one.positions, b.positions[1:])


def _padded_reference(worlds):
    """WorldBatch.of's documented padding, item by item (the fast paths must equal it)."""
    b, n = len(worlds), max(w.n_balls for w in worlds)
    nv = max(w.table.n_vertices for w in worlds)
    ref = {"vertices": np.zeros((b, nv, 2)), "vertex_mask": np.zeros((b, nv), bool),
           "positions": np.zeros((b, n, 2)), "radii": np.ones((b, n)),
           "ball_colors": np.ones((b, n, 3)), "wall_color": np.zeros((b, 3)),
           "ball_mask": np.zeros((b, n), bool)}
    for i, w in enumerate(worlds):
        k, v = w.n_balls, w.table.n_vertices
        ref["vertices"][i, :v], ref["vertex_mask"][i, :v] = w.table.vertices, True
        ref["positions"][i, :k], ref["radii"][i, :k] = w.positions, w.radii
        ref["ball_colors"][i, :k], ref["wall_color"][i] = w.ball_colors, w.wall_color
        ref["ball_mask"][i, :k] = True
    return ref


def test_batches_of_alike_worlds_equal_the_padded_construction():
    rng = np.random.default_rng(5)
    for family, balls in (("rect", 2), ("polygon", 1)):
        worlds = [sample_world(family, balls, rng) for _ in range(6)]
        if family == "polygon":  # one shape, so that no table needs padding
            worlds = [w for w in worlds if w.table.n_vertices == worlds[0].table.n_vertices]
        b = WorldBatch.of(worlds)
        for name, want in _padded_reference(worlds).items():
            got = getattr(b, name)
            assert got.dtype == want.dtype and np.array_equal(got, want), name


def test_pack_equals_each_tables_own_edges_normals_and_corners():
    rng = np.random.default_rng(6)
    worlds = [sample_world(f, k, rng) for f in ("rect", "polygon", "polygon-concave", "polygon")
              for k in (1, 2)]
    p = pack(worlds)
    assert p.corner_mask.shape[1] == max(len(w.table.touchable_corners) for w in worlds) > 0
    for i, w in enumerate(worlds):
        t, v = w.table, w.table.n_vertices
        start, end = t.edges
        d = end - start
        length = np.linalg.norm(d, axis=1)
        assert p.edge_mask[i].tolist() == [True] * v + [False] * (p.edge_mask.shape[1] - v)
        # Bit for bit: the simulator's golden trajectories depend on these numbers.
        assert p.edge_start[i, :v].tobytes() == start.tobytes()
        assert p.edge_len[i, :v].tobytes() == length.tobytes()
        assert p.edge_dir[i, :v].tobytes() == (d / length[:, None]).tobytes()
        assert p.edge_normal[i, :v].tobytes() == t.inward_normals.tobytes()
        assert not p.edge_start[i, v:].any() and not p.edge_normal[i, v:].any()
        assert not p.edge_dir[i, v:].any() and not p.edge_len[i, v:].any()
        c = t.touchable_corners
        assert p.corners[i, : len(c)].tobytes() == c.tobytes()
        assert p.corner_mask[i].tolist() == [True] * len(c) + [False] * (
            p.corner_mask.shape[1] - len(c))
        assert not p.corners[i, len(c):].any()
