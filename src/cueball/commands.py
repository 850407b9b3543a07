"""What each ``cueball`` command does with its parsed arguments (:mod:`cueball.cli` parses them
and turns the errors into one line: a bad input raises ``ValueError``, here or below).

The heavy modules are imported inside each command, so that ``cueball --help`` stays fast.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from cueball import __version__
from cueball.fileio import check_writable
from cueball.logs import LOGGER
from cueball.progress import progress_bar

if TYPE_CHECKING:
    from argparse import Namespace

    from cueball.physics import PhysicsConfig
    from cueball.plan import PlanConfig

__all__ = ["cmd_demo", "cmd_evaluate", "cmd_generate", "cmd_imagine", "cmd_plan", "cmd_reproduce",
           "cmd_serve", "cmd_simulate", "cmd_train", "MAX_VIDEO_PX", "physics_config",
           "plan_config", "read_config"]

MAX_VIDEO_PX = 8192
"""The largest video side ``simulate --scale`` may ask for (px)."""

_T = TypeVar("_T")


def physics_config(args: Namespace) -> PhysicsConfig:
    """The ``PhysicsConfig`` of ``--friction`` and ``--restitution``."""
    from cueball.physics import PhysicsConfig

    return PhysicsConfig(restitution=args.restitution, wall_restitution=args.restitution,
                         friction=args.friction)


def read_config(path: Path, what: str, from_dict: Callable[[Any], _T]) -> _T:
    """``from_dict`` of the JSON in ``--config`` ``path`` (``what`` it should be, for the
    one-line error of a file that is missing or is not one)."""
    from cueball.fileio import read_json

    data = read_json(path, "--config")  # its own one-line errors: missing, a device, too deep
    try:
        return from_dict(data)
    except (OSError, ValueError, TypeError, KeyError, AttributeError) as exc:
        raise ValueError(f"--config {path} is not {what} ({exc})") from None


def cmd_simulate(args: Namespace) -> int:
    import numpy as np

    from cueball.families import sample_world
    from cueball.fileio import write_json
    from cueball.physics import simulate
    from cueball.video import check_video_path, iter_rollout_frames, write_video
    from cueball.world import World

    out = check_writable(check_video_path(args.out))
    sidecar = check_writable(out.with_suffix(".json"))
    if args.world is not None and sidecar.resolve() == args.world.resolve():
        raise ValueError(f"--out {out} would write its JSON sidecar over the input world "
                         f"{args.world}; choose another --out name")
    config = physics_config(args)
    if args.world is not None:
        world = World.load(args.world)
    else:
        world = sample_world(args.family, args.balls, np.random.default_rng(args.seed))
    v = world.table.vertices
    side = float((v.max(axis=0) - v.min(axis=0)).max()) * args.scale
    if side > MAX_VIDEO_PX:
        raise ValueError(f"--scale {args.scale:g} makes a {side:.0f}-px video; at most "
                         f"{MAX_VIDEO_PX} px a side")
    rollout = simulate(world, args.frames, config)
    bar = progress_bar(args.frames + 1, "render", "frame")
    frames = iter_rollout_frames(world, rollout.positions[0], trail=args.trail,
                                 pixel_size=1.0 / args.scale,
                                 color="grey" if args.grey else "rgb", progress=bar)
    write_video(out, frames, fps=args.fps)
    write_json(sidecar, {
        "cueball_version": __version__,
        "command": "simulate",
        "config": {"family": args.family if args.world is None else None,
                   "world_file": str(args.world) if args.world is not None else None,
                   "balls": world.n_balls, "frames": args.frames, "seed": args.seed,
                   "fps": args.fps, "scale": args.scale, "trail": args.trail,
                   "physics": config.to_dict()},
        "world": world.to_dict(),
        "events": rollout.events[:, 1:].tolist(),
        "final_positions": rollout.positions[0, -1].tolist(),
    })
    LOGGER.info(f"wrote {out} ({args.frames + 1} frames, {world.n_balls} balls, "
          f"{len(rollout.events)} collisions) and {sidecar}")
    return 0


def cmd_generate(args: Namespace) -> int:
    import time

    from cueball.generate import GenerateConfig, generate, shard_range

    check_writable(args.out, folder=True)
    cfg = GenerateConfig(family=args.family, balls=args.balls, sequences=args.sequences,
                         seed=args.seed, min_frames=args.min_frames,
                         max_frames=args.max_frames, physics=physics_config(args))
    start, stop = shard_range(cfg.sequences, *args.shard)
    t0 = time.perf_counter()
    with progress_bar(stop - start, f"generate {args.family} {args.balls}b", "seq") as bar:
        path = generate(cfg, args.out, workers=args.workers, shard=args.shard,
                        overwrite=args.overwrite, progress=bar)
    dt = time.perf_counter() - t0
    LOGGER.info(f"wrote {path}: sequences {start}..{stop - 1} of {cfg.sequences} in {dt:.1f} s "
          f"({(stop - start) / dt:.0f} seq/s)")
    return 0


def cmd_train(args: Namespace) -> int:
    import dataclasses

    from cueball.checkpoint import RunConfig, resolve_spec
    from cueball.devices import check_device
    from cueball.overrides import parse_sets
    from cueball.train import configure, resolve, train

    check_writable(args.out, folder=True)
    sets = parse_sets(args.set)
    flags = {k: v for k, v in {"steps": args.steps, "seed": args.seed,
                               "workers": args.workers}.items() if v is not None}
    twice = sorted(set(flags) & set(sets.get("train", {})))
    if twice:
        raise ValueError(f"train.{twice[0]} is given twice (--{twice[0]} and --set "
                         f"train.{twice[0]}); give it once")
    sets.setdefault("train", {}).update(flags)
    run_flags = {"device": args.device,
                 "init": resolve_spec(args.init) if args.init else None,
                 "alexnet_weights": str(args.alexnet_weights) if args.alexnet_weights
                 else None}
    sets.setdefault("", {}).update({k: v for k, v in run_flags.items() if v is not None})
    if args.config is not None:
        if args.kind is not None:
            raise ValueError("--config fixes the model kind; leave out --kind (or --set "
                             "window.kind=oc|fc|ioc)")
        run = configure(read_config(args.config, "a run's config.json", RunConfig.from_dict),
                        sets)
        if args.data is not None:
            run = dataclasses.replace(run, data=args.data)
    else:
        if args.kind is None or args.data is None:
            raise ValueError("need --kind and --data (or --config RUN/config.json)")
        run = resolve(args.kind, args.preset, args.data, sets=sets)
    check_device(run.device)
    path = train(run, args.out, resume=args.resume)
    LOGGER.info(f"wrote {path} ({run.train.steps} steps; metrics in {args.out / 'metrics.jsonl'})")
    return 0


def cmd_evaluate(args: Namespace) -> int:
    from cueball.checkpoint import resolve_spec
    from cueball.dataset import BilliardsData
    from cueball.evaluate import check_disjoint, evaluate, physics_of, result_record, table_rows
    from cueball.fileio import write_json
    from cueball.predictors import get, inner_spec
    from cueball.suite import run_suite

    if args.suite:
        if args.model or args.data or args.sequences:
            raise ValueError("--suite chooses its own models and data: use --runs instead "
                             "of --model/--data/--sequences")
        check_writable(args.out, folder=True)
        summary = run_suite(args.out, args.runs, args.data_root, device=args.device)
        print((args.out / "table.md").read_text())
        if summary["missing"]:
            LOGGER.warning(f"skipped (no model): {', '.join(summary['missing'])}")
        LOGGER.info(f"wrote {args.out}/results.json, table.md and figure4_*.png "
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
    pred = get(args.model, device=args.device, physics=physics_of(data))
    if inner_spec(args.model) not in ("cv", "oracle"):
        check_disjoint(resolve_spec(inner_spec(args.model)), data)
    n = data.n_sequences if args.sequences is None else min(args.sequences, data.n_sequences)
    scores = evaluate(pred, data, range(n), progress=True)
    rec = result_record(args.model, str(args.data), scores, pred, data, n)
    write_json(args.out, rec)
    print("\n".join(table_rows({pred.kind: rec})))
    LOGGER.info(f"{n} sequences, {rec['at_rest']} target frames at rest left out; wrote "
                f"{args.out}")
    return 0


def cmd_imagine(args: Namespace) -> int:
    import numpy as np

    from cueball.families import sample_world
    from cueball.imagination import write_imagination
    from cueball.predictors import get

    check_writable(args.out, folder=True)
    pred = get(args.model, horizon=1, device=args.device)  # imagination uses t+1 only
    world = sample_world(args.family, args.balls, np.random.default_rng(args.seed))
    rec = write_imagination(
        pred, world, args.frames, args.out, gif=args.gif, progress=True,
        title=f"{pred.kind}: imagined (x) vs true (o), {args.family}, seed {args.seed}",
        config={"model": args.model, "family": args.family, "balls": args.balls,
                "frames": args.frames, "seed": args.seed})
    errors = rec["position_error_px"]
    print("position error (px): " + ", ".join(f"frame {k}: {v:.1f}" for k, v in errors.items()))
    LOGGER.info("wrote " + ", ".join(str(p) for p in rec["paths"]))
    return 0


def _plan_from_dict(doc: Any) -> PlanConfig:
    """The ``PlanConfig`` of a plan's JSON (its ``config``) or of a bare config dict."""
    from cueball.plan import PlanConfig

    d = doc.get("config", doc) if isinstance(doc, dict) else None
    d = {**d, "force_range": tuple(d["force_range"])} if "force_range" in d else d
    return PlanConfig(**d)


def plan_config(args: Namespace) -> PlanConfig:
    """The PlanConfig of ``cueball plan``: the task's default budget
    (:meth:`~cueball.plan.PlanConfig.for_task`) or ``--config``'s, then ``--set``, then the
    flags given."""
    from cueball.overrides import override, parse_sets
    from cueball.plan import PlanConfig

    cfg = PlanConfig.for_task(args.task or "reach")
    if args.config is not None:
        cfg = read_config(args.config, "a plan's JSON", _plan_from_dict)
    sets = parse_sets(args.set)
    if set(sets) - {""}:
        raise ValueError("plan's --set takes FIELD=VALUE (PlanConfig has no sections)")
    flags = {"task": args.task, "family": args.family, "horizon": args.horizon,
             "balls": args.balls, "population": args.population,
             "generations": args.generations, "time_weight": args.time_weight,
             "start": args.start, "patience": args.patience, "chunk": args.chunk}
    given = {k: v for k, v in flags.items() if v is not None}
    for name in ("horizon", "balls"):  # a new task: its own default horizon and balls
        if "task" in given and name not in given and name not in sets.get("", {}):
            given[name] = 0
    return override(cfg, {**sets.get("", {}), **given}, "plan")


def cmd_plan(args: Namespace) -> int:
    from cueball.figures import plan_figure
    from cueball.fileio import write_json
    from cueball.plan import plan_document, run_plan, summary_line
    from cueball.predictors import get

    if args.out.suffix != ".json":
        raise ValueError(f"--out must be a .json file, got {args.out}")
    if args.figure is not None and args.figure.suffix != ".png":
        raise ValueError(f"--figure must be a .png file, got {args.figure}")
    check_writable(args.out)
    if args.figure is not None:
        check_writable(args.figure)
    cfg = plan_config(args)
    # Imagination uses t+1 only: CV and the Oracle need predict no further.
    pred = None if args.model == "random" else get(args.model, horizon=1, device=args.device)
    method = "random" if pred is None else pred.kind
    res = run_plan(method, cfg, args.trials, args.seed, pred, progress=True,
                   keep_first=args.figure is not None, workers=args.workers,
                   threads=args.threads, lockstep=args.lockstep)
    write_json(args.out, plan_document(args.model, method, cfg, args.seed, res))
    if args.figure is not None:
        plan_figure(cfg, res["first"], args.figure, title=f"{cfg.task}, {method}, trial 0")
    print(f"{summary_line(cfg, method, res['summary'])}; wrote {args.out}")
    return 0


def cmd_demo(args: Namespace) -> int:
    from cueball.demo import DemoConfig, run_demo

    check_writable(args.out, folder=True)
    cfg = DemoConfig(model=args.model, family=args.family, balls=args.balls, seed=args.seed,
                     frames=args.frames, reach_shots=args.shots, device=args.device)
    run_demo(cfg, args.out, log=LOGGER.info)
    return 0


def cmd_reproduce(args: Namespace) -> int:
    from cueball.reproduce import reproduce

    only = None
    if args.stages is not None:
        only = [s.strip() for s in args.stages.split(",") if s.strip()]
    check_writable(args.out, folder=True)
    res = reproduce(args.out, args.preset, only, device=args.device)
    total = sum(res["stages"][n]["seconds"] for n in res["ran"])
    report = args.out / "report.md"
    LOGGER.info(f"ran {len(res['ran'])} stages ({total / 60:.1f} min), {len(res['skipped'])} up to "
          f"date" + (f"; report: {report}" if report.is_file() else ""))
    return 0


def cmd_serve(args: Namespace) -> int:
    from cueball.serve import ServeConfig, serve

    models = tuple(m.strip() for m in args.models.split(",") if m.strip())
    cfg = ServeConfig(host=args.host, port=args.port, models=models,
                      results=None if args.results is None else str(args.results),
                      device=args.device, workers=args.workers)
    serve(cfg)
    return 0
