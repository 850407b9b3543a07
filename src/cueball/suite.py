"""The paper's evaluation suite (section 4): which models meet which test sets, the tables, the
Figure-4 curves. The metrics themselves live in :mod:`cueball.evaluate`.

Models come from a runs folder laid out as ``cueball reproduce`` and the README train them:
``RUNS/{oc,fc}-{1,2,3}b/model.safetensors``, ``RUNS/ioc-{2,3}b/model.safetensors`` (the
interaction OC model, whose balls see each other), ``RUNS/oc-mixed-1b/model.safetensors`` (rect and
polygon tables) and ``RUNS/oc-mixed-convex-1b/model.safetensors`` (no non-convex table: the
held-out-shape experiment); a missing model with a shipped checkpoint (:data:`SHIPPED_AS`) falls
back to it. Whatever is still missing is skipped and listed in ``results.json``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from cueball import __version__
from cueball.checkpoint import MODEL_FILE, SHIPPED, SHIPPED_AS
from cueball.dataset import BilliardsData
from cueball.evaluate import (
    PROTOCOL_VERSION,
    TABLE_HORIZONS,
    TEST_SETS,
    ensure_test_set,
    evaluate,
    physics_of,
    result_record,
    table_cell,
)
from cueball.figures import figure4
from cueball.fileio import atomic_write, write_json

__all__ = ["MODELS", "PAPER_TABLE1", "Entry", "find_models", "paper_entries", "run_suite", "tables"]

# The paper's Table 1 (1-ball rect): (angle°, magnitude) at t+1, t+5, t+20.
PAPER_TABLE1 = {
    "cv": {"overall": [(3.0, 0.00), (11.8, 0.01), (45.3, 0.01)],
           "near_collision": [(23.2, 0.00), (56.6, 0.05), (123.0, 0.04)]},
    "fc": {"overall": [(6.2, 0.04), (8.7, 0.05), (16.3, 0.09)],
           "near_collision": [(11.4, 0.06), (21.1, 0.12), (54.8, 0.20)]},
    "oc": {"overall": [(5.1, 0.03), (7.2, 0.04), (14.8, 0.09)],
           "near_collision": [(9.8, 0.04), (17.9, 0.10), (54.8, 0.20)]},
}


MODELS = ("oc-1b", "oc-2b", "oc-3b", "fc-1b", "fc-2b", "fc-3b", "oc-mixed-1b",
          "oc-mixed-convex-1b", "ioc-2b", "ioc-3b")
"""The suite's model names (folders of a runs folder)."""
"""Suite model -> the shipped checkpoint standing in for it when a runs folder lacks it."""


@dataclasses.dataclass(frozen=True)
class Entry:
    """One evaluation of the suite: ``model`` (``cv`` or ``oc-2b`` ...) on test set ``test``."""

    model: str
    test: str

    @property
    def key(self) -> str:
        return f"{self.model}@{self.test}"


def _groups() -> dict[str, list[Entry]]:
    """The suite's evaluations by table: n-on-n, nB-on-mB, other tables."""
    nn = [Entry(m, f"rect-{n}b") for n in (1, 2, 3) for m in ("cv", f"fc-{n}b", f"oc-{n}b")]
    gen = [Entry(f"{m}-{n}b", f"rect-{k}b") for n, k in ((2, 3), (2, 4), (2, 6), (3, 4), (3, 6))
           for m in ("fc", "oc")] + [Entry("cv", "rect-4b"), Entry("cv", "rect-6b")]
    other = [Entry(m, t) for t in ("rect-large-1b", "polygon-1b") for m in ("cv", "fc-1b", "oc-1b")]
    shapes = ([Entry("oc-mixed-1b", t) for t in ("rect-1b", "rect-large-1b", "polygon-1b",
                                                  "polygon-concave-1b")]
              + [Entry(m, "polygon-concave-1b") for m in ("cv", "oc-1b", "oc-mixed-convex-1b")])
    balls = [Entry(m, f"rect-{k}b") for k in (1, 2, 3, 4, 6) for m in ("ioc-2b", "ioc-3b")]
    return {"n-ball models on n-ball worlds (Figure 4, left)": nn,
            "nB-on-mB: generalisation to more balls (Figure 4, right)": gen,
            "Balls that see each other: the interaction OC model (IOC) on 1-6 balls": balls,
            "Bigger (800-1200 px) and polygonal tables": other,
            "Trained on rect and polygon tables (mixed); held-out shapes (mixed-convex: no L, "
            "T, U or notched table in training, tested on them only)": shapes}


def paper_entries() -> list[Entry]:
    """Every evaluation of ``--suite paper``, in order."""
    return [e for group in _groups().values() for e in group]


def find_models(runs: Path | None, shipped: bool = True) -> dict[str, Path]:
    """``{"oc-1b": path, ...}`` of the models present in ``runs`` (and, with ``shipped``, the
    shipped OC checkpoints for those missing)."""
    found: dict[str, Path] = {}
    for name in MODELS:
        shipped_file = SHIPPED / f"{SHIPPED_AS.get(name)}.safetensors"
        if runs is not None and (runs / name / MODEL_FILE).is_file():
            found[name] = runs / name / MODEL_FILE
        elif shipped and name in SHIPPED_AS and shipped_file.is_file():
            found[name] = shipped_file
    return found


def run_suite(out: str | Path, runs: str | Path | None = None, data_root: str | Path | None = None,
              device: str = "cpu", progress: bool = True, shipped: bool = True,
              sequences: int | None = None) -> dict:
    """Run ``--suite paper`` into folder ``out``: ``results.json``, ``table.md``, figures.

    ``shipped``: fall back to the shipped OC checkpoints for models missing from ``runs``.
    ``sequences``: score only the first N sequences of each test set (a quick look, not the
    protocol; recorded in ``results.json``)."""
    from cueball.predictors import get

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    root = Path(data_root) if data_root is not None else out / "data"
    models = find_models(Path(runs) if runs is not None else None, shipped)
    results: dict[str, dict] = {}
    missing: list[str] = []
    t0 = time.perf_counter()
    for e in paper_entries():
        if e.model != "cv" and e.model not in models:
            missing.append(e.key)
            continue
        path = ensure_test_set(root, e.test)
        data = BilliardsData(path)
        spec = "cv" if e.model == "cv" else str(models[e.model])
        pred = get(spec, device=device, physics=physics_of(data))
        t = time.perf_counter()
        n = data.n_sequences if sequences is None else min(sequences, data.n_sequences)
        scores = evaluate(pred, data, range(n), progress=progress)
        rec = result_record(spec, str(path), scores, pred, data, n)
        rec["seconds"] = round(time.perf_counter() - t, 2)
        results[e.key] = rec
    summary = {
        "suite": "paper", "protocol_version": PROTOCOL_VERSION, "cueball_version": __version__,
        "models": {k: str(v) for k, v in models.items()},
        "test_sets": {k: dataclasses.asdict(v) for k, v in TEST_SETS.items()},
        "sequences_cap": sequences, "missing": missing,
        "seconds": round(time.perf_counter() - t0, 1), "results": results,
    }
    write_json(out / "results.json", summary)
    text = "\n".join(tables(results, missing))
    atomic_write(out / "table.md", lambda tmp: tmp.write_text(text + "\n"))
    figure4(results, out)
    return summary


def tables(results: dict[str, dict], missing: list[str]) -> list[str]:
    """``table.md``: Table 1 beside the paper's, n-on-n, nB-on-mB, other tables."""
    lines = ["# cueball evaluation: the paper's suite", "",
             "Cells are `angle error (degrees) / relative magnitude error`; see "
             "docs/evaluation.md for the protocol.", "",
             "## Table 1: 1-ball rect (ours, with the paper's in brackets)", "",
             "| time | CV overall | FC overall | OC overall | CV near coll. | FC near coll. "
             "| OC near coll. |", "|---|---|---|---|---|---|---|"]
    for i, k in enumerate(TABLE_HORIZONS):
        cells = []
        for group in ("overall", "near_collision"):
            for m in ("cv", "fc", "oc"):
                key = f"{'cv' if m == 'cv' else m + '-1b'}@rect-1b"
                a, b = PAPER_TABLE1[m][group][i]
                ours = table_cell(results[key], group, k) if key in results else "-"
                cells.append(f"{ours} ({a:.1f}°/{b:.2f})")
        lines.append(f"| t+{k} | " + " | ".join(cells) + " |")

    def block(title: str, keys: list[str]) -> None:
        keys = [k for k in keys if k in results]
        if not keys:
            return
        lines.extend(["", f"## {title}", "",
                      "| model @ test set | " + " | ".join(
                          f"t+{k} overall" for k in TABLE_HORIZONS) + " | " + " | ".join(
                          f"t+{k} near coll." for k in TABLE_HORIZONS) + " | n (t+1) |",
                      "|---|" + "---|" * (2 * len(TABLE_HORIZONS) + 1)])
        for key in keys:
            r = results[key]
            cells = [table_cell(r, g, k) for g in ("overall", "near_collision")
                     for k in TABLE_HORIZONS]
            lines.append(f"| {key} | " + " | ".join(cells) + f" | {r['overall']['count'][0]} |")

    for title, entries in _groups().items():
        block(title, [e.key for e in entries])
    if missing:
        lines.extend(["", "Not evaluated (model not found): " + ", ".join(missing)])
    return lines
