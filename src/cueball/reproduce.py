"""``cueball reproduce``: the paper end to end, as resumable stages.

Stages, in order (each writes under the output folder ``DIR``):

- ``data-rect-{1,2,3}b``, ``data-mixed-1b``, ``data-mixed-convex-1b``: the training sets
  (``DIR/data/NAME``, seeds in :data:`TRAIN_SETS`); ``data-test``: the standard test sets of
  :mod:`cueball.evaluate` (``DIR/data/test``).
- ``train-{oc,fc}-{1,2,3}b``: the curriculum (2 balls start from the 1-ball weights, 3 from the
  2-ball ones); ``train-oc-mixed-1b`` (rect and polygon tables) and ``train-oc-mixed-convex-1b``
  (the held-out-shape experiment: no L, T, U or notched table), both from the 1-ball rect
  weights; all into ``DIR/runs`` (the layout ``--suite paper --runs`` reads).
- ``evaluate``: ``--suite paper`` into ``DIR/suite`` (Table 1, nB-on-mB, Figure 4).
- ``imagine``: imagination errors at frames 5/20/60 and videos into ``DIR/imagine``.
- ``plan-{reach,hit,bank}-{oracle,random,cv,fc,oc}``: Table 2 into ``DIR/plan``; and
  ``plan-reach-{polygon,rect-large}-{oracle,random,cv,oc}``: reach on the other families.
- ``report``: ``DIR/report.md`` with our tables beside the paper's, and ``DIR/index.html`` (the
  same as a web page, videos inline).

A stage is skipped when ``DIR/stages.json`` says it finished with the same key -- a checksum of
its configuration and of the files its inputs wrote -- and its own files still match their
recorded checksums. So a re-run after an interruption picks up where it stopped (an interrupted
training run resumes from its last checkpoint), and changing a preset reruns exactly what depends
on the change.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from cueball import __version__
from cueball.checkpoint import MODEL_FILE, STATE_FILE
from cueball.fileio import atomic_write, write_json
from cueball.htmlpage import write_index
from cueball.plan import PlanConfig
from cueball.progress import progress_bar

TRAIN_SETS = {"rect-1b": ("rect", 1, 0), "rect-2b": ("rect", 2, 1), "rect-3b": ("rect", 3, 2),
              "mixed-1b": ("mixed", 1, 4), "mixed-convex-1b": ("mixed-convex", 1, 5)}
"""Training set name -> (world family, balls, generator seed); test sets use seeds >= 10 000."""


@dataclass(frozen=True)
class RunSpec:
    """One training run of a reproduction: model kind, training set, the run it starts from."""

    kind: str
    data: str
    init: str | None = None


RUN_SPECS = {
    "oc-1b": RunSpec("oc", "rect-1b"), "oc-2b": RunSpec("oc", "rect-2b", "oc-1b"),
    "oc-3b": RunSpec("oc", "rect-3b", "oc-2b"),
    "fc-1b": RunSpec("fc", "rect-1b"), "fc-2b": RunSpec("fc", "rect-2b", "fc-1b"),
    "fc-3b": RunSpec("fc", "rect-3b", "fc-2b"),
    "oc-mixed-1b": RunSpec("oc", "mixed-1b", "oc-1b"),
    "oc-mixed-convex-1b": RunSpec("oc", "mixed-convex-1b", "oc-1b"),
}
RUNS = tuple(RUN_SPECS)
METHODS = ("oracle", "random", "cv", "fc", "oc")
PAPER_TABLE2 = {"oracle": (95, 100, 100), "random": (3, 14, 23), "fc": (15, 39, 60),
                "oc": (30, 56, 85)}
"""The paper's Table 2 (reach), % of trials within 10 / 25 / 50 px."""


@dataclass(frozen=True)
class PlanSpec:
    """One planning stage: a task on a family's trials with a method (and the run it plans
    with, for fc and oc)."""

    task: str
    family: str
    method: str
    run: str | None = None

    @property
    def name(self) -> str:
        """``plan-{task}-{method}`` on rect (the paper's table), else with the family."""
        fam = "" if self.family == "rect" else f"{self.family}-"
        return f"plan-{self.task}-{fam}{self.method}"

    @property
    def file(self) -> str:
        return self.name.removeprefix("plan-") + ".json"


def _learned_run(task: str, method: str) -> str | None:
    """The run a learned method plans ``task`` with: the 1-ball model, hit included. Chosen on
    seed 1, not the reported seed 0: on its 60 hit trials the shipped 1-ball OC model collided
    in 93 %, the 3-ball one in 82 % (a ball imagined alone is imagined best up to the contact,
    which is all that decides a hit; docs/planning.md)."""
    return f"{method}-1b" if method in ("fc", "oc") else None


PLANS = (*(PlanSpec(task, "rect", m, _learned_run(task, m))
           for task in ("reach", "hit", "bank") for m in METHODS),
         *(PlanSpec("reach", "polygon", m, "oc-mixed-1b" if m == "oc" else None)
           for m in ("oracle", "random", "cv", "oc")),
         *(PlanSpec("reach", "rect-large", m, "oc-1b" if m == "oc" else None)
           for m in ("oracle", "random", "cv", "oc")))
"""Table 2 (reach, hit and bank on the paper's rect tables, every method) and reach on the
other families with the model that generalises to them (polygon: the mixed-family model;
rect-large: the 1-ball model, trained on small tables only)."""
PLANNER_VERSION = 2
"""Bumped when planning's results or timings change for the same inputs (plan stages re-run).
2: lockstep planning, every trial's population of a generation in one batch."""
GROUPS = ("data", "train", "evaluate", "imagine", "plan", "report")


@dataclass(frozen=True)
class ReproducePreset:
    """What one reproduction costs: data size, training steps, planning trials."""

    train_preset: str
    sequences: int
    """Training sequences per ball count (paper: 10 000)."""
    steps: dict = field(default_factory=dict)
    """Training steps per run (``oc-1b`` ...)."""
    trials: int = 100
    population: int = PlanConfig.population
    generations: int = PlanConfig.generations
    suite_sequences: int | None = None
    """Score only the first N sequences of each test set (None: the whole protocol)."""
    imagine_sequences: int = 200
    imagine_frames: int = 60
    video_frames: int = 60
    workers: int | None = None
    """Processes for data generation (None: the core count)."""


PRESETS = {
    # Seconds, for tests: tiny data and models, two planning trials.
    "debug": ReproducePreset("debug", sequences=24, steps=dict.fromkeys(RUNS, 4), trials=2,
                             population=4, generations=2, suite_sequences=3,
                             imagine_sequences=3, imagine_frames=8, video_frames=8,
                             workers=1),
    # A 2-core CPU, sized for 150 minutes (164 measured on one without native bf16, which trains
    # OC in float32; docs/generalisation.md): FC's later stages are shorter, as it trains slower.
    "cpu": ReproducePreset("cpu", sequences=10_000,
                           steps={"oc-1b": 4000, "oc-2b": 1500, "oc-3b": 6000, "fc-1b": 5000,
                                  "fc-2b": 800, "fc-3b": 800, "oc-mixed-1b": 6000,
                                  "oc-mixed-convex-1b": 6000}),
    # A GPU, the paper's network and image size.
    "paper": ReproducePreset("paper", sequences=10_000,
                             steps={"oc-1b": 60_000, "oc-2b": 20_000, "oc-3b": 20_000,
                                    "fc-1b": 60_000, "fc-2b": 20_000, "fc-3b": 20_000,
                                    "oc-mixed-1b": 20_000, "oc-mixed-convex-1b": 20_000}),
}


@dataclass
class Context:
    """What every stage sees."""

    out: Path
    preset: ReproducePreset
    preset_name: str
    device: str = "cpu"
    progress: bool = True
    log: Callable[[str], None] = print
    key: str = ""
    """The key of the stage being run (training folders record it, to resume only their own)."""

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


# -- stages -------------------------------------------------------------------------------------
def _generate_config(preset: ReproducePreset, name: str):
    from cueball.generate import GenerateConfig

    family, balls, seed = TRAIN_SETS[name]
    return GenerateConfig(family=family, balls=balls, sequences=preset.sequences, seed=seed)


def _data_stage(ctx: Context, name: str) -> list[Path]:

    from cueball.generate import generate

    cfg = _generate_config(ctx.preset, name)
    out = ctx.out / "data" / name
    if out.exists():
        shutil.rmtree(out)  # stale or partial: regenerate
    with progress_bar(cfg.sequences, f"generate {name}", "seq", enabled=ctx.progress) as bar:
        return [generate(cfg, out, workers=ctx.preset.workers, progress=bar)]


def _test_data_stage(ctx: Context) -> list[Path]:
    from cueball.evaluate import TEST_SETS, ensure_test_set

    root = ctx.out / "data" / "test"
    paths = []
    for name in TEST_SETS:
        try:
            folder = ensure_test_set(root, name, workers=ctx.preset.workers)
        except ValueError:  # another version of the set (the protocol changed): regenerate
            ctx.log(f"   {root / name} is not the current test set {name}; regenerating it")
            shutil.rmtree(root / name)
            folder = ensure_test_set(root, name, workers=ctx.preset.workers)
        paths.extend(sorted(folder.glob("shard-*.h5")))
    return paths


def _run_config(preset: ReproducePreset, name: str, out: Path | None = None,
                device: str = "cpu"):
    """The training run ``name`` (``oc-2b`` ...) of a reproduction in ``out`` (``None``: with
    placeholder paths, for the stage key)."""
    from cueball.train import resolve

    spec = RUN_SPECS[name]
    data = (out / "data" / spec.data).resolve() if out else "DATA"
    init = None
    if spec.init is not None:
        init = str((out / "runs" / spec.init / MODEL_FILE).resolve()) if out else "INIT"
    return resolve(spec.kind, preset.train_preset, data, steps=preset.steps[name],
                   device=device, init=init)


def _train_stage(ctx: Context, name: str) -> list[Path]:
    from cueball.train import train

    run = _run_config(ctx.preset, name, ctx.out, ctx.device)
    out = ctx.run_dir(name)
    resume = False
    if (out / STATE_FILE).exists():
        try:
            key = (out / "stage-key").read_text().strip()
            config = json.loads((out / "config.json").read_text())
        except (OSError, ValueError):
            key, config = None, None
        if key != ctx.key:
            why = "from other inputs or settings"
        elif config != json.loads(json.dumps(run.to_dict())):
            why = "with another device or folder"
        else:
            why = None
        if why is None:
            resume = True
            ctx.log(f"   resuming {out} from its last checkpoint")
        else:
            ctx.log(f"   {out} holds a run made {why}; starting it afresh")
            shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "stage-key", lambda tmp: tmp.write_text(ctx.key + "\n"))
    return [train(run, out, resume=resume, progress=ctx.progress)]


def _evaluate_stage(ctx: Context) -> list[Path]:
    from cueball.suite import run_suite

    out = ctx.out / "suite"
    run_suite(out, ctx.out / "runs", ctx.out / "data" / "test", device=ctx.device,
              progress=ctx.progress, shipped=False, sequences=ctx.preset.suite_sequences)
    return [out / "results.json", out / "table.md", out / "figure4_left.png",
            out / "figure4_right.png"]


IMAGINE_VIDEOS = (("oc-2b", "rect", 2), ("fc-2b", "rect", 2), ("oc-1b", "rect-large", 1),
                  ("oc-mixed-1b", "polygon", 1), ("oc-mixed-convex-1b", "polygon-concave", 1))
"""(model, world family, balls) of the imagination videos (seed 3); rect-large is figure 7."""
IMAGINE_SETS = {"rect-1b": ("cv", "fc-1b", "oc-1b"), "rect-3b": ("cv", "fc-3b", "oc-3b"),
                "rect-large-1b": ("cv", "oc-1b"), "polygon-1b": ("cv", "oc-1b", "oc-mixed-1b"),
                "polygon-concave-1b": ("cv", "oc-mixed-1b", "oc-mixed-convex-1b")}
"""Test set -> the predictors whose imagination error is measured on it."""


def _imagine_stage(ctx: Context) -> list[Path]:
    import numpy as np

    from cueball.dataset import BilliardsData
    from cueball.evaluate import ensure_test_set
    from cueball.imagine import imagination_error, write_imagination
    from cueball.predictors import get
    from cueball.world import sample_world

    out = ctx.out / "imagine"
    frames = ctx.preset.imagine_frames
    errors: dict[str, dict] = {}
    for test, models in IMAGINE_SETS.items():
        data = BilliardsData(ensure_test_set(ctx.out / "data" / "test", test))
        seqs = range(min(ctx.preset.imagine_sequences, data.n_sequences))
        for model in models:
            spec = "cv" if model == "cv" else str(ctx.run_dir(model) / MODEL_FILE)
            pred = get(spec, horizon=1, device=ctx.device)
            errors[f"{model}@{test}"] = imagination_error(pred, data, frames, seqs)
    paths = [write_json(out / "errors.json", {
        "cueball_version": __version__, "command": "reproduce imagine",
        "config": {"frames": frames, "sequences": ctx.preset.imagine_sequences,
                   "models": {m: str(ctx.run_dir(m) / MODEL_FILE) for m in RUNS},
                   "test_sets": {t: str(ctx.out / "data" / "test" / t)
                                 for t in IMAGINE_SETS}},
        "frames": frames, "errors": errors})]
    for model, family, balls in IMAGINE_VIDEOS:
        pred = get(str(ctx.run_dir(model) / MODEL_FILE), horizon=1, device=ctx.device)
        world = sample_world(family, balls, np.random.default_rng(3))
        rec = write_imagination(pred, world, ctx.preset.video_frames, out / f"{model}-{family}",
                                title=f"{model}: imagined (x) vs true (o), {family}, seed 3",
                                config={"model": model, "worlds": family, "balls": balls,
                                        "seed": 3}, progress=ctx.progress, preview=True)
        paths.extend(rec["paths"])
    return paths


def _plan_config(preset: ReproducePreset, task: str, family: str = "rect"):
    from cueball.plan import PlanConfig

    return PlanConfig(task=task, family=family, population=preset.population,
                      generations=preset.generations)


def _plan_stage(ctx: Context, spec: PlanSpec) -> list[Path]:
    from cueball.figures import plan_figure
    from cueball.plan import plan_document, run_plan, summary_line
    from cueball.predictors import get

    p = ctx.preset
    cfg = _plan_config(p, spec.task, spec.family)
    model = spec.run or spec.method
    path = str(ctx.run_dir(spec.run) / MODEL_FILE) if spec.run else spec.method
    pred = None if spec.method == "random" else get(path, horizon=1, device=ctx.device)
    figure = spec.method in ("oracle", "oc")
    res = run_plan(spec.method, cfg, p.trials, 0, pred, progress=ctx.progress,
                   keep_first=figure)
    out = ctx.out / "plan" / spec.file
    paths = [write_json(out, plan_document(model, spec.method, cfg, 0, res))]
    if figure:
        title = f"{spec.task} on {spec.family}, {spec.method}, trial 0"
        plan_figure(cfg, res["first"], out.with_suffix(".png"), title=title)
        paths.append(out.with_suffix(".png"))
    ctx.log("   " + summary_line(cfg, spec.method, res["summary"]))
    return paths


def _report_stage(ctx: Context) -> list[Path]:
    path = ctx.out / "report.md"
    text = report_text(ctx)
    written = atomic_write(path, lambda tmp: tmp.write_text(text))
    return [written, write_index(written, f"cueball reproduce: {ctx.preset_name} preset")]


def stages(preset: ReproducePreset, device: str = "cpu") -> list[Stage]:
    """Every stage of a reproduction on ``device``, in order, with what it needs."""
    from cueball.predictors import INFERENCE_VERSION

    out: list[Stage] = []
    for name in TRAIN_SETS:
        out.append(Stage(f"data-{name}", "data", (), _generate_config(preset, name).to_dict(),
                         lambda ctx, name=name: _data_stage(ctx, name)))
    out.append(Stage("data-test", "data", (), {"protocol": _protocol()}, _test_data_stage))
    for name, spec in RUN_SPECS.items():
        needs = (f"data-{spec.data}",) + ((f"train-{spec.init}",) if spec.init else ())
        run = _run_config(preset, name, device=device).to_dict()
        # Where it trains does not change what it learns, except the precision, which the
        # device decides (train.bf16, native bf16 only) and which stays in the key.
        run.pop("device")
        out.append(Stage(f"train-{name}", "train", needs, run,
                         lambda ctx, name=name: _train_stage(ctx, name)))
    trained = tuple(f"train-{r}" for r in RUNS)
    out.append(Stage("evaluate", "evaluate", ("data-test", *trained),
                     {"sequences": preset.suite_sequences, "protocol": _protocol(),
                      "version": __version__, "inference": INFERENCE_VERSION}, _evaluate_stage))
    out.append(Stage("imagine", "imagine", ("data-test", *trained),
                     {"sequences": preset.imagine_sequences, "frames": preset.imagine_frames,
                      "video_frames": preset.video_frames, "version": __version__,
                      "inference": INFERENCE_VERSION,
                      "videos": [list(v) for v in IMAGINE_VIDEOS],
                      "sets": {k: list(v) for k, v in IMAGINE_SETS.items()}}, _imagine_stage))
    for spec in PLANS:
        needs = (f"train-{spec.run}",) if spec.run else ()
        cfg = _plan_config(preset, spec.task, spec.family).for_learned(bool(needs))
        out.append(Stage(spec.name, "plan", needs,
                         {"trials": preset.trials, "version": __version__,
                          "planner": PLANNER_VERSION,
                          **({"inference": INFERENCE_VERSION} if needs else {}), **cfg.to_dict()},
                         lambda ctx, spec=spec: _plan_stage(ctx, spec)))
    upstream = tuple(s.name for s in out if s.group in ("evaluate", "imagine", "plan"))
    out.append(Stage("report", "report", upstream, {"format": 2, "version": __version__},
                     _report_stage))
    return out


def _protocol() -> dict:
    from cueball.evaluate import PROTOCOL_VERSION, TEST_SETS

    return {"version": PROTOCOL_VERSION,
            "sets": {k: dataclasses.asdict(v) for k, v in TEST_SETS.items()}}


# -- bookkeeping --------------------------------------------------------------------------------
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


def _key(stage: Stage, records: dict) -> str:
    inputs = {n: records[n]["outputs"] for n in stage.needs}
    blob = json.dumps({"stage": stage.name, "config": stage.config, "inputs": inputs},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def _fresh(stage: Stage, records: dict, out: Path, by_name: dict[str, Stage]) -> bool:
    """Finished with the current key, its files intact, and every stage it needs fresh too."""
    rec = records.get(stage.name)
    if rec is None or any(n not in records for n in stage.needs):
        return False
    if rec["key"] != _key(stage, records):
        return False
    if not all((out / p).is_file() and sha256(out / p) == h for p, h in rec["outputs"].items()):
        return False
    return all(_fresh(by_name[n], records, out, by_name) for n in stage.needs)


def select(all_stages: list[Stage], names: list[str] | None) -> list[Stage]:
    """The stages named (stage or group names), in order; all of them for ``None``."""
    if names is None:
        return all_stages
    if not names:
        raise ValueError("no stage named; stages are groups "
                         f"({', '.join(GROUPS)}) or names such as train-oc-2b, plan-reach-oc")
    known = {s.name for s in all_stages} | set(GROUPS)
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown stage {', '.join(bad)}; stages are groups "
                         f"({', '.join(GROUPS)}) or names such as train-oc-2b, plan-reach-oc")
    return [s for s in all_stages if s.name in names or s.group in names]


def _load_state(path: Path) -> dict:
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


def reproduce(out: str | Path, preset: str = "cpu", only: list[str] | None = None,
              device: str = "cpu", progress: bool = True, log=print) -> dict:
    """Run (or resume) a reproduction into ``out``. Returns ``{"ran": [...], "skipped":
    [...], "stages": records}`` (the records as in ``stages.json``)."""
    from cueball.checkpoint import check_device

    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    check_device(device)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} exists and is not a folder")
    ctx = Context(out, PRESETS[preset], preset, device, progress, log)
    all_stages = stages(ctx.preset, ctx.device)
    by_name = {s.name: s for s in all_stages}
    chosen = select(all_stages, only)
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / "stages.json"
    state = _load_state(state_path)
    if state and state.get("preset") != preset:
        raise ValueError(f"{out} holds a reproduction with preset {state.get('preset')!r}; "
                         "choose another --out")
    records: dict = state.get("stages", {})
    attempts: dict = state.get("attempts", {})

    def save() -> None:
        write_json(state_path, {"preset": preset, "cueball_version": __version__,
                                "config": dataclasses.asdict(ctx.preset), "stages": records,
                                "attempts": attempts})

    ran, skipped = [], []
    for i, stage in enumerate(chosen, 1):
        head = f"[{i}/{len(chosen)}] {stage.name}"
        if _fresh(stage, records, out, by_name):
            log(f"{head}: up to date ({records[stage.name]['seconds']:.0f} s when run), skipped")
            skipped.append(stage.name)
            continue
        stale = [n for n in stage.needs if not _fresh(by_name[n], records, out, by_name)]
        if stale:
            raise ValueError(f"stage {stage.name} needs {', '.join(stale)}, not (freshly) run; "
                             "run those stages first (or run without --stages)")
        log(f"{head} ...")
        ctx.key = _key(stage, records)
        attempts[stage.name] = attempts.get(stage.name, 0) + 1
        records.pop(stage.name, None)  # not finished until it finishes
        save()
        t0 = time.perf_counter()
        paths = stage.run(ctx)
        seconds = time.perf_counter() - t0
        records[stage.name] = {
            "key": ctx.key, "seconds": round(seconds, 1),
            "finished": time.strftime("%Y-%m-%d %H:%M:%S"), "attempts": attempts[stage.name],
            "outputs": {str(Path(p).relative_to(out)): sha256(Path(p)) for p in paths}}
        attempts[stage.name] = 0
        save()
        ran.append(stage.name)
        log(f"{head}: done in {_minutes(seconds)}")
    return {"ran": ran, "skipped": skipped, "stages": records}


def _minutes(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    return f"{m} min {s:02d} s" if m else f"{s} s"


# -- the report ---------------------------------------------------------------------------------
def _torch_version() -> str:
    import torch

    return torch.__version__


def _gpu() -> str:
    import torch

    return f", GPU {torch.cuda.get_device_name()}" if torch.cuda.is_available() else ", no GPU"


def _read(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def report_text(ctx: Context) -> str:
    """``report.md``: stage times, Table 1 and the suite beside the paper, Figure 4, Table 2
    beside the paper, imagination errors, links to videos and figures."""
    out = ctx.out
    state = _read(out / "stages.json") or {"stages": {}}
    recs = state["stages"]
    total = sum(r["seconds"] for r in recs.values())
    lines = [f"# cueball reproduction ({ctx.preset_name} preset)", "",
             f"cueball {__version__}; command `cueball reproduce --preset {ctx.preset_name} "
             f"--out {out.name}`, torch {_torch_version()}, {os.cpu_count()} CPU cores"
             f"{_gpu()}. The paper's numbers are in brackets or beside ours.", "",
             f"Total time of the stages: **{_minutes(total)}** (the sum of the stage times "
             "below; a stage that was interrupted and run again counts its last attempt only, "
             "marked with its number of attempts).", "",
             "| stage | seconds | finished | attempts |", "|---|---|---|---|"]
    lines += [f"| {k} | {v['seconds']:.0f} | {v['finished']} | {v.get('attempts', 1)} |"
              for k, v in recs.items()]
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
              "figures in brackets. Every task plans with the 1-ball models (hit too); "
              "reach on polygon tables the mixed-family OC model, on rect-large the 1-ball one "
              "(trained on small tables only). The time weight is the planner's cost per frame "
              "of delay (px); seconds per shot are each lockstep batch's time over its trials "
              "(docs/planning.md).", "",
              "| task | tables | method | trials | within 10 / 25 / 50 px | collided / met a "
              "wall | mean closest (px) | s/shot | time weight |",
              "|---|---|---|---|---|---|---|---|---|"]
    for spec in PLANS:
        doc = _read(out / "plan" / spec.file)
        if doc is None:
            continue
        s = doc["summary"]
        hits = " / ".join(f"{100 * s[f'hit_{p}']:.0f}" for p in (10, 25, 50))
        if (spec.task, spec.family) == ("reach", "rect") and spec.method in PAPER_TABLE2:
            hits += " (" + " / ".join(str(v) for v in PAPER_TABLE2[spec.method]) + ")"
        share = s.get("collided", s.get("wall_contact"))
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
                  for m, f, b in IMAGINE_VIDEOS]
    return "\n".join(lines) + "\n"
