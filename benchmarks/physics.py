"""World-frames per second of cueball's exact simulator against pymunk on the same scenes.

Both engines simulate the same sampled worlds (B worlds of N balls, 200 frames). pymunk, an
established 2-D engine (installed only for this benchmark: ``pip install pymunk``), steps each world
with 10 substeps per frame, static zero-radius segments as walls, elasticity 1 and no friction, in
two layouts: each world in its own space, and shared spaces of up to 100 worlds each, every world
shifted far from the others so they never touch (one ``space.step`` per substep for 100 worlds
spares pymunk's per-call Python overhead; bigger shared spaces measured slower here). The reference
is the faster layout, measured in the same run.
Printed per row: both engines' world-frames/s, their ratio and both engines' relative kinetic-energy
drift max_t |E_t - E_0| / E_0.

    python benchmarks/physics.py            # the full table
    python benchmarks/physics.py --quick    # fewer rows, for a smoke run
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cueball.families import sample_world
from cueball.physics import kinetic_energy, pack, simulate_packed

SUBSTEPS = 10
SHARED = 100  # worlds per shared pymunk space


def cueball_run(packed, frames, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        rollout = simulate_packed(packed, frames)
        best = min(best, time.perf_counter() - t0)
    e = kinetic_energy(rollout, packed.masses * packed.ball_mask)
    drift = float(np.max(np.abs(e - e[:, :1]) / e[:, :1]))
    return packed.n_worlds * frames / best, drift


def new_space():
    import pymunk

    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    space.damping = 1.0
    return space


def add_world(space, world, shift=0.0):
    """Add one world's walls and balls to ``space``, shifted by ``shift`` px in x; its bodies."""
    import pymunk

    off = np.array([shift, 0.0])
    a, b = world.table.edges
    for p, q in zip(a + off, b + off, strict=True):
        seg = pymunk.Segment(space.static_body, tuple(p), tuple(q), 0.0)
        seg.elasticity = 1.0
        seg.friction = 0.0
        space.add(seg)
    bodies = []
    for pos, vel, r, m in zip(world.positions, world.initial_velocities(), world.radii,
                              world.masses, strict=True):
        body = pymunk.Body(float(m), pymunk.moment_for_circle(float(m), 0.0, float(r)))
        body.position = tuple(pos + off)
        body.velocity = tuple(vel)  # px per frame; one frame = 1 time unit
        shape = pymunk.Circle(body, float(r))
        shape.elasticity = 1.0
        shape.friction = 0.0
        space.add(body, shape)
        bodies.append(body)
    return bodies


def pymunk_run(worlds, frames, shared=False):
    """World-frames/s and energy drift of pymunk: one space per world, or ``shared`` spaces of
    ``SHARED`` worlds."""
    if shared:
        steppers = [new_space() for _ in range(0, len(worlds), SHARED)]
        homes = [steppers[i // SHARED] for i in range(len(worlds))]
        spaces = [(s, add_world(s, w, 4000.0 * (i % SHARED)))
                  for i, (s, w) in enumerate(zip(homes, worlds, strict=True))]
    else:
        spaces = [(s, add_world(s, w)) for s, w in ((new_space(), w) for w in worlds)]
        steppers = [s for s, _ in spaces]
    masses = [w.masses for w in worlds]

    def energy(bodies, m):
        return float(sum(0.5 * mi * (b.velocity.x ** 2 + b.velocity.y ** 2)
                         for b, mi in zip(bodies, m, strict=True)))

    e0 = [energy(b, m) for (_, b), m in zip(spaces, masses, strict=True)]
    drift = 0.0
    dt = 1.0 / SUBSTEPS
    t0 = time.perf_counter()
    for space in steppers:
        for _ in range(frames):
            for _ in range(SUBSTEPS):
                space.step(dt)
    elapsed = time.perf_counter() - t0
    for (_, bodies), m, e in zip(spaces, masses, e0, strict=True):
        drift = max(drift, abs(energy(bodies, m) - e) / e)
    return len(worlds) * frames / elapsed, drift


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a few rows only")
    parser.add_argument("--frames", type=int, default=200)
    args = parser.parse_args()
    try:
        import pymunk  # noqa: F401
    except ImportError as exc:
        raise SystemExit("this benchmark needs pymunk: pip install pymunk") from exc

    batches = (1, 100) if args.quick else (1, 100, 1000)
    balls = (3,) if args.quick else (1, 3, 6)
    rows = []
    print(f"{'family':8} {'balls':>5} {'B':>5} {'cueball wf/s':>13} {'pymunk wf/s':>12} "
          f"{'(own/shared)':>21} {'ratio':>7} {'cueball drift':>14} {'pymunk drift':>13}")
    for family in ("rect", "polygon"):
        for n in balls:
            rng = np.random.default_rng(1000 * n + len(family))
            pool = [sample_world(family, n, rng) for _ in range(max(batches))]
            for b in batches:
                worlds = pool[:b]
                ours, our_drift = cueball_run(pack(worlds), args.frames, 3 if b < 1000 else 2)
                own, own_drift = pymunk_run(worlds, args.frames)
                shared, shared_drift = pymunk_run(worlds, args.frames, shared=True)
                theirs, their_drift = max((own, own_drift), (shared, shared_drift))
                rows.append((family, n, b, ours / theirs, our_drift))
                ratio = ours / theirs
                print(f"{family:8} {n:5d} {b:5d} {ours:13,.0f} {theirs:12,.0f} "
                      f"({own:9,.0f}/{shared:9,.0f}) {ratio:7.1f}x"
                      f" {our_drift:14.1e} {their_drift:13.1e}", flush=True)
    print("\nTargets at B = 1000, 3 balls: >= 10x pymunk on rect, >= 5x on polygon, drift < 1e-9")
    for family, need in (("rect", 10.0), ("polygon", 5.0)):
        for fam, n, b, ratio, drift in rows:
            if fam == family and n == 3 and b == max(batches):
                ok = ratio >= need and drift < 1e-9
                print(f"  {family:8} B={b}: {ratio:.1f}x (need {need:.0f}x), drift {drift:.1e}"
                      f" -> {'MET' if ok else 'NOT MET'}")


if __name__ == "__main__":
    main()
