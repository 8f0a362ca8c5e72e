"""The whole job, split by stage: a 120-frame 1920x1080 morph of two ~100k-face meshes.

    python benchmarks/bench_end_to_end.py [--quick] [--json PATH] [--frames N] [--size WxH] [--device D]

Source: a bent tube (``morph.shapes.generalized_cylinder``, 100k faces); target: the 100k-face
gear prism of ``bench_adjustment``. Grid 128 x 256 with 32 cap rings (49k vertices, 98k
triangles). Stages, each timed once after a warm-up of the kernels:

- ``bvh``: both meshes' Warp BVHs;
- ``sampling``: both plain samplings;
- ``adjustment``: what feature adjustment and the common topology add (``Morph`` minus
  the two samplings);
- ``in-betweens``: ``Morph.vertices`` for all frames;
- ``render + png``: ``viewer.render_sequence`` of all frames at the size with 4x MSAA,
  PNG files included (it computes its own in-betweens in chunks, overlapped).

``compute share`` is the in-betweens' time over the time of the job (bvh + sampling +
adjustment + render + png).
"""

import sys
import tempfile
import time

import numpy as np

import common
import morph
from morph.search import SurfaceBVH

from bench_adjustment import gear

GRID = (128, 256, 32)


def tube(samples=500, points=100):
    t = np.linspace(0.0, 1.0, 200)
    curve = np.stack([0.6 * np.sin(1.2 * t), 0.2 * t, 3.0 * t - 1.5], axis=1)
    angle = np.linspace(0.0, 2 * np.pi, points, endpoint=False)
    profile = 0.7 * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    shape = morph.shapes.generalized_cylinder(curve, profile, scale=lambda s: 1.0 + 0.3 * np.sin(np.pi * s),
                                              samples=samples)
    return shape.mesh, shape.axis


def clock(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def run(frames, size, device, quick):
    import viewer

    (a_mesh, a_axis), (b_mesh, b_axis) = tube(samples=50 if quick else 500), gear(samples=52 if quick else 520)
    grid = morph.Grid(*((16, 32, 4) if quick else GRID))
    morph.Morph(a_mesh, b_mesh, a_axis, b_axis, grid=morph.Grid(4, 8, 1), device=device)  # compile the kernels
    (bvh_a, bvh_b), t_bvh = clock(lambda: (SurfaceBVH(a_mesh.vertices, a_mesh.faces, device),
                                           SurfaceBVH(b_mesh.vertices, b_mesh.faces, device)))
    _, t_sampling = clock(lambda: (morph.sample(a_mesh, a_axis, grid, bvh=bvh_a),
                                   morph.sample(b_mesh, b_axis, grid, bvh=bvh_b)))
    m, t_morph = clock(lambda: morph.Morph(a_mesh, b_mesh, a_axis, b_axis, grid=grid, device=device))
    t_adjustment = max(t_morph - t_sampling - t_bvh, 0.0)
    times = np.linspace(0.0, 1.0, frames)
    _, t_between = clock(lambda: m.vertices(times))
    with tempfile.TemporaryDirectory() as out:
        _, t_render = clock(lambda: viewer.render_sequence(m, times, out, size=size, samples=4, progress=False))
    total = t_bvh + t_sampling + t_adjustment + t_render
    return {
        "faces": f"{len(a_mesh.faces)} + {len(b_mesh.faces)}",
        "grid": common.grid_label(grid),
        "vertices": int(len(m.source.vertices)),
        "frames": frames,
        "size": f"{size[0]}x{size[1]}",
        "bvh_s": t_bvh,
        "sampling_s": t_sampling,
        "adjustment_s": t_adjustment,
        "in_betweens_s": t_between,
        "render_png_s": t_render,
        "total_s": total,
        "compute_share": t_between / total,
    }


COLUMNS = [("faces", "faces", "s"), ("grid", "grid", "s"), ("frames", "frames", "d"), ("size", "size", "s"),
           ("bvh_s", "bvh s", ".3f"), ("sampling_s", "sampling s", ".3f"), ("adjustment_s", "adjustment s", ".3f"),
           ("in_betweens_s", "in-betweens s", ".3f"), ("render_png_s", "render + png s", ".2f"),
           ("total_s", "total s", ".2f"), ("compute_share", "in-betweens share", ".1%")]


def parse_args(argv):
    parser = common.base_parser(__doc__, "tiny meshes and grid, 4 frames at 320x180", repeat=1)
    parser.add_argument("--frames", type=int, default=None, help="frames (default 120, 4 with --quick)")
    parser.add_argument("--size", default=None, help="frame size WxH (default 1920x1080, 320x180 with --quick)")
    return parser.parse_args(argv)


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    device, info = common.begin(args.device)
    size = tuple(int(v) for v in (args.size or ("320x180" if args.quick else "1920x1080")).split("x"))
    record = run(args.frames or (4 if args.quick else 120), size, device, args.quick)
    print(f"  total {record['total_s']:.2f} s, in-betweens {record['compute_share']:.1%}", file=sys.stderr)
    return common.finish(info, [record], COLUMNS, args.json)


if __name__ == "__main__":
    main()
