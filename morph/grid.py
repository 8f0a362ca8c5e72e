"""The sampling grid: one latitude-longitude net from the start pole to the end pole."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import constants
from .errors import InputError

#: Sheet codes used in ``Grid.sheet`` and in :class:`morph.SamplingError` reports.
START_CAP, CYLINDER, END_CAP = 0, 1, 2
SHEET_NAMES = ("start cap", "cylinder", "end cap")


@dataclass(frozen=True)
class Grid:
    """Resolution of the sampling: ``sections`` n, ``angles`` m, ``cap_rings`` k.

    Vertex order (DESIGN.md): start pole (index 0), then ``n + 2k`` rings of m vertices each
    (start-cap rings from the pole side, cylinder rings 0..n-1, end-cap rings towards the
    pole), then the end pole (index V - 1). Vertex ``1 + r m + j`` is ring r, angle
    ``θ_j = 2πj/m``. So ``V = m (n + 2k) + 2``, with ``(n + 2k - 1) m`` quads and ``2m``
    pole triangles.

    Raises InputError, naming the field, for n < 2, m < 3, k < 0, non-integers or a value
    over :data:`morph.constants.MAX_HALF_LINES`, and for a net too large to allocate.
    """

    sections: int = 7
    angles: int = 16
    cap_rings: int = 3

    def __post_init__(self) -> None:
        for name, low in (("sections", 2), ("angles", 3), ("cap_rings", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise InputError(f"grid {name} must be a whole number, got {value!r}")
            if value < low:
                raise InputError(f"grid {name} must be at least {low}, got {value}")
            if value > constants.MAX_HALF_LINES:
                raise InputError(f"grid {name} must be at most {constants.MAX_HALF_LINES}, got {value}")
            object.__setattr__(self, name, int(value))
        if self.rings * self.angles > constants.MAX_HALF_LINES:
            mib = self.vertex_count * 8 * 3 * 8 / 2**20
            raise InputError(
                f"grid {self.sections}x{self.angles} with {self.cap_rings} cap rings has "
                f"{self.vertex_count} half-lines (about {mib:.0f} MiB of sampling arrays), over the limit of "
                f"{constants.MAX_HALF_LINES}; use a coarser grid"
            )

    @property
    def rings(self) -> int:
        """Number of rings, poles excluded: ``n + 2k``."""
        return self.sections + 2 * self.cap_rings

    @property
    def vertex_count(self) -> int:
        return self.angles * self.rings + 2

    @property
    def quad_count(self) -> int:
        return (self.rings - 1) * self.angles

    @property
    def triangle_count(self) -> int:
        """Triangles of :attr:`faces`: two per quad plus the pole fans."""
        return 2 * self.quad_count + 2 * self.angles

    def ring_vertex(self, ring: int | np.ndarray, angle: int | np.ndarray) -> np.ndarray:
        """Vertex index of ``(ring, angle)``; both may be arrays and ``angle`` wraps."""
        return 1 + np.asarray(ring) * self.angles + np.asarray(angle) % self.angles

    @cached_property
    def quads(self) -> np.ndarray:
        """``(Q, 4) int64`` quads ``(r,j), (r,j+1), (r+1,j+1), (r+1,j)``, counter-clockwise outside.

        Quad ``q = r m + j`` lies between rings r and r+1 and angles j and j+1.
        """
        r, j = np.divmod(np.arange(self.quad_count), self.angles)
        v = self.ring_vertex
        out = np.stack([v(r, j), v(r, j + 1), v(r + 1, j + 1), v(r + 1, j)], axis=1)
        out.flags.writeable = False
        return out.astype(np.int64)

    @cached_property
    def pole_triangles(self) -> np.ndarray:
        """``(2m, 3) int64``: the start pole's fan, then the end pole's."""
        j = np.arange(self.angles)
        start = np.stack([np.zeros_like(j), self.ring_vertex(0, j + 1), self.ring_vertex(0, j)], axis=1)
        last = self.rings - 1
        end = np.stack(
            [self.ring_vertex(last, j), self.ring_vertex(last, j + 1), np.full_like(j, self.vertex_count - 1)], axis=1
        )
        return np.concatenate([start, end]).astype(np.int64)

    @cached_property
    def faces(self) -> np.ndarray:
        """``(F, 3) int64`` triangles: each quad split along its ``(r,j)–(r+1,j+1)`` diagonal, then the poles."""
        out = self.triangulate(np.zeros(self.quad_count, dtype=np.int8))
        out.flags.writeable = False
        return out

    def triangulate(self, diagonals: np.ndarray) -> np.ndarray:
        """``(F, 3) int64`` triangles with quad q split along ``diagonals[q]``: 0 or 1 the
        ``(r,j)–(r+1,j+1)`` diagonal, 2 the ``(r,j+1)–(r+1,j)`` one; then the pole fans.
        Winding stays counter-clockwise seen from outside."""
        other = np.flatnonzero(np.asarray(diagonals) == 2)
        if "faces" in self.__dict__:  # the default net, with the other diagonal's quads rewritten
            out = self.faces.copy()
        else:
            q = self.quads
            tri = np.stack([q[:, [0, 1, 2]], q[:, [0, 2, 3]]], axis=1).reshape(-1, 3)
            out = np.concatenate([tri, self.pole_triangles])
        q = self.quads[other]
        out[2 * other] = q[:, [0, 1, 3]]
        out[2 * other + 1] = q[:, [1, 2, 3]]
        return out

    @cached_property
    def sheet(self) -> np.ndarray:
        """``(V,) int8`` sheet code of every vertex (START_CAP, CYLINDER, END_CAP)."""
        ring = self.vertex_ring
        out = np.full(self.vertex_count, CYLINDER, dtype=np.int8)
        out[ring < self.cap_rings] = START_CAP
        out[ring >= self.cap_rings + self.sections] = END_CAP
        return out

    @cached_property
    def vertex_ring(self) -> np.ndarray:
        """``(V,) int64`` ring of every vertex: -1 for the start pole, ``rings`` for the end pole."""
        out = np.empty(self.vertex_count, dtype=np.int64)
        out[0], out[-1] = -1, self.rings
        out[1:-1] = np.arange(self.rings * self.angles) // self.angles
        return out

    @cached_property
    def vertex_angle(self) -> np.ndarray:
        """``(V,) int64`` angle index j of every vertex (0 for the poles)."""
        out = np.zeros(self.vertex_count, dtype=np.int64)
        out[1:-1] = np.arange(self.rings * self.angles) % self.angles
        return out

    @cached_property
    def attachment(self) -> np.ndarray:
        """``(V,) int64`` the section whose frame each vertex is attached to."""
        ring = self.vertex_ring - self.cap_rings
        out = np.clip(ring, 0, self.sections - 1)
        out.flags.writeable = False  # shared by every sampling on the grid
        return out

    def locate(self, vertex: int | np.ndarray) -> np.ndarray:
        """``(K, 3) int64`` rows ``(sheet, ring, angle)`` for vertex indices, for reports.

        Cylinder rings are the section index i; cap rings are ``l = 1..k`` counted from the
        cylinder (polar angle ``α_l``), and the pole is ``l = k + 1`` (α = 0, angle 0).
        """
        vertex = np.atleast_1d(vertex)
        ring = self.vertex_ring[vertex]
        sheet = self.sheet[vertex].astype(np.int64)
        k, n = self.cap_rings, self.sections
        local = np.select([sheet == START_CAP, sheet == END_CAP], [k - ring, ring - k - n + 1], ring - k)
        return np.stack([sheet, local, self.vertex_angle[vertex]], axis=1)

    @cached_property
    def half_line_angles(self) -> tuple[np.ndarray, np.ndarray]:
        """``(theta (m,), alpha (k + 2,))``: the angles θ_j = 2πj/m around the axis and the
        polar angles α_l = (π/2)(1 - l/(k+1)) of the cap levels l = 0..k+1 (l = k+1 the pole)."""
        theta = 2.0 * np.pi * np.arange(self.angles) / self.angles
        alpha = 0.5 * np.pi * (1.0 - np.arange(self.cap_rings + 2) / (self.cap_rings + 1))
        return theta, alpha


def as_grid(grid: Grid | tuple[int, int, int] | list[int] | None) -> Grid:
    """A :class:`Grid` from a Grid, a ``(sections, angles, cap_rings)`` tuple or list of three
    whole numbers, or None (the default ``Grid()``). Raises InputError for anything else."""
    if grid is None:
        return Grid()
    if isinstance(grid, Grid):
        return grid
    if isinstance(grid, (tuple, list)) and len(grid) == 3:
        return Grid(*grid)
    raise InputError(f"grid must be a morph.Grid or a tuple (sections, angles, cap_rings) of three whole numbers, "
                     f"got {grid!r}")
