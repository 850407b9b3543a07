"""A generic engine of resumable stages (what ``cueball reproduce`` runs its catalogue with).

A :class:`Stage` has a name, a group, the stages it needs, a configuration (JSON) and a function
that writes files under the output folder and returns them. :func:`run_stages` skips a stage
when the state file (``stages.json``) says it finished with the same key -- a checksum of its
configuration and of the files its inputs wrote (:func:`stage_key`) -- and its own files still
match their recorded checksums (:func:`is_fresh`). So a re-run after an interruption picks up
where it stopped, and a changed configuration reruns exactly what depends on it.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cueball.fileio import locked_folder, write_json

__all__ = ["Context", "Stage", "is_fresh", "load_state", "minutes", "run_stages", "select",
           "sha256", "stage_key"]


@dataclass
class Context:
    """What every stage sees: the output folder, the settings its catalogue sizes stages by
    (``preset``, and its name), the device, progress bars and the log."""

    out: Path
    preset: Any
    preset_name: str
    device: str = "cpu"
    progress: bool = True
    log: Callable[[str], None] = print
    key: str = ""
    """The key of the stage being run (training folders record it, to resume only their own)."""
    carried: float = 0.0
    """Seconds the stage being run had spent in earlier attempts that it resumes from (a
    training run's checkpoint sets it): its record counts them."""

    def run_dir(self, name: str) -> Path:
        return self.out / "runs" / name


@dataclass(frozen=True)
class Stage:
    """One resumable step: ``run(ctx)`` writes files under ``ctx.out`` and returns them."""

    name: str
    group: str
    needs: tuple[str, ...]
    config: dict
    run: Callable[[Context], list[Path]]


_SHA_CACHE: dict[tuple, str] = {}


def sha256(path: Path) -> str:
    """Hex digest of a file (cached by path, size and modification time)."""
    st = Path(path).stat()
    key = (str(Path(path).resolve()), st.st_size, st.st_mtime_ns)
    if key not in _SHA_CACHE:
        _SHA_CACHE[key] = _digest(path)
    return _SHA_CACHE[key]


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def stage_key(stage: Stage, records: dict) -> str:
    """The stage's key: a checksum of its name, configuration and its inputs' files."""
    inputs = {n: records[n]["outputs"] for n in stage.needs}
    blob = json.dumps({"stage": stage.name, "config": stage.config, "inputs": inputs},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def is_fresh(stage: Stage, records: dict, out: Path, by_name: dict[str, Stage]) -> bool:
    """Finished with the current key, its files intact, and every stage it needs fresh too."""
    rec = records.get(stage.name)
    if rec is None or any(n not in records for n in stage.needs):
        return False
    if rec["key"] != stage_key(stage, records):
        return False
    if not all((out / p).is_file() and sha256(out / p) == h for p, h in rec["outputs"].items()):
        return False
    return all(is_fresh(by_name[n], records, out, by_name) for n in stage.needs)


def select(all_stages: list[Stage], names: list[str] | None, groups: Sequence[str],
           example: str = "") -> list[Stage]:
    """The stages named (stage or group names), in order; all of them for ``None``."""
    if names is None:
        return all_stages
    hint = f"stages are groups ({', '.join(groups)}) or stage names{example}"
    if not names:
        raise ValueError(f"no stage named; {hint}")
    known = {s.name for s in all_stages} | set(groups)
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown stage {', '.join(bad)}; {hint}")
    return [s for s in all_stages if s.name in names or s.group in names]


def load_state(path: Path) -> dict:
    """The state file's contents (``{}`` if there is none); a ``ValueError`` if damaged."""
    if not path.exists():
        return {}
    try:
        state = json.loads(path.read_text())
        for name, rec in state.get("stages", {}).items():
            if not {"key", "seconds", "finished", "outputs"} <= set(rec):
                raise ValueError(f"stage {name}'s record lacks fields")
    except (OSError, ValueError, AttributeError) as exc:
        raise ValueError(f"{path} is damaged ({exc}); remove it to redo every stage (finished "
                         "training runs still resume from their checkpoints)") from None
    return state


def minutes(seconds: float) -> str:
    """``"2 min 05 s"`` (or ``"5 s"``)."""
    m, s = divmod(round(seconds), 60)
    return f"{m} min {s:02d} s" if m else f"{s} s"


def run_stages(ctx: Context, all_stages: list[Stage], chosen: list[Stage],
               header: dict) -> dict:
    """Run the ``chosen`` stages of ``all_stages`` in order into ``ctx.out``, skipping fresh
    ones; ``stages.json`` holds ``header`` and every stage's record (key, seconds, finish time,
    attempts, outputs and their checksums), saved before and after each stage. Returns
    ``{"ran": [...], "skipped": [...], "stages": records}``."""
    with locked_folder(ctx.out, "reproduce"):
        return _run(ctx, all_stages, chosen, header)


def _run(ctx: Context, all_stages: list[Stage], chosen: list[Stage], header: dict) -> dict:
    """:func:`run_stages`, inside the output folder's lock."""
    out, log = ctx.out, ctx.log
    by_name = {s.name: s for s in all_stages}
    state_path = out / "stages.json"
    state = load_state(state_path)
    records: dict = state.get("stages", {})
    attempts: dict = state.get("attempts", {})

    def save() -> None:
        write_json(state_path, {**header, "stages": records, "attempts": attempts})

    ran, skipped = [], []
    for i, stage in enumerate(chosen, 1):
        head = f"[{i}/{len(chosen)}] {stage.name}"
        if is_fresh(stage, records, out, by_name):
            log(f"{head}: up to date ({records[stage.name]['seconds']:.0f} s when run), skipped")
            skipped.append(stage.name)
            continue
        stale = [n for n in stage.needs if not is_fresh(by_name[n], records, out, by_name)]
        if stale:
            raise ValueError(f"stage {stage.name} needs {', '.join(stale)}, not (freshly) run; "
                             "run those stages first (or run without --stages)")
        log(f"{head} ...")
        ctx.key = stage_key(stage, records)
        attempts[stage.name] = attempts.get(stage.name, 0) + 1
        records.pop(stage.name, None)  # not finished until it finishes
        save()
        t0, ctx.carried = time.perf_counter(), 0.0
        paths = stage.run(ctx)
        seconds = time.perf_counter() - t0 + ctx.carried
        records[stage.name] = {
            "key": ctx.key, "seconds": round(seconds, 1), "carried": round(ctx.carried, 1),
            "finished": time.strftime("%Y-%m-%d %H:%M:%S"), "attempts": attempts[stage.name],
            "outputs": {str(Path(p).relative_to(out)): sha256(Path(p)) for p in paths}}
        attempts[stage.name] = 0
        save()
        ran.append(stage.name)
        log(f"{head}: done in {minutes(seconds)}")
    return {"ran": ran, "skipped": skipped, "stages": records}
