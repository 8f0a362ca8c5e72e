"""In-between vertices per second of ``Morph.vertices`` against numpy on the same equations.

    python benchmarks/bench_interpolation.py [--quick] [--json PATH] [--repeat K] [--times T]

A :class:`morph.Morph` between an icosphere (``trimesh.creation.icosphere(4)``) and a
1.2-unit box, both around a vertical axis from z = -0.3 to 0.3, is built on grids of about
1k, 10k and 100k vertices (``Grid(200, 500, 0)`` has 100002). For a batch of T times (120
by default) it times:

- ``axis``: :func:`morph.interpolate_axis` (numpy, shared by both sides);
- ``warp kernel``: :func:`morph.interpolation.interpolate_vertices`, one launch over the
  batch given the interpolated axes, writing into a buffer allocated once (``out=``), as
  the copy that measures the bandwidth does;
- ``warp total``: ``m.vertices(times)``, axis plus kernel into a new array each call (the
  first writes into fresh memory take page faults, which numpy's side pays too);
- ``numpy vertices``: :func:`numpy_vertices`, the same ``p = γ_f(t) + R_f(t) ((1 - t) l_A + t l_B)``
  vectorised over vertices; ``numpy total`` adds the axis time.

Both sides must agree to 1e-9 (``max diff``, the largest absolute coordinate difference);
the ratios are numpy time / Warp time. ``bandwidth bound`` is the time the bytes the
kernel must move take at the copy bandwidth measured in the same run (a numpy copy, the
best of one thread and one per core); ``kernel/bound`` is how far the kernel is from it.
"""

import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import trimesh

import common
import morph
from morph.device import cpu_threads
from morph.interpolation import interpolate_axis, interpolate_vertices

#: ``(sections, angles, cap_rings)``: 1002, 9986 and 100002 vertices.
GRIDS = ((20, 50, 0), (64, 156, 0), (200, 500, 0))
TOLERANCE = 1e-9

COLUMNS = [
    ("vertices", "vertices", "d"),
    ("times", "times", "d"),
    ("axis_s", "axis s", ".4f"),
    ("warp_kernel_s", "warp kernel s", ".4f"),
    ("warp_s", "warp total s", ".4f"),
    ("numpy_kernel_s", "numpy vertices s", ".4f"),
    ("numpy_s", "numpy total s", ".4f"),
    ("warp_rate", "warp vertices/s", ".3g"),
    ("numpy_rate", "numpy vertices/s", ".3g"),
    ("ratio", "numpy/warp total", ".2f"),
    ("kernel_ratio", "numpy/warp kernel", ".2f"),
    ("max_difference", "max diff", ".1e"),
    ("bound_s", "bandwidth bound s", ".4f"),
    ("bound_ratio", "kernel/bound", ".2f"),
]

#: Bytes moved by the copy that measures the machine's memory bandwidth.
COPY_BYTES = 256 * 2**20


def copy_bandwidth(repeat):
    """Bytes per second (read + write counted) of a plain numpy copy of COPY_BYTES, the best
    of one thread and of one thread per core: the memory bandwidth this machine gives, the
    bound a memory-bound kernel cannot beat."""
    src = np.ones(COPY_BYTES // 8)
    dst = np.empty_like(src)
    threads = cpu_threads()
    bounds = [len(src) * k // threads for k in range(threads + 1)]
    pieces = list(zip(bounds[:-1], bounds[1:]))

    def parallel():
        with ThreadPoolExecutor(threads) as pool:  # np.copyto releases the GIL
            list(pool.map(lambda ab: np.copyto(dst[ab[0]:ab[1]], src[ab[0]:ab[1]]), pieces))

    best = min(common.measure(lambda: np.copyto(dst, src), repeat)["best"], common.measure(parallel, repeat)["best"])
    return 2 * COPY_BYTES / best


def bytes_moved(times, vertices, sections):
    """What the kernel must read and write at least: the (T, V, 3) float64 output, both local
    coordinate arrays, the attachments and the interpolated axes."""
    return times * vertices * 24 + 2 * vertices * 24 + vertices * 4 + times * sections * (72 + 24)


def numpy_vertices(axis_points, axis_frames, attachment, local_source, local_target, times):
    """``p = γ_f(t) + R_f(t) ((1 - t) l_A + t l_B)`` in numpy: ``(T, V, 3) float64``.

    Same inputs as :func:`morph.interpolation.interpolate_vertices`. Each vertex's frame and
    point are gathered with ``np.take`` a few times at a time, so the gathered ``(c, V, 3, 3)``
    frames stay near 128k matrices (cache-sized) instead of ``T V`` of them; the 3x3
    product is three broadcast multiply-adds into the output, which measured faster than
    ``einsum`` or ``matmul`` on stacks of 3x3 matrices.
    """
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    attachment = np.asarray(attachment)
    delta = local_target - local_source
    count = len(attachment)
    out = np.empty((len(times), count, 3))
    chunk = max(1, (1 << 17) // max(count, 1))
    for start in range(0, len(times), chunk):
        stop = min(start + chunk, len(times))
        local = local_source + times[start:stop, None, None] * delta  # (c, V, 3)
        frames = np.take(axis_frames[start:stop], attachment, axis=1)  # (c, V, 3, 3)
        block = out[start:stop]
        np.take(axis_points[start:stop], attachment, axis=1, out=block)
        for j in range(3):
            block += frames[..., j] * local[..., j : j + 1]
    return out


def build_morph(grid, device):
    """The benchmark's Morph: icosphere(4) to a 1.2-unit box on ``grid``."""
    axis = morph.Axis([[0.0, 0.0, -0.3], [0.0, 0.0, 0.3]])
    source = trimesh.creation.icosphere(subdivisions=4)
    target = trimesh.creation.box((1.2, 1.2, 1.2))
    return morph.Morph(source, target, axis, axis, grid=grid, device=device)


def run_grid(grid, count, repeat, device, bandwidth):
    m = build_morph(grid, device)
    times = np.linspace(0.0, 1.0, count)
    src, tgt = m.source, m.target

    def axis():
        return interpolate_axis(src.axis_points, src.axis_frames, tgt.axis_points, tgt.axis_frames, times,
                                m.anchor, m.turn)

    points, frames = axis()
    args = (points, frames, src.attachment, src.local, tgt.local, times)
    timed_axis = common.measure(axis, repeat)
    buffer = np.empty((count, grid.vertex_count, 3))
    kernel = common.measure(lambda: interpolate_vertices(*args, device=device, out=buffer), repeat, device=device)
    total = common.measure(lambda: m.vertices(times), repeat, device=device)
    reference = common.measure(lambda: numpy_vertices(*args), repeat)
    numpy_total = timed_axis["best"] + reference["best"]
    difference = float(np.abs(total["result"] - reference["result"]).max())
    kernel_difference = float(np.abs(kernel["result"] - reference["result"]).max())
    pairs = count * grid.vertex_count
    return {
        "vertices": grid.vertex_count,
        "times": count,
        "grid": common.grid_label(grid),
        "axis_s": timed_axis["best"],
        "axis_median_s": timed_axis["median"],
        "warp_kernel_s": kernel["best"],
        "warp_kernel_median_s": kernel["median"],
        "warp_s": total["best"],
        "warp_median_s": total["median"],
        "numpy_kernel_s": reference["best"],
        "numpy_kernel_median_s": reference["median"],
        "numpy_s": numpy_total,
        "warp_rate": pairs / total["best"],
        "numpy_rate": pairs / numpy_total,
        "ratio": numpy_total / total["best"],
        "kernel_ratio": reference["best"] / kernel["best"],
        "max_difference": max(difference, kernel_difference),
        "agree": max(difference, kernel_difference) <= TOLERANCE,
        "bandwidth_bytes_per_s": bandwidth,
        "bound_s": bytes_moved(count, grid.vertex_count, grid.sections) / bandwidth,
        "bound_ratio": kernel["best"] / (bytes_moved(count, grid.vertex_count, grid.sections) / bandwidth),
    }


def parse_args(argv):
    parser = common.base_parser(__doc__, "only the smallest grid (a few seconds)", repeat=5)
    parser.add_argument("--times", type=int, default=120, help="times in the batch (default 120)")
    return parser.parse_args(argv)


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    device, info = common.begin(args.device)
    records = []
    bandwidth = copy_bandwidth(args.repeat)
    print(f"  copy bandwidth {bandwidth / 1e9:.2f} GB/s (read + write)", file=sys.stderr)
    for sections, angles, cap_rings in GRIDS[:1] if args.quick else GRIDS:
        record = run_grid(morph.Grid(sections, angles, cap_rings), args.times, args.repeat, device, bandwidth)
        records.append(record)
        print(f"  {record['vertices']} vertices x {record['times']} times: warp {record['warp_s']:.4f} s, "
              f"numpy {record['numpy_s']:.4f} s", file=sys.stderr, flush=True)
    return common.finish(info, records, COLUMNS, args.json)


if __name__ == "__main__":
    main()
