"""The validity check (``morph.check``) against the rest of a ``morph run`` without rendering.

    python benchmarks/bench_check.py [--quick] [--json PATH] [--repeat K] [--device D] [--frames T]

The paper's cube into its cone (``morph.shapes.box`` and ``cone``, their PLY files and axis
files written to a temporary folder) on ``morph run``'s default grid at 128 x 256 (8 cap
rings: 36866 vertices, 73728 triangles) over T frames (300 by default). Timed:

- ``run``: ``morph run SOURCE TARGET ... --frames T --no-check`` in this process: reading,
  sampling, adjustment, the in-betweens and their PLY files (the rest of the run);
- ``check``: ``morph.check(m, times)`` of the same morph, split into its stages: the
  in-betweens it computes (``in-betweens``), the per-time sums (``sums``: areas, volume,
  degenerate and reversing triangles) and the incremental self-intersection test
  (``self-intersections``);
- ``exhaustive``: the check as it was, every time tested afresh (numpy sums and a refitted
  BVH per time), run once.

``check / run`` is the goal's ratio (at most 0.25); ``speed-up`` is exhaustive over check.
``peak MB`` is the anonymous memory the check adds at its peak, in a fresh process
(:func:`morph.device.peak_memory`); a further row checks LONG_FRAMES
frames, longer than ``morph.check`` holds at once (``CHUNK_BYTES``), whose peak stays that
of a chunk.
"""

import importlib
import json
import os
import sys
import tempfile
import time

import numpy as np

import common
import morph
from morph import cli

checking = importlib.import_module("morph.check")  # the module; morph.check is the function

GRID, QUICK_GRID = (128, 256, 8), (16, 32, 4)
GOAL = 0.25
#: Frames of the row that checks more in-betweens than one chunk holds (about 4 chunks).
LONG_FRAMES, QUICK_LONG_FRAMES = 2400, 60

#: The check of the cube-to-cone morph in a fresh process: its seconds and the peak of
#: anonymous resident memory it adds.
MEASURE = """
import importlib, json, sys, time
import numpy as np
import morph
from morph.device import peak_memory

grid, frames, chunk = json.loads(sys.argv[1])
cube, cone = morph.shapes.box(), morph.shapes.cone()
m = morph.Morph(cube.mesh, cone.mesh, cube.axis, cone.axis, grid=morph.Grid(*grid))
checking = importlib.import_module("morph.check")  # the module; morph.check is the function
if chunk:
    checking.CHUNK_BYTES = chunk
morph.check(m, np.linspace(0.0, 1.0, 3))  # kernels loaded
start = time.perf_counter()
report, peak = peak_memory(lambda: morph.check(m, np.linspace(0.0, 1.0, frames)))
seconds = time.perf_counter() - start
print(json.dumps({"seconds": seconds, "peak": peak, "crossings": int(report.self_intersections.sum())}))
"""

COLUMNS = [("grid", "grid", "s"), ("triangles", "triangles", "d"), ("frames", "frames", "d"),
           ("run_s", "run --no-check s", ".2f"), ("check_s", "check s", ".2f"),
           ("between_s", "in-betweens s", ".3f"), ("sums_s", "sums s", ".3f"),
           ("crossings_s", "self-intersections s", ".2f"), ("exhaustive_s", "exhaustive s", ".2f"),
           ("ratio", "check / run", ".2f"), ("speedup", "speed-up", ".1f"), ("peak_mb", "peak MB", ".0f")]


def write_inputs(folder):
    """The cube and the cone as PLY files with their axis files; returns the four paths."""
    cube, cone = morph.shapes.box(), morph.shapes.cone()
    paths = []
    for name, shape in (("cube", cube), ("cone", cone)):
        mesh_path, axis_path = os.path.join(folder, f"{name}.ply"), os.path.join(folder, f"{name}_axis.json")
        shape.mesh.export(mesh_path)
        with open(axis_path, "w", encoding="utf-8") as fh:
            json.dump({"points": np.asarray(shape.axis.points).tolist()}, fh)
        paths += [mesh_path, axis_path]
    return paths


def clock(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def stages(m, times, device):
    """Seconds of the check's stages, run as :func:`morph.check` runs them."""
    import warp as wp

    vertices, t_between = clock(lambda: np.ascontiguousarray(m.vertices(times)))
    start = time.perf_counter()
    points = wp.array(vertices, dtype=wp.vec3d, device=device, copy=not device.is_cpu)
    nonfinite, diagonal = checking.vertex_sums(points, device)
    checking.triangle_sums(points, np.asarray(m.faces), diagonal, device)
    t_sums = time.perf_counter() - start
    counter = checking.SelfIntersectionsOverTime(np.asarray(m.faces), device)
    _, t_crossings = clock(lambda: counter.count(vertices, nonfinite == 0, False, points))
    return t_between, t_sums, t_crossings


def run(grid, frames, repeat, device, quick):
    times = np.linspace(0.0, 1.0, frames)
    with tempfile.TemporaryDirectory(dir=os.getcwd()) as folder:
        source, source_axis, target, target_axis = write_inputs(folder)
        argv = ["--quiet", "run", source, target, "--source-axis", source_axis, "--target-axis", target_axis,
                "--sections", str(grid[0]), "--angles", str(grid[1]), "--cap-rings", str(grid[2]),
                "--frames", str(frames), "--no-check", "--overwrite", "--out", os.path.join(folder, "out"),
                *(["--device", device.alias] if device.is_cuda else [])]
        status = cli.main(argv)  # a warm-up: kernels compiled, files cached
        if status != 0:
            raise RuntimeError(f"morph run failed with exit status {status}")
        t_run = common.measure(lambda: cli.main(argv), repeat=repeat, warmup=0)["best"]
        m = morph.Morph(source, target, source_axis, target_axis, grid=morph.Grid(*grid), device=device)
    t_check = common.measure(lambda: morph.check(m, times), repeat=repeat, warmup=1, device=device)
    report = t_check["result"]
    between, sums, crossings = stages(m, times, device)
    exhaustive, t_exhaustive = clock(lambda: checking._exhaustive_check(m, times))
    if not np.array_equal(report.self_intersections, exhaustive.self_intersections):
        raise RuntimeError("the incremental check counted other self-intersections than the exhaustive one")
    return {"grid": common.grid_label(morph.Grid(*grid)), "triangles": int(len(m.faces)), "frames": frames,
            "run_s": t_run, "check_s": t_check["best"], "between_s": between, "sums_s": sums,
            "crossings_s": crossings, "exhaustive_s": t_exhaustive, "ratio": t_check["best"] / t_run,
            "speedup": t_exhaustive / t_check["best"], "self_intersections": int(report.self_intersections.sum())}


def measured(grid, frames, chunk=None):
    """``{"seconds", "peak", "crossings"}`` of a check in a fresh process (:data:`MEASURE`);
    ``chunk`` overrides ``CHUNK_BYTES`` (the quick run's rows are too small to need one)."""
    import subprocess

    out = subprocess.run([sys.executable, "-c", MEASURE, json.dumps([list(grid), frames, chunk])], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def long_record(grid, frames, quick):
    """The row of a check longer than one chunk: its time and peak, beside the first row's."""
    chunk = None
    if quick:  # a few chunks of the quick grid's frames
        chunk = 16 * morph.Grid(*grid).vertex_count * 24
    out = measured(grid, frames, chunk)
    return {"grid": common.grid_label(morph.Grid(*grid)), "frames": frames, "check_s": out["seconds"],
            "peak_mb": out["peak"] / 2**20}


def parse_args(argv):
    parser = common.base_parser(__doc__, "a 16 x 32 grid and 20 frames", repeat=2)
    parser.add_argument("--frames", type=int, default=None, help="frames (default 300, 20 with --quick)")
    return parser.parse_args(argv)


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    device, info = common.begin(args.device)
    grid, frames = QUICK_GRID if args.quick else GRID, args.frames or (20 if args.quick else 300)
    record = run(grid, frames, args.repeat, device, args.quick)
    record["peak_mb"] = measured(grid, frames)["peak"] / 2**20
    long = long_record(grid, QUICK_LONG_FRAMES if args.quick else LONG_FRAMES, args.quick)
    print(f"  check {record['ratio']:.2f}x the rest of the run (goal: at most {GOAL:g}x), "
          f"{record['speedup']:.1f}x faster than the exhaustive check; peak {record['peak_mb']:.0f} MB at {frames} "
          f"frames, {long['peak_mb']:.0f} MB at {long['frames']}", file=sys.stderr)
    return common.finish(info, [record, long], COLUMNS, args.json)


if __name__ == "__main__":
    main()
