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

from collections.abc import Callable, Mapping

__all__ = ["InputError", "ConfigError", "BoardNotFoundError", "ParameterError", "reword"]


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

    Examples
    --------
    >>> str(ParameterError("dx_mm", "must be positive, got 0"))
    'dx_mm: must be positive, got 0'
    """

    def __init__(self, param: str, problem: str):
        self.param = param
        self.problem = problem
        super().__init__(f"{param}: {problem}")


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
        ``"WHERE: problem"``, or ``exc`` itself when the parameter is not in ``names``.

    Examples
    --------
    >>> str(reword(ParameterError("dx_mm", "must be positive, got 0"), {"dx_mm": "--dx"}))
    '--dx: must be positive, got 0'
    """
    where = names(exc.param) if callable(names) else names.get(exc.param)
    if where is None:
        return exc
    out = type(exc)(exc.param, exc.problem)
    out.args = (f"{where}: {exc.problem}",)
    return out
