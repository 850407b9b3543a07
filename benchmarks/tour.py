"""The README's 5-minute tour, timed command by command (issue 32, item 5: honest timings).

Runs each command of README.md's "A 5-minute tour" in a temporary folder, as written, and
prints its wall seconds and the total; ``--busy`` runs them beside one spinning CPU process
(what "other work on the machine" does to them) and prints both runs side by side with the
ratio.

    python benchmarks/tour.py            # alone
    python benchmarks/tour.py --busy     # alone, then beside a busy process

Run it alone: nothing else may use the CPU while it measures.
"""

from __future__ import annotations

import argparse
import re
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def tour_commands() -> list[list[str]]:
    """The tour's commands, parsed from the README's first code block after its heading."""
    text = README.read_text()
    section = text[text.index("## A 5-minute tour"):]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    lines = block.replace("\\\n", " ").splitlines()
    return [shlex.split(line) for line in lines if line.strip().startswith("cueball ")]


def run_tour(where: Path) -> list[float]:
    """Wall seconds of each tour command, run in ``where`` with this Python's cueball."""
    times = []
    for cmd in tour_commands():
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "cueball", "--quiet", *cmd[1:]], cwd=where,
                       check=True)
        times.append(time.perf_counter() - t0)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--busy", action="store_true", help="also beside a busy process")
    args = parser.parse_args()
    cmds = tour_commands()
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("alone", "busy"):
            Path(tmp, name).mkdir()
        alone, busy = run_tour(Path(tmp) / "alone"), None
        if args.busy:
            spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
            try:
                busy = run_tour(Path(tmp) / "busy")
            finally:
                spinner.kill()
                spinner.wait()
    print(f"{'command':60} {'alone s':>8}" + (f" {'busy s':>8} {'ratio':>6}" if busy else ""))
    for i, cmd in enumerate(cmds):
        line = f"{' '.join(cmd[:3])[:60]:60} {alone[i]:8.1f}"
        if busy:
            line += f" {busy[i]:8.1f} {busy[i] / alone[i]:6.2f}"
        print(line)
    total = f"{'total':60} {sum(alone):8.1f}"
    if busy:
        total += f" {sum(busy):8.1f} {sum(busy) / sum(alone):6.2f}"
    print(total)


if __name__ == "__main__":
    main()
