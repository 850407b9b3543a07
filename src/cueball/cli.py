"""The ``cueball`` command line (also ``python -m cueball``): the arguments of every command and,
in :func:`main`, the one place its errors become one line. What each command does is
:mod:`cueball.commands`."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from cueball import __version__
from cueball.commands import (
    cmd_demo,
    cmd_evaluate,
    cmd_generate,
    cmd_imagine,
    cmd_plan,
    cmd_reproduce,
    cmd_serve,
    cmd_simulate,
    cmd_train,
)
from cueball.logs import LOGGER, configure

__all__ = ["build_parser", "DefaultsFormatter", "main", "PLAN_DEFAULTS", "RENAMED_TASKS",
           "REPRODUCE_GROUPS", "REPRODUCE_PRESETS", "TRAIN_PRESETS"]

# What the parser shows, spelled here so that building it imports neither torch nor a web
# framework (`cueball --version` and `cueball CMD --help` stay fast); tests/test_cli.py checks
# each against the module it mirrors.
TRAIN_PRESETS = ("debug", "cpu", "paper")  # train.PRESETS
REPRODUCE_PRESETS = ("debug", "cpu", "paper")  # reproduce.PRESETS
REPRODUCE_GROUPS = ("data", "train", "evaluate", "imagine", "plan", "report")  # reproduce.GROUPS
PLAN_DEFAULTS = {"population": 16, "generations": 10, "start": "broad", "patience": 0,
                 "chunk": 1}
"""plan.PlanConfig's defaults of the budget flags."""


def _int_at_least(lo: int):
    """An argparse type: an integer >= ``lo``, with a clear message otherwise."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < lo:
            want = "a positive integer" if lo == 1 else f"an integer >= {lo}"
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return value

    return parse


_positive_int, _nonneg_int = _int_at_least(1), _int_at_least(0)


class _Renamed(argparse.Action):
    """An option's old name, still taken (hidden from ``--help``): it stores into the new
    option's ``dest`` and says the new name once on stderr."""

    def __init__(self, option_strings, dest, new: str, **kwargs) -> None:
        self.new = new
        super().__init__(option_strings, dest, help=argparse.SUPPRESS,
                         default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        LOGGER.warning(f"cueball: {option_string} is now called {self.new}")
        setattr(namespace, self.dest, values)


RENAMED_TASKS = {"hit": "intercept"}
"""Task names of cueball 0.1.0, still taken on the command line."""


def _task_name(text: str) -> str:
    """A ``--task`` value, an old name (:data:`RENAMED_TASKS`) taken with a note."""
    if text in RENAMED_TASKS:
        LOGGER.warning(f"cueball: task {text!r} is now called {RENAMED_TASKS[text]!r}")
        return RENAMED_TASKS[text]
    return text


def _renamed(p, old: str, new: str, **kwargs) -> None:
    """Take ``old`` as a hidden alias of the option ``new`` (added before it)."""
    p.add_argument(old, action=_Renamed, new=new, dest=new.lstrip("-").replace("-", "_"),
                   **kwargs)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {value}")
    return value


def _add_world_options(p, balls: int, seed_help: str = "random seed (default 0)") -> None:
    """``--family``, ``--balls`` and ``--seed``: which worlds to sample."""
    from cueball.families import FAMILIES

    p.add_argument("--family", choices=FAMILIES, default="rect", help="world family (default rect)")
    _renamed(p, "--worlds", "--family", choices=FAMILIES)
    p.add_argument("--balls", type=_positive_int, default=balls,
                   help=f"balls per world (default {balls})")
    p.add_argument("--seed", type=_nonneg_int, default=0, help=seed_help)


def _add_simulate(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate one world and render it to a video",
        description="Sample a world (or load one with --world), simulate it exactly and write a "
        "video with fading trajectory trails, plus a JSON sidecar with the world, forces, events "
        "and configuration.",
    )
    _add_world_options(p, balls=3)
    p.add_argument("--frames", type=_positive_int, default=200, help="frames to simulate")
    p.add_argument("--world", type=Path, metavar="FILE.json",
                   help="simulate this world (World.to_dict JSON, forces included) instead")
    p.add_argument("--out", type=Path, default=Path("sim.mp4"), help="output .mp4 or .gif")
    p.add_argument("--fps", type=_positive_float, default=30.0, help="frames per second")
    p.add_argument("--scale", type=_positive_float, default=1.0,
                   help="output pixels per world pixel (default 1)")
    p.add_argument("--trail", type=_nonneg_int, default=40, help="trail length in frames")
    p.add_argument("--grey", action="store_true", help="render in greyscale")
    _add_physics_options(p)
    p.set_defaults(func=cmd_simulate)


def _shard(text: str) -> tuple[int, int]:
    try:
        i, k = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected i/k (shard i of k), got {text!r}") from None
    if k < 1 or not 0 <= i < k:
        raise argparse.ArgumentTypeError(f"need 0 <= i < k in i/k, got {text!r}")
    return i, k


def _add_physics_options(p) -> None:
    p.add_argument("--friction", type=float, default=0.0, help="velocity lost per frame, [0, 1)")
    p.add_argument("--restitution", type=float, default=1.0, help="(0, 1], balls and walls")


def _add_generate(sub) -> None:
    p = sub.add_parser(
        "generate",
        help="generate a dataset of simulated sequences (HDF5 shards)",
        description="Sample worlds of a family, push every ball once at frame 0, simulate each "
        "sequence exactly and write the states to DIR/shard-i-of-k.h5 (format: "
        "docs/data-format.md). The output depends on --seed and the sequence index only.",
    )
    _add_world_options(p, balls=1)
    p.add_argument("--sequences", type=_positive_int, default=10_000, help="sequences in all")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--shard", type=_shard, default=(0, 1), metavar="I/K",
                   help="write only shard I of K (for job arrays); default 0/1")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="processes (default: the core count)")
    p.add_argument("--min-frames", type=_int_at_least(2), default=20,
                   help="shortest sequence, frames")
    p.add_argument("--max-frames", type=_int_at_least(2), default=200,
                   help="longest sequence, frames")
    p.add_argument("--overwrite", action="store_true", help="replace an existing shard")
    _add_physics_options(p)
    p.set_defaults(func=cmd_generate)


def _add_train(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train a model: object-centric (oc), frame-centric (fc) or interacting (ioc)",
        description="Train a model on a dataset folder (from `cueball generate`) with a named "
        "preset. The run folder gets config.json, metrics.jsonl, ckpt.pt (latest, for --resume), "
        "model.safetensors (final; weights and config, safe to share) and TensorBoard scalars "
        "in tb/.",
    )
    kinds = ("oc", "fc", "ioc")  # models.KINDS, torch-free here (tests/test_cli.py checks)
    p.add_argument("--kind", choices=kinds, help="the model kind (not with --config)")
    _renamed(p, "--model", "--kind", choices=kinds)
    p.add_argument("--data", type=Path, nargs="+", metavar="DATA",
                   help="dataset folder or shard file; several join into one training set, "
                        "e.g. 1-, 2- and 3-ball worlds (with --config: default its data)")
    p.add_argument("--preset", choices=TRAIN_PRESETS, default="cpu",
                   help="debug (seconds), cpu (this 2-core CPU), paper (a GPU)")
    p.add_argument("--config", type=Path, metavar="RUN/config.json",
                   help="start from another run's resolved config instead of a preset")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                   help="override any config field, e.g. --set train.lr=3e-4 --set "
                        "window.glimpse_px=48 --set model.lstm=512 (repeatable; values as JSON)")
    p.add_argument("--out", type=Path, required=True, help="run folder")
    p.add_argument("--init", help="start from this checkpoint's weights (curriculum): a "
                   ".safetensors file, a run folder or shipped:NAME")
    p.add_argument("--alexnet-weights", type=Path, metavar="FILE",
                   help="torchvision AlexNet state dict: initialise conv2 and conv3 from it")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--steps", type=_positive_int, help="override the preset's steps")
    p.add_argument("--seed", type=_nonneg_int, help="override the preset's seed")
    p.add_argument("--workers", type=_nonneg_int, help="DataLoader worker processes")
    p.add_argument("--device", help="cpu, cuda, cuda:1, ... (default cpu, or the --config's)")
    p.set_defaults(func=cmd_train)


def _add_evaluate(sub) -> None:
    p = sub.add_parser(
        "evaluate",
        help="score a model's predictions the paper's way (angle and magnitude errors)",
        description="Run a model (a checkpoint, or cv / oracle) along every sequence of a test "
        "dataset and score its predicted displacements for t+1 .. t+20: angle and relative "
        "magnitude error, overall and near collisions (docs/evaluation.md). Prints a "
        "Table-1-style table and writes JSON. --suite paper runs the paper's whole set of "
        "models and test sets (generated when missing) into a folder.",
    )
    p.add_argument("--model",
                   help="checkpoint (.safetensors, a run folder, shipped:NAME), cv or oracle; "
                        "rollout:SPEC for its forecasts rebuilt from its own rollout")
    p.add_argument("--data", type=Path, help="test dataset folder or shard file")
    p.add_argument("--out", type=Path, required=True,
                   help="results .json (or, with --suite, a folder)")
    p.add_argument("--suite", choices=("paper",), help="run the paper's whole suite")
    p.add_argument("--runs", type=Path,
                   help="with --suite: folder of runs named {oc,fc}-{1,2,3}b (default: shipped)")
    p.add_argument("--data-root", type=Path,
                   help="with --suite: where the standard test sets live (default OUT/data)")
    p.add_argument("--sequences", type=_positive_int, help="score only the first N sequences")
    p.add_argument("--device", default="cpu", help="cpu, cuda, ...")
    p.set_defaults(func=cmd_evaluate)


def _add_imagine(sub) -> None:
    p = sub.add_parser(
        "imagine",
        help="roll a model forward on its own predictions (visual imagination)",
        description="Sample a world, push its balls, and let a predictor imagine the motion: "
        "each frame the balls move by the predicted displacement and the next observation is "
        "rendered from the imagined state. Writes DIR/imagination.mp4 (imagination beside the "
        "truth), DIR/trajectories.png (imagined vs true centres, coloured by time, with the "
        "force arrows) and DIR/imagine.json (world, positions, errors at frames 5, 20, 60).",
    )
    p.add_argument("--model", required=True,
                   help="checkpoint (.safetensors, a run folder, shipped:NAME), oracle or cv")
    _add_world_options(p, balls=2)
    p.add_argument("--frames", type=_positive_int, default=60, help="frames to imagine")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--gif", action="store_true", help="write a GIF instead of an MP4")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, ...")
    p.set_defaults(func=cmd_imagine)


def _budget_words(budget: dict) -> str:
    """A task's default planning budget in words, e.g. ``aim 16 x 5, chunks of 4``."""
    b = {**PLAN_DEFAULTS, **budget}
    return (f"{b['start']} {b['population']} x {b['generations']}, "
            + (f"chunks of {b['chunk']}" if b["chunk"] > 1 else "frame by frame"))


def _add_plan(sub) -> None:
    from cueball.tasks import TASKS

    p = sub.add_parser(
        "plan",
        help="plan pushes with CMA-ES over imagined rollouts (reach, intercept, bank, pot)",
        description="Plan shots with a predictor (CMA-ES over its imagined rollouts; the trials "
        "run in lockstep, every trial's population of a generation imagined in one batch) or at "
        "random, execute each chosen push in the simulator and score it: reach -- hit within "
        "10/25/50 px of the target; intercept -- a collision with the moving ball; bank -- reach, "
        "counting only what follows the ball's first wall contact; pot -- the object ball "
        "(ball 1) within 10/25/50 px of the target after the cue ball meets it. Writes JSON "
        "with every trial (docs/planning.md). The same --seed gives the same trials for every "
        "method. Each task has its default budget (docs/planning.md, 'Budgets'): "
        + "; ".join(f"{name} {_budget_words(spec.budget)}" for name, spec in TASKS.items())
        + ". The flags override it; --start broad --population 16 --generations 10 --chunk 1 "
        "is the budget of before.",
    )
    from cueball.families import FAMILIES

    p.add_argument("--task", choices=TASKS, type=_task_name, help="the task (default reach)")
    p.add_argument("--family", choices=FAMILIES,
                   help="world family of the trials (default rect, the paper's)")
    _renamed(p, "--worlds", "--family", choices=FAMILIES)
    p.add_argument("--model", required=True,
                   help="checkpoint (.safetensors, a run folder, shipped:NAME), oracle, cv or "
                        "random")
    p.add_argument("--trials", type=_positive_int, default=100, help="trials to plan")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="the trials' seed")
    p.add_argument("--horizon", type=_positive_int, help="frames after the push (task default)")
    p.add_argument("--balls", type=_positive_int,
                   help="balls per trial (default: the task's least; pot with 3: an obstacle)")
    p.add_argument("--population", type=_int_at_least(2),
                   help="CMA-ES population (default: the task's budget, above)")
    p.add_argument("--generations", type=_positive_int,
                   help="CMA-ES generations (default: the task's budget)")
    p.add_argument("--start", choices=("broad", "aim"),
                   help="where each search starts: broad, or the task's first guess (default: "
                        "the task's budget)")
    p.add_argument("--patience", type=_nonneg_int,
                   help="stop a search after this many generations without improvement (0: "
                        f"never; default {PLAN_DEFAULTS['patience']})")
    p.add_argument("--chunk", type=_int_at_least(1),
                   help="frames imagined per network step after the push (chunked imagination;"
                        " 1: frame by frame; default: the task's budget)")
    p.add_argument("--config", type=Path, metavar="PLAN.json",
                   help="start from the config of an earlier plan's JSON (the flags and --set "
                        "override it)")
    p.add_argument("--set", action="append", metavar="FIELD=VALUE",
                   help="override any PlanConfig field, e.g. --set sigma0=0.3 (repeatable)")
    p.add_argument("--time-weight", type=float, metavar="W",
                   help="planner's cost: closest distance + W px per frame of its time (default "
                        "PlanConfig's; 0 for the distance alone)")
    p.add_argument("--out", type=Path, required=True, help="results .json")
    p.add_argument("--figure", type=Path, metavar="PNG",
                   help="draw the first trial: last generation, chosen push, true outcome")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, ...")
    p.add_argument("--workers", type=_positive_int, default=1,
                   help="processes planning trials in parallel (the results do not change)")
    p.add_argument("--threads", type=_positive_int,
                   help="torch threads per planning process (default: the machine's, shared "
                        "out among the workers)")
    p.add_argument("--lockstep", type=_positive_int, metavar="N",
                   help="trials planned side by side in one batch (default: as many as fit "
                        "4096 candidate rollouts and 2 GiB of images; 1 plans them one by one; "
                        "the results do not change)")
    p.set_defaults(func=cmd_plan)


def _add_demo(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="the main job: imagination, planned shots and a summary, on the shipped model",
        description="Sample unseen worlds, show the object-centric model's visual imagination "
        "beside the truth, plan reach shots and one intercept shot with it (CMA-ES over imagined "
        "rollouts), execute them in the simulator and write OUT: videos, planning figures and "
        "summary.md. A few minutes on a 2-core CPU.",
    )
    p.add_argument("--model", help="checkpoint to use for everything (default: the shipped "
                   "oc-small-rect-1b for reach and oc-rect-1b for intercept on rect tables, "
                   "oc-mixed-1b on others; for imagination and pot ioc-rect-3b on rect tables, "
                   "oc-rect-3b on others)")
    _add_world_options(p, balls=2, seed_help="which demo (default 0): its worlds and trials "
                                             "come from seed 20 000 + SEED, apart from every "
                                             "test and tuning seed")
    p.add_argument("--frames", type=_positive_int, default=60,
                   help="imagination frames (default 60)")
    p.add_argument("--shots", type=_nonneg_int, default=3,
                   help="reach shots to plan (default 3)")
    p.add_argument("--out", type=Path, default=Path("demo"), help="output folder (default demo)")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, ...")
    p.set_defaults(func=cmd_demo)


def _add_reproduce(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="the paper end to end: data, training, evaluation, imagination, planning, report",
        description="Generate the datasets, train OC and FC for 1, 2, 3 balls (curriculum), run "
        "--suite paper, measure imagination, plan (reach, bank, intercept and pot, every method) "
        "and write OUT/report.md with the paper's numbers beside ours. Resumable: a re-run skips "
        "the stages that finished with the same inputs and configuration (OUT/stages.json).",
    )
    p.add_argument("--preset", choices=REPRODUCE_PRESETS, default="cpu",
                   help="cpu (a 2-core CPU; sized for 200 min: measured 197 min on one "
                        "with native bf16, 332 on one without it at half the speed of one "
                        "that ran it without the IOC stages in 164), paper (a GPU), debug "
                        "(seconds)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--stages", help="comma-separated stages or groups to run "
                   f"({', '.join(REPRODUCE_GROUPS)}, or names such as train-oc-2b); default all")
    p.add_argument("--device", default="cpu", help="cpu, cuda, ...")
    p.set_defaults(func=cmd_reproduce)


def _add_serve(sub) -> None:
    from cueball.service import DEFAULT_MODELS

    p = sub.add_parser(
        "serve",
        help="a local web page: push a ball, watch imagination beside the truth, ask the planner",
        description="Start a local web server and print its URL. The page draws a world, lets you "
        "drag a push from a ball and plays the true rollout beside the chosen predictors' "
        "imagination (with the OC glimpses and the error per frame), plans reach / bank / "
        "intercept / pot shots, and with --results shows a reproduce or demo folder. JSON API: "
        "docs/serve.md.",
    )
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default loopback: only this machine can connect)")
    p.add_argument("--port", type=_int_at_least(1), default=8000, help="port (default 8000)")
    p.add_argument("--models", default=",".join(DEFAULT_MODELS),
                   help="comma-separated checkpoints (shipped:NAME or paths); cv and oracle "
                   "are always there")
    p.add_argument("--results", type=Path, help="a reproduce or demo folder to show")
    p.add_argument("--workers", type=_int_at_least(1), default=2,
                   help="threads for the heavy requests (imagine, plan, ...)")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, ...")
    p.set_defaults(func=cmd_serve)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cueball",
        description="Visual predictive models of physics for billiards (Fragkiadaki et al. 2016).",
    )
    parser.add_argument("--version", action="version", version=f"cueball {__version__}")
    _add_verbosity(parser, 0)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_simulate(sub)
    _add_generate(sub)
    _add_train(sub)
    _add_evaluate(sub)
    _add_imagine(sub)
    _add_plan(sub)
    _add_reproduce(sub)
    _add_demo(sub)
    _add_serve(sub)
    for command in sub.choices.values():
        command.formatter_class = DefaultsFormatter
        _add_verbosity(command, argparse.SUPPRESS)  # after the command, too
    return parser


def _add_verbosity(parser: argparse.ArgumentParser, default) -> None:
    """``--quiet`` / ``--verbose`` (:mod:`cueball.logs`), before or after the command."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("-q", "--quiet", dest="verbosity", action="store_const", const=-1,
                       default=default, help="warnings and errors only: no progress, no "
                       "'wrote' lines")
    group.add_argument("-v", "--verbose", dest="verbosity", action="store_const", const=1,
                       default=default, help="debug lines too (and serve's access log)")


class DefaultsFormatter(argparse.HelpFormatter):
    """Every option's help shows its default, unless the help says it already (or there is
    none, or the option is a flag)."""

    def _get_help_string(self, action) -> str:
        text = action.help or ""
        if (action.option_strings and action.nargs != 0 and "default" not in text
                and action.default not in (None, argparse.SUPPRESS)
                and text != argparse.SUPPRESS):
            text += (" " if text else "") + "(default: %(default)s)"
        return text


def main(argv: list[str] | None = None) -> int:
    """Run the command of ``argv``. An error ends it with one line, ``cueball COMMAND: error:
    ...``, and exit status 2: a bad input (``ValueError``, ``DataFormatError`` among them, or an
    output that exists, ``FileExistsError``) always; a simulation that cannot finish, a full
    disk or a killed worker (``SimulationError``, ``OSError``) unless ``CUEBALL_DEBUG=1`` asks
    for the traceback."""
    # OpenMP workers that spin while they wait take the core another process needs: beside one
    # busy process on 2 cores training fell to 0.44x its speed alone, to 0.65x with passive
    # waiting, which costs nothing alone (benchmarks/contention.py). Before torch loads; a
    # user's own setting wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    configure(0)  # the renamed-option notes of parsing are warnings already
    parser = build_parser()
    args = parser.parse_args(argv)
    configure(args.verbosity)
    if args.command is None:
        parser.print_help()
        return 2
    from cueball.physics import SimulationError

    LOGGER.debug(f"cueball {__version__}: {args.command} {vars(args)}")
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileExistsError) as exc:
        LOGGER.error(f"cueball {args.command}: error: {exc}")
        return 2
    except (SimulationError, OSError) as exc:
        if os.environ.get("CUEBALL_DEBUG"):
            raise
        LOGGER.error(f"cueball {args.command}: error: {exc}")
        return 2
    except KeyboardInterrupt:
        LOGGER.error("interrupted")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
