"""Figures: imagination trajectories (paper, figure 6), a planned shot (figure 8) and the
suite's Figure 4, drawn with matplotlib and written atomically as PNG."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from cueball.fileio import save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from cueball.world import Table, World

__all__ = ["draw_table", "figure4", "plan_figure", "pyplot", "trajectory_figure"]


def pyplot() -> ModuleType:
    """matplotlib's pyplot on the Agg backend (files only, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_table(ax: Axes, table: Table) -> None:
    """A table's outline, closed."""
    v = np.vstack([table.vertices, table.vertices[:1]])
    ax.plot(v[:, 0], v[:, 1], color="0.3", lw=2)


def trajectory_figure(world: World, imagined: np.ndarray, true: np.ndarray, path: str | Path,
                      title: str = "") -> None:
    """Figure-6-style plot: true (dots) and imagined (crosses) centres coloured by time, the
    table, and each pushed ball's force arrow; written atomically as PNG."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 5))
    draw_table(ax, world.table)
    t = np.arange(len(true))
    for n in range(world.n_balls):
        ax.scatter(true[:, n, 0], true[:, n, 1], c=t, cmap="viridis", s=10, marker="o",
                   label="true" if n == 0 else None)
        sc = ax.scatter(imagined[:, n, 0], imagined[:, n, 1], c=t, cmap="viridis", s=18,
                        marker="x", label="imagined" if n == 0 else None)
        f = world.forces[n]
        if np.any(f):
            d = f / np.linalg.norm(f) * 60 * np.linalg.norm(f) / 80_000
            ax.annotate("", xy=true[0, n] + d, xytext=true[0, n],
                        arrowprops={"arrowstyle": "->", "color": "red", "lw": 2})
    fig.colorbar(sc, ax=ax, label="frame")
    ax.set_aspect("equal")
    ax.invert_yaxis()  # image convention: y down
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)


def plan_figure(cfg: Any, first: dict, path: str | Path, title: str = "") -> None:
    """Figure-8-style plot of one trial: the last CMA-ES generation's imagined trajectories of the
    pushed ball (thin), the chosen push imagined (dashed) and its true outcome (thick).
    ``cfg``: the trial's :class:`cueball.plan.PlanConfig`."""
    # (cfg is Any: cueball.plan imports this module, through cueball.imagination)
    plt = pyplot()
    trial = first["trial"]  # a cueball.tasks.Trial
    fig, ax = plt.subplots(figsize=(5.5, 5))
    draw_table(ax, trial.world.table)
    b = trial.ball
    last = first.get("last_generation")
    if last is not None:
        for tr in last["trajectories"]:
            ax.plot(tr[:, b, 0], tr[:, b, 1], color="C0", alpha=0.25, lw=1)
    chosen = first.get("chosen_imagined")
    if chosen is not None:
        ax.plot(chosen[:, b, 0], chosen[:, b, 1], "--", color="C0", lw=2,
                label="chosen push, imagined")
    true = first["outcome"]["true_trajectory"]
    ax.plot(true[:, b, 0], true[:, b, 1], color="C3", lw=2, label="executed (true)")
    marks = cfg.spec.marks(trial)  # what the task marks (cueball.tasks.Task.marks)
    if marks["target"] is not None:
        ax.plot(*marks["target"], marker="*", color="gold", ms=16, mec="k", label="target")
    for j, label in marks["balls"].items():
        ax.plot(true[:, j, 0], true[:, j, 1], color="C2", lw=2, label=label)
    ax.plot(*true[0, b], "o", color="k", ms=6)
    ax.set_aspect("equal")
    ax.invert_yaxis()
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)


def figure4(results: dict[str, dict], out: Path) -> list[Path]:
    """Angle error near collisions vs horizon: left n-on-n (n = 1, 2, 3), right nB-on-mB;
    OC solid, FC dashed, IOC dotted (paper, figure 4, with the interaction model beside it)."""
    plt = pyplot()
    kinds = ("oc", "fc", "ioc")
    styles = {"oc": "-", "fc": "--", "ioc": ":"}
    panels = {
        "figure4_left.png": [(f"{m}-{n}b@rect-{n}b", f"{n}B-on-{n}B") for n in (1, 2, 3)
                             for m in kinds],
        "figure4_right.png": [(f"{m}-{n}b@rect-{k}b", f"{n}B-on-{k}B")
                              for n, k in ((2, 3), (2, 4), (2, 6), (3, 4), (3, 6))
                              for m in kinds],
    }
    written = []
    for name, curves in panels.items():
        fig, ax = plt.subplots(figsize=(5, 3.6))
        labels = sorted({label for _, label in curves}, key=[c[1] for c in curves].index)
        colors = {label: f"C{i}" for i, label in enumerate(labels)}
        for key, label in curves:
            if key not in results:
                continue
            r = results[key]
            kind = key.split("-")[0]
            ys = [np.nan if v is None else v for v in r["near_collision"]["angle_deg"]]
            ax.plot(r["horizons"], ys, color=colors[label], linestyle=styles[kind],
                    label=f"{kind.upper()} {label}")
        ax.set_xlabel("horizon (frames)")
        ax.set_ylabel("angle error near collisions (°)")
        ax.set_xlim(1, 20)
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=6, ncol=2)
        fig.tight_layout()
        path = out / name
        save_figure(fig, path, dpi=120)
        written.append(path)
    return written
