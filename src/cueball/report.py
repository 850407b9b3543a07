"""``report.md`` of a reproduction: stage times, the evaluation suite beside the paper's Table 1
and Figure 4, the planning table beside the paper's Table 2, imagination errors and videos."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

from cueball import __version__
from cueball.stages import Context, minutes
from cueball.tasks import TASKS

__all__ = ["report_text"]


def _torch_version() -> str:
    import torch

    return torch.__version__


def _gpu() -> str:
    import torch

    return f", GPU {torch.cuda.get_device_name()}" if torch.cuda.is_available() else ", no GPU"


def _read(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _planned_with() -> str:
    """Which learned models plan which task, from each task's ``model_balls`` (what
    ``cueball reproduce`` plans it with; beyond one ball the interaction model IOC too)."""
    parts = []
    for i, n in enumerate(sorted({t.model_balls for t in TASKS.values()})):
        names = [name for name, t in TASKS.items() if t.model_balls == n]
        listed = " and ".join([", ".join(names[:-1]), names[-1]] if len(names) > 1 else names)
        parts.append(f"{listed}{' plan' if i == 0 else ''} with the {n}-ball "
                     f"{'models' if i == 0 else 'ones'}{' and IOC' if n > 1 else ''}")
    text = ", ".join(parts)
    return text[0].upper() + text[1:]


def report_text(ctx: Context, plans: Sequence, paper_table2: dict, videos: Sequence) -> str:
    """``report.md``: stage times, Table 1 and the suite beside the paper, Figure 4, Table 2
    beside the paper (``paper_table2``: method -> reach's % within 10 / 25 / 50 px) for the
    planning stages ``plans`` (their ``task``, ``family``, ``method`` and result ``file``),
    imagination errors, the imagination ``videos`` ((model, family, balls) each)."""
    out = ctx.out
    state = _read(out / "stages.json") or {"stages": {}}
    recs = state["stages"]
    total = sum(r["seconds"] for r in recs.values())
    lines = [f"# cueball reproduction ({ctx.preset_name} preset)", "",
             f"cueball {__version__}; command `cueball reproduce --preset {ctx.preset_name} "
             f"--out {out.name}`, torch {_torch_version()}, {os.cpu_count()} CPU cores"
             f"{_gpu()}. The paper's numbers are in brackets or beside ours.", "",
             f"Total time of the stages: **{minutes(total)}** (the sum of the stage times "
             "below. A stage run more than once counts its last attempt, plus, where that "
             "attempt resumed a training run, the training before the checkpoint it resumed "
             "from (carried; none from a checkpoint written before cueball recorded it). Work "
             "an interruption lost after a checkpoint is not counted).", "",
             "| stage | seconds | of them carried | finished | attempts |",
             "|---|---|---|---|---|"]
    lines += [f"| {k} | {v['seconds']:.0f} | {v.get('carried', 0):.0f} | {v['finished']} | "
              f"{v.get('attempts', 1)} |" for k, v in recs.items()]
    suite = out / "suite" / "table.md"
    if suite.is_file():
        body = suite.read_text().splitlines()[1:]  # drop its title
        lines += ["", "## Evaluation (Table 1, Figure 4)"]
        lines += [("#" + x) if x.startswith("## ") else x for x in body]
        lines += ["", "![Figure 4, left](suite/figure4_left.png) "
                  "![Figure 4, right](suite/figure4_right.png)", "",
                  "Why the OC model needs the hidden-wall windows to carry over to bigger "
                  "tables, and the ablation behind the `cpu` preset: docs/generalisation.md."]
    lines += ["", "## Planning (Table 2)", "",
              "Trials of seed 0 (the same worlds and targets for every method of a row group; "
              "bank's are reach's); % of trials whose true closest approach lies within 10 / "
              "25 / 50 px (bank: after the ball's first wall contact); the paper's reach "
              f"figures in brackets. {_planned_with()} (pot: the object ball's "
              "closest approach after the cue ball meets it); "
              "reach on polygon tables the mixed-family OC model, on rect-large the 1-ball one "
              "(trained on small tables only). The time weight is the planner's cost per frame "
              "of delay (px); seconds per shot are each lockstep batch's time over its trials "
              "(docs/planning.md).", "",
              "| task | tables | method | trials | within 10 / 25 / 50 px | collided / met a "
              "wall / met the object ball | mean closest (px) | s/shot | time weight |",
              "|---|---|---|---|---|---|---|---|---|"]
    for spec in plans:
        doc = _read(out / "plan" / spec.file)
        if doc is None:
            continue
        s = doc["summary"]
        hits = " / ".join(f"{100 * s[f'hit_{p}']:.0f}" for p in (10, 25, 50))
        if (spec.task, spec.family) == ("reach", "rect") and spec.method in paper_table2:
            hits += " (" + " / ".join(str(v) for v in paper_table2[spec.method]) + ")"
        share = next((s[k] for k in TASKS[spec.task].summary_words if k in s), None)
        share = "-" if share is None else f"{100 * share:.0f} %"
        closest = s["mean_min_distance"]
        lines.append(f"| {spec.task} | {spec.family} | {spec.method} | {s['trials']} | {hits} | "
                     f"{share} | {'-' if closest is None else f'{closest:.1f}'} | "
                     f"{s['median_seconds_per_trial']:.2f} | "
                     f"{doc['config'].get('time_weight', 0.0) or 0:g} |")
    figs = sorted((out / "plan").glob("*.png")) if (out / "plan").is_dir() else []
    if figs:
        lines += ["", " ".join(f"![{p.stem}](plan/{p.name})" for p in figs)]
    errs = _read(out / "imagine" / "errors.json")
    if errs is not None:
        frames = sorted({int(k) for e in errs["errors"].values() for k in e["frames"]})
        lines += ["", "## Visual imagination", "",
                  "Mean distance (px) between imagined and true balls, imagining test sequences "
                  "from the push on (no true frame seen after frame 0).", "",
                  "| model @ test set | sequences | " + " | ".join(
                      f"frame {k}" for k in frames) + " |", "|---|---|" + "---|" * len(frames)]
        for key, e in errs["errors"].items():
            lines.append(f"| {key} | {e['sequences']} | " + " | ".join(
                f"{e['frames'][str(k)]:.1f}" for k in frames) + " |")
        lines += ["", "Imagination (left) beside the simulated truth (right), world seed 3; the "
                  "full-resolution `imagination.mp4` lies beside each GIF in the reproduction "
                  "folder.", ""]
        lines += [f"- {m} on {f} ({b} ball{'s' if b > 1 else ''}): "
                  f"![imagination](imagine/{m}-{f}/imagination.gif) "
                  f"![trajectories](imagine/{m}-{f}/trajectories.png)"
                  for m, f, b in videos]
    return "\n".join(lines) + "\n"
