"""Frames per second of ``viewer.render_sequence`` against pyrender's ``OffscreenRenderer``.

    python benchmarks/bench_render.py [--quick] [--json PATH] [--repeat K] [--frames N] [--size WxH] [--samples S]

A :class:`morph.Morph` between an icosphere (``trimesh.creation.icosphere(4)``) and a
1.2-unit box on ``Grid(200, 250, 0)`` has 100000 triangles in its common topology. Both
sides render the same N in-betweens (24 by default) with the same camera (fitted to the
whole sequence), smooth-shaded, and write each frame as a PNG with the same encoder
(:func:`viewer.encode_png`), at 1920x1080 and 3840x2160:

- ``viewer``: one ``viewer.render_sequence`` call with MSAA 1 or 4: topology uploaded once,
  positions and normals per frame, in-betweens computed in chunks in a worker thread, PNG
  encoding in a thread pool while the next frame draws; each frame cleared, drawn and
  resolved only within the rectangle of the image its morph can cover;
- ``pyrender``: ``Morph.vertices`` for all times in one batch, then per frame a
  ``pyrender.Mesh.from_trimesh`` (smooth normals) swapped into the scene,
  ``OffscreenRenderer.render`` (EGL, ``PYOPENGL_PLATFORM=egl``; pyrender always renders
  with 4x MSAA and reads depth back too) and the PNG write.

Each side's time covers creating its renderer and everything after, best of K runs after a
one-frame warm-up. Then the viewer's frame is taken apart, each stage alone and waited for
(``ctx.finish``), median over the frames: the in-between with its normals, upload, draw,
MSAA resolve, read-back, PNG encoding (:func:`viewer.encode_png`: the "up" filter, zlib-ng
level ``viewer.constants.PNG_LEVEL`` with the run-length strategy) and the file write; and
the PNG's size and encoding time beside Pillow's default PNG writer (adaptive filters,
level 6). In ``render_sequence`` the in-betweens (a thread), drawing and encoding (a pool)
overlap, so its frame time is less than the stages' sum where there are cores to spare. ``ratio`` is viewer fps / pyrender fps; at MSAA 1 it compares against
pyrender's only setting, 4x. ``overlap`` is the intersection over union of the two sides'
silhouettes on the last frame (1 when they draw the same thing). Where pyrender is not
importable its columns are left out, with a note.
"""

import argparse
import math
import os
import sys
import tempfile
import time
import warnings

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")  # pyrender's headless backend: before it is imported

import numpy as np
import trimesh

import common
import morph
import viewer

SIZES = ((1920, 1080), (3840, 2160))
SAMPLES = (1, 4)
GRID = (200, 250, 0)
STYLE = viewer.Style(shading="smooth")

COLUMNS = [
    ("size", "size", "s"),
    ("samples", "MSAA", "d"),
    ("frames", "frames", "d"),
    ("triangles", "triangles", "d"),
    ("viewer_s", "viewer s", ".2f"),
    ("viewer_fps", "viewer fps", ".2f"),
]
PYRENDER_COLUMNS = [
    ("pyrender_s", "pyrender s (4x MSAA)", ".2f"),
    ("pyrender_fps", "pyrender fps", ".2f"),
    ("ratio", "ratio", ".2f"),
    ("overlap", "overlap", ".3f"),
]


def build_morph():
    """The benchmark's Morph: icosphere(4) to a 1.2-unit box, 100000 triangles."""
    axis = morph.Axis([[0.0, 0.0, -0.3], [0.0, 0.0, 0.3]])
    source = trimesh.creation.icosphere(subdivisions=4)
    target = trimesh.creation.box((1.2, 1.2, 1.2))
    return morph.Morph(source, target, axis, axis, grid=morph.Grid(*GRID), features=False)


def load_pyrender():
    """``(pyrender module, None)``, or ``(None, why not)`` when it cannot be imported."""
    try:
        import pyrender
    except Exception as exc:  # ImportError, or PyOpenGL failing to find EGL
        return None, f"{type(exc).__name__}: {exc}"
    return pyrender, None


def viewer_run(m, times, size, samples, camera, out_dir):
    viewer.render_sequence(m, times, out_dir, size=size, samples=samples, style=STYLE, progress=False, camera=camera)


def pyrender_run(pyrender, m, times, size, camera, out_dir):
    """Render and write ``times`` with pyrender; returns the last frame's depth (0 where empty)."""
    width, height = size
    renderer = pyrender.OffscreenRenderer(width, height)
    try:
        scene = pyrender.Scene(bg_color=[1.0, 1.0, 1.0, 1.0], ambient_light=[0.3, 0.3, 0.3])
        pose = np.linalg.inv(camera.view_matrix())
        scene.add(pyrender.PerspectiveCamera(yfov=math.radians(camera.fov_y), aspectRatio=width / height,
                                             znear=camera.near, zfar=camera.far), pose=pose)
        scene.add(pyrender.DirectionalLight(intensity=3.0), pose=pose)
        node, depth = None, None
        faces = np.asarray(m.faces)
        names = viewer.sequence.frame_names(len(times))
        for k, vertices in enumerate(m.vertices(times)):
            mesh = pyrender.Mesh.from_trimesh(trimesh.Trimesh(vertices, faces, process=False), smooth=True)
            if node is not None:
                scene.remove_node(node)
            node = scene.add(mesh)
            color, depth = renderer.render(scene)
            viewer.write_png(os.path.join(out_dir, names[k]), color)
        return depth
    finally:
        renderer.delete()


#: The stages of one frame, as :func:`stage_times` records them (milliseconds).
STAGES = ("between", "upload", "draw", "resolve", "readback", "encode", "write")
STAGE_COLUMNS = [("size", "size", "s"), ("samples", "MSAA", "d")] + [
    (f"{name}_ms", f"{label} ms", ".1f") for name, label in zip(
        STAGES, ("in-between + normals", "upload", "draw", "resolve", "read-back", "PNG encode", "write"))] + [
    ("stages_ms", "sum ms", ".1f"), ("frame_ms", "pipelined frame ms", ".1f"), ("png_kb", "PNG kB", ".0f"),
    ("pillow_ms", "Pillow PNG ms", ".1f"), ("pillow_kb", "Pillow kB", ".0f")]


def stage_times(m, times, size, samples, camera):
    """Median milliseconds of each stage of a frame (:data:`STAGES`), each run alone and
    waited for, and the PNG's size beside Pillow's; a dict of ``<stage>_ms``, ``png_kb``,
    ``pillow_ms``, ``pillow_kb``."""
    import io

    from PIL import Image

    from viewer.sequence import _frame_data

    model = viewer.morph_model(m, STYLE)
    runs = {name: [] for name in (*STAGES, "pillow")}
    sizes = {"png": [], "pillow": []}

    def timed(name, fn):
        start = time.perf_counter()
        out = fn()
        runs[name].append(time.perf_counter() - start)
        return out

    width, height = size
    buffer = bytearray(width * height * 3)
    with viewer.Renderer(width, height, samples) as renderer, tempfile.TemporaryDirectory() as tmp:
        scene = renderer.upload(model, STYLE)
        normals_of = scene._items[0].normals_of
        with renderer._current():
            for k in range(len(times)):
                vertices, normals, _, _ = timed("between", lambda: _frame_data(m, times[k:k + 1], normals_of, False))
                ctx = renderer.ctx
                timed("upload", lambda: (scene.set_vertices(vertices[0], normals=None if normals is None else normals[0]),
                                         ctx.finish()))
                timed("draw", lambda: (renderer._draw(scene, camera), ctx.finish()))
                timed("resolve", lambda: (renderer._resolve(False), ctx.finish()))
                timed("readback", lambda: renderer._resolved_color.read_into(buffer, components=3, alignment=1))
                pixels = np.frombuffer(buffer, dtype=np.uint8).reshape(height, width, 3)[::-1]
                data = timed("encode", lambda: viewer.encode_png(pixels))
                timed("write", lambda: viewer.png.write_atomic(os.path.join(tmp, f"f{k}.png"), data))
                sizes["png"].append(len(data))
                image = Image.fromarray(np.ascontiguousarray(pixels))
                out = io.BytesIO()
                timed("pillow", lambda: image.save(out, "PNG"))
                sizes["pillow"].append(out.tell())
    skip = 1 if len(times) > 1 else 0  # the first frame warms the caches
    record = {f"{name}_ms": 1e3 * float(np.median(runs[name][skip:])) for name in STAGES}
    record["stages_ms"] = sum(record[f"{name}_ms"] for name in STAGES)
    record.update(png_kb=float(np.median(sizes["png"])) / 1e3, pillow_kb=float(np.median(sizes["pillow"])) / 1e3,
                  pillow_ms=1e3 * float(np.median(runs["pillow"][skip:])))
    return record


def best_time(fn, repeat):
    runs = []
    for _ in range(max(1, repeat)):
        start = time.perf_counter()
        result = fn()
        runs.append(time.perf_counter() - start)
    return min(runs), result


def overlap(viewer_frame, pyrender_depth):
    ours = np.any(viewer.read_png(viewer_frame) != 255, axis=2)
    theirs = pyrender_depth > 0.0
    return float((ours & theirs).sum() / max((ours | theirs).sum(), 1))


def run_size(m, size, samples_list, frames, repeat, pyrender):
    times = np.linspace(0.0, 1.0, frames)
    camera = viewer.sequence_camera(m, times, size)
    records = []
    with tempfile.TemporaryDirectory() as tmp:
        viewer_run(m, times[:1], size, samples_list[0], camera, tmp)  # warm-up
        py_s = depth = None
        if pyrender is not None:
            pyrender_run(pyrender, m, times[:1], size, camera, tmp)
            py_s, depth = best_time(lambda: pyrender_run(pyrender, m, times, size, camera, tmp), repeat)
        for samples in samples_list:
            ours, _ = best_time(lambda: viewer_run(m, times, size, samples, camera, tmp), repeat)
            record = {
                "size": f"{size[0]}x{size[1]}", "width": size[0], "height": size[1], "samples": samples,
                "frames": frames, "triangles": len(m.faces), "viewer_s": ours, "viewer_fps": frames / ours,
                "pyrender_s": py_s, "pyrender_fps": None if py_s is None else frames / py_s,
                "ratio": None if py_s is None else py_s / ours,
                "overlap": None if depth is None else overlap(os.path.join(tmp, viewer.sequence.frame_names(frames)[-1]),
                                                             depth),
                **stage_times(m, times, size, samples, camera),
            }
            record["frame_ms"] = 1e3 * ours / frames
            records.append(record)
            print(f"  {record['size']} MSAA {samples}: viewer {record['viewer_fps']:.2f} fps"
                  + ("" if py_s is None else f", pyrender {record['pyrender_fps']:.2f} fps"),
                  file=sys.stderr, flush=True)
    return records


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the smallest size, a few frames")
    parser.add_argument("--json", metavar="PATH", help="write the machine and the raw records to PATH")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per measurement, after a warm-up")
    parser.add_argument("--frames", type=int, default=None, help="frames per run (default 24, 3 with --quick)")
    parser.add_argument("--size", action="append", metavar="WxH", help="image size (repeatable; default both)")
    parser.add_argument("--samples", type=int, action="append", help="MSAA samples (repeatable; default 1 and 4)")
    return parser.parse_args(argv)


def _sizes(args):
    if args.size:
        try:
            return [tuple(int(x) for x in s.lower().split("x")) for s in args.size]
        except ValueError:
            raise SystemExit(f"--size must be WIDTHxHEIGHT, got {args.size}") from None
    return SIZES[:1] if args.quick else SIZES


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    ok, reason = viewer.context_available("egl")
    if not ok:
        raise SystemExit(f"no EGL context, nothing to measure: {reason}")
    pyrender, missing = load_pyrender()
    info = common.machine()
    with viewer.Renderer(1, 1, samples=0) as r, r._current():
        info["gl_renderer"] = r.ctx.info["GL_RENDERER"]
        info["gl_version"] = r.ctx.info["GL_VERSION"]
    info["moderngl"] = common._version("moderngl")
    info["pyrender"] = common._version("pyrender") if pyrender is not None else "absent"
    print(common.machine_line(info) + f"; GL {info['gl_renderer']} ({info['gl_version']}), "
          f"moderngl {info['moderngl']}, pyrender {info['pyrender']}")
    frames = args.frames or (3 if args.quick else 24)
    m = build_morph()
    records = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # PyOpenGL's, under pyrender
        for size in _sizes(args):
            records += run_size(m, size, args.samples or SAMPLES, frames, args.repeat, pyrender)
    print()
    print(common.markdown_table(records, COLUMNS + (PYRENDER_COLUMNS if pyrender is not None else [])))
    print()
    print(common.markdown_table(records, STAGE_COLUMNS))
    if pyrender is None:
        print(f"\npyrender columns left out: pyrender is not importable ({missing}); pip install pyrender")
    if args.json:
        common.write_json(args.json, info, records)
    return records


if __name__ == "__main__":
    main()
