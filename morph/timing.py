"""Frame times of an animation: how many frames, how the morph time runs through them
(easing) and how long it rests at each key (holds).

A frame's morph time is ``ease(u)`` for its fraction ``u`` of the run, evenly spaced from 0
to 1; a hold repeats each key's time (0 and 1 for a :class:`morph.Morph`, every key of a
:class:`morph.Sequence`) on that many more frames where the run reaches it. With the
defaults (linear, no hold) the times are ``np.linspace(0, 1, frames)``, as they always were.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError

#: Easing curves ``[0, 1] -> [0, 1]`` by name: ``smooth`` starts and stops at rest
#: (smoothstep, ``3u² - 2u³``), ``in`` starts at rest (``u²``), ``out`` stops at rest (``1 - (1 - u)²``).
EASES = {
    "linear": lambda u: u,
    "smooth": lambda u: u * u * (3.0 - 2.0 * u),
    "in": lambda u: u * u,
    "out": lambda u: 1.0 - (1.0 - u) * (1.0 - u),
}

#: Frames per second of an animation unless told otherwise.
DEFAULT_FPS = 24.0
#: Frames of a run given neither frames nor seconds.
DEFAULT_FRAMES = 11


def check_fps(fps) -> float:
    """``fps`` as a positive finite float; InputError otherwise."""
    try:
        value = float(fps)
    except (TypeError, ValueError):
        raise InputError(f"fps must be a positive number, got {fps!r}") from None
    if not (np.isfinite(value) and value > 0.0):
        raise InputError(f"fps must be a positive, finite number, got {fps}")
    return value


def eased(times, ease: str = "linear") -> np.ndarray:
    """``(T,) float64`` the ease ``ease`` (a name of :data:`EASES`) of times in [0, 1]."""
    if ease not in EASES:
        raise InputError(f"ease must be one of {', '.join(EASES)}, got {ease!r}")
    t = np.asarray(times, dtype=np.float64)
    return t if ease == "linear" else EASES[ease](t)


def held(times, hold: int = 0, keys=(0.0, 1.0)) -> np.ndarray:
    """``times (T,)``, non-decreasing, with each key's time inserted ``hold`` more times where
    the run reaches it (after the last frame before it), so that the animation rests there
    for ``hold`` frames. Raises InputError for a negative or fractional hold, or times that
    go back while holds are asked for."""
    hold = _whole(hold, "hold")
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if hold == 0:
        return t
    if np.any(np.diff(t) < 0.0):
        raise InputError("holds need times that never go back; pass increasing times or no hold")
    keys = np.asarray(keys, dtype=np.float64)
    at = np.searchsorted(t, keys, side="left")
    return np.insert(t, np.repeat(at, hold), np.repeat(keys, hold))


def _whole(value, name):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise InputError(f"{name} must be a whole number of frames, 0 or more, got {value!r}")
    return int(value)


def _run_frames(frames, seconds, fps):
    """Frames of the run from t = 0 to 1 (before holds), checked."""
    if frames is not None and seconds is not None:
        raise InputError("give the number of frames or the seconds, not both (--frames or --seconds)")
    if seconds is not None:
        try:
            seconds = float(seconds)
        except (TypeError, ValueError):
            raise InputError(f"seconds must be a positive number, got {seconds!r}") from None
        if not (np.isfinite(seconds) and seconds > 0.0):
            raise InputError(f"seconds must be a positive, finite number, got {seconds}")
        return round(seconds * check_fps(fps)) + 1
    count = DEFAULT_FRAMES if frames is None else frames
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)):
        raise InputError(f"frames must be a whole number, got {count!r}")
    if count < 1:
        raise InputError(f"--frames must be at least 1, got {count}")
    return int(count)


def frame_count(frames: int | None = None, seconds: float | None = None, fps: float = DEFAULT_FPS, hold: int = 0,
                keys=(0.0, 1.0)) -> int:
    """How many frames :func:`frame_times` makes, without making them (to refuse a run
    that will not fit before anything is allocated); raises as it does."""
    return _run_frames(frames, seconds, fps) + _whole(hold, "hold") * len(keys)


def frame_times(frames: int | None = None, seconds: float | None = None, fps: float = DEFAULT_FPS,
                ease: str = "linear", hold: int = 0, keys=(0.0, 1.0)) -> np.ndarray:
    """``(T,) float64`` morph times of an animation's frames, in [0, 1].

    Parameters
    ----------
    frames : frames of the run from t = 0 to t = 1 (before holds); default
        :data:`DEFAULT_FRAMES`, or from ``seconds``
    seconds : the run's length: ``round(seconds * fps) + 1`` frames, the first at 0 s and the
        last at ``seconds`` (give frames or seconds, not both)
    fps : frames per second (only with ``seconds``; exports take it too)
    ease : "linear" (default), "smooth", "in" or "out" (:data:`EASES`)
    hold : frames added at each key, where the animation rests (0 by default)
    keys : the key times held at: ``(0, 1)`` for a Morph, ``Sequence.keys`` for a Sequence

    A single frame is t = 0. Raises InputError for frames below 1, seconds that are not
    positive, both frames and seconds, a bad fps, ease or hold.
    """
    count = _run_frames(frames, seconds, fps)
    check_fps(fps)
    u = np.linspace(0.0, 1.0, count) if count > 1 else np.zeros(1)
    return held(eased(u, ease), hold, keys)
