"""The API reference (pdoc) of every public module, generated from the docstrings.

    python scripts/build_docs.py [OUT]    # default build/api; `make docs` runs it

Fails (exit 1), naming each, on any warning pdoc raises while it reads the modules (a name in
an ``__all__`` that does not exist, a module that cannot be imported, a docstring it cannot
parse), so CI keeps the reference whole. Modules of an optional extra are documented when the
extra is installed and listed as skipped otherwise.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import warnings
from pathlib import Path

PRIVATE = ("cueball.__main__", "cueball.cli", "cueball.commands")
"""Modules that are the command line's own (``cueball --help`` documents them)."""


def modules() -> tuple[list[str], list[str]]:
    """The public modules that import here, and those skipped for a missing extra."""
    import cueball

    found, skipped = ["cueball"], []
    for info in pkgutil.walk_packages(cueball.__path__, "cueball."):
        if info.name in PRIVATE:
            continue
        try:
            importlib.import_module(info.name)
        except ModuleNotFoundError as exc:  # an optional extra (gym, rl, serve)
            skipped.append(f"{info.name} ({exc.name} missing)")
            continue
        found.append(info.name)
    return found, skipped


def main(argv: list[str]) -> int:
    import pdoc

    out = Path(argv[0] if argv else "build/api")
    names, skipped = modules()
    pdoc.render.configure(docformat="restructuredtext", footer_text="cueball API reference")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pdoc.pdoc(*names, output_directory=out)
    ours = [w for w in caught if "pdoc" in w.filename or "cueball" in str(w.message)]
    for w in ours:
        print(f"build_docs: warning: {w.message}", file=sys.stderr)
    print(f"wrote {out}/index.html: {len(names)} modules"
          + (f"; skipped {', '.join(skipped)}" if skipped else ""))
    return 1 if ours else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
