"""WorldBatch: the one padding of a list of worlds, as every user of it reads it."""

import numpy as np
import torch

from cueball.batch import WorldBatch
from cueball.physics import pack
from cueball.render import Scene
from cueball.world import sample_world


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
    assert np.array_equal(pack(worlds).velocities, b.initial_velocities)
    a, c = b.to_scene(dtype=torch.float64), Scene.from_worlds(worlds, dtype=torch.float64)
    assert all(torch.equal(getattr(a, f), getattr(c, f)) for f in ("vertices", "positions",
                                                                     "radii", "ball_mask"))
    one = b.take(np.array([False, True]))
    assert one.n_worlds == 1 and np.array_equal(one.positions, b.positions[1:])
