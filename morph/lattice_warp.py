"""A lattice warp: one object's half-lines moved so that its features fall on chosen grid vertices.

The grid (:class:`morph.Grid`) puts its half-lines at uniform angles ``θ_j = 2πj/m``, its
cylinder rings at sections uniform in arc length, and its cap rings at polar angles
``α_l = (π/2)(1 - l/(k+1))``. A :class:`LatticeWarp` keeps the net (the same rings of m
vertices, the same faces, the same correspondence by index) but moves, monotonically and
one to one, where each half-line starts and points: the sections along the axis (one
place per cylinder ring), and each vertex's angle θ and, on the caps, its polar angle α.
:mod:`morph.correspondence` builds the warps of two objects so that their matched features
lie on the same grid vertices; the sampling kernels read the warp's per-vertex tables
(:func:`kernels.half_lines.half_line_direction`).

Lattice coordinates: the continuous ring coordinate ρ runs from -1 (start pole) through the
start cap (``α = (π/2)(ρ + 1)/(k + 1)``), the cylinder (``ρ = k + s``, s the continuous
section index of the uniform resampling) and the end cap to ``rings`` (end pole), so that
the unwarped grid's ring r sits at ρ = r.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .axis import arc_lengths, points_at_arc
from .errors import InputError


def rho_to_alpha(rho, grid):
    """Polar angle ``α`` (radians, 0 at the pole) of cap ring coordinates ``rho``: the start cap
    for ``rho < k``, the end cap beyond the cylinder's last ring."""
    rho = np.asarray(rho, dtype=np.float64)
    k, n = grid.cap_rings, grid.sections
    start = 0.5 * np.pi * (rho + 1.0) / (k + 1)
    end = 0.5 * np.pi * (1.0 - (rho - (k + n - 1)) / (k + 1))
    return np.where(rho <= k, start, end)


def alpha_to_rho(alpha, grid, end):
    """Ring coordinate of polar angles ``alpha`` on the start cap (``end`` False) or the end cap."""
    k, n = grid.cap_rings, grid.sections
    alpha = np.asarray(alpha, dtype=np.float64)
    if end:
        return (k + n - 1) + (k + 1) * (1.0 - 2.0 * alpha / np.pi)
    return (k + 1) * 2.0 * alpha / np.pi - 1.0


def points_at_shares(points, shares):
    """``(K, 3) float64`` points of the polyline ``points (P, 3)`` at ``shares (K,)`` of its arc
    length (in [0, 1]), its extremities exactly at 0 and 1."""
    points = np.asarray(points, dtype=np.float64)
    shares = np.asarray(shares, dtype=np.float64)
    segments, arc = arc_lengths(points)
    out = points_at_arc(points, segments, arc, shares * arc[-1])
    out[shares == 0.0], out[shares == 1.0] = points[0], points[-1]
    return out


@dataclass(frozen=True, eq=False)
class LatticeWarp:
    """Where one object's half-lines start and point.

    Attributes
    ----------
    grid : Grid
    sections : (n,) float64, the sections' places along the axis as shares of its arc
        length, strictly increasing within [0, 1] (uniform: ``i / (n - 1)``); the caps'
        half-lines start at the first and the last, which are the axis' extremities unless
        a rim crossing from the cylinder to a cap moved one inwards
        (:mod:`morph.correspondence`)
    theta : (V,) float64, each vertex's angle around the axis, radians from ``e2`` towards
        ``e3`` (0 at the poles); along every ring strictly increasing over less than a turn
    alpha : (V,) float64, each cap vertex's polar angle from the outward tangent, radians in
        [0, π/2) (0 at the poles); on the cylinder, each vertex's angle from the axis' forward
        tangent e1, in (0, π): π/2 square to the axis, less tilted forwards (so that a ring
        follows a rim that is not square to the axis)

    Raises InputError for arrays of the wrong shape, sections that do not increase from 0
    to 1, or polar angles outside [0, π/2].
    """

    grid: object
    sections: np.ndarray
    theta: np.ndarray
    alpha: np.ndarray

    def __post_init__(self):
        g = self.grid
        for name, size in (("sections", g.sections), ("theta", g.vertex_count), ("alpha", g.vertex_count)):
            value = np.array(getattr(self, name), dtype=np.float64)
            if value.shape != (size,) or not np.all(np.isfinite(value)):
                raise InputError(f"a lattice warp's {name} must be ({size},) finite numbers, got shape {value.shape}")
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        s = self.sections
        if s[0] < 0.0 or s[-1] > 1.0 or np.any(np.diff(s) <= 0.0):
            raise InputError("a lattice warp's sections must increase strictly within [0, 1]")
        k, n = g.cap_rings, g.sections
        polar = self.alpha[1:-1].reshape(g.rings, g.angles)
        caps = np.concatenate([self.alpha[:1], polar[:k].ravel(), polar[k + n:].ravel(), self.alpha[-1:]])
        if np.any(caps < 0.0) or np.any(caps > 0.5 * np.pi):
            raise InputError("a lattice warp's polar angles must lie in [0, π/2] on the caps")
        if np.any(polar[k:k + n] <= 0.0) or np.any(polar[k:k + n] >= np.pi):
            raise InputError("a lattice warp's cylinder half-lines must point away from the axis (angles in (0, π))")
        rings = self.theta[1:-1].reshape(g.rings, g.angles)
        steps = np.empty_like(rings)
        np.subtract(rings[:, 1:], rings[:, :-1], out=steps[:, :-1])
        np.subtract(rings[:, 0], rings[:, -1], out=steps[:, -1])
        np.add(steps, 2.0 * np.pi, out=steps, where=steps < 0.0)  # around the circle: np.mod, without its cost
        if np.any((steps < 0.0) | (steps >= 2.0 * np.pi)):
            steps = np.mod(steps, 2.0 * np.pi)  # angles beyond one turn
        if np.any(steps <= 0.0) or np.any(np.abs(steps.sum(axis=1) - 2.0 * np.pi) > 1e-9):
            raise InputError("a lattice warp's angles must go once around every ring, increasing")
        start, end = polar[:k], polar[k + n:]
        if (np.any(np.diff(np.vstack([np.zeros((1, g.angles)), start, np.full((1, g.angles), 0.5 * np.pi)]), axis=0) <= 0.0)
                or np.any(np.diff(np.vstack([np.full((1, g.angles), 0.5 * np.pi), end, np.zeros((1, g.angles))]),
                                  axis=0) >= 0.0)):
            raise InputError("a lattice warp's cap rings must keep their order from the cylinder to the pole")

    @classmethod
    def identity(cls, grid):
        """The grid's own half-lines, as a warp (equal to no warp at all)."""
        theta, alpha = grid.half_line_angles
        k, n = grid.cap_rings, grid.sections
        ring = grid.vertex_ring
        level = np.where(ring < k, k - ring, np.clip(ring - k - n + 1, 0, k + 1))
        cap = (ring < k) | (ring >= k + n)
        return cls(grid, np.linspace(0.0, 1.0, n), theta[grid.vertex_angle] * (ring >= 0) * (ring < grid.rings),
                   np.where(cap, alpha[level], 0.5 * np.pi))

    def section_points(self, axis):
        """``(n, 3) float64`` points of ``axis`` (a :class:`morph.Axis`) at :attr:`sections`
        shares of its arc length (:func:`points_at_shares`)."""
        return points_at_shares(axis.points, self.sections)

    def cos_sin(self):
        """``((cos θ, sin θ), (cos α, sin α))``, each ``(V,) float64``: the values the kernels
        read, so that host and kernels build the same directions to the bit (a half-line
        square to the axis, α = π/2, has cos α exactly 0: its direction is the radial one)."""
        square = self.alpha == 0.5 * np.pi
        return ((np.cos(self.theta), np.sin(self.theta)),
                (np.where(square, 0.0, np.cos(self.alpha)), np.where(square, 1.0, np.sin(self.alpha))))

    def tables(self, device):
        """The per-vertex ``(cos, sin)`` tables of θ and α as ``wp.vec2d`` arrays on ``device``."""
        return tuple(wp.array(np.stack([c, s], axis=1), dtype=wp.vec2d, device=device) for c, s in self.cos_sin())

    def lattice(self):
        """``(V, 2)`` each vertex's (ρ, θ) in the unwarped lattice of its object: ρ the ring
        coordinate (module docstring), θ in angle cells ``θ m / 2π``."""
        g = self.grid
        k, n = g.cap_rings, g.sections
        ring = g.vertex_ring
        rho = np.empty(g.vertex_count)
        cylinder = (ring >= k) & (ring < k + n)
        rho[cylinder] = k + self.sections[ring[cylinder] - k] * (n - 1)
        start, end = (ring < k), (ring >= k + n)
        rho[start] = alpha_to_rho(self.alpha[start], g, False)
        rho[end] = alpha_to_rho(self.alpha[end], g, True)
        return np.stack([rho, self.theta * g.angles / (2.0 * np.pi)], axis=1)
