"""The flowed lattice laid out again where the flow shrank thin parts beyond what the
cartograms can grow back (a tail, a long leg): :func:`area_balanced_layout`.

A conformal flow maps a tube of length L and girth c onto a sphere with a scale that falls
by about exp(2π L / c) along it: the cow's legs and tail reach 1e-22 of their share of the
sphere's area, far below what a grid of cells (or float64 lattice coordinates) can spread
again. A convex-combination map (Tutte; Floater, "One-to-one piecewise linear mappings over
triangulations", 2003) keeps the lattice one to one whatever its positive weights are, so
those weights are free to trade angles for area: starting from the mean value weights of
the input (Floater 2003), each round divides the weights towards a vertex by how much more
input area its faces hold than their share of the sphere (the stretch-minimizing
reweighting of Yoshizawa, Belyaev and Seidel, SMI 2004, with area for stretch), which pushes
its neighbours away from it and grows the region around it.

The sphere is laid out a hemisphere at a time in the stereographic chart from the other
pole, each held along the faces across the equator of the flow's lattice, where they are:
the equator is the middle of the axis, where the body is thick and the flow distorts little.
The chart is conformal, so a layout one to one in it is one to one on the sphere; only a
sliver's chord can turn over there (straight lines of the chart are circles on the sphere):
its free corners are then held where the round before left them, and the rest laid out again.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

#: The lattice is laid out again only where some face of the flow's holds more than this
#: many times its share of the sphere's input area per area: the cartograms spread the
#: Stanford bunny's 1e7 and the made quadruped's 2e6 to every part, not the cow's 3e22.
LAYOUT_CONTRAST = 1e8
#: ... and it is reweighted until every face holds at most this many times its share: what
#: is left the cartograms spread, keeping more of the flow's angles than further rounds
#: would (the bunny's 1e7 they spread whole).
LAYOUT_TARGET = 1e6
#: Rounds of reweighting at most, and the most a vertex's weight changes in one round
#: (measured at 128 x 256: at 10 the cow comes within 1e6 in 7 rounds and the long-legged
#: quadruped flips 5 faces; at 3 neither is there in 16 rounds, and the quadruped flips 37).
LAYOUT_ROUNDS = 16
LAYOUT_FACTOR = 10.0
#: Times a hemisphere is laid out again with the free corners of its folded slivers held.
LAYOUT_TRIES = 8


def floater_weights(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """``(V, V)`` Floater's mean value weights of the surface ``vertices (V, 3)``, ``faces
    (F, 3)``: ``w_ij = (tan(a/2) + tan(b/2)) / |x_i - x_j|`` with a, b the angles at i of the two
    faces of edge ij; positive for any triangles (degenerate ones are given a tiny angle)."""
    rows, cols, values = [], [], []
    for k in range(3):
        i, j, l = faces[:, k], faces[:, (k + 1) % 3], faces[:, (k + 2) % 3]
        e1, e2 = vertices[j] - vertices[i], vertices[l] - vertices[i]
        n1, n2 = np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1)
        cos = np.einsum("kd,kd->k", e1, e2) / np.maximum(n1 * n2, 1e-300)
        half = np.tan(0.5 * np.clip(np.arccos(np.clip(cos, -1.0, 1.0)), 1e-6, np.pi - 1e-6))
        floor = 1e-12 * max(float(n1.max(initial=0.0)), 1e-300)
        rows += [i, i]
        cols += [j, l]
        values += [half / np.maximum(n1, floor), half / np.maximum(n2, floor)]
    count = len(vertices)
    return sp.coo_matrix((np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(count, count)).tocsr()


def face_contrast(sphere: np.ndarray, faces: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """``(F,)`` each face's share of ``weight (F,)`` (the input's area) over its share of the
    area of its triangle on ``sphere (V, 3)``: 1 everywhere for an equal-area map."""
    tri = sphere[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return (weight / weight.sum()) / np.maximum(area / max(area.sum(), 1e-300), 1e-300)


class _Hemisphere:
    """The free vertices of one hemisphere of the flow's lattice ``sphere (V, 3)`` (``side``
    -1: z < 0, 1: z > 0), those of no face across the equator, each to be laid out at a convex
    combination of its neighbours; the others are held."""

    def __init__(self, sphere, faces, side):
        mine = side * sphere[:, 2] > 0.0
        across = mine[faces].any(axis=1) & ~mine[faces].all(axis=1)
        self.side, self.faces = side, faces
        self.free = mine.copy()
        self.free[faces[across].ravel()] = False

    def lay_out(self, sphere, weights):
        """``sphere`` with the free vertices laid out by ``weights`` (CSR ``(V, V)``) against the
        others where they are; a face folded next to a free vertex (a sliver whose chord turns
        over, as straight lines of the chart are circles on the sphere) holds its free corners
        where they are, and the rest is laid out again (up to :data:`LAYOUT_TRIES`). Returns the
        new sphere, or None."""
        from .flow import reversed_faces

        out = sphere.copy()
        for _ in range(LAYOUT_TRIES):
            free = np.flatnonzero(self.free)
            if not len(free):
                return out
            rows = weights[free]
            # The stereographic chart from the other pole (which only the other side's vertices,
            # never read here, can be at).
            chart = sphere[:, :2] / np.maximum(1.0 + self.side * sphere[:, 2], 1e-300)[:, None]
            held = ~self.free
            system = sp.diags(np.asarray(rows.sum(axis=1)).ravel()) - rows[:, free]
            planar = spla.splu(system.tocsc()).solve(rows[:, held] @ chart[held])
            r2 = np.einsum("kd,kd->k", planar, planar)
            out[free, :2] = 2.0 * planar / (1.0 + r2)[:, None]
            out[free, 2] = self.side * (1.0 - r2) / (1.0 + r2)
            near = self.free[self.faces].any(axis=1) & reversed_faces(out, self.faces)
            if not near.any():
                return out
            corners = self.faces[near].ravel()
            self.free[corners] = False
            out[corners] = sphere[corners]
        return None


def area_balanced_layout(vertices: np.ndarray, faces: np.ndarray, sphere: np.ndarray,
                         weight: np.ndarray) -> tuple[np.ndarray, int] | None:
    """The flowed lattice ``sphere (V, 3)`` (unit points, one to one) of the surface
    ``vertices (V, 3)``, ``faces (F, 3)`` laid out again towards equal ``weight (F,)`` per area
    (see the module's docstring): ``(sphere (V, 3), rounds)``, one to one, its faces' largest
    :func:`face_contrast` at most :data:`LAYOUT_TARGET` where :data:`LAYOUT_ROUNDS` reach it;
    None where no round gave a layout without folds (the flow's lattice is then kept)."""
    base = floater_weights(vertices, faces)
    halves = [_Hemisphere(sphere, faces, side) for side in (-1, 1)]
    scale = np.ones(len(sphere))
    total = np.bincount(faces.ravel(), np.repeat(weight, 3), minlength=len(sphere))  # each vertex's faces' weight
    best, current = None, sphere
    for rounds in range(1, LAYOUT_ROUNDS + 1):
        weights = (base @ sp.diags(1.0 / scale)).tocsr()
        for half in halves:
            laid = half.lay_out(current, weights)
            if laid is None:
                return best
            current = laid
        contrast = face_contrast(current, faces, weight)
        best = (current, rounds)
        if contrast.max() <= LAYOUT_TARGET:
            break
        # Each vertex's stretch: the input-area-weighted root mean square of its faces' contrast.
        stretch = np.sqrt(np.bincount(faces.ravel(), np.repeat(weight * contrast, 3), minlength=len(sphere))
                          / np.maximum(total, 1e-300))
        stretch = np.clip(stretch / np.exp(np.mean(np.log(np.maximum(stretch, 1e-300)))), 1.0 / LAYOUT_FACTOR,
                          LAYOUT_FACTOR)
        scale = scale * stretch
    return best
