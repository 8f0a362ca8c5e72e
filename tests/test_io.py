"""morph.io.load_mesh: files read as they are, cleaned relative to the mesh's size."""

import gc
import weakref

import numpy as np
import pytest
import trimesh

import morph
from morph import Grid, InputError
from morph.cli import main
from morph.edges import unique_edges
from morph.io import load_mesh

AXIS = np.array([[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]])


def parse_obj(path):
    """A hand parse of an OBJ of triangles: ``v`` (V, 3), ``vt`` (T, 2), and per face the
    0-based ``v`` and ``vt`` index of each corner, (F, 3, 2) (vt -1 where absent)."""
    v, vt, faces = [], [], []
    for line in path.read_text().splitlines():
        fields = line.split()
        if fields and fields[0] == "v":
            v.append([float(x) for x in fields[1:4]])
        elif fields and fields[0] == "vt":
            vt.append([float(x) for x in fields[1:3]])
        elif fields and fields[0] == "f":
            faces.append([[int(i) - 1 if i else -1 for i in (c.split("/") + [""])[:2]] for c in fields[1:]])
    return np.array(v), np.array(vt).reshape(-1, 2), np.array(faces)


def write_obj(path, vertices, faces, header=(), uv=None):
    """An OBJ with every digit of float64 (trimesh's exporter writes 8 decimals); with ``uv``
    (F, 3, 2), one ``vt`` per corner, as a texture atlas has along its seams."""
    lines = list(header)
    lines += [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in vertices]
    if uv is None:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    else:
        lines += [f"vt {float(s)!r} {float(t)!r}" for s, t in np.reshape(uv, (-1, 2))]
        lines += ["f " + " ".join(f"{v + 1}/{3 * i + k + 1}" for k, v in enumerate(face)) for i, face in enumerate(faces)]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_ply(path, vertices, faces):
    """An ASCII PLY with double-precision vertices (trimesh's exporter writes float32)."""
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}", "property double x", "property double y",
             "property double z", f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    lines += [f"{float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in vertices]
    lines += [f"3 {a} {b} {c}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def boundary_edge_count(mesh):
    _, uses = unique_edges(mesh.faces)
    return int((uses == 1).sum())


def seam_split_box():
    """A 2-unit box whose six sides each have their own 4 vertices: 24 vertices, 12 faces."""
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    vertices, faces = [], []
    for facet in box.facets:
        own, index = np.unique(box.faces[facet], return_inverse=True)
        faces.append(index.reshape(-1, 3) + len(vertices) * 4)
        vertices.append(box.vertices[own])
    return np.concatenate(vertices), np.concatenate(faces)


def test_spot_is_one_closed_surface_with_the_files_uvs_per_corner(shared_mesh):
    path = shared_mesh("spot.obj")
    mesh = morph.io.load_mesh(path)
    assert mesh.body_count == 1 and mesh.is_watertight and mesh.is_winding_consistent
    assert boundary_edge_count(mesh) == 0
    v, vt, corners = parse_obj(path)
    assert len(mesh.vertices) == len(v)  # every seam copy merged back into its OBJ vertex
    uv = mesh.metadata["morph_corner_uv"]
    assert uv.shape == (len(mesh.faces), 3, 2) and uv.dtype == np.float64
    np.testing.assert_array_equal(mesh.vertices[mesh.faces], v[corners[:, :, 0]])
    np.testing.assert_array_equal(uv, vt[corners[:, :, 1]])
    assert not isinstance(mesh.visual, trimesh.visual.TextureVisuals)  # plain geometry


def test_a_users_seam_split_mesh_is_merged_on_a_copy(shared_mesh):
    split = trimesh.load(shared_mesh("spot.obj"), process=False)
    assert split.body_count > 1
    mesh = morph.io.load_mesh(split)
    assert len(split.vertices) == 3225  # the caller's mesh is untouched
    assert mesh.body_count == 1 and mesh.is_watertight
    np.testing.assert_array_equal(mesh.vertices[mesh.faces], split.vertices[split.faces])
    np.testing.assert_array_equal(mesh.metadata["morph_corner_uv"], split.visual.uv[split.faces])
    assert morph.io.load_mesh(split) is mesh and morph.io.load_mesh(mesh) is mesh


def test_spot_is_reported_as_one_closed_part(shared_mesh, capsys):
    assert main(["info", str(shared_mesh("spot.obj")), "--sections", "6", "--angles", "12", "--cap-rings", "2"]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.lstrip().startswith("input"))
    assert "1 part(s), 0 boundary edges" in row


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_a_non_finite_obj_vertex_is_named_by_number_and_line(tmp_path, value):
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    path = write_obj(tmp_path / "bad.obj", box.vertices, box.faces, header=["# a comment", "o box"])
    lines = path.read_text().splitlines()
    lines[2 + 4] = f"v 0.5 {value} 0.5"  # the 5th vertex, on line 7
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"bad\.obj: vertex 5 \(line 7\) is not finite"):
        morph.io.load_mesh(path)


def test_a_non_finite_ply_vertex_is_named_by_index(tmp_path):
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    vertices = box.vertices.copy()
    vertices[3, 2] = np.inf
    with pytest.raises(InputError, match=r"bad\.ply: vertex 3 is not finite"):
        morph.io.load_mesh(write_ply(tmp_path / "bad.ply", vertices, box.faces))


@pytest.mark.parametrize("scale", [1e-12, 1e11])
@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_any_scale_loads_unchanged(tmp_path, scale, fmt):
    cube = trimesh.creation.box((2.0, 2.0, 2.0))
    vertices = cube.vertices * scale
    path = (write_obj if fmt == "obj" else write_ply)(tmp_path / f"cube.{fmt}", vertices, cube.faces)
    mesh = morph.io.load_mesh(path)
    np.testing.assert_array_equal(mesh.vertices, vertices)
    np.testing.assert_array_equal(mesh.faces, cube.faces)
    assert "morph_dropped_faces" not in mesh.metadata
    assert mesh.volume == pytest.approx(8.0 * scale**3, rel=1e-9)
    if scale < 1:
        sampling = morph.sample(mesh, AXIS * scale, Grid(6, 12, 2))
        assert not sampling.report.problems
        np.testing.assert_allclose(np.abs(sampling.vertices).max(axis=0), scale, rtol=1e-6)


@pytest.mark.parametrize("scale", [1e-300, 1e300])
def test_the_ends_of_float64_load_without_dropping_a_face(scale):
    cube = trimesh.creation.box((2.0, 2.0, 2.0))
    mesh = morph.io.load_mesh((cube.vertices * scale, cube.faces))
    assert len(mesh.vertices) == 8 and len(mesh.faces) == 12
    assert "morph_dropped_faces" not in mesh.metadata


@pytest.mark.parametrize("fmt", ["obj", "ply", "stl", "off", "glb"])
def test_a_seam_split_box_loads_as_eight_vertices(tmp_path, fmt):
    vertices, faces = seam_split_box()
    split = trimesh.Trimesh(vertices, faces, process=False)
    split.export(tmp_path / f"box.{fmt}")
    mesh = morph.io.load_mesh(tmp_path / f"box.{fmt}")
    assert len(mesh.vertices) == 8 and len(mesh.faces) == 12
    assert mesh.is_watertight and mesh.body_count == 1 and mesh.volume == pytest.approx(8.0)


def test_a_users_seam_split_box_is_merged_and_cached():
    vertices, faces = seam_split_box()
    split = trimesh.Trimesh(vertices, faces, process=False)
    mesh = morph.io.load_mesh(split)
    assert len(split.vertices) == 24 and split.body_count == 6
    assert len(mesh.vertices) == 8 and mesh.is_watertight
    assert morph.io.load_mesh(split) is mesh
    split.vertices[0] += 1e-3  # a changed mesh is checked again
    assert morph.io.load_mesh(split) is not mesh


def test_only_exactly_equal_positions_merge_unless_told(monkeypatch):
    vertices, faces = seam_split_box()
    vertices = vertices + np.arange(len(vertices))[:, None] * 1e-13  # each copy a little apart
    nearly = trimesh.Trimesh(vertices, faces, process=False)
    assert morph.io.load_mesh(nearly) is nearly
    monkeypatch.setattr(morph.io, "VERTEX_MERGE", 1e-9)
    merged = morph.io.load_mesh((vertices, faces))
    assert len(merged.vertices) == 8 and merged.is_watertight


def test_a_mirrored_node_of_a_scene_keeps_its_faces_outward(tmp_path):
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="a")
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
    mirror[0, 3] = 5.0
    scene.add_geometry(box, node_name="b", transform=mirror)
    scene.export(tmp_path / "two.glb")
    mesh = morph.io.load_mesh(tmp_path / "two.glb")
    assert mesh.body_count == 2 and mesh.is_winding_consistent
    assert [part.volume for part in mesh.split(only_watertight=False)] == pytest.approx([8.0, 8.0])
    assert mesh.bounds.tolist() == [[-1.0, -1.0, -1.0], [6.0, 1.0, 1.0]]


def test_uvs_of_a_part_without_them_are_nan(tmp_path):
    with_uv = trimesh.creation.box((2.0, 2.0, 2.0))
    with_uv.visual = trimesh.visual.TextureVisuals(uv=with_uv.vertices[:, :2] * 0.25 + 0.5)
    scene = trimesh.Scene()
    scene.add_geometry(with_uv, node_name="a")
    scene.add_geometry(trimesh.creation.box((2.0, 2.0, 2.0)), node_name="b",
                       transform=trimesh.transformations.translation_matrix([5.0, 0.0, 0.0]))
    scene.export(tmp_path / "two.glb")
    mesh = morph.io.load_mesh(tmp_path / "two.glb")
    uv = mesh.metadata["morph_corner_uv"]
    first = mesh.vertices[mesh.faces].mean(axis=1)[:, 0] < 2.5  # the faces of part "a"
    assert first.sum() == 12
    np.testing.assert_allclose(uv[first], mesh.vertices[mesh.faces[first]][..., :2] * 0.25 + 0.5, atol=1e-7)
    assert np.isnan(uv[~first]).all()


def test_vertex_colours_are_kept_per_corner(tmp_path):
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    lines = [f"v {x!r} {y!r} {z!r} {float(x > 0)!r} {float(y > 0)!r} 0.0" for x, y, z in box.vertices.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in box.faces]
    (tmp_path / "colours.obj").write_text("\n".join(lines) + "\n")
    mesh = morph.io.load_mesh(tmp_path / "colours.obj")
    colours = mesh.metadata["morph_corner_color"]
    assert colours.shape == (12, 3, 4) and colours.dtype == np.uint8
    corners = mesh.vertices[mesh.faces]
    np.testing.assert_array_equal(colours[..., 0], np.where(corners[..., 0] > 0, 255, 0))
    np.testing.assert_array_equal(colours[..., 1], np.where(corners[..., 1] > 0, 255, 0))
    assert "morph_corner_uv" not in mesh.metadata


def test_degenerate_faces_of_a_file_are_dropped_counted_and_their_uvs_with_them(tmp_path):
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    vertices = np.concatenate([box.vertices, box.vertices[:1], (box.vertices[:1] + box.vertices[1:2]) / 2])
    # a triangle whose corners are two copies of one position, and one of zero area
    faces = np.concatenate([box.faces[:6], [[0, 8, 1], [0, 9, 1]], box.faces[6:]])
    uv = np.random.default_rng(0).uniform(size=(len(faces), 3, 2))
    mesh = morph.io.load_mesh(write_obj(tmp_path / "box.obj", vertices, faces, uv=uv))
    assert mesh.metadata["morph_dropped_faces"] == 2
    assert len(mesh.faces) == 12 and len(mesh.vertices) == 8 and mesh.is_watertight
    kept = np.r_[0:6, 8:14]
    np.testing.assert_array_equal(mesh.metadata["morph_corner_uv"], uv[kept])
    np.testing.assert_array_equal(mesh.vertices[mesh.faces], vertices[faces[kept]])


def test_a_face_listed_twice_stays_once_and_a_sheet_doubled_back_goes():
    """Two faces on one triangle's corners wound alike are one face; wound opposite ways they
    add nothing to what the surface encloses (a fin of no volume): both go."""
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    fin = np.array([[0.0, 0.0, 1.0], [0.0, 0.5, 2.0], [0.5, 0.0, 2.0]])  # on a corner of the box
    vertices = np.concatenate([box.vertices, fin[1:]])
    corner = int(np.flatnonzero(np.all(box.vertices == [-1.0, -1.0, 1.0], axis=1))[0])
    flap = [[corner, 8, 9], [9, 8, corner]]
    faces = np.concatenate([box.faces, box.faces[3:4], flap, box.faces[5:6]])
    mesh = morph.io.load_mesh((vertices, faces))
    assert mesh.metadata["morph_dropped_faces"] == 4 and mesh.metadata["morph_dropped_doubled"] == 4
    assert len(mesh.faces) == 12 and mesh.is_watertight and mesh.is_winding_consistent
    s = morph.sample(mesh, morph.Axis([[0, 0, -0.5], [0, 0, 0.5]]), morph.Grid(8, 16, 2))
    assert "4 degenerate or doubled faces dropped (4 doubled)" in dict(s.report.rows())["input"]


def test_unreferenced_vertices_of_a_file_are_dropped(tmp_path):
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    vertices = np.concatenate([[[9.0, 9.0, 9.0]], box.vertices])
    mesh = morph.io.load_mesh(write_ply(tmp_path / "box.ply", vertices, box.faces + 1))
    np.testing.assert_array_equal(mesh.vertices, box.vertices)
    assert mesh.body_count == 1


def test_unreferenced_vertices_of_a_mesh_object_are_dropped():
    """A stray point no face uses (faces cut away, left in the arrays) would count in the
    mesh's size and in its fidelity: the sampling of a sphere with one far away is as good as
    without it, and a mesh with none is returned itself."""
    sphere = trimesh.creation.icosphere(3)
    stray = trimesh.Trimesh(np.concatenate([[[9.0, 9.0, 9.0]], sphere.vertices]), sphere.faces + 1, process=False)
    loaded = morph.io.load_mesh(stray)
    np.testing.assert_array_equal(loaded.vertices, sphere.vertices)
    np.testing.assert_array_equal(loaded.faces, sphere.faces)
    np.testing.assert_array_equal(morph.io.load_mesh((stray.vertices, stray.faces)).vertices, sphere.vertices)
    assert morph.io.load_mesh(sphere) is sphere
    axis = morph.Axis([[0, 0, -0.5], [0, 0, 0.5]])
    with_stray = morph.sample(stray, axis, morph.Grid(8, 16, 2), through="rays").report.fidelity.hausdorff
    without = morph.sample(sphere, axis, morph.Grid(8, 16, 2), through="rays").report.fidelity.hausdorff
    assert with_stray == without < 0.05


def test_files_with_no_triangles_are_refused(tmp_path):
    (tmp_path / "points.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(InputError, match="holds no triangles"):
        morph.io.load_mesh(tmp_path / "points.obj")
    (tmp_path / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    with pytest.raises(InputError, match="flat.obj: every triangle is degenerate") as flat:
        morph.io.load_mesh(tmp_path / "flat.obj")
    assert "nothing to sample" in str(flat.value) and "precision" not in str(flat.value)


def test_a_part_rounded_flat_far_from_the_origin_is_told_why(tmp_path):
    """A unit ball a billion units out, written as trimesh writes PLY (float32 coordinates):
    every vertex rounds to one of a few points, and the error says why."""
    ball = trimesh.creation.icosphere(2)
    ball.apply_translation([1e9, 0.0, 0.0])
    ball.export(tmp_path / "far.ply")
    with pytest.raises(InputError, match="every triangle is degenerate") as far:
        morph.io.load_mesh(tmp_path / "far.ply")
    assert "1e+09 from the origin" in str(far.value) and "double precision" in str(far.value)


def test_a_checked_mesh_is_checked_again_after_it_changes(ball):
    mesh = ball.copy()
    first = morph.io.load_mesh(mesh)
    assert morph.io.load_mesh(mesh) is first
    mesh.vertices[0] = [np.nan, 0.0, 0.0]
    with pytest.raises(InputError, match="not finite"):
        morph.io.load_mesh(mesh)


def test_checked_meshes_are_not_kept_alive(ball):
    mesh = ball.copy()
    morph.io.load_mesh(mesh)
    ref = weakref.ref(mesh)
    del mesh
    gc.collect()
    assert ref() is None


def test_an_obj_with_a_latin1_comment_and_a_byte_order_mark_loads(tmp_path):
    text = "# café, été\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
    for name, data in (("latin1.obj", text.encode("latin-1")), ("bom.obj", b"\xef\xbb\xbf" + text.encode("utf-8")),
                       ("both.obj", b"\xef\xbb\xbf" + text.encode("latin-1"))):
        (tmp_path / name).write_bytes(data)
        mesh = load_mesh(tmp_path / name)
        assert mesh.vertices.shape == (4, 3) and mesh.is_watertight and mesh.metadata["file_name"] == name
    off = "\ufeffOFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"
    (tmp_path / "bom.off").write_bytes(off.encode("utf-8"))
    assert load_mesh(tmp_path / "bom.off").is_watertight


def test_a_closed_mesh_wound_inconsistently_is_rewound_and_an_open_one_reported():
    ball = trimesh.creation.icosphere(2)
    faces = ball.faces.copy()
    faces[::7] = faces[::7, ::-1]
    mesh = load_mesh((ball.vertices, faces))
    assert mesh.is_winding_consistent and mesh.volume > 0
    assert mesh.metadata["morph_rewound_faces"] == len(faces[::7])
    report = morph.sample(mesh, [[0, 0, -0.3], [0, 0, 0.3]], morph.Grid(6, 12, 2)).report
    assert report.input_rewound_faces == len(faces[::7]) and report.flipped_faces == 0
    assert report.input_winding_consistent and "faces rewound" in dict(report.rows())["input"]
    # Open: which way a face should turn is not decided by its neighbours alone; reported.
    open_faces = faces[ball.triangles_center[:, 2] < 0.8]
    open_mesh = load_mesh((ball.vertices, open_faces))
    assert "morph_rewound_faces" not in open_mesh.metadata
    report = morph.sample(open_mesh, [[0, 0, -0.3], [0, 0, 0.3]], morph.Grid(6, 12, 2), on_miss="fill").report
    assert not report.input_winding_consistent
    assert any(p.startswith("inconsistent winding") for p in report.problems)


def test_an_obj_counting_vertices_from_zero_is_refused_with_its_line(tmp_path):
    """OBJ counts vertices from 1; trimesh reads a face's 0 as the first vertex and shifts the
    rest, so a 0-based file would load scrambled."""
    cube = trimesh.creation.box()
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in cube.vertices.tolist()]
    lines += [f"f {a} {b} {c}" for a, b, c in cube.faces.tolist()]  # 0-based
    path = tmp_path / "zero.obj"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"zero\.obj line (9|1[0-9]|20): a face names vertex 0, but OBJ counts "
                                         r"vertices from 1"):
        load_mesh(path)
    assert main(["info", str(path), "--sections", "4", "--angles", "8", "--cap-rings", "1"]) == 2
    # Zeros elsewhere are coordinates and texture indices of a well-formed file.
    ok = write_obj(tmp_path / "ok.obj", np.vstack([[0.0, 0.0, 0.0], cube.vertices[1:]]), cube.faces,
                   header=["vt 0 0", "# f 0 1 2"])
    assert len(load_mesh(ok).faces) == 12


def test_zero_based_lines_are_told_apart_from_zero_coordinates():
    from morph.io import _zero_based_line

    assert _zero_based_line(b"v 0 0 0\nv 1 0 0\nf 1 2 3\n") is None
    assert _zero_based_line(b"v 0 0 0\nf 3 0 1\n") == 2
    assert _zero_based_line(b"f 1/1 0/2 2/3\r\n") == 1
    assert _zero_based_line(b"f 1//0 2//1 3//2\n") is None  # a normal's 0 (malformed, but not this)
    assert _zero_based_line(b"f 10 20 30\nf 1 2 0") == 2
    assert _zero_based_line(b"f -1 -2 -3\n") is None


@pytest.mark.parametrize("scale", [1e-12, 1e12, 1e18])
def test_distances_to_a_surface_scale_with_it(scale):
    """Closest-point queries run on the mesh scaled to a unit size, so they find their faces
    however large or small it is (at 1e-12 Warp's point queries found none before)."""
    from morph.search import SurfaceBVH

    sphere = trimesh.creation.icosphere(2)
    points = np.random.default_rng(0).normal(size=(64, 3)) * 0.6
    expected = SurfaceBVH(sphere.vertices, sphere.faces).distances(points)
    bvh = SurfaceBVH(sphere.vertices * scale, sphere.faces)
    np.testing.assert_allclose(bvh.distances(points * scale), expected * scale, rtol=1e-9)
    assert np.all(bvh.closest_faces(points * scale) >= 0)
    s = morph.sample((sphere.vertices * scale, sphere.faces), np.array([[0, 0, -0.8], [0, 0, 0.8]]) * scale,
                     (8, 16, 2))
    unit = morph.sample((sphere.vertices, sphere.faces), np.array([[0, 0, -0.8], [0, 0, 0.8]]), (8, 16, 2))
    assert s.report.fidelity.hausdorff == pytest.approx(unit.report.fidelity.hausdorff, rel=1e-6)


def test_a_mesh_beyond_its_searches_reach_is_refused_saying_how_to_scale_it():
    cube = trimesh.creation.box()
    with pytest.raises(InputError, match=r"lie up to 5e\+29 from its centre, beyond the 1e\+18 its searches reach: "
                                         r"scale it down \(normalize=True"):
        morph.sample((cube.vertices * 1e30, cube.faces), np.array([[0, 0, -0.4], [0, 0, 0.4]]) * 1e30, (4, 8, 1))
    with pytest.raises(InputError, match="beyond the 1e\\+18"):
        morph.fit_axis((cube.vertices * 1e30, cube.faces))


@pytest.mark.parametrize("offset", [0.5, np.nan])
def test_face_indices_that_are_not_whole_numbers_are_refused(offset):
    cube = trimesh.creation.box()
    with pytest.raises(InputError, match="face indices must be whole numbers"):
        load_mesh((cube.vertices, cube.faces + offset))
    assert len(load_mesh((cube.vertices, cube.faces.astype(np.float64))).faces) == 12
