"""The common topology of two adjusted samplings (paper, section 4: the same diagonals are
reported in both meshes).

Per grid quad, with ``dA`` and ``dB`` the two objects' diagonals: a quad with a diagonal in
one object only, or the same in both, is split along it in both; a quad with two different
diagonals gets a centre vertex (in each object, the midpoint of that object's own diagonal)
and four triangles; every other quad is split along ``(r,j)–(r+1,j+1)``. The result depends
only on the pair of diagonals, so ``(A, B)`` and ``(B, A)`` give identical faces. Vertices:
the grid vertices in grid order, then the centre vertices in quad order.
"""

from dataclasses import replace

import numpy as np

from .sampling import local_coordinates


def reconcile(source_diagonals, target_diagonals):
    """``(split (Q,) int8, centred (C,) int64)``: the diagonal every quad is split along
    (1 or 2), and the quads that get a centre vertex instead."""
    a = np.asarray(source_diagonals, dtype=np.int8)
    b = np.asarray(target_diagonals, dtype=np.int8)
    split = np.where(a > 0, a, b)
    split = np.where(split > 0, split, 1).astype(np.int8)
    centred = np.flatnonzero((a > 0) & (b > 0) & (a != b))
    return split, centred


def common_faces(grid, split, centred):
    """``(F, 3) int64`` faces of the common topology, counter-clockwise seen from outside."""
    q = grid.quads
    count = grid.quad_count
    other = split == 2
    tris = np.empty((count, 4, 3), dtype=np.int64)
    tris[:, 0] = np.where(other[:, None], q[:, [0, 1, 3]], q[:, [0, 1, 2]])
    tris[:, 1] = np.where(other[:, None], q[:, [1, 2, 3]], q[:, [0, 2, 3]])
    used = np.zeros((count, 4), dtype=bool)
    used[:, :2] = True
    if len(centred):
        centre = grid.vertex_count + np.arange(len(centred))
        fan = q[centred]
        for k in range(4):
            tris[centred, k] = np.stack([fan[:, k], fan[:, (k + 1) % 4], centre], axis=1)
        used[centred] = True
    return np.concatenate([tris[used], grid.pole_triangles])


def _centres(sampling, centred):
    """Midpoints of this object's own diagonal in the centred quads, ``(C, 3)``."""
    q = sampling.grid.quads[centred]
    own = sampling.diagonals[centred]
    v = sampling.vertices
    return np.where((own == 2)[:, None], 0.5 * (v[q[:, 1]] + v[q[:, 3]]), 0.5 * (v[q[:, 0]] + v[q[:, 2]]))


def _extended(sampling, split, centred, faces):
    """``sampling`` in the common topology: centre vertices appended, attached to the frame of
    their quad's first corner; they are not surface hits (face_index -1)."""
    grid = sampling.grid
    centre = _centres(sampling, centred)
    attach = grid.attachment[grid.quads[centred, 0]]
    vertices = np.concatenate([sampling.vertices, centre])
    attachment = np.concatenate([sampling.attachment, attach])
    count = len(centred)
    return replace(
        sampling,
        vertices=vertices,
        faces=faces,
        local=local_coordinates(vertices, attachment, sampling.axis_points, sampling.axis_frames),
        attachment=attachment,
        face_index=np.concatenate([sampling.face_index, np.full(count, -1, dtype=np.int64)]),
        barycentric=np.concatenate([sampling.barycentric, np.zeros((count, 3))]),
        distance=np.concatenate([sampling.distance,
                                 np.linalg.norm(centre - sampling.axis_points[attach], axis=1)]),
        moved=np.concatenate([sampling.moved, np.zeros(count, dtype=bool)]),
        diagonals=np.where(np.isin(np.arange(grid.quad_count), centred), 0, split).astype(np.int8),
    )


def common_topology(source, target):
    """The two samplings in one triangulation: ``(source', target')`` with equal ``faces``.

    Raises ValueError when the two samplings are not on the same grid.
    """
    if source.grid != target.grid:
        raise ValueError(f"samplings on different grids: {source.grid} and {target.grid}")
    split, centred = reconcile(source.diagonals, target.diagonals)
    faces = common_faces(source.grid, split, centred)
    return _extended(source, split, centred, faces), _extended(target, split, centred, faces)


def reconcile_all(diagonals):
    """:func:`reconcile` for any number of objects: ``diagonals`` a list of ``(Q,)`` arrays.

    A quad whose objects all agree on one diagonal (those with none aside) is split along
    it in all; a quad given both diagonals by different objects gets a centre vertex; the
    rest are split along diagonal 1. For two objects the faces are those of :func:`reconcile`.
    """
    stacked = np.stack([np.asarray(d, dtype=np.int8) for d in diagonals])
    first, second = np.any(stacked == 1, axis=0), np.any(stacked == 2, axis=0)
    split = np.where(second & ~first, 2, 1).astype(np.int8)
    return split, np.flatnonzero(first & second)


def common_topology_all(samplings):
    """Any number of samplings (the keys of a :class:`morph.Sequence`) in one triangulation:
    every diagonal of every object reported in all (:func:`reconcile_all`); a centre vertex
    lies at the midpoint of each object's own diagonal there, or of diagonal 1 in an object
    that has none. Returns the list of samplings with equal ``faces``.

    Raises ValueError when they are not all on one grid.
    """
    samplings = list(samplings)
    grids = {s.grid for s in samplings}
    if len(grids) != 1:
        raise ValueError(f"samplings on different grids: {sorted(map(str, grids))}")
    split, centred = reconcile_all([s.diagonals for s in samplings])
    faces = common_faces(samplings[0].grid, split, centred)
    return [_extended(s, split, centred, faces) for s in samplings]
