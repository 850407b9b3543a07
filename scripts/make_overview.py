"""The README's picture: a demo's reach planning figure beside its imagination figure.

    cueball demo --out runs/demo && python scripts/make_overview.py runs/demo docs/img/overview.png
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from cueball.fileio import save_figure  # noqa: E402


def main(demo: Path, out: Path) -> None:
    panels = [demo / "reach.png", demo / "imagination" / "trajectories.png"]
    missing = [p for p in panels if not p.is_file()]
    if missing:
        raise SystemExit(f"missing {missing[0]}: run `cueball demo --out {demo}` first")
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, path in zip(axes, panels, strict=True):
        ax.imshow(plt.imread(path))
        ax.axis("off")
    fig.tight_layout()
    save_figure(fig, out, dpi=100)
    print(f"wrote {out}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]))
