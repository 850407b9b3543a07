"""Regenerate tests/golden/datasets.json: fingerprints of a 20-sequence dataset per family.

Run this only when a change to sampling or physics is intended; the golden test fails on any
other change. Usage: python scripts/make_golden.py
"""

from __future__ import annotations

import json
from pathlib import Path

from cueball.dataformat import fingerprint
from cueball.generate import generate_golden

OUT = Path(__file__).resolve().parent.parent / "tests" / "golden" / "datasets.json"


def main() -> None:
    data = {family: fingerprint(seqs) for family, seqs in generate_golden().items()}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
