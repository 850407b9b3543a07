"""Episodes per second of the native vector environment against Gymnasium's SyncVectorEnv.

Workload: ``cueball/Billiards-v0`` (default: reach on rect, 1 ball, 64-px frames, 65-frame
horizon; ``--task``, ``--family``, ``--obs`` choose others), N
sub-environments, one reset and ``--steps`` steps of random actions (every step ends N one-push
episodes and starts N new ones). Reference, measured in the same run on the same seeds:
``gymnasium.make_vec(..., vectorization_mode="sync")`` with same-step autoreset. Target (issue 17):
the native one >= 20x at N = 256.

    python benchmarks/env.py              # N = 256, 10 steps, best of 3 runs each
    python benchmarks/env.py --n 64 --steps 20
    python benchmarks/env.py --task intercept --family polygon --obs state
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import numpy as np

import cueball.env  # noqa: F401  (registers the id)


def rate(vec, n: int, steps: int, repeat: int) -> float:
    """Episodes per second: the best of ``repeat`` timed runs of ``steps`` steps, each from the
    same reset and actions (timing noise only slows a run down)."""
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, (n, 2)).astype(np.float32) for _ in range(steps)]
    best = 0.0
    for _ in range(repeat):
        vec.reset(seed=0)
        t = time.perf_counter()
        for a in actions:
            vec.step(a)
        best = max(best, n * steps / (time.perf_counter() - t))
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3, help="timed runs each; the best counts")
    ap.add_argument("--task", default="reach", choices=("reach", "bank", "intercept"))
    ap.add_argument("--family", default="rect")
    ap.add_argument("--obs", default="pixels", choices=("pixels", "state"))
    args = ap.parse_args()
    kw = {"task": args.task, "family": args.family, "obs": args.obs}
    same = {"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP}
    sync = gymnasium.make_vec(cueball.env.ENV_ID, num_envs=args.n, vectorization_mode="sync",
                              vector_kwargs=same, **kw)
    native = gymnasium.make_vec(cueball.env.ENV_ID, num_envs=args.n,
                                vectorization_mode="vector_entry_point", **kw)
    r_sync = rate(sync, args.n, args.steps, args.repeat)
    r_native = rate(native, args.n, args.steps, args.repeat)
    print(f"{args.task} on {args.family} ({args.obs}), N = {args.n}, {args.steps} steps, best "
          f"of {args.repeat}: native vector env "
          f"{r_native:.0f} episodes/s, SyncVectorEnv {r_sync:.0f} episodes/s: "
          f"{r_native / r_sync:.1f}x")


if __name__ == "__main__":
    main()
