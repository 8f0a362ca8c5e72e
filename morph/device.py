"""Warp start-up and device choice, in one place."""

import functools

import warp as wp

from .errors import InputError


# Warp's start-up banner and per-module compile lines are noise to users of a library.
wp.config.log_level = wp.LOG_ERROR


@functools.lru_cache(maxsize=None)
def _init():
    wp.init()
    return True


def resolve(device=None):
    """A Warp device: ``None`` picks CUDA when Warp sees a GPU, else the CPU.

    Raises InputError for a device Warp does not know (e.g. "cuda" on a machine without one).
    """
    _init()
    if device is None:
        return wp.get_device("cuda" if wp.is_cuda_available() else "cpu")
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError) as exc:
        raise InputError(f"unknown or unavailable device {device!r}: {exc}; use 'cpu' or None") from None
