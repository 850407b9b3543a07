"""Tables, balls, validation, the sampling families and serialisation."""

import json
from collections import Counter

import numpy as np
import pytest

from cueball.families import FAMILIES, POLYGON_SHAPES, SIDE_RANGES, sample_table, sample_world
from cueball.world import Table, World, mass_for_radius


# -- table validation ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "vertices, message",
    [
        ([[0, 0], [400, 0]], "3 to 256 vertices"),
        ([[0, 0], [400, 0], [0, 400], [400, 400]], "self-intersecting"),
        ([[0, 0], [400, 0], [400, 300], [400, 0], [0, 300]], "repeated vertices"),
        ([[0, 0], [400, 0], [400, 300], [0, 300], [0, 20]], "too short"),
        # Two rooms joined by a corridor 40 px wide: a 50-px ball cannot pass.
        ([[0, 0], [200, 0], [200, 180], [300, 180], [300, 0], [500, 0], [500, 400], [300, 400],
          [300, 220], [200, 220], [200, 400], [0, 400]], "corridor"),
        ([[0, 0], [np.nan, 0], [0, 300]], "non-finite"),
        ([[0, 0], [np.inf, 0], [0, 300]], "non-finite"),
        ([[0, 0], [100, 0], [200, 0]], "zero area|overlap"),
        ("abc", "numeric"),
        ([[0, 0, 0], [1, 1, 1], [2, 2, 2]], "shape"),
    ],
)
def test_bad_tables_are_rejected_with_a_clear_message(vertices, message):
    with pytest.raises(ValueError, match=message):
        Table(np.asarray(vertices, dtype=object) if isinstance(vertices, str) else vertices)


def test_orientation_is_normalised_and_normals_point_inward():
    cw = Table(np.array([[0, 0], [0, 300], [400, 300], [400, 0]], float))
    ccw = Table.rectangle(400, 300)
    assert cw.area == ccw.area == 120000
    for t in (cw, ccw):
        a, b = t.edges
        mid = (a + b) / 2
        assert t.contains(mid + 1.0 * t.inward_normals).all()
        assert not t.contains(mid - 1.0 * t.inward_normals).any()


def test_reflex_vertices_of_an_l():
    t = Table(np.array([[0, 0], [400, 0], [400, 200], [200, 200], [200, 400], [0, 400]], float))
    assert t.reflex.tolist() == [False, False, False, True, False, False]
    assert not t.is_convex and Table.rectangle(300, 300).is_convex


# -- balls --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"positions": [[100, 100], [140, 100]]}, "overlap by"),
        ({"positions": [[10, 100]]}, "overlaps a wall"),
        ({"positions": [[-100, 100]]}, "outside the table"),
        ({"positions": [[100, 100]], "radii": [0.0]}, "radii must be > 0"),
        ({"positions": [[100, 100]], "radii": [-3.0]}, "radii must be > 0"),
        ({"positions": [[100, 100]], "masses": [0.0]}, "masses must be > 0"),
        ({"positions": [[100, np.nan]]}, "non-finite"),
        ({"positions": []}, "shape|1 to 64 balls"),
        ({"positions": [[100, 100]], "radii": [25, 25]}, "shape|entries"),
        ({"positions": [[100, 100]], "radii": [120.0]}, "overlaps a wall"),
        ({"positions": [[100, 100]], "ball_colors": [[2, 0, 0]]}, r"\[0, 1\]"),
    ],
)
def test_bad_balls_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        World(Table.rectangle(400, 300), **kwargs)


def test_ball_too_big_for_a_corridor():
    arm = Table(np.array([[0, 0], [500, 0], [500, 150], [150, 150], [150, 500], [0, 500]], float))
    World(arm, [[75, 75]], radii=[70.0])
    with pytest.raises(ValueError, match="too short|too narrow"):
        World(arm, [[75, 75]], radii=[75.5])


def test_touching_balls_and_wall_are_allowed_and_masses_follow_the_contract():
    w = World(Table.rectangle(400, 300), [[25, 100], [75, 100]], radii=[25, 25])
    assert np.array_equal(w.masses, [8000, 8000])
    assert mass_for_radius(50) == 32000
    v = World(Table.rectangle(400, 300), [[100, 100]], forces=[[40000, 0]])
    assert np.allclose(v.initial_velocities(), [[5, 0]])


# -- families -----------------------------------------------------------------------------------
@pytest.mark.parametrize("family", ["rect", "rect-large"])
def test_rect_families_side_ranges(family):
    rng = np.random.default_rng(0)
    lo, hi = SIDE_RANGES[family]
    sides = np.array([np.ptp(sample_table(family, rng).vertices, axis=0) for _ in range(300)])
    assert sides.min() >= lo and sides.max() <= hi
    assert sides.min() < lo + 0.1 * (hi - lo) and sides.max() > hi - 0.1 * (hi - lo)


def _free_space_components(table, radius, step=6.0):
    """Connected components of the centres a ball can occupy, on a grid (4-neighbour)."""
    lo, hi = table.bounds
    xs = np.arange(lo[0] + radius, hi[0] - radius + 1e-9, step)
    ys = np.arange(lo[1] + radius, hi[1] - radius + 1e-9, step)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx, gy], -1)
    free = table.contains(pts) & (table.distance_to_walls(pts) >= radius + 1.0)
    label = np.zeros(free.shape, int)
    count = 0
    for start in zip(*np.nonzero(free), strict=True):
        if label[start]:
            continue
        count += 1
        stack = [start]
        label[start] = count
        while stack:
            i, j = stack.pop()
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                a, b = i + di, j + dj
                inside = 0 <= a < free.shape[0] and 0 <= b < free.shape[1]
                if inside and free[a, b] and not label[a, b]:
                    label[a, b] = count
                    stack.append((a, b))
    return count


def test_polygon_family_variety_validity_and_reachability():
    rng = np.random.default_rng(1)
    tables = [sample_table("polygon", rng) for _ in range(150)]
    n_vertices = Counter(t.n_vertices for t in tables)
    convex = sum(t.is_convex for t in tables)
    assert set(range(5, 9)) <= set(n_vertices), n_vertices
    assert 20 <= convex <= 130, "want both convex and non-convex tables"
    for t in tables:
        lo, hi = t.bounds
        assert np.all(hi - lo >= 300 - 1e-9) and np.all(hi - lo <= 550 + 1e-9)
        assert _free_space_components(t, 25.0) == 1
    # Every named shape is sampled and valid.
    for shape in POLYGON_SHAPES:
        t = sample_table("polygon", rng, shape=shape)
        assert (shape == "convex") == t.is_convex
        assert _free_space_components(t, 25.0) == 1


@pytest.mark.parametrize("family", FAMILIES)
def test_sample_world_is_valid_and_follows_the_contract(family):
    rng = np.random.default_rng(2)
    for n in (1, 3, 6):
        w = sample_world(family, n, rng)
        assert w.n_balls == n and np.all(w.radii == 25)
        f = np.linalg.norm(w.forces, axis=1)
        assert np.all((f >= 30000) & (f <= 80000))
        speed = np.linalg.norm(w.initial_velocities(), axis=1)
        assert np.all((speed >= 3.75 - 1e-12) & (speed <= 10 + 1e-12))


def test_positions_are_uniform_over_the_table():
    rng = np.random.default_rng(3)
    table = Table.rectangle(500, 500)
    from cueball.families import sample_positions

    pts = np.concatenate([sample_positions(table, [25.0], rng) for _ in range(4000)])
    # The free square is [25, 475]^2: each half holds half the mass.
    assert abs(np.mean(pts[:, 0] < 250) - 0.5) < 0.03 and abs(np.mean(pts[:, 1] < 250) - 0.5) < 0.03
    assert pts.min() >= 25 and pts.max() <= 475


def test_sampling_is_seeded_and_ignores_global_state():
    np.random.seed(0)  # noqa: NPY002 - global state must not matter
    a = sample_world("polygon", 3, np.random.default_rng(42))
    np.random.seed(1)  # noqa: NPY002
    np.random.random(100)  # noqa: NPY002
    b = sample_world("polygon", 3, np.random.default_rng(42))
    assert a == b
    assert a != sample_world("polygon", 3, np.random.default_rng(43))


def _kind(table: Table) -> str:
    from cueball.windows import is_rectangle

    if is_rectangle(table.vertices):
        return "rect"
    return "concave" if np.any(table.reflex) else "convex"


def test_mixtures_draw_their_parts_and_the_held_out_shapes_are_held_out():
    from cueball.families import HELD_OUT, MIXTURES

    n = 1200
    kinds = {f: Counter(_kind(sample_table(f, np.random.default_rng([7, i]))) for i in range(n))
             for f in ("mixed", "mixed-convex", "polygon-concave")}
    sigma = 5 * np.sqrt(0.25 / n)
    # mixed: half rectangles, half the polygon family (1 of its 6 shapes convex).
    assert abs(kinds["mixed"]["rect"] / n - MIXTURES["mixed"]["rect"]) < sigma
    assert abs(kinds["mixed"]["convex"] / n - 0.5 / 6) < 5 * np.sqrt(0.08 / n)
    assert kinds["mixed"]["concave"] > 0.3 * n
    # mixed-convex never has a reflex corner; polygon-concave always has one.
    assert kinds["mixed-convex"]["concave"] == 0
    assert abs(kinds["mixed-convex"]["rect"] / n - 0.5) < sigma
    assert set(kinds["polygon-concave"]) == {"concave"}
    assert set(HELD_OUT["polygon-concave"]) == set(POLYGON_SHAPES) - {"convex"}
    with pytest.raises(ValueError, match="shape applies only"):
        sample_table("mixed", np.random.default_rng(0), shape="L")


def test_bad_family_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="unknown world family"):
        sample_world("hexagon", 1, rng)
    with pytest.raises(ValueError, match=r"an integer in \[1, 64\]"):
        sample_world("rect", 0, rng)
    with pytest.raises(ValueError, match=r"an integer in \[1, 64\]"):
        sample_world("rect", 65, rng)
    with pytest.raises(ValueError, match="unknown polygon shape"):
        sample_table("polygon", rng, shape="star")


# -- serialisation ------------------------------------------------------------------------------
@pytest.mark.parametrize("family", FAMILIES)
def test_worlds_round_trip_through_json_exactly(family):
    rng = np.random.default_rng(4)
    for n in (1, 4):
        w = sample_world(family, n, rng)
        text = json.dumps(w.to_dict())
        back = World.from_dict(json.loads(text))
        assert back == w
        for f in ("positions", "radii", "masses", "forces", "ball_colors", "wall_color"):
            assert getattr(back, f).tobytes() == getattr(w, f).tobytes()
        assert back.table.vertices.tobytes() == w.table.vertices.tobytes()
        assert World.from_json(w.to_json()) == w


def test_bad_world_dicts():
    with pytest.raises(ValueError, match="missing"):
        World.from_dict({"positions": [[1, 2]]})
    with pytest.raises(ValueError, match="unknown fields"):
        World.from_dict({"table": Table.rectangle(300, 300).to_dict(), "positions": [[100, 100]],
                         "colour": 1})
    with pytest.raises(ValueError, match="JSON"):
        World.from_json("{not json")


@pytest.mark.parametrize(("w", "h"), [(400, 300), (300, 550), (1200.5, 800.25), (50, 50)])
def test_rectangle_fast_path_equals_the_checked_table(w, h):
    fast = Table.rectangle(w, h)
    slow = Table(np.array([[0, 0], [w, 0], [w, h], [0, h]], float))
    assert np.array_equal(fast.vertices, slow.vertices) and fast.clearance == slow.clearance
    assert fast == slow and not fast.vertices.flags.writeable
    assert Table.rectangle(w, h, clearance=10).clearance == 10.0


@pytest.mark.parametrize("family", FAMILIES)
def test_sampled_worlds_equal_their_checked_construction(family):
    rng = np.random.default_rng(7)
    for balls in (1, 3):
        for _ in range(5):
            w = sample_world(family, balls, rng)
            checked = World(w.table, w.positions.copy(), radii=w.radii.copy(),
                            forces=w.forces.copy(), ball_colors=w.ball_colors.copy(),
                            wall_color=w.wall_color.copy())
            assert w == checked
            for f in ("positions", "radii", "masses", "velocities", "forces", "ball_colors",
                      "wall_color"):
                a, b = getattr(w, f), getattr(checked, f)
                assert a.dtype == b.dtype == np.float64 and a.shape == b.shape, f
                assert not a.flags.writeable, f
    # Balls wider than the table's clearance go through the checks; too wide: a clear error.
    big = sample_world("rect", 2, np.random.default_rng(0), radius=60.0)
    assert big.radii.tolist() == [60.0, 60.0] and big == World(
        big.table, big.positions, radii=big.radii, forces=big.forces,
        ball_colors=big.ball_colors, wall_color=big.wall_color)
    with pytest.raises(ValueError, match="could not place ball 0 of radius 400"):
        sample_world("rect", 1, np.random.default_rng(0), radius=400.0)


def test_rectangle_too_small_or_bad_still_fails_clearly():
    with pytest.raises(ValueError, match="too short"):
        Table.rectangle(40, 300)
    with pytest.raises(ValueError, match="zero area|repeated"):
        Table.rectangle(0, 300, clearance=0)
    with pytest.raises(ValueError, match="finite"):
        Table.rectangle(float("nan"), 300)


def test_replace_checks_placement_only_when_it_can_change():
    w = World(Table.rectangle(400, 300), [[100, 100], [200, 100]])
    moved = w.replace(velocities=[[1.0, 0.0], [0.0, 0.0]], forces=[[0.0, 5.0], [0.0, 0.0]])
    assert moved.velocities[0, 0] == 1.0 and np.array_equal(moved.positions, w.positions)
    with pytest.raises(ValueError, match="overlap"):
        w.replace(positions=[[100, 100], [120, 100]])
    with pytest.raises(ValueError, match="outside"):
        w.replace(table=Table.rectangle(90, 90))
    with pytest.raises(ValueError, match="velocities"):
        w.replace(velocities=[[1.0, 0.0]])  # the other fields are still checked
    with pytest.raises(ValueError, match="overlap"):  # the skip does not leak past replace
        World(Table.rectangle(400, 300), [[100, 100], [120, 100]])


def test_replace_of_forces_and_velocities_equals_a_checked_world():
    rng = np.random.default_rng(4)
    w = sample_world("polygon", 3, rng)
    f, v = rng.uniform(-5e4, 5e4, (3, 2)), rng.uniform(-3, 3, (3, 2))
    fast = w.replace(forces=f, velocities=v)
    slow = World(w.table, w.positions, radii=w.radii, masses=w.masses, velocities=v, forces=f,
                 ball_colors=w.ball_colors, wall_color=w.wall_color)
    assert fast == slow and fast.to_dict() == slow.to_dict()
    assert not fast.forces.flags.writeable and fast.forces is not f
    with pytest.raises(ValueError, match="ball forces has 2 entries for 3 balls"):
        w.replace(forces=f[:2])
    with pytest.raises(ValueError, match="non-finite"):
        w.replace(velocities=np.full((3, 2), np.nan))
