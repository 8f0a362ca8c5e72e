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

Nothing holds a hemisphere's pole, and growing a neck or a leg near it pushes the rest aside:
the tall quadruped's end pole drifted 30 degrees, from the top of its head to its chest, so
its end cap's rings spanned chest, neck and head, and mid-morph a shorter-necked animal's
head grew into its chest. :func:`poles_kept` moves the points of the flow's lattice at the
poles back there afterwards, by the Möbius transformation of the sphere that takes them
there (conformal and one to one: it folds nothing; the cartograms spread what it moves).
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
#: Where the layout took a pole farther from the axis' end than the flow's lattice had it, by
#: more than this share of the diagonal, the poles are moved back (:func:`poles_kept`): the
#: tall quadruped's end pole drifted 30% of its diagonal, from its head to its chest; the
#: cow's start pole moved 0.1% (on its rump), and its end pole nearer its nose than the flow
#: had it.
POLE_DRIFT = 0.05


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


def _at_poles(sphere: np.ndarray, faces: np.ndarray) -> list[tuple[int, np.ndarray] | None]:
    """``[start, end]``: for each pole of the lattice ``sphere (V, 3)`` (z = -1, z = 1), the face
    holding it and the pole's weights of that face's corners ``(face, (3,))`` (the chord's
    point on the ray to the pole), found in the tangent plane at the pole, whose lines are
    great circles; None where no face holds it."""
    out, tri = [], sphere[faces]
    for side in (-1.0, 1.0):
        near = np.flatnonzero((side * tri[:, :, 2] > 0.0).all(axis=1))
        flat = tri[near, :, :2] / (side * tri[near, :, 2:])
        # The pole (the plane's origin) as weights of a face's corners: each the signed area
        # of the triangle the origin makes with the other two, over the corner's height.
        area = np.stack([flat[:, (k + 1) % 3, 0] * flat[:, (k + 2) % 3, 1] - flat[:, (k + 1) % 3, 1] * flat[:, (k + 2) % 3, 0]
                         for k in range(3)], axis=1)
        holding = np.flatnonzero((area >= 0.0).all(axis=1) | (area <= 0.0).all(axis=1))
        if not len(holding):
            out.append(None)
            continue
        f = int(near[holding[0]])
        w = area[holding[0]] / (side * tri[f, :, 2])
        out.append((f, w / w.sum()))
    return out


def _unit(p: np.ndarray) -> np.ndarray:
    return p / np.linalg.norm(p)


def _stereographic(p: np.ndarray) -> np.ndarray:
    """Points of the unit sphere ``(..., 3)`` as complex numbers, seen from the end pole (z = 1,
    at infinity); the start pole is 0."""
    return (p[..., 0] + 1j * p[..., 1]) / np.maximum(1.0 - p[..., 2], 1e-300)


def _unstereographic(z: np.ndarray) -> np.ndarray:
    r2 = np.abs(z) ** 2
    return np.stack([2.0 * z.real, 2.0 * z.imag, r2 - 1.0], axis=-1) / (1.0 + r2)[..., None]


def poles_kept(vertices: np.ndarray, faces: np.ndarray, sphere: np.ndarray, laid: np.ndarray,
               ends: list[np.ndarray | None]) -> np.ndarray:
    """The lattice ``laid (V, 3)`` (the flow's ``sphere (V, 3)`` of the surface ``vertices (V,
    3)``, ``faces (F, 3)`` laid out again, one to one) with its poles back on the points of
    the surface the flow's lattice had there, where the layout took either farther from the
    surface's own end there, ``ends[0]`` or ``ends[1] (3,)`` (None: no end known), by more
    than :data:`POLE_DRIFT` of the diagonal. The points of the flow's lattice at the poles
    (:func:`_at_poles`), where they lie on ``laid`` (a and b, seen stereographically), are
    taken to the poles by the Möbius transformation ``w = (z - a) / (1 - z / b)`` of the
    sphere: conformal and orientation-preserving, so no face folds that did not, and the
    identity where a and b are the poles already. (Rescaling w to keep the input area on
    either side of the equator as the layout left it spread the long-legged quadruped worse
    at 32 x 64: 45 flipped faces, against 7.)

    Returns ``(V, 3)`` unit points (``laid`` itself where the layout kept the poles, or
    where rounding at a pole would fold a face)."""
    flowed, placed = _at_poles(sphere, faces), _at_poles(laid, faces)
    if any(p is None for p in flowed + placed):
        return laid
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    drift = [np.linalg.norm(now[1] @ vertices[faces[now[0]]] - end) - np.linalg.norm(was[1] @ vertices[faces[was[0]]] - end)
             for end, was, now in zip(ends, flowed, placed) if end is not None]
    if not drift or max(drift) <= POLE_DRIFT * diagonal:
        return laid
    from .flow import reversed_faces

    a, b = (_stereographic(_unit(was[1] @ laid[faces[was[0]]])) for was in flowed)
    z = _stereographic(laid)
    with np.errstate(all="ignore"):
        kept = _unstereographic((z - a) / (1.0 - z / b))
    # A point at a pole to the last bit would not survive the chart: the layout is then kept.
    if not np.all(np.isfinite(kept)) or (reversed_faces(kept, faces) & ~reversed_faces(laid, faces)).any():
        return laid
    return kept
