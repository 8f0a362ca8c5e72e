"""Time to write one animated file of a morph: glTF morph targets, USD time samples, PC2.

    python benchmarks/bench_export.py [--quick] [--json PATH] [--repeat K] [--device D] [--frames T]

A :class:`morph.Morph` of the paper's cube into its cone (``morph.shapes.box`` and
``cone``) is built on grids of about 1.5k, 10k and 50k vertices (``Grid(128, 256, 32)`` has
49154). For T frames (120 by default, t from 0 to 1) it times:

- ``in-betweens``: ``m.vertices`` over the frames, FRAME_CHUNK at a time into one buffer,
  as every export computes them: the part of each time that is not writing;
- ``glb``: ``morph.export(m, "x.glb", times)`` (K morph targets, positions and normals,
  vertices split along sharp edges, the one-hot weights animation);
- ``usd``: ``morph.export(m, "x.usd", times)`` (binary layer: points, extent and normals
  sampled at every frame, saved every chunk);
- ``pc2``: ``morph.export(m, "x.pc2", times)`` (float32 positions);
- ``sequence``: the in-betweens of a :class:`morph.Sequence` through the cube, the cone and
  a ball on the same grid (keyed splines, one launch a chunk), and ``sequence glb`` its
  glb, beside the Morph's in-betweens and glb of the same run (their ratios).

Each run writes a new file in a temporary folder beside the script's working folder
(removed at the end), so the times do not include deleting the previous run's file. The
goal: a glb of 120 frames of 50k vertices in under 1 s. Needs the optional packages
(``pip install "axismorph[gltf,usd]"``).
"""

import os
import sys
import tempfile
import warnings

import numpy as np

import common
import morph
from morph import output

#: ``(sections, angles, cap_rings)``: 1538, 10242 and 49154 vertices.
GRIDS = ((16, 64, 4), (48, 128, 16), (128, 256, 32))
#: The goal for the largest grid at 120 frames, seconds.
GOAL_S = 1.0

COLUMNS = [
    ("vertices", "vertices", "d"),
    ("frames", "frames", "d"),
    ("compute_s", "in-betweens s", ".4f"),
    ("glb_s", "glb s", ".4f"),
    ("usd_s", "usd s", ".4f"),
    ("pc2_s", "pc2 s", ".4f"),
    ("glb_mb", "glb MB", ".1f"),
    ("usd_mb", "usd MB", ".1f"),
    ("pc2_mb", "pc2 MB", ".1f"),
    ("glb_rate", "glb MB/s", ".0f"),
    ("sequence_s", "sequence in-betweens s", ".4f"),
    ("sequence_ratio", "sequence / morph", ".2f"),
    ("sequence_glb_s", "sequence glb s", ".4f"),
]


def build_morph(grid, device):
    shapes = morph.shapes
    cube, cone = shapes.box(), shapes.cone()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.SamplingWarning)  # the coarsest grid is a little coarse for the cone
        return morph.Morph(cube.mesh, cone.mesh, cube.axis, cone.axis, grid=grid, device=device)


def build_sequence(grid, device):
    shapes = morph.shapes
    objects = [shapes.box(), shapes.cone(), shapes.sphere()]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.SamplingWarning)
        return morph.Sequence([o.mesh for o in objects], [o.axis for o in objects], grid=grid, device=device)


def in_betweens(m, times):
    """The in-betweens as an export computes them: a chunk at a time into one buffer."""
    size = output.FRAME_CHUNK
    buffer = np.empty((min(size, len(times)), len(m.source.vertices), 3))
    for start in range(0, len(times), size):
        block = times[start:start + size]
        m.vertices(block, out=buffer[:len(block)])


def run_grid(grid, frames, repeat, device, folder):
    m = build_morph(grid, device)
    times = np.linspace(0.0, 1.0, frames)
    record = {"vertices": grid.vertex_count, "frames": frames, "grid": common.grid_label(grid)}
    record["compute_s"] = common.measure(lambda: in_betweens(m, times), repeat, device=device)["best"]
    for ext in ("glb", "usd", "pc2"):
        runs = iter(range(10**6))

        def write():
            return morph.export(m, os.path.join(folder, f"{grid.vertex_count}_{next(runs)}.{ext}"), times)

        timed = common.measure(write, repeat, device=device)
        record[f"{ext}_s"] = timed["best"]
        record[f"{ext}_median_s"] = timed["median"]
        record[f"{ext}_mb"] = os.path.getsize(timed["result"]) / 1e6
        for name in os.listdir(folder):
            os.remove(os.path.join(folder, name))
    record["glb_rate"] = record["glb_mb"] / record["glb_s"]
    s = build_sequence(grid, device)
    record["sequence_s"] = common.measure(lambda: in_betweens(s, times), repeat, device=device)["best"]
    record["sequence_ratio"] = record["sequence_s"] / record["compute_s"]
    runs = iter(range(10**6))
    record["sequence_glb_s"] = common.measure(
        lambda: morph.export(s, os.path.join(folder, f"sequence_{next(runs)}.glb"), times), repeat, device=device)["best"]
    for name in os.listdir(folder):
        os.remove(os.path.join(folder, name))
    if grid.vertex_count > 40000 and frames == 120:
        record["goal_s"] = GOAL_S
        record["goal_met"] = record["glb_s"] < GOAL_S
    return record


def parse_args(argv):
    parser = common.base_parser(__doc__, "only the smallest grid (a few seconds)", repeat=3)
    parser.add_argument("--frames", type=int, default=120, help="frames in the file (default 120)")
    return parser.parse_args(argv)


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    for module, extra in (("pygltflib", "gltf"), ("pxr", "usd")):
        try:
            __import__(module)
        except ImportError:
            sys.exit(f'bench_export.py needs {module}: pip install "axismorph[{extra}]"')
    device, info = common.begin(args.device)
    records = []
    with tempfile.TemporaryDirectory(prefix="bench_export_", dir=".") as folder:
        for sections, angles, cap_rings in GRIDS[:1] if args.quick else GRIDS:
            record = run_grid(morph.Grid(sections, angles, cap_rings), args.frames, args.repeat, device, folder)
            records.append(record)
            print(f"  {record['vertices']} vertices x {record['frames']} frames: glb {record['glb_s']:.3f} s, "
                  f"usd {record['usd_s']:.3f} s, pc2 {record['pc2_s']:.3f} s", file=sys.stderr, flush=True)
    common.finish(info, records, COLUMNS, args.json)
    for record in records:
        if "goal_s" in record:
            print(f"\nglb of {record['frames']} frames of {record['vertices']} vertices: {record['glb_s']:.3f} s "
                  f"(goal: under {record['goal_s']:.0f} s): {'met' if record['goal_met'] else 'not met'}")
    return records


if __name__ == "__main__":
    main()
