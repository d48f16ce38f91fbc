"""Logging for the command line: the package's records (loggers ``swarmsearch_env.*``) to stderr.

The library only creates loggers (e.g. ``swarmsearch_env.backends.proxy`` for
what a real robot's proxy does); a program that uses it configures logging as
it likes. ``swarmsearch run`` and ``swarmsearch emulate`` call
:func:`configure_logging` with their ``--log-level``.
"""

from __future__ import annotations

import logging
import sys

__all__ = ["LOG_LEVELS", "configure_logging"]

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")
_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


class _StderrHandler(logging.StreamHandler):
    """Writes to the sys.stderr of the moment (a test or a caller may replace it)."""

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stderr  # under the handler's lock, as emit always is
        super().emit(record)


def configure_logging(level: str) -> None:
    """Log the package's records at ``level`` (one of :data:`LOG_LEVELS`) and above to stderr.

    Other libraries' loggers are left alone; calling it again changes the level only.

    Args:
        level: "DEBUG", "INFO", "WARNING" or "ERROR".

    Raises:
        ValueError: for a level not in :data:`LOG_LEVELS`.
    """
    if level not in LOG_LEVELS:
        raise ValueError(f"log level must be one of {', '.join(LOG_LEVELS)}, got {level!r}")
    logger = logging.getLogger("swarmsearch_env")
    logger.setLevel(level)
    if not any(isinstance(h, _StderrHandler) for h in logger.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter(_FORMAT))
        logger.addHandler(handler)
