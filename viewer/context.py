"""The one factory of OpenGL contexts, and the check that turns GL errors into exceptions."""

import functools

import moderngl

#: Context backends :func:`create_context` accepts: ``"egl"`` (headless, Mesa llvmpipe where
#: there is no GPU) or ``None`` for moderngl's default standalone backend of the platform.
BACKENDS = ("egl", None)

#: Oldest GL version the shaders need (geometry shaders, ``#version 330``).
REQUIRED_GL = 330


class ViewerError(RuntimeError):
    """Rendering failed: no context could be created, or OpenGL reported an error."""


class GLError(ViewerError):
    """OpenGL reported an error (``ctx.error`` was not ``GL_NO_ERROR``)."""


def create_context(backend="egl"):
    """A standalone moderngl context (OpenGL 3.3 core or later).

    Every context of the viewer is made here. ``backend`` is ``"egl"`` (headless, the
    default) or ``None`` (moderngl's default for the platform, e.g. GLX on X11). Raises
    ValueError for another backend and :class:`ViewerError` when no context can be made.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    settings = {"backend": backend} if backend is not None else {}
    try:
        return moderngl.create_context(standalone=True, require=REQUIRED_GL, **settings)
    except Exception as exc:  # moderngl and glcontext raise several unrelated types
        raise ViewerError(f"cannot create an OpenGL {REQUIRED_GL // 100}.{REQUIRED_GL % 100 // 10} context "
                          f"with backend {backend!r}: {exc}") from exc


def check_gl(ctx, what):
    """Raise :class:`GLError` naming ``what`` when OpenGL has recorded an error on ``ctx``."""
    error = ctx.error
    if error != "GL_NO_ERROR":
        raise GLError(f"OpenGL error {error} after {what}")


@functools.lru_cache(maxsize=None)
def context_available(backend="egl"):
    """``(True, "")`` when a context can be created with ``backend``, else ``(False, reason)``.

    Tried once per backend and process; for tests and benchmarks to skip with the reason.
    """
    try:
        ctx = create_context(backend)
    except ViewerError as exc:
        return False, str(exc)
    ctx.release()
    return True, ""
