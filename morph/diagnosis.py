"""Why a sampling cannot work, in words a user can act on: the advice of the refusals.

Each refusal says what is true of the input and what to do, naming the Python argument and
the command-line flag alike: an input that self-intersects or has inner shells (half-lines
from inside meet an inward-facing surface first: ``hit="last"``), an open mesh whose holes
let half-lines through (``on_miss="fill"``), an object with a through-hole (genus > 0: no
axis sees it whole), an axis that leaves the object.
"""

from __future__ import annotations

import numpy as np

from .edges import parts_and_euler, unique_edges

#: Directions along which a point's winding number is counted; the majority decides, so
#: that one ray grazing an edge does not.
WINDING_DIRECTIONS = np.array([[0.5773502691896258, 0.5773502691896258, 0.5773502691896258],
                               [0.8017837257372732, -0.5345224838248488, 0.2672612419124244],
                               [-0.2672612419124244, 0.5345224838248488, -0.8017837257372732]])

HIT_LAST = 'hit="last" (--hit last)'
ON_MISS_FILL = 'on_miss="fill" (--on-miss fill)'
WRITE_AXIS = "morph.fit_axis(mesh) or `morph info MESH --write-axis FILE` to write an axis to edit"


def is_closed(mesh) -> bool:
    """Whether ``mesh`` is a closed surface wound consistently (inside and outside make sense)."""
    return bool(mesh.is_watertight and mesh.is_winding_consistent)


def boundary_edges(mesh) -> int:
    """Edges of ``mesh`` used by one face only: an open surface's holes."""
    return int((unique_edges(mesh.faces)[1] == 1).sum())


def genus(mesh) -> int | None:
    """The genus of a closed ``mesh`` (through-holes, summed over its parts: a torus has 1),
    from its Euler characteristic ``V - E + F = 2 (parts - genus)``; None for an open mesh.

    Counted with one vertex per fan of faces around it: a vertex where two sheets touch (a
    pinch, the cow's tail against its back) is no through-hole."""
    from .flow import fan_faces

    if not is_closed(mesh):
        return None
    parts, chi = parts_and_euler(fan_faces(np.asarray(mesh.faces))[0])
    return max(parts - chi // 2, 0)


def inside(bvh, mesh, points: np.ndarray) -> np.ndarray:
    """``(K,) bool``: which of ``points (K, 3)`` lie inside the closed ``mesh`` by their
    winding number (:meth:`morph.search.SurfaceBVH.winding`, the majority of three rays),
    which self-intersections and inner shells do not fool as a first hit's facing does."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    outward = np.sign(mesh.volume) or 1.0
    origins = np.repeat(points, len(WINDING_DIRECTIONS), axis=0)
    directions = np.tile(WINDING_DIRECTIONS, (len(points), 1))
    winding = bvh.winding(origins, directions).reshape(len(points), -1) * outward
    return (winding >= 1).sum(axis=1) >= 2


def genus_advice(mesh) -> str:
    """``"; the object has genus 1 (...)"`` for a closed mesh with through-holes, else ``""``."""
    g = genus(mesh)
    if not g:
        return ""
    return (f"; the object has genus {g} (a through-hole): no axis sees it whole, so part of it will be "
            f"missing; fit an axis and edit it ({WRITE_AXIS}), or keep the outer surface with {HIT_LAST}")


def outside_advice(bvh, mesh, origins: np.ndarray, hit: str) -> tuple[bool, str]:
    """``(inner, advice)`` for half-lines from ``origins (K, 3)`` that miss a closed mesh or
    meet it entering: ``inner`` where they all start inside it (the input self-intersects or
    holds inner shells), otherwise the axis leaves the object; and what to say."""
    if hit == "first" and np.all(inside(bvh, mesh, origins)):
        return True, ("the input self-intersects or has inner shells: from inside it, these half-lines meet an "
                      f"inward-facing surface first; {HIT_LAST} keeps each half-line's outermost crossing")
    return False, f"move the axis inside the object ({WRITE_AXIS})" + genus_advice(mesh)


def miss_advice(mesh) -> str:
    """What to say of half-lines that meet nothing: through the holes of an open mesh, or past
    an axis that leaves the object."""
    holes = boundary_edges(mesh)
    if holes:
        return (f"the mesh is open ({holes} boundary edges): half-lines through its holes meet nothing; "
                f"{ON_MISS_FILL} fills them from their neighbours, or close the holes")
    return f"the axis leaves the object there; move it inside ({WRITE_AXIS})" + genus_advice(mesh)
