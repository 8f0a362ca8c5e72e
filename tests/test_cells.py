"""Sampling by grid cells around a straight axis (morph.cells, kernels.slices)."""

import numpy as np
import pytest
import trimesh
import warp as wp

import morph
from morph import Grid, InputError, cells
from morph.bvh import SurfaceBVH
from morph.device import resolve
from morph.sampling import half_lines
from kernels import slices

from conftest import (assert_same_sampling, assert_work_arrays_reused_faithfully, bumpy, flat_capped,
                      ray_triangle_parameters, sampled_on_threads)

STRAIGHT = [[-0.2, -0.1, -0.3], [0.15, 0.2, 0.35]]
BENT = [[0.0, 0.0, -0.35], [0.1, 0.05, 0.0], [0.0, 0.15, 0.3]]


def all_crossings(origins, directions, triangles, offset, slack=1e-7):
    """``(R, F) bool``: which triangles each ray crosses past ``offset``, slightly widened."""
    with np.errstate(divide="ignore", invalid="ignore"):  # rays in a triangle's plane
        det, u, v, t = ray_triangle_parameters(origins, directions, triangles)
        return (np.abs(det) > 1e-300) & (u >= -slack) & (v >= -slack) & (u + v <= 1 + slack) & (t > offset)


def listing_of(mesh, axis, grid):
    """Per grid vertex, the set of triangles its cell lists."""
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    axis = morph.Axis(axis)
    points = axis.resample(grid.sections)
    frames = morph.rotation_minimizing_frames(points, axis.up)
    bins = cells.straight_bins(points, frames, grid, bvh.diagonal)
    assert bins is not None
    listing = cells.list_triangles(bvh.vertices_f64, bvh.mesh.indices, len(mesh.faces), bins, grid, bvh.device,
                                   limit=None)
    sets = [None] * grid.vertex_count
    for vertex, faces in zip(cells.cell_vertices(grid), cells.cell_triangles(listing, grid.vertex_count)):
        assert np.all(np.diff(faces) > 0), "a cell's triangles are listed once each, in index order"
        sets[vertex] = set(faces.tolist())
    return sets, points, frames, bvh


TILTED = [[0.02, -0.03, -0.3], [-0.05, 0.04, 0.3]]


@pytest.mark.parametrize("make, grid, axis", [
    (lambda: bumpy(2), Grid(9, 17, 4), TILTED),
    (lambda: trimesh.creation.box((1.6, 1.2, 2.0)), Grid(9, 17, 4), TILTED),
    (lambda: trimesh.creation.cone(0.8, 1.6, sections=11), Grid(9, 17, 4), TILTED),
    # Small triangles against many angles, sections and cap levels: most are dropped by
    # the pre-test on their corners' lattice intervals, the caps' included.
    (lambda: bumpy(3), Grid(6, 48, 16), TILTED),
    (lambda: bumpy(4), Grid(24, 24, 8), [[0.1, 0.0, -0.5], [0.1, 0.0, 0.5]]),
])
def test_every_crossed_triangle_is_listed_in_its_half_lines_cell(make, grid, axis):
    mesh = make()
    mesh.vertices -= mesh.bounds.mean(axis=0)
    sets, points, frames, bvh = listing_of(mesh, axis, grid)
    origins, directions = half_lines(points, frames, grid)
    crossed = all_crossings(origins, directions, mesh.triangles, bvh.offset)
    assert crossed.any(axis=1).all()
    for vertex in range(grid.vertex_count):
        missing = set(np.flatnonzero(crossed[vertex]).tolist()) - sets[vertex]
        assert not missing, f"vertex {vertex}: crossed triangles {sorted(missing)} not listed"
    # The listing is selective: a cell lists few of the triangles.
    assert np.mean([len(s) for s in sets]) < 0.5 * len(mesh.faces)


def test_cell_order_covers_every_vertex_once():
    grid = Grid(5, 7, 3)
    order = cells.cell_vertices(grid)
    assert sorted(order.tolist()) == list(range(grid.vertex_count))
    assert order[0] == grid.ring_vertex(grid.cap_rings, 0)


@pytest.mark.parametrize("hit", ["first", "last"])
def test_cells_and_the_bvh_find_the_same_points(hit):
    mesh = bumpy(4)
    if hit == "last":  # a second, inner surface: half-lines cross three times or more
        inner = trimesh.creation.icosphere(3, radius=0.6)
        inner.invert()
        mesh = trimesh.util.concatenate([mesh, inner])
    axis = [[0.0, 0.0, -0.25], [0.0, 0.0, 0.3]] if hit == "first" else [[0.0, 0.0, 0.1], [0.0, 0.0, 0.3]]
    grid = Grid(24, 48, 6)
    by_bvh = morph.sample(mesh, axis, grid, method="bvh", hit=hit, on_miss="fill")
    by_cells = morph.sample(mesh, axis, grid, method="cells", hit=hit, on_miss="fill")
    diag = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    np.testing.assert_allclose(by_cells.vertices, by_bvh.vertices, rtol=0, atol=1e-12 * diag)
    same = by_cells.face_index == by_bvh.face_index
    assert same.mean() > 0.9  # the rest met a shared edge or corner, where either triangle is right
    np.testing.assert_allclose(by_cells.local, by_bvh.local, rtol=0, atol=1e-12 * diag)
    assert np.all(by_cells.face_index >= 0) and not by_cells.filled.any()


def test_the_polar_angle_approximation_is_within_its_bound():
    r, h = np.meshgrid(np.geomspace(1e-9, 10, 300), np.geomspace(1e-9, 10, 300))
    r = np.concatenate([r.ravel(), [0.0, 1.0, 0.0]])
    h = np.concatenate([h.ravel(), [1.0, 0.0, 1e-320]])
    device = resolve("cpu")

    @wp.kernel
    def evaluate(r: wp.array(dtype=wp.float64), h: wp.array(dtype=wp.float64), out: wp.array(dtype=wp.float64)):
        i = wp.tid()
        out[i] = slices.polar_angle(r[i], h[i])

    out = wp.empty(len(r), dtype=wp.float64, device=device)
    wp.launch(evaluate, dim=len(r), inputs=[wp.array(r, dtype=wp.float64, device=device),
                                            wp.array(h, dtype=wp.float64, device=device)], outputs=[out], device=device)
    error = np.abs(out.numpy() - np.arctan2(r, h))
    # The coefficients' rounding takes the error a little past Abramowitz and Stegun's 1e-5.
    assert error.max() < 0.7 * float(slices.ATAN_ERROR)


def test_only_a_straight_evenly_spaced_axis_gets_cells():
    grid = Grid(8, 12, 2)
    for axis, straight in ((STRAIGHT, True), (BENT, False)):
        axis = morph.Axis(axis)
        points = axis.resample(grid.sections)
        frames = morph.rotation_minimizing_frames(points, axis.up)
        assert (cells.straight_bins(points, frames, grid, 1.0) is not None) == straight
    uneven = np.array(STRAIGHT[0]) + np.array(STRAIGHT[1]) * np.linspace(0, 1, 8)[:, None] ** 2
    frames = morph.rotation_minimizing_frames(uneven)
    assert cells.straight_bins(uneven, frames, grid, 1.0) is None


def test_sampling_methods_are_checked():
    ball = trimesh.creation.icosphere(2)
    with pytest.raises(InputError, match="straight axis"):
        morph.sample(ball, BENT, Grid(6, 12, 2), method="cells")
    with pytest.raises(InputError, match="method must be one of"):
        morph.sample(ball, STRAIGHT, Grid(6, 12, 2), method="raster")


def test_cells_are_chosen_on_the_cpu_for_fine_grids_only():
    cpu = resolve("cpu")
    assert cells.worth_binning(1000, Grid(128, 256, 32), cpu)
    assert not cells.worth_binning(10_000_000, Grid(64, 128, 16), cpu)
    # The same faces per half-line, but on few half-lines the passes' fixed cost tips it.
    assert cells.worth_binning(20_480, Grid(128, 256, 32), cpu)
    assert not cells.worth_binning(5_120, Grid(64, 128, 16), cpu)
    # More than 1.8 faces per half-line: the half-lines' own descents.
    assert not cells.worth_binning(81_920, Grid(128, 256, 32), cpu)
    assert cells.worth_binning(327_680, Grid(512, 1024, 128), cpu)


@pytest.mark.parametrize("threads", [2, 3])
def test_splitting_the_cells_passes_over_threads_changes_no_bit(monkeypatch, threads):
    monkeypatch.setattr(morph.device, "MIN_ITEMS_PER_THREAD", 64)  # split even small passes
    args = (bumpy(3), [[0.0, 0.0, -0.3], [0.0, 0.0, 0.3]], Grid(12, 40, 4))
    assert_same_sampling(sampled_on_threads(threads, *args, method="cells"),
                         sampled_on_threads(1, *args, method="cells"))


def test_work_arrays_kept_on_the_bvh_give_the_same_samplings_on_any_grid_order():
    assert_work_arrays_reused_faithfully(bumpy(3), [[0.0, 0.0, -0.3], [0.0, 0.0, 0.3]], "cells")


def test_cells_are_refused_on_a_gpu(monkeypatch):
    ball = trimesh.creation.icosphere(2)
    bvh = SurfaceBVH(ball.vertices, ball.faces, "cpu")
    monkeypatch.setattr(bvh, "device", type("Gpu", (), {"is_cuda": True})())
    with pytest.raises(InputError, match="CPU only"):
        bvh._listing(*_straight_axis_sections(Grid(6, 12, 2)), Grid(6, 12, 2), forced=True)


def _straight_axis_sections(grid):
    axis = morph.Axis(STRAIGHT)
    points = axis.resample(grid.sections)
    return points, morph.rotation_minimizing_frames(points, axis.up)



def test_dense_caps_go_to_the_bvh_and_the_cylinder_keeps_its_cells():
    # A prism with flat fans at both ends: every fan triangle has a corner on the axis, so
    # it is listed at every angle of its cap levels, far more than the cylinder's cells hold.
    mesh, axis = flat_capped([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    grid = Grid(16, 64, 8)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, "cpu")
    points = axis.resample(grid.sections)
    frames = morph.rotation_minimizing_frames(points, axis.up)
    bins = cells.straight_bins(points, frames, grid, bvh.diagonal)
    listing = cells.list_triangles(bvh.vertices_f64, bvh.mesh.indices, len(mesh.faces), bins, grid, bvh.device)
    assert listing is not None and listing.cells == grid.sections * grid.angles
    # Unless the caps may be left apart, such a listing is given up.
    assert cells.list_triangles(bvh.vertices_f64, bvh.mesh.indices, len(mesh.faces), bins, grid, bvh.device,
                                caps_apart=False) is None
    everything = cells.list_triangles(bvh.vertices_f64, bvh.mesh.indices, len(mesh.faces), bins, grid, bvh.device,
                                      limit=None)
    assert everything.cells == grid.vertex_count
    by_cells = morph.sample(mesh, axis, grid, bvh=bvh, method="cells")
    by_bvh = morph.sample(mesh, axis, grid, bvh=bvh, method="bvh")
    diag = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    np.testing.assert_allclose(by_cells.vertices, by_bvh.vertices, rtol=0, atol=1e-12 * diag)
