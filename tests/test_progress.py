"""Progress outside a terminal: plain lines a batch job's log shows."""

import io
import os
import subprocess
import sys

from cueball.progress import LineProgress, progress_bar


def test_lines_say_what_how_far_how_fast_and_how_long():
    p = LineProgress(400, "train oc", "step", initial=100, stream=io.StringIO(), every=1e9)
    p._t0 -= 10.0  # 10 s of work so far
    p.update(100)  # 200 of 400: 10 step/s, 20 s left
    p.set_postfix(loss="0.4100", val_loss="0.4500")
    line = p.line(p._t0 + 10.0)
    assert line == ("train oc: 200/400 step (50 %), 10 step/s, 20 s left; loss=0.4100, "
                    "val_loss=0.4500")
    assert "done in 10 s" in p.line(p._t0 + 10.0, done=True)


def test_a_file_gets_lines_a_terminal_gets_a_bar_and_disabled_is_silent():
    out = io.StringIO()
    with progress_bar(3, "plan reach oc", "shot", stream=out, every=0) as bar:
        for _ in range(3):
            bar.update(1)
    lines = out.getvalue().splitlines()
    assert len(lines) == 4 and lines[-1].startswith("plan reach oc: 3/3 shot (100 %)")
    quiet = io.StringIO()
    with progress_bar(3, "x", stream=quiet, enabled=False) as bar:
        bar.update(3)
    assert quiet.getvalue() == ""

    class Tty(io.StringIO):
        def isatty(self):
            return True

    assert not isinstance(progress_bar(3, "x", stream=Tty()), LineProgress)


def test_train_piped_to_a_log_prints_progress(tmp_path):
    from cueball.generate import GenerateConfig, generate

    generate(GenerateConfig(family="rect", balls=1, sequences=6, seed=3, min_frames=20,
                            max_frames=30), tmp_path / "d", workers=1)
    env = {**os.environ, "CUEBALL_PROGRESS_EVERY": "0", "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-m", "cueball", "train", "--kind", "oc", "--data",
                           str(tmp_path / "d"), "--preset", "debug", "--out",
                           str(tmp_path / "r")], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    lines = [x for x in done.stderr.splitlines() if x.startswith("train oc: ")]
    assert len(lines) >= 12  # one per step here, and the last one
    assert "step/s" in lines[3] and "left" in lines[3] and "loss=" in lines[-1]
    assert "val_loss=" in lines[-1] and "windows_per_s=" in lines[-1]
    assert lines[-1].startswith("train oc: 12/12 step (100 %)") and "done in" in lines[-1]
