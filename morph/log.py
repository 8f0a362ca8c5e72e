"""The library's logger, ``axismorph``: silent unless the application configures logging
(``logging.basicConfig(level=logging.DEBUG)``, or ``morph --verbose``)."""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from . import _entry

logger = logging.getLogger("axismorph")
logger.addHandler(logging.NullHandler())

#: The innermost step a KeyboardInterrupt went through (``None`` until one does), so that the
#: command line can say what was interrupted; :func:`interrupted_step` reads it.
_interrupted = {"step": None}


@contextmanager
def timed(step: str, level: int = logging.DEBUG, **fields: Any) -> Iterator[dict[str, Any]]:
    """Log ``"<step> took <seconds> s (key=value, ...)"`` at ``level`` when the block ends
    without an error. The block gets ``fields`` as a dict and may add to it what it learns."""
    if _entry.received() is not None:  # a signal whose KeyboardInterrupt an import swallowed
        raise KeyboardInterrupt
    start = time.perf_counter()
    try:
        yield fields
    except KeyboardInterrupt:
        if _interrupted["step"] is None:
            _interrupted["step"] = step
        raise
    if logger.isEnabledFor(level):
        extra = ", ".join(f"{key}={value}" for key, value in fields.items())
        logger.log(level, "%s took %.3f s%s", step, time.perf_counter() - start, f" ({extra})" if extra else "")


@contextmanager
def to_stderr(level: int = logging.DEBUG) -> Iterator[logging.Handler]:
    """Within the block, this logger's records of ``level`` and above also go to ``sys.stderr``."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("morph: %(message)s"))
    handler.setLevel(level)
    saved = logger.level
    logger.addHandler(handler)
    logger.setLevel(level if saved == logging.NOTSET else min(saved, level))
    try:
        yield handler
    finally:
        logger.removeHandler(handler)
        logger.setLevel(saved)


def interrupted_step(reset: bool = False) -> str | None:
    """The innermost :func:`timed` step the last KeyboardInterrupt went through, or None;
    ``reset`` forgets it (before a new run)."""
    step = _interrupted["step"]
    if reset:
        _interrupted["step"] = None
    return step
