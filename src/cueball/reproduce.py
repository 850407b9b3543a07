"""``cueball reproduce``: the paper end to end, as resumable stages.

Stages, in order (each writes under the output folder ``DIR``):

- ``data-rect-{1,2,3}b``, ``data-mixed-1b``, ``data-mixed-convex-1b``: the training sets
  (``DIR/data/NAME``, seeds in :data:`TRAIN_SETS`); ``data-test``: the standard test sets of
  :mod:`cueball.evaluate` (``DIR/data/test``).
- ``train-{oc,fc}-{1,2,3}b``: the curriculum (2 balls start from the 1-ball weights, 3 from the
  2-ball ones); ``train-ioc-{2,3}b``: the interaction OC model, 2 balls from the 1-ball OC
  weights, 3 from its 2-ball ones; ``train-oc-mixed-1b`` (rect and polygon tables) and
  ``train-oc-mixed-convex-1b`` (the held-out-shape experiment: no L, T, U or notched table),
  both from the 1-ball rect weights; all into ``DIR/runs`` (the layout ``--suite paper
  --runs`` reads).
- ``evaluate``: ``--suite paper`` into ``DIR/suite`` (Table 1, nB-on-mB, Figure 4).
- ``imagine``: imagination errors at frames 5/20/60 and videos into ``DIR/imagine``.
- ``plan-{reach,intercept,bank,pot}-{oracle,random,cv,fc,oc}``: Table 2 into ``DIR/plan``;
  ``plan-pot-{oracle,random,cv,fc,oc,ioc}``: the pot shot with the 3-ball models; and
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
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from cueball import __version__
from cueball.checkpoint import MODEL_FILE, STATE_FILE, read_checkpoint
from cueball.fileio import atomic_write, write_json
from cueball.htmlpage import write_index
from cueball.plan import PlanConfig
from cueball.progress import progress_bar
from cueball.report import report_text
from cueball.stages import Context, Stage, load_state, minutes, run_stages, select
from cueball.tasks import TASKS, Task

__all__ = ["GROUPS", "IMAGINE_SETS", "IMAGINE_VIDEOS", "METHODS", "PAPER_TABLE2", "PLANNER_VERSION",
           "PLANS", "PRESETS", "RUNS", "RUN_SPECS", "TRAIN_SETS", "PlanSpec", "ReproducePreset",
           "RunSpec", "reproduce", "stages"]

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
    "ioc-2b": RunSpec("ioc", "rect-2b", "oc-1b"), "ioc-3b": RunSpec("ioc", "rect-3b", "ioc-2b"),
}
RUNS = tuple(RUN_SPECS)
METHODS = ("oracle", "random", "cv", "fc", "oc")
"""The planning methods of the paper's Table 2; a task planned with multi-ball models
(:attr:`cueball.tasks.Task.model_balls`) adds the interaction model, ``ioc``."""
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


def _learned_run(task: Task, method: str) -> str | None:
    """The run a learned method plans ``task`` with: its ``model_balls``-ball model -- the
    1-ball one for reach, bank and intercept (chosen on seed 1, not the reported seed 0: on its 60
    intercept trials the shipped 1-ball OC model collided in 93 %, the 3-ball one in 82 %; a ball
    imagined alone is imagined best up to the contact, which is all that decides a collision;
    docs/planning.md), the 3-ball ones for pot (chosen on 50 trials of seed 1: the reproduction's
    IOC-3b potted 22 / 54 / 72 % within 10 / 25 / 50 px, its IOC-2b 24 / 42 / 52 %)."""
    return f"{method}-{task.model_balls}b" if method in ("fc", "oc", "ioc") else None


def _methods(task: Task) -> tuple[str, ...]:
    return METHODS + (("ioc",) if task.model_balls > 1 else ())


PLANS = (*(PlanSpec(task.name, "rect", m, _learned_run(task, m))
           for task in TASKS.values() for m in _methods(task)),
         *(PlanSpec("reach", "polygon", m, "oc-mixed-1b" if m == "oc" else None)
           for m in ("oracle", "random", "cv", "oc")),
         *(PlanSpec("reach", "rect-large", m, "oc-1b" if m == "oc" else None)
           for m in ("oracle", "random", "cv", "oc")))
"""Table 2 (reach, intercept and bank on the paper's rect tables, every method) and reach on the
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
    # A 2-core CPU, sized for 200 minutes (197 measured on 2026-12-25 on one with native bf16;
    # 332 on 2026-12-24 on one without it, which trains in float32, at half the speed of the one
    # that ran it without the IOC stages in 164; docs/generalisation.md): FC's later stages are
    # shorter, as it trains slower.
    "cpu": ReproducePreset("cpu", sequences=10_000,
                           steps={"oc-1b": 4000, "oc-2b": 1500, "oc-3b": 6000, "fc-1b": 5000,
                                  "fc-2b": 800, "fc-3b": 800, "oc-mixed-1b": 6000,
                                  "oc-mixed-convex-1b": 6000, "ioc-2b": 3000,
                                  "ioc-3b": 4000}),
    # A GPU, the paper's network and image size.
    "paper": ReproducePreset("paper", sequences=10_000,
                             steps={"oc-1b": 60_000, "oc-2b": 20_000, "oc-3b": 20_000,
                                    "fc-1b": 60_000, "fc-2b": 20_000, "fc-3b": 20_000,
                                    "oc-mixed-1b": 20_000, "oc-mixed-convex-1b": 20_000,
                                    "ioc-2b": 20_000, "ioc-3b": 20_000}),
}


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
            ctx.carried = float(read_checkpoint(out / STATE_FILE).get("seconds") or 0.0)
            ctx.log(f"   resuming {out} from its last checkpoint "
                    f"({minutes(ctx.carried)} of training before it)")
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
IMAGINE_SETS = {"rect-1b": ("cv", "fc-1b", "oc-1b"),
                "rect-3b": ("cv", "fc-3b", "oc-3b", "ioc-3b"),
                "rect-large-1b": ("cv", "oc-1b"), "polygon-1b": ("cv", "oc-1b", "oc-mixed-1b"),
                "polygon-concave-1b": ("cv", "oc-mixed-1b", "oc-mixed-convex-1b")}
"""Test set -> the predictors whose imagination error is measured on it."""


def _imagine_stage(ctx: Context) -> list[Path]:
    import numpy as np

    from cueball.dataset import BilliardsData
    from cueball.evaluate import ensure_test_set
    from cueball.families import sample_world
    from cueball.imagination import imagination_error, write_imagination
    from cueball.predictors import get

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
                                config={"model": model, "family": family, "balls": balls,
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
    figure = spec.method in ("oracle", "oc", "ioc")  # a trial of each: the truth, the models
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
    text = report_text(ctx, PLANS, PAPER_TABLE2, IMAGINE_VIDEOS)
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


def reproduce(out: str | Path, preset: str = "cpu", only: list[str] | None = None,
              device: str = "cpu", progress: bool = True,
              log: Callable[[str], None] = print) -> dict:
    """Run (or resume) a reproduction into ``out``. Returns ``{"ran": [...], "skipped":
    [...], "stages": records}`` (the records as in ``stages.json``)."""
    from cueball.devices import check_device

    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    check_device(device)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} exists and is not a folder")
    ctx = Context(out, PRESETS[preset], preset, device, progress, log)
    all_stages = stages(ctx.preset, ctx.device)
    chosen = select(all_stages, only, GROUPS, example=" such as train-oc-2b, plan-reach-oc")
    state = load_state(out / "stages.json")
    if state and state.get("preset") != preset:
        raise ValueError(f"{out} holds a reproduction with preset {state.get('preset')!r}; "
                         "choose another --out")
    header = {"preset": preset, "cueball_version": __version__,
              "config": dataclasses.asdict(ctx.preset)}
    return run_stages(ctx, all_stages, chosen, header)
