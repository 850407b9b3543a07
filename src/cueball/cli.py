"""The ``cueball`` command line (also ``python -m cueball``)."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from cueball import __version__
from cueball.fileio import check_writable
from cueball.progress import progress_bar

MAX_VIDEO_PX = 8192
"""The largest video side ``simulate --scale`` may ask for (px)."""


class CLIError(Exception):
    """A user-facing error: printed as ``cueball <command>: error: ...``, exit status 2."""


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


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {value}")
    return value


def _add_world_options(p, balls: int) -> None:
    """``--worlds``, ``--balls`` and ``--seed``: which worlds to sample."""
    from cueball.world import FAMILIES

    p.add_argument("--worlds", choices=FAMILIES, default="rect", help="world family (default rect)")
    p.add_argument("--balls", type=_positive_int, default=balls,
                   help=f"balls per world (default {balls})")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="random seed (default 0)")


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
    p.add_argument("--fps", type=_positive_float, default=30.0)
    p.add_argument("--scale", type=_positive_float, default=1.0,
                   help="output pixels per world pixel (default 1)")
    p.add_argument("--trail", type=_nonneg_int, default=40, help="trail length in frames")
    p.add_argument("--grey", action="store_true", help="render in greyscale")
    _add_physics_options(p)
    p.set_defaults(func=_cmd_simulate)


def _cmd_simulate(args) -> int:
    import numpy as np

    from cueball.fileio import write_json
    from cueball.physics import SimulationError, simulate
    from cueball.video import check_video_path, iter_rollout_frames, write_video
    from cueball.world import World, sample_world

    try:
        out = check_writable(check_video_path(args.out))
        sidecar = check_writable(out.with_suffix(".json"))
        if args.world is not None and sidecar.resolve() == args.world.resolve():
            raise ValueError(f"--out {out} would write its JSON sidecar over the input world "
                             f"{args.world}; choose another --out name")
        config = _physics(args)
        if args.world is not None:
            world = World.load(args.world)
        else:
            world = sample_world(args.worlds, args.balls, np.random.default_rng(args.seed))
        v = world.table.vertices
        side = float((v.max(axis=0) - v.min(axis=0)).max()) * args.scale
        if side > MAX_VIDEO_PX:
            raise ValueError(f"--scale {args.scale:g} makes a {side:.0f}-px video; at most "
                             f"{MAX_VIDEO_PX} px a side")
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    try:
        rollout = simulate(world, args.frames, config)
    except SimulationError as exc:
        raise CLIError(str(exc)) from exc
    bar = progress_bar(args.frames + 1, "render", "frame")
    frames = iter_rollout_frames(world, rollout.positions[0], trail=args.trail,
                            pixel_size=1.0 / args.scale, color="grey" if args.grey else "rgb",
                            progress=bar)
    write_video(out, frames, fps=args.fps)
    write_json(sidecar, {
        "cueball_version": __version__,
        "command": "simulate",
        "config": {"worlds": args.worlds if args.world is None else None,
                   "world_file": str(args.world) if args.world is not None else None,
                   "balls": world.n_balls, "frames": args.frames, "seed": args.seed,
                   "fps": args.fps, "scale": args.scale, "trail": args.trail,
                   "physics": config.to_dict()},
        "world": world.to_dict(),
        "events": rollout.events[:, 1:].tolist(),
        "final_positions": rollout.positions[0, -1].tolist(),
    })
    print(f"wrote {out} ({args.frames + 1} frames, {world.n_balls} balls, "
          f"{len(rollout.events)} collisions) and {sidecar}")
    return 0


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


def _physics(args):
    from cueball.physics import PhysicsConfig

    return PhysicsConfig(restitution=args.restitution, wall_restitution=args.restitution,
                         friction=args.friction)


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
    p.add_argument("--min-frames", type=_int_at_least(2), default=20)
    p.add_argument("--max-frames", type=_int_at_least(2), default=200)
    p.add_argument("--overwrite", action="store_true", help="replace an existing shard")
    _add_physics_options(p)
    p.set_defaults(func=_cmd_generate)


def _cmd_generate(args) -> int:
    import time

    from cueball.generate import GenerateConfig, generate, shard_range

    try:
        check_writable(args.out, folder=True)
        cfg = GenerateConfig(family=args.worlds, balls=args.balls, sequences=args.sequences,
                             seed=args.seed, min_frames=args.min_frames,
                             max_frames=args.max_frames, physics=_physics(args))
        start, stop = shard_range(cfg.sequences, *args.shard)
        t0 = time.perf_counter()
        with progress_bar(stop - start, f"generate {args.worlds} {args.balls}b", "seq") as bar:
            path = generate(cfg, args.out, workers=args.workers, shard=args.shard,
                            overwrite=args.overwrite, progress=bar)
    except (ValueError, FileExistsError) as exc:
        raise CLIError(str(exc)) from exc
    dt = time.perf_counter() - t0
    print(f"wrote {path}: sequences {start}..{stop - 1} of {cfg.sequences} in {dt:.1f} s "
          f"({(stop - start) / dt:.0f} seq/s)")
    return 0


def _add_train(sub) -> None:
    from cueball.train import PRESETS

    p = sub.add_parser(
        "train",
        help="train the object-centric (oc) or frame-centric (fc) model",
        description="Train a model on a dataset folder (from `cueball generate`) with a named "
        "preset. The run folder gets config.json, metrics.jsonl, ckpt.pt (latest, for --resume), "
        "model.safetensors (final; weights and config, safe to share) and TensorBoard scalars "
        "in tb/.",
    )
    p.add_argument("--model", choices=("oc", "fc", "ioc"),  # models.KINDS (torch-free here)
                   help="the model (not with --config)")
    p.add_argument("--data", type=Path,
                   help="dataset folder or shard file (with --config: default its data)")
    p.add_argument("--preset", choices=tuple(PRESETS), default="cpu")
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
    p.set_defaults(func=_cmd_train)


def _run_config(path: Path):
    """A run's resolved config from its ``config.json`` (a one-line error for a bad file)."""
    import json

    from cueball.checkpoint import RunConfig

    try:
        return RunConfig.from_dict(json.loads(Path(path).read_text()))
    except FileNotFoundError:
        raise ValueError(f"--config {path} does not exist") from None
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"--config {path} is not a run's config.json ({exc})") from None


def _cmd_train(args) -> int:
    from cueball.checkpoint import check_device
    from cueball.overrides import parse_sets
    from cueball.predictors import checkpoint_path
    from cueball.train import configure, resolve, train

    try:
        check_writable(args.out, folder=True)
        sets = parse_sets(args.set)
        flags = {"steps": args.steps, "seed": args.seed, "workers": args.workers}
        sets.setdefault("train", {}).update({k: v for k, v in flags.items() if v is not None})
        run_flags = {"data": None if args.data is None else str(args.data),
                     "device": args.device,
                     "init": checkpoint_path(args.init) if args.init else None,
                     "alexnet_weights": str(args.alexnet_weights) if args.alexnet_weights
                     else None}
        sets.setdefault("", {}).update({k: v for k, v in run_flags.items() if v is not None})
        if args.config is not None:
            if args.model is not None:
                raise ValueError("--config fixes the model; leave out --model (or --set "
                                 "window.model=oc|fc)")
            run = configure(_run_config(args.config), sets)
        else:
            if args.model is None or args.data is None:
                raise ValueError("need --model and --data (or --config RUN/config.json)")
            run = resolve(args.model, args.preset, args.data, sets=sets)
        check_device(run.device)
        path = train(run, args.out, resume=args.resume)
    except (ValueError, FileExistsError) as exc:
        raise CLIError(str(exc)) from exc
    print(f"wrote {path} ({run.train.steps} steps; metrics in {args.out / 'metrics.jsonl'})")
    return 0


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
                   help="checkpoint (.safetensors, a run folder, shipped:NAME), cv or oracle")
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
    p.set_defaults(func=_cmd_evaluate)


def _cmd_evaluate(args) -> int:
    from cueball.dataset import BilliardsData, DataFormatError
    from cueball.evaluate import check_disjoint, evaluate, physics_of, result_record, table_rows
    from cueball.fileio import write_json
    from cueball.predictors import checkpoint_path, get
    from cueball.suite import run_suite

    try:
        if args.suite:
            if args.model or args.data or args.sequences:
                raise ValueError("--suite chooses its own models and data: use --runs instead "
                                 "of --model/--data/--sequences")
            check_writable(args.out, folder=True)
            summary = run_suite(args.out, args.runs, args.data_root, device=args.device)
            print((args.out / "table.md").read_text())
            if summary["missing"]:
                print(f"skipped (no model): {', '.join(summary['missing'])}")
            print(f"wrote {args.out}/results.json, table.md and figure4_*.png "
                  f"in {summary['seconds']:.0f} s")
            return 0
        if not args.model or not args.data:
            raise ValueError("need --model and --data (or --suite paper)")
        if args.runs or args.data_root:
            raise ValueError("--runs and --data-root go with --suite")
        if args.out.suffix != ".json":
            raise ValueError(f"--out must be a .json file, got {args.out}")
        check_writable(args.out)
        data = BilliardsData(args.data)
        if args.model not in ("cv", "oracle"):
            check_disjoint(checkpoint_path(args.model), data)
        pred = get(args.model, device=args.device, physics=physics_of(data))
        n = data.n_sequences if args.sequences is None else min(args.sequences,
                                                                  data.n_sequences)
        scores = evaluate(pred, data, range(n), progress=True)
    except (ValueError, DataFormatError) as exc:
        raise CLIError(str(exc)) from exc
    rec = result_record(args.model, str(args.data), scores, pred, data, n)
    write_json(args.out, rec)
    print("\n".join(table_rows({pred.name: rec})))
    print(f"{n} sequences, {rec['at_rest']} target frames at rest left out; wrote {args.out}")
    return 0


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
    p.add_argument("--frames", type=_positive_int, default=60)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--gif", action="store_true", help="write a GIF instead of an MP4")
    p.add_argument("--device", default="cpu")
    p.set_defaults(func=_cmd_imagine)


def _cmd_imagine(args) -> int:
    import numpy as np

    from cueball.imagine import write_imagination
    from cueball.predictors import get
    from cueball.world import sample_world

    try:
        check_writable(args.out, folder=True)
        pred = get(args.model, horizon=1, device=args.device)  # imagination uses t+1 only
        world = sample_world(args.worlds, args.balls, np.random.default_rng(args.seed))
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    rec = write_imagination(
        pred, world, args.frames, args.out, gif=args.gif, progress=True,
        title=f"{pred.name}: imagined (x) vs true (o), {args.worlds}, seed {args.seed}",
        config={"model": args.model, "worlds": args.worlds, "balls": args.balls,
                "frames": args.frames, "seed": args.seed})
    errors = rec["position_error_px"]
    print("position error (px): " + ", ".join(f"frame {k}: {v:.1f}" for k, v in errors.items()))
    print("wrote " + ", ".join(str(p) for p in rec["paths"]))
    return 0


def _add_plan(sub) -> None:
    from cueball.plan import TASKS, PlanConfig

    p = sub.add_parser(
        "plan",
        help="plan pushes with CMA-ES over imagined rollouts (reach a target, hit a ball, bank)",
        description="Plan shots with a predictor (CMA-ES over its imagined rollouts; the trials "
        "run in lockstep, every trial's population of a generation imagined in one batch) or at "
        "random, execute each chosen push in the simulator and score it: reach -- hit within "
        "10/25/50 px of the target; hit -- a collision with the moving ball; bank -- reach, "
        "counting only what follows the ball's first wall contact. Writes JSON with every trial "
        "(docs/planning.md). The same --seed gives the same trials for every method.",
    )
    from cueball.world import FAMILIES

    p.add_argument("--task", choices=TASKS, help="the task (default reach)")
    p.add_argument("--worlds", choices=FAMILIES,
                   help="world family of the trials (default rect, the paper's)")
    p.add_argument("--model", required=True,
                   help="checkpoint (.safetensors, a run folder, shipped:NAME), oracle, cv or "
                        "random")
    p.add_argument("--trials", type=_positive_int, default=100)
    p.add_argument("--seed", type=_nonneg_int, default=0)
    p.add_argument("--horizon", type=_positive_int, help="frames after the push (task default)")
    p.add_argument("--population", type=_int_at_least(2),
                   help=f"CMA-ES population (default {PlanConfig.population})")
    p.add_argument("--generations", type=_positive_int,
                   help=f"CMA-ES generations (default {PlanConfig.generations})")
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
    p.add_argument("--device", default="cpu")
    p.add_argument("--workers", type=_positive_int, default=1,
                   help="processes planning trials in parallel (the results do not change)")
    p.add_argument("--threads", type=_positive_int,
                   help="torch threads per planning process (default: the machine's, shared "
                        "out among the workers)")
    p.add_argument("--lockstep", type=_positive_int, metavar="N",
                   help="trials planned side by side in one batch (default: as many as fit "
                        "4096 candidate rollouts and 2 GiB of images; 1 plans them one by one; "
                        "the results do not change)")
    p.set_defaults(func=_cmd_plan)


def _plan_config(args):
    """The PlanConfig of ``cueball plan``: defaults or ``--config``'s, then ``--set``, then
    the flags given."""
    import json

    from cueball.overrides import override, parse_sets
    from cueball.plan import PlanConfig

    cfg = PlanConfig()
    if args.config is not None:
        try:
            doc = json.loads(args.config.read_text())
            d = doc.get("config", doc) if isinstance(doc, dict) else None
            d = {**d, "force_range": tuple(d["force_range"])} if "force_range" in d else d
            cfg = PlanConfig(**d)
        except FileNotFoundError:
            raise ValueError(f"--config {args.config} does not exist") from None
        except (OSError, ValueError, TypeError, AttributeError) as exc:
            raise ValueError(f"--config {args.config} is not a plan's JSON ({exc})") from None
    sets = parse_sets(args.set)
    if set(sets) - {""}:
        raise ValueError("plan's --set takes FIELD=VALUE (PlanConfig has no sections)")
    flags = {"task": args.task, "family": args.worlds, "horizon": args.horizon,
             "population": args.population, "generations": args.generations,
             "time_weight": args.time_weight}
    given = {k: v for k, v in flags.items() if v is not None}
    if "task" in given and "horizon" not in given and "horizon" not in sets.get("", {}):
        given["horizon"] = 0  # a new task: its own default horizon
    return override(cfg, {**sets.get("", {}), **given}, "plan")


def _cmd_plan(args) -> int:
    from cueball.figures import plan_figure
    from cueball.fileio import write_json
    from cueball.plan import plan_document, run_plan, summary_line
    from cueball.predictors import get

    try:
        if args.out.suffix != ".json":
            raise ValueError(f"--out must be a .json file, got {args.out}")
        if args.figure is not None and args.figure.suffix != ".png":
            raise ValueError(f"--figure must be a .png file, got {args.figure}")
        check_writable(args.out)
        if args.figure is not None:
            check_writable(args.figure)
        cfg = _plan_config(args)
        # Imagination uses t+1 only: CV and the Oracle need predict no further.
        pred = None if args.model == "random" else get(args.model, horizon=1, device=args.device)
        method = "random" if pred is None else pred.name
        res = run_plan(method, cfg, args.trials, args.seed, pred, progress=True,
                       keep_first=args.figure is not None, workers=args.workers,
                       threads=args.threads, lockstep=args.lockstep)
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    write_json(args.out, plan_document(args.model, method, cfg, args.seed, res))
    if args.figure is not None:
        plan_figure(cfg, res["first"], args.figure, title=f"{cfg.task}, {method}, trial 0")
    print(f"{summary_line(cfg, method, res['summary'])}; wrote {args.out}")
    return 0


def _add_demo(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="the main job: imagination, planned shots and a summary, on the shipped model",
        description="Sample unseen worlds, show the object-centric model's visual imagination "
        "beside the truth, plan reach shots and one hit shot with it (CMA-ES over imagined "
        "rollouts), execute them in the simulator and write OUT: videos, planning figures and "
        "summary.md. A few minutes on a 2-core CPU.",
    )
    p.add_argument("--model", help="checkpoint to use for everything (default: the shipped "
                   "oc-rect-1b for reach and hit, oc-rect-3b for imagination)")
    _add_world_options(p, balls=2)
    p.add_argument("--frames", type=_positive_int, default=60, help="imagination frames")
    p.add_argument("--shots", type=_nonneg_int, default=3, help="reach shots to plan")
    p.add_argument("--out", type=Path, default=Path("demo"), help="output folder (default demo)")
    p.add_argument("--device", default="cpu")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args) -> int:
    from cueball.demo import DemoConfig, run_demo

    try:
        check_writable(args.out, folder=True)
        cfg = DemoConfig(model=args.model, worlds=args.worlds, balls=args.balls, seed=args.seed,
                         frames=args.frames, reach_shots=args.shots, device=args.device)
        run_demo(cfg, args.out)
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    return 0


def _add_reproduce(sub) -> None:
    from cueball.reproduce import GROUPS, PRESETS

    p = sub.add_parser(
        "reproduce",
        help="the paper end to end: data, training, evaluation, imagination, planning, report",
        description="Generate the datasets, train OC and FC for 1, 2, 3 balls (curriculum), run "
        "--suite paper, measure imagination, plan (reach and hit, every method) and write "
        "OUT/report.md with the paper's numbers beside ours. Resumable: a re-run skips the "
        "stages that finished with the same inputs and configuration (OUT/stages.json).",
    )
    p.add_argument("--preset", choices=tuple(PRESETS), default="cpu",
                   help="cpu (a 2-core CPU; sized for 150 min, measured 164 min on one "
                        "without native bf16), paper (a GPU), debug (seconds)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--stages", help="comma-separated stages or groups to run "
                   f"({', '.join(GROUPS)}, or names such as train-oc-2b); default all")
    p.add_argument("--device", default="cpu", help="cpu, cuda, ...")
    p.set_defaults(func=_cmd_reproduce)


def _cmd_reproduce(args) -> int:
    from cueball.dataset import DataFormatError
    from cueball.reproduce import reproduce

    only = None
    if args.stages is not None:
        only = [s.strip() for s in args.stages.split(",") if s.strip()]
    try:
        check_writable(args.out, folder=True)
        res = reproduce(args.out, args.preset, only, device=args.device)
    except (ValueError, FileExistsError, DataFormatError) as exc:
        raise CLIError(str(exc)) from exc
    total = sum(res["stages"][n]["seconds"] for n in res["ran"])
    report = args.out / "report.md"
    print(f"ran {len(res['ran'])} stages ({total / 60:.1f} min), {len(res['skipped'])} up to "
          f"date" + (f"; report: {report}" if report.is_file() else ""))
    return 0


def _add_serve(sub) -> None:
    from cueball.serve import DEFAULT_MODELS

    p = sub.add_parser(
        "serve",
        help="a local web page: push a ball, watch imagination beside the truth, ask the planner",
        description="Start a local web server and print its URL. The page draws a world, lets you "
        "drag a push from a ball and plays the true rollout beside the chosen predictors' "
        "imagination (with the OC glimpses and the error per frame), plans reach / bank / hit "
        "shots, and with --results shows a reproduce or demo folder. JSON API: docs/serve.md.",
    )
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default loopback: only this machine can connect)")
    p.add_argument("--port", type=_int_at_least(1), default=8000)
    p.add_argument("--models", default=",".join(DEFAULT_MODELS),
                   help="comma-separated checkpoints (shipped:NAME or paths); cv and oracle "
                   "are always there")
    p.add_argument("--results", type=Path, help="a reproduce or demo folder to show")
    p.add_argument("--workers", type=_int_at_least(1), default=2,
                   help="threads for the heavy requests (imagine, plan, ...)")
    p.add_argument("--device", default="cpu")
    p.set_defaults(func=_cmd_serve)


def _cmd_serve(args) -> int:
    from cueball.serve import ServeConfig, serve

    models = tuple(m.strip() for m in args.models.split(",") if m.strip())
    try:
        cfg = ServeConfig(host=args.host, port=args.port, models=models,
                          results=None if args.results is None else str(args.results),
                          device=args.device, workers=args.workers)
        serve(cfg)
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cueball",
        description="Visual predictive models of physics for billiards (Fragkiadaki et al. 2016).",
    )
    parser.add_argument("--version", action="version", version=f"cueball {__version__}")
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
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    from cueball.dataset import DataFormatError
    from cueball.physics import SimulationError

    try:
        return int(args.func(args) or 0)
    except CLIError as exc:
        print(f"cueball {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (SimulationError, DataFormatError, OSError) as exc:
        # What bad inputs and a full disk or a killed worker raise from deep inside: one line
        # (CUEBALL_DEBUG=1 shows the traceback).
        if os.environ.get("CUEBALL_DEBUG"):
            raise
        print(f"cueball {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
