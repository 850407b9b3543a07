"""Smoke tests that run the real ``cueball`` entry points."""

import json
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
import pytest

from cueball.cli import main
from cueball.world import Table, World


def test_simulate_writes_a_video_and_a_sidecar(tmp_path):
    out = tmp_path / "sim.mp4"
    assert main(["simulate", "--family", "polygon", "--balls", "3", "--frames", "30",
                 "--seed", "1", "--out", str(out)]) == 0
    reader = imageio.get_reader(out)
    frames = [f for f in reader]
    assert len(frames) == 31
    assert frames[0].ndim == 3 and frames[0].shape[2] == 3
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["config"]["seed"] == 1 and meta["config"]["frames"] == 30
    world = World.from_dict(meta["world"])
    assert world.n_balls == 3 and world.table.n_vertices >= 5
    # Nothing else (no temporary files) is left behind; outputs are not private to root.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim.json", "sim.mp4"]
    assert out.stat().st_mode & 0o044


def test_simulate_gif_from_a_world_file(tmp_path):
    world = World(Table.rectangle(300, 300), [[100.0, 150.0]], forces=[[80000.0, 0.0]],
                  ball_colors=[[1.0, 0.0, 0.0]])
    path = tmp_path / "w.json"
    path.write_text(world.to_json())
    out = tmp_path / "sim.gif"
    assert main(["simulate", "--world", str(path), "--frames", "12", "--out", str(out)]) == 0
    frames = imageio.mimread(out)
    assert len(frames) == 13
    meta = json.loads(out.with_suffix(".json").read_text())
    assert World.from_dict(meta["world"]) == world
    # 10 px/frame to the right from x = 100: x = 220 at frame 12, no collision yet.
    assert np.allclose(meta["final_positions"], [[220.0, 150.0]])
    # The ball is red where it should be in the last frame (world px -> image px: +30 band).
    last = np.asarray(frames[-1])[..., :3].astype(float)
    assert last[150 + 30, 220 + 30, 0] > 200 and last[150 + 30, 220 + 30, 1] < 60


@pytest.mark.parametrize(
    "args, message",
    [
        (["--out", "x.avi"], "must end in"),
        (["--world", "missing.json"], "does not exist"),
        (["--friction", "1.5"], "friction"),
    ],
)
def test_simulate_bad_arguments_are_clear_errors(tmp_path, capsys, args, message):
    assert main(["simulate", "--frames", "2", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_simulate_bad_world_file(tmp_path, capsys):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"table": {"vertices": [[0, 0], [1, 0]]}, "positions": [[0, 0]]}))
    assert main(["simulate", "--world", str(path), "--out", str(tmp_path / "o.mp4")]) == 2
    assert "3 to 256 vertices" in capsys.readouterr().err


def test_argparse_rejects_bad_numbers(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--balls", "0"])
    assert exc.value.code == 2 and "positive integer" in capsys.readouterr().err


def test_python_dash_m_entry_point():
    out = subprocess.run([sys.executable, "-m", "cueball", "--version"], capture_output=True,
                         text=True, check=True)
    assert out.stdout.startswith("cueball ")


def test_train_kinds_are_the_model_kinds():
    """cli.py spells the kinds without importing torch; they must be ``models.KINDS``."""
    from cueball.cli import build_parser
    from cueball.models import KINDS

    train = build_parser()._subparsers._group_actions[0].choices["train"]
    kind = next(a for a in train._actions if "--kind" in a.option_strings)
    assert tuple(kind.choices) == KINDS


@pytest.mark.parametrize(("old", "new", "value"), [
    (["simulate", "--worlds"], "--family", "polygon"),
    (["train", "--model"], "--kind", "fc"),
])
def test_old_option_names_still_work_and_say_the_new_one(capsys, old, new, value):
    from cueball.cli import build_parser

    args = build_parser().parse_args([*old, value, *(["--out", "x"] if old[0] == "train" else [])])
    assert getattr(args, new.lstrip("-")) == value
    assert f"{old[1]} is now called {new}" in capsys.readouterr().err
    helptext = build_parser()._subparsers._group_actions[0].choices[old[0]].format_help()
    assert new in helptext and old[1] + " " not in helptext


def test_the_old_task_name_hit_plans_intercept(capsys):
    from cueball.cli import build_parser

    args = build_parser().parse_args(["plan", "--task", "hit", "--model", "cv", "--out", "x"])
    assert args.task == "intercept"
    assert "now called 'intercept'" in capsys.readouterr().err


def test_every_option_with_a_default_says_it_in_help():
    """Issue 32: ``--help`` shows every default (an option without one, a flag, or a hidden old
    name aside)."""
    import argparse

    from cueball.cli import build_parser

    missing = []
    for name, sub in build_parser()._subparsers._group_actions[0].choices.items():
        formatter = sub.formatter_class(prog=name)
        for a in sub._actions:
            if (not a.option_strings or a.help == argparse.SUPPRESS or a.nargs == 0
                    or a.default in (None, argparse.SUPPRESS)):
                continue
            if not a.help or "default" not in formatter._get_help_string(a):
                missing.append(f"{name} {a.option_strings[0]}")
        assert "(default: 8000)" in sub.format_help() or name != "serve" or \
            "port (default 8000)" in sub.format_help()
    assert not missing, missing


def test_the_parser_imports_neither_torch_nor_a_web_framework():
    """``cueball --version`` and ``cueball CMD --help`` stay fast (issue 32): building the
    parser, and --version, import no torch, fastapi or pydantic."""
    code = ("import sys; from cueball.cli import build_parser; build_parser(); "
            "heavy = [m for m in ('torch', 'fastapi', 'pydantic', 'matplotlib') "
            "if m in sys.modules]; print(heavy); sys.exit(1 if heavy else 0)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_parsers_spelled_constants_match_their_modules():
    from cueball import cli, reproduce, train
    from cueball.plan import PlanConfig

    assert cli.TRAIN_PRESETS == tuple(train.PRESETS)
    assert cli.REPRODUCE_PRESETS == tuple(reproduce.PRESETS)
    assert cli.REPRODUCE_GROUPS == tuple(reproduce.GROUPS)
    assert cli.PLAN_DEFAULTS == {k: getattr(PlanConfig, k) for k in cli.PLAN_DEFAULTS}


@pytest.mark.parametrize(("flags", "wrote", "debug"), [
    ([], True, False), (["--quiet"], False, False), (["-q"], False, False),
    (["--verbose"], True, True), (["AFTER", "--verbose"], True, True),
    (["AFTER", "-q"], False, False)])
def test_quiet_and_verbose_set_what_the_log_says(tmp_path, capsys, flags, wrote, debug):
    """``--quiet`` / ``--verbose`` (before or after the command) set the ``cueball`` logger's
    level: the 'wrote' line (stderr) shows by default and with --verbose, the debug line with
    --verbose only, and the output is written whatever the level."""
    out = tmp_path / "a.gif"
    cmd = ["simulate", "--balls", "1", "--frames", "3", "--out", str(out)]
    argv = ([*cmd, *flags[1:]] if flags[:1] == ["AFTER"] else [*flags, *cmd])
    assert main(argv) == 0 and out.is_file()
    err = capsys.readouterr().err
    assert ("wrote " in err) == wrote and ("cueball 0." in err) == debug
    with pytest.raises(SystemExit):
        main(["--quiet", "--verbose", "simulate"])  # one or the other
    main(["--quiet", "simulate", "--balls", "1", "--frames", "2", "--out", str(out)])
    assert "error: " in capsys.readouterr().err  # an error shows even when quiet (it exists)


def test_errors_carry_no_ansi_escapes_off_a_terminal(tmp_path, capsys, monkeypatch):
    """An error whose text a library coloured reaches a log file (stderr not a terminal) as
    plain text; Python warnings go through the same handler."""
    import logging

    import cueball.cli as cli
    from cueball.logs import strip_ansi

    def coloured(args):
        # what logging.captureWarnings does with a warning (pytest records real ones itself)
        logging.getLogger("py.warnings").warning("\x1b[33mWARN: a coloured library warning\x1b[0m")
        raise ValueError("\x1b[31mbad\x1b[0m thing \x1b[1;4mhere\x1b[0m")

    parser = cli.build_parser
    monkeypatch.setattr(cli, "build_parser", lambda: _with_func(parser(), coloured))
    assert main(["simulate", "--out", str(tmp_path / "x.mp4")]) == 2
    err = capsys.readouterr().err
    assert "\x1b" not in err and "cueball simulate: error: bad thing here" in err
    assert "WARN: a coloured library warning" in err
    assert strip_ansi("\x1b[2K\x1b[1;32mdone\x1b[0m \x1b7x") == "done x"


def _with_func(parser, func):
    sub = parser._subparsers._group_actions[0].choices["simulate"]
    sub.set_defaults(func=func)
    return parser


def test_serve_follows_the_verbosity():
    from cueball.logs import configure, uvicorn_level

    for v, level in ((-1, "error"), (0, "warning"), (1, "info")):
        configure(v)
        assert uvicorn_level() == level
    configure(0)
    with pytest.raises(ValueError, match="verbosity"):
        configure(3)
