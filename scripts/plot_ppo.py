"""One figure of several PPO runs' learning curves (their curve.json, from train_ppo.py).

    python scripts/plot_ppo.py docs/img/ppo-reach.png runs/ppo-reach-s*/curve.json --goal 15
"""

from __future__ import annotations

import argparse

from cueball.fileio import read_json, save_figure
from cueball.rl import curve_figure


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out")
    ap.add_argument("curves", nargs="+")
    ap.add_argument("--goal", type=float, default=None, help="a line at this distance (px)")
    args = ap.parse_args()
    save_figure(curve_figure([read_json(p) for p in args.curves], args.goal), args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
