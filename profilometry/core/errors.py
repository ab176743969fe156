"""Exceptions shared by the whole package.

Bad input raises :class:`InputError` (or a subclass) whose message is one line
that names the file or option and says what is wrong.  The command line turns
it into that line on stderr and exit status 2; anything else is an internal
error (exit status 1).

Library code does not know whether a value came from a command-line flag, an
``experiment.toml`` key or a Python call, so it raises :class:`ParameterError`
with the *Python parameter's* name (``dx_mm: must be positive, got 0``).  The
layer that does know re-words it with :func:`reword`: the CLI maps parameters
to flags (``--dx: must be positive, got 0``), the experiment loader to the key
and the file (``experiment.toml: [video] dx_mm = 0: must be positive, got 0``).
"""

from __future__ import annotations

import copy
import unicodedata
from collections.abc import Callable, Mapping

__all__ = ["InputError", "ConfigError", "BoardNotFoundError", "ParameterError", "reword", "printable"]


def printable(text) -> str:
    """``text`` safe to show on a terminal in one line: control and format characters escaped.

    Text read from a file (an HDF5 attribute, a TOML string, a file name) is
    data: a newline in it must not start a fake line, an escape sequence must
    not hide text or set the window title, a right-to-left mark must not turn
    what follows.  Every character of Unicode category C (control, format,
    surrogate, private, unassigned) and the line and paragraph separators is
    written as an escape (``\\x1b``, ``\\x0a``, ``\\u202e``).

    >>> printable("ok\\nprofilometry: error: fake\\x1b]0;title\\x07")
    'ok\\\\x0aprofilometry: error: fake\\\\x1b]0;title\\\\x07'
    """
    s = str(text)
    if s.isprintable():
        return s
    out = []
    for ch in s:
        if ch == " " or not (unicodedata.category(ch)[0] == "C" or unicodedata.category(ch) in ("Zl", "Zp")):
            out.append(ch)
        else:
            o = ord(ch)
            out.append(f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}" if o < 0x10000 else f"\\U{o:08x}")
    return "".join(out)


class InputError(ValueError):
    """Bad usage or bad input: a missing file, an unreadable frame, a bad value."""


class ConfigError(InputError):
    """A bad key or value in a configuration file (names the key and the file)."""


class BoardNotFoundError(InputError):
    """A calibration board could not be found in an image."""


class ParameterError(InputError):
    """A bad value of a named parameter of a library function.

    Parameters
    ----------
    param : str
        The Python parameter's name, as in the function's signature (``dx_mm``).
    problem : str
        What is wrong, one line without the name (``must be positive, got 0``).

    Attributes
    ----------
    param, problem : str
    where : str or None
        What the user wrote instead of ``param`` (a flag, a TOML key and its
        file), once :func:`reword` has named it; None until then.

    Examples
    --------
    >>> str(ParameterError("dx_mm", "must be positive, got 0"))
    'dx_mm: must be positive, got 0'
    """

    def __init__(self, param: str, problem: str):
        # args are (param, problem): the error copies and pickles (process pools, Dask) as it is
        super().__init__(param, problem)
        self.param = param
        self.problem = problem
        self.where: str | None = None

    def __str__(self) -> str:
        return f"{self.where or self.param}: {self.problem}"


def reword(exc: ParameterError, names: Mapping[str, str] | Callable[[str], str | None]) -> InputError:
    """The same error under the name the user wrote, where ``names`` knows it.

    Parameters
    ----------
    exc : ParameterError
    names : mapping or callable
        Python parameter name -> what the user wrote (``{"dx_mm": "--dx"}``), or a
        function returning it (None: not known here).

    Returns
    -------
    InputError
        A copy of ``exc`` (same type) whose message is ``"WHERE: problem"``; ``exc``
        itself when the parameter is not in ``names`` or when ``exc`` was already
        reworded (the innermost layer that knows the user's words wins: a value from
        ``experiment.toml`` keeps its key when the error passes the CLI).

    Examples
    --------
    >>> e = reword(ParameterError("dx_mm", "must be positive, got 0"), {"dx_mm": "--dx"})
    >>> str(e), e.param
    ('--dx: must be positive, got 0', 'dx_mm')
    >>> str(reword(e, {"dx_mm": "somewhere else"}))
    '--dx: must be positive, got 0'
    """
    if exc.where is not None:
        return exc
    where = names(exc.param) if callable(names) else names.get(exc.param)
    if where is None:
        return exc
    out = copy.copy(exc)
    out.where = where
    return out
