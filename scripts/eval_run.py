"""Score a training run's final model against CV on the run's own validation split (held-out
sequences of its training data; `cueball evaluate` scores on the standard test sets):
python scripts/eval_run.py RUN_DIR [N_SEQUENCES]"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from cueball.evaluate import evaluate_run, table_rows


def main() -> None:
    run_dir = Path(sys.argv[1])
    n = int(sys.argv[2]) if len(sys.argv) > 2 else None
    res = evaluate_run(run_dir, n)
    seqs = res.pop("sequences")
    print(f"{len(seqs)} validation sequences of {run_dir}")
    print("\n".join(table_rows(res)))
    (run_dir / "eval_provisional.json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
