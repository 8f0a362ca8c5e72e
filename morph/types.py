"""Type aliases of the public API, for annotations (modules using them start with
``from __future__ import annotations``, so nothing here is imported at run time but names)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from typing import TypeAlias

    import trimesh
    import warp as wp

    from .axis import Axis

#: A mesh as :func:`morph.io.load_mesh` takes it: a Trimesh, a mesh-file path or ``(vertices, faces)``.
MeshLike: TypeAlias = "trimesh.Trimesh | str | os.PathLike[str] | tuple[np.ndarray, np.ndarray]"

#: An axis as :func:`morph.axis.as_axis` takes it: an Axis, ``(m, 3)`` points or an axis-file path.
AxisLike: TypeAlias = "Axis | np.ndarray | Sequence[Sequence[float]] | str | os.PathLike[str]"

#: A Warp device or its name ("cpu", "cuda:0"); None picks CUDA when present, else the CPU.
DeviceLike: TypeAlias = "wp.Device | str | None"

#: One time, or a sequence of times, in [0, 1].
Times: TypeAlias = "float | Sequence[float] | np.ndarray"

__all__ = ["ArrayLike", "AxisLike", "DeviceLike", "MeshLike", "Times"]
