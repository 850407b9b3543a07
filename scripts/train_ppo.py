"""PPO on a cueball task from the "vector" observation (docs/rl.md): the learning curve, beside
the aimed-shot and random baselines on the same evaluation episodes.

    python scripts/train_ppo.py --task reach --steps 200000 --out runs/ppo-reach

Writes OUT/curve.json (the recipe, the curve, the baselines), OUT/curve.png and
OUT/policy.safetensors. Needs the ``rl`` extra: pip install -e '.[rl]'.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from cueball.rl import PPORecipe, train_ppo


def main(argv: list[str] | None = None) -> int:
    defaults = PPORecipe()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(PPORecipe):
        value = getattr(defaults, f.name)
        if isinstance(value, tuple):
            ap.add_argument(f"--{f.name.replace('_', '-')}", type=int, nargs="+", default=value)
        else:
            ap.add_argument(f"--{f.name.replace('_', '-')}", type=type(value), default=value)
    ap.add_argument("--out", required=True, help="folder for curve.json, curve.png and the policy")
    args = vars(ap.parse_args(argv))
    out = args.pop("out")
    try:
        recipe = PPORecipe(**{k: tuple(v) if isinstance(v, list) else v for k, v in args.items()})
        train_ppo(recipe, out, progress=lambda s: print(s, flush=True))
    except (ValueError, OSError) as exc:
        print(f"train_ppo: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
