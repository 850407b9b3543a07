"""Copy a finished `cueball reproduce` folder's report and its small artefacts into the repo.

    python scripts/publish_results.py repro docs/results

Copies report.md, stages.json, the suite's table, results and Figure 4, the planning JSONs and
figures, and the imagination errors, preview GIFs and figures (not the datasets, checkpoints or
full-size MP4s), so the report's relative links keep working.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

PATTERNS = ("report.md", "stages.json", "suite/table.md", "suite/results.json", "suite/*.png",
            "plan/*.json", "plan/*.png", "imagine/errors.json", "imagine/*/imagination.gif",
            "imagine/*/trajectories.png")


def publish(src: Path, dst: Path) -> list[Path]:
    if not (src / "report.md").is_file():
        raise SystemExit(f"{src} has no report.md: run `cueball reproduce` to the end first")
    copied = []
    for pattern in PATTERNS:
        for path in sorted(src.glob(pattern)):
            out = dst / path.relative_to(src)
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, out)
            copied.append(out)
    return copied


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    files = publish(Path(sys.argv[1]), Path(sys.argv[2]))
    size = sum(f.stat().st_size for f in files)
    print(f"copied {len(files)} files ({size / 1e6:.1f} MB) into {sys.argv[2]}")
