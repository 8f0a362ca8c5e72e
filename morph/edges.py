"""Edges of triangle meshes, counted fast (one integer key per edge instead of row-wise
``np.unique(..., axis=0)``, which is many times slower on large meshes)."""

import numpy as np


def unique_edges(faces):
    """``(edges (E, 2) int64, uses (E,) int64)``: every undirected edge of ``faces (F, 3)``,
    smaller index first, in sorted order, and how many faces use it (1 on a boundary)."""
    faces = np.asarray(faces, dtype=np.int64)
    pairs = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    base = int(faces.max()) + 1 if faces.size else 1
    keys, uses = np.unique(pairs[:, 0] * base + pairs[:, 1], return_counts=True)
    return np.stack([keys // base, keys % base], axis=1), uses


def boundary_vertices(faces, count):
    """``(count,) bool``: vertices on an edge that only one face uses."""
    edges, uses = unique_edges(faces)
    out = np.zeros(count, dtype=bool)
    out[edges[uses == 1].ravel()] = True
    return out


def parts_and_euler(faces):
    """``(parts, chi)`` of the surface ``faces (F, 3)``: its connected parts (through shared
    edges and vertices; vertices no face uses do not count) and its Euler characteristic
    ``V - E + F`` over the vertices the faces use. A closed surface of genus g in p parts
    has ``chi = 2 (p - g)``."""
    import scipy.sparse as sp
    import scipy.sparse.csgraph as csgraph

    faces = np.asarray(faces, dtype=np.int64)
    edges = unique_edges(faces)[0]
    count = int(faces.max()) + 1 if faces.size else 0
    used = len(np.unique(faces))
    graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(count, count))
    parts = csgraph.connected_components(graph, directed=False)[0] - (count - used)
    return int(parts), used - len(edges) + len(faces)
