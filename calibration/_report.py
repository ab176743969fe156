"""A tiny reporter: warnings about skipped inputs go to the ``calibration`` logger (stderr by default)."""

from __future__ import annotations

import logging

__all__ = ["logger", "warn"]

logger = logging.getLogger("calibration")


def warn(message: str) -> None:
    """Report a skipped file or a doubtful result (one line) on the ``calibration`` logger."""
    logger.warning(message)
