"""The kernels' own rates on one device, against that device's limits.

    python benchmarks/bench_device.py [--quick] [--json PATH] [--repeat K] [--device D]

Meant for a GPU (``--device cuda``), where host transfers would hide the kernels, it runs
on any Warp device. Everything is timed on arrays already on the device, the device
synchronised before and after each timed call:

- ``copy``: ``wp.copy`` between two device arrays of COPY_BYTES (GPU) or QUICK_COPY_BYTES;
  bandwidth = bytes read + written / time. It is the memory-bandwidth limit below, and is
  measured after the kernels (on this project's CPU, kernels timed after it ran slower).
- ``sampling``: ``SurfaceBVH.search().hits`` (the search "auto" takes there) on a deformed icosphere of 1.3M
  faces (``common.deformed_icosphere(8)``), half-lines per second; beside it the bare BVH
  query on the same half-lines (``SurfaceBVH.cast_on_device``: first-hit triangle only),
  the ray rate Warp's BVH reaches on that device, and the time the sampling's outputs take
  at the copy bandwidth. Target on an H100/H200: 1e9 half-lines per second.
- ``interpolation``: ``morph.interpolation.launch_interpolation`` of 120 times of the
  interpolation benchmark's morph, vertices per second, against the bytes it must move
  (``bench_interpolation.bytes_moved``) at the copy bandwidth.
"""

import sys

import numpy as np
import warp as wp

import common
import morph
from bench_interpolation import build_morph, bytes_moved
from morph.search import SurfaceBVH
from morph.interpolation import interpolate_axis, launch_interpolation
from morph.sampling import half_lines

#: Bytes of each array of the copy that measures the device's bandwidth.
COPY_BYTES = 1 << 30
QUICK_COPY_BYTES = 1 << 26
#: ``(subdivisions, grids)`` of the sampling: the 1.3M-face mesh on the two finest grids.
SAMPLING = (8, ((512, 1024, 128), (1024, 2048, 256)))
QUICK_SAMPLING = (3, ((64, 128, 16),))
#: Bytes a sampled half-line writes: face (4), distance and facing (2 x 8), barycentric,
#: position and local coordinates (3 x 24).
SAMPLE_BYTES = 4 + 2 * 8 + 3 * 24
#: ``(grid, times)`` of the interpolation.
INTERPOLATION = ((256, 384, 8), 120)
QUICK_INTERPOLATION = ((24, 64, 4), 8)
#: Half-lines per second a GPU is to reach on the 1.3M-face mesh.
TARGET_RATE = 1e9

COLUMNS = [
    ("stage", "stage", "s"),
    ("size", "size", "s"),
    ("time_s", "time s", ".3g"),
    ("rate", "per second", ".3g"),
    ("unit", "of", "s"),
    ("limit", "limit", "s"),
    ("limit_s", "limit s", ".3g"),
    ("ratio", "time / limit", ".2f"),
]


def copy_bandwidth(nbytes, repeat, device):
    """Bytes per second (read + write) of ``wp.copy`` between two device arrays."""
    src = wp.zeros(nbytes // 8, dtype=wp.float64, device=device)
    dst = wp.empty_like(src)
    timed = common.measure(lambda: wp.copy(dst, src), repeat, device=device)
    return 2 * nbytes / timed["best"], timed["best"]


def sampling_records(subdivisions, grids, repeat, device):
    mesh = common.deformed_icosphere(subdivisions)
    axis = common.straight_axis()
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, device)
    records = []
    for sections, angles, cap_rings in grids:
        grid = morph.Grid(sections, angles, cap_rings)
        points = axis.resample(sections)
        frames = morph.rotation_minimizing_frames(points, axis.up)
        origins, directions = half_lines(points, frames, grid)
        starts, dirs = bvh.to_device(origins - bvh.center, wp.vec3), bvh.to_device(directions, wp.vec3)
        search = bvh.search("auto")
        sample = common.measure(lambda: search.hits(points, frames, grid), repeat, device=device)
        cast = common.measure(lambda: bvh.cast_on_device(starts, dirs), repeat, device=device)
        hits = int(np.count_nonzero(sample["result"]["face"].numpy() >= 0))
        if hits != grid.vertex_count:
            raise RuntimeError(f"{grid.vertex_count - hits} half-lines missed the test mesh")
        count, label = grid.vertex_count, f"{len(mesh.faces)} faces, {common.grid_label(grid)}"
        records.append(_record("sampling", label, sample["best"], count, "half-lines", "Warp BVH query", cast["best"]))
        records.append(_record("sampling", label, sample["best"], count, "half-lines", "outputs at copy bandwidth",
                               None, limit_bytes=count * SAMPLE_BYTES))
    return records


def interpolation_record(grid_size, count, repeat, device):
    grid = morph.Grid(*grid_size)
    m = build_morph(grid, device)
    src, tgt = m.source, m.target
    times = np.linspace(0.0, 1.0, count)
    points, frames = interpolate_axis(src.axis_points, src.axis_frames, tgt.axis_points, tgt.axis_frames, times,
                                      m.anchor, m.turn)
    by_time = [wp.array(times, dtype=wp.float64, device=device), wp.array(points, dtype=wp.vec3d, device=device),
               wp.array(frames, dtype=wp.mat33d, device=device)]
    by_vertex = [wp.array(src.attachment.astype(np.int32), dtype=wp.int32, device=device),
                 wp.array(src.local, dtype=wp.vec3d, device=device), wp.array(tgt.local, dtype=wp.vec3d, device=device)]
    target = wp.empty((count, grid.vertex_count), dtype=wp.vec3d, device=device)
    timed = common.measure(lambda: launch_interpolation(by_time, by_vertex, target, device), repeat, device=device)
    expected = m.vertices(times)
    if not np.allclose(target.numpy(), expected, rtol=0.0, atol=1e-12):
        raise RuntimeError("the interpolation on the device disagrees with Morph.vertices")
    label = f"{grid.vertex_count} vertices x {count} times"
    return _record("interpolation", label, timed["best"], count * grid.vertex_count, "vertices",
                   "bytes at copy bandwidth", None, limit_bytes=bytes_moved(count, grid.vertex_count, grid.sections))


def _record(stage, size, seconds, items, unit, limit, limit_seconds, limit_bytes=None):
    """One row; a limit given in bytes gets its seconds from the copy bandwidth later."""
    record = {"stage": stage, "size": size, "time_s": seconds, "items": items, "rate": items / seconds,
              "unit": unit, "limit": limit, "limit_s": limit_seconds, "limit_bytes": limit_bytes}
    record["ratio"] = seconds / limit_seconds if limit_seconds else None
    return record


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = common.base_parser(__doc__, "a small mesh, grid and batch (a few seconds)", repeat=5).parse_args(argv)
    device, info = common.begin(args.device)
    # The large copy runs last: after it, on this CPU, the interpolation ran up to 1.7x slower.
    grid_size, count = QUICK_INTERPOLATION if args.quick else INTERPOLATION
    interpolation = interpolation_record(grid_size, count, args.repeat, device)
    subdivisions, grids = QUICK_SAMPLING if args.quick else SAMPLING
    sampling = sampling_records(subdivisions, grids, args.repeat, device)
    nbytes = QUICK_COPY_BYTES if args.quick else COPY_BYTES
    bandwidth, copy_s = copy_bandwidth(nbytes, args.repeat, device)
    print(f"  copy bandwidth {bandwidth / 1e9:.1f} GB/s (read + write) on {device}", file=sys.stderr)
    records = [_record("copy", f"{nbytes >> 20} MiB", copy_s, 2 * nbytes, "bytes", "itself", copy_s),
               *sampling, interpolation]
    for r in records:
        if r["limit_bytes"] is not None:
            r["limit_s"] = r["limit_bytes"] / bandwidth
            r["ratio"] = r["time_s"] / r["limit_s"]
    for r in records:
        if r["stage"] == "sampling" and r["limit"] == "Warp BVH query":
            met = "meets" if r["rate"] >= TARGET_RATE else "misses"
            print(f"  sampling {r['size']}: {r['rate']:.3g} half-lines/s, {met} the GPU target of "
                  f"{TARGET_RATE:.0e}", file=sys.stderr)
    return common.finish(info, records, COLUMNS, args.json)


if __name__ == "__main__":
    main()
