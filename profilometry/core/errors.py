"""Exceptions shared by the whole package.

Bad input raises :class:`InputError` (or a subclass) whose message is one line
that names the file or option and says what is wrong.  The command line turns
it into that line on stderr and exit status 2; anything else is an internal
error (exit status 1).
"""

__all__ = ["InputError", "ConfigError", "BoardNotFoundError"]


class InputError(ValueError):
    """Bad usage or bad input: a missing file, an unreadable frame, a bad value."""


class ConfigError(InputError):
    """A bad key or value in a configuration file (names the key and the file)."""


class BoardNotFoundError(InputError):
    """A calibration board could not be found in an image."""
