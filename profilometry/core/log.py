"""Logging: library modules log, the command line decides what reaches the terminal.

Every module that reports something takes a logger of its own name
(``logger = get_logger(__name__)``) and never prints.  A command line shows
the package's messages on stderr for the duration of a command with
:func:`log_to_stderr` (one prefix, the level it chooses).

Where nothing shows them (a script that set up no console logging), warnings
still reach stderr, as :data:`logging.lastResort` would show them: a fallback
handler on the ``profilometry`` logger writes WARNING and above to stderr
unless a handler on the way up already writes to the terminal.  Unlike
``lastResort`` it does not stand back for handlers that only capture (a log
file, pytest's capture), so a warning is never lost and never shown twice.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Iterator, Sequence

from tqdm.auto import tqdm

__all__ = ["get_logger", "log_to_stderr", "StderrHandler", "PACKAGE"]

PACKAGE = "profilometry"


class StderrHandler(logging.Handler):
    """Records as lines on the current ``sys.stderr`` (looked up at each record), above any progress bar."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # noqa: BLE001 - logging must never raise
            self.handleError(record)


def _writes_to_terminal(h: logging.Handler) -> bool:
    if isinstance(h, StderrHandler):
        return True
    stream = getattr(h, "stream", None)
    return isinstance(h, logging.StreamHandler) and stream is not None and any(
        stream is s for s in (sys.stderr, sys.stdout, sys.__stderr__, sys.__stdout__))


class _Fallback(logging.Handler):
    """WARNING and above on stderr where no other handler on the way up shows them on the terminal."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.setFormatter(logging.Formatter(f"{PACKAGE}: %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        lg: logging.Logger | None = logging.getLogger(record.name)
        while lg is not None:
            if any(h is not self and _writes_to_terminal(h) and record.levelno >= h.level for h in lg.handlers):
                return
            lg = lg.parent if lg.propagate else None
        try:
            sys.stderr.write(self.format(record) + "\n")
        except Exception:  # noqa: BLE001
            self.handleError(record)


_FALLBACK = _Fallback()


def get_logger(name: str) -> logging.Logger:
    """The logger of a module of the package (``get_logger(__name__)``), the stderr fallback in place."""
    package = logging.getLogger(PACKAGE)
    if _FALLBACK not in package.handlers:
        package.addHandler(_FALLBACK)
    return logging.getLogger(name)


class _LevelFormatter(logging.Formatter):
    """``PREFIX: message`` for information, ``PREFIX: warning: message`` (or ``error:``) above."""

    def __init__(self, prefix: str):
        super().__init__()
        self.prefix = prefix

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        if record.levelno >= logging.WARNING:
            text = f"{'error' if record.levelno >= logging.ERROR else 'warning'}: {text}"
        return f"{self.prefix}: {text}" if self.prefix else text


@contextlib.contextmanager
def log_to_stderr(prefix: str, *, level: int = logging.INFO, names: Sequence[str] = (PACKAGE,)) -> Iterator[logging.Handler]:
    """Show the loggers ``names`` (and their children) on stderr at ``level`` and above while the block runs.

    For command lines: ``with log_to_stderr("profilometry extract", level=logging.WARNING if quiet else logging.INFO):``.
    The loggers' levels and handlers are restored afterwards.
    """
    handler = StderrHandler(level)
    handler.setFormatter(_LevelFormatter(prefix))
    loggers = [get_logger(n) for n in names]
    old = [lg.level for lg in loggers]
    # a logger already shown on the terminal (the command dispatcher's handler) only gets the level: one line per record
    added = [lg for lg in loggers if not any(_writes_to_terminal(h) for h in lg.handlers)]
    for lg in loggers:
        if lg in added:
            lg.addHandler(handler)
        lg.setLevel(min(level, lg.getEffectiveLevel()))
    try:
        yield handler
    finally:
        for lg, lv in zip(loggers, old):
            if lg in added:
                lg.removeHandler(handler)
            lg.setLevel(lv)
