"""What the command line says while it works: Python ``logging`` under the ``cueball`` logger.

``cueball --quiet`` shows warnings and errors only (no progress, no "wrote ..." lines),
``--verbose`` adds debug lines; the default shows progress and one line per output written.
Results a command exists to print (an evaluation table) go to stdout whatever the level; log
lines go to stderr. Where stderr is not a terminal, ANSI escape sequences are stripped from
every line (some libraries colour their warnings unconditionally), so a log file or a CI page
holds plain text. Python warnings are routed through the same handler.

A library user configures ``logging.getLogger("cueball")`` as any other logger; nothing here
runs until :func:`configure` is called.
"""

from __future__ import annotations

import logging
import re
import sys

__all__ = ["LOGGER", "LEVELS", "configure", "quiet", "strip_ansi", "uvicorn_level"]

LOGGER = logging.getLogger("cueball")
LEVELS = {-1: logging.WARNING, 0: logging.INFO, 1: logging.DEBUG}
"""Verbosity (``--quiet`` -1, default 0, ``--verbose`` 1) -> logging level."""

_ANSI = re.compile(r"\x1b\[[0-?]*[ -/]*[@-~]"  # CSI: colours, cursor moves
                   r"|\x1b\][^\x07\x1b]*(?:\x07|\x1b\\)"  # OSC: titles, links
                   r"|\x1b[ -/]*[0-~]")  # the two-character escapes
_state = {"verbosity": 0}


def strip_ansi(text: str) -> str:
    """``text`` without ANSI escape sequences (colours, cursor moves)."""
    return _ANSI.sub("", text)


class _StderrHandler(logging.StreamHandler):
    """Writes to the *current* ``sys.stderr`` (which tests and notebooks replace), one plain
    line per record where it is not a terminal."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):  # noqa: D102 - logging.StreamHandler's attribute
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        try:
            tty = sys.stderr.isatty()
        except (AttributeError, ValueError):
            tty = False
        return text if tty else strip_ansi(text)


def configure(verbosity: int = 0) -> None:
    """Set the command line's log level (see the module docstring): one handler on the
    ``cueball`` logger and on Python's warnings, replacing any an earlier call made."""
    if verbosity not in LEVELS:
        raise ValueError(f"verbosity must be one of {sorted(LEVELS)}, got {verbosity!r}")
    _state["verbosity"] = verbosity
    logging.captureWarnings(True)
    for name in ("cueball", "py.warnings"):
        logger = logging.getLogger(name)
        for h in [h for h in logger.handlers if isinstance(h, _StderrHandler)]:
            logger.removeHandler(h)
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
        logger.setLevel(LEVELS[verbosity])
        logger.propagate = False


def quiet() -> bool:
    """Whether ``--quiet`` was asked for (progress bars then stay silent)."""
    return _state["verbosity"] < 0


def uvicorn_level() -> str:
    """``cueball serve``'s uvicorn log level at the current verbosity: its access lines show
    with ``--verbose`` only."""
    return {-1: "error", 0: "warning", 1: "info"}[_state["verbosity"]]
