"""How each stage's cost grows: measured log-log slopes beside the expected ones, as a plot.

    python benchmarks/bench_scaling.py [--quick] [--json PATH] [--plot PNG] [--repeat K] [--device D]

- sampling against the number of half-lines (grids from 32 x 64 to 256 x 512 on a fixed
  82k-face mesh): expected slope 1 (cost ∝ rays);
- sampling against the number of faces (fixed 128 x 256 grid, 1k to 1.3M faces): expected
  slope about 0 on a log-log plot of time against faces, since a BVH query costs ∝ log faces;
- interpolation against times x vertices (100k vertices, 8 to 128 times): expected slope 1;
- rendering against pixels (100k triangles, 480x270 to 3840x2160, MSAA 1, no PNG): expected
  slope up to 1 (∝ pixels + triangles, so below 1 where the triangles dominate).

The plot (matplotlib) shows each measured curve with a line of the expected slope through
its first point; the table gives the fitted slopes.
"""

import sys

import numpy as np

import common
import morph
from morph.search import SurfaceBVH


def fit_slope(x, y):
    """Least-squares slope of log y against log x."""
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def sampling_by_rays(repeat, device, quick):
    mesh = common.deformed_icosphere(4 if quick else 6)
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, device)
    axis = common.straight_axis()
    grids = [(32, 64, 8), (64, 128, 16)] if quick else [(32, 64, 8), (64, 128, 16), (128, 256, 32), (256, 512, 64)]
    x, y = [], []
    for n, m, k in grids:
        grid = morph.Grid(n, m, k)
        x.append(grid.vertex_count)
        y.append(common.measure(lambda: morph.sample(mesh, axis, grid, bvh=bvh, through="rays"), repeat=repeat, device=device)["best"])
    return x, y


def sampling_by_faces(repeat, device, quick):
    axis = common.straight_axis()
    grid = morph.Grid(128, 256, 32)
    x, y = [], []
    for s in ((3, 4) if quick else (3, 4, 5, 6, 7, 8)):
        mesh = common.deformed_icosphere(s)
        bvh = SurfaceBVH(mesh.vertices, mesh.faces, device)
        x.append(len(mesh.faces))
        y.append(common.measure(lambda: morph.sample(mesh, axis, grid, bvh=bvh, through="rays"), repeat=repeat, device=device)["best"])
    return x, y


def interpolation_by_work(repeat, device, quick):
    import trimesh

    grid = morph.Grid(40, 100, 0) if quick else morph.Grid(200, 500, 0)
    ball, box = trimesh.creation.icosphere(4), trimesh.creation.box((1.2, 1.2, 1.2))
    axis = [[0, 0, -0.3], [0, 0, 0.3]]
    m = morph.Morph(ball, box, axis, axis, grid=grid, device=device, features=False)
    x, y = [], []
    for times in ((8, 32) if quick else (8, 16, 32, 64, 128)):
        t = np.linspace(0, 1, times)
        x.append(times * len(m.source.vertices))
        y.append(common.measure(lambda: m.vertices(t), repeat=repeat, device=device)["best"])
    return x, y


def rendering_by_pixels(repeat, quick):
    try:
        import viewer
    except ImportError:
        return [], []
    if not viewer.context_available()[0]:
        return [], []
    import trimesh

    mesh = trimesh.creation.icosphere(5)  # 20480 triangles
    sizes = ((480, 270), (960, 540)) if quick else ((480, 270), (960, 540), (1920, 1080), (3840, 2160))
    x, y = [], []
    for w, h in sizes:
        with viewer.Renderer(w, h, samples=1) as r:
            camera = viewer.Camera.fit(mesh.bounds, (-0.55, 1.0, -0.45), aspect=w / h)
            x.append(w * h)
            y.append(common.measure(lambda: r.render(mesh, camera), repeat=repeat)["best"])
    return x, y


CURVES = [
    ("sampling vs half-lines", "half-lines", 1.0, sampling_by_rays),
    ("sampling vs faces", "faces", 0.0, sampling_by_faces),
    ("interpolation vs times x vertices", "times x vertices", 1.0, interpolation_by_work),
    ("rendering vs pixels", "pixels", 1.0, None),
]
COLUMNS = [("curve", "curve", "s"), ("points", "points", "d"), ("slope", "measured slope", ".2f"),
           ("expected", "expected slope", ".2f"), ("first_s", "smallest s", ".4f"), ("last_s", "largest s", ".4f")]


def plot(records, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(records), figsize=(4.2 * len(records), 3.6))
    for ax, r in zip(np.atleast_1d(axes), records):
        x, y = np.array(r["x"]), np.array(r["y"])
        ax.loglog(x, y, "o-", label=f"measured (slope {r['slope']:.2f})")
        ax.loglog(x, y[0] * (x / x[0]) ** r["expected"], "--", label=f"expected slope {r['expected']:g}")
        ax.set_title(r["curve"], fontsize=10)
        ax.set_xlabel(r["unit"])
        ax.set_ylabel("seconds")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def parse_args(argv):
    parser = common.base_parser(__doc__, "two points per curve, small sizes", repeat=3)
    parser.add_argument("--plot", metavar="PNG", help="write the scaling plot to PNG")
    return parser.parse_args(argv)


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    device, info = common.begin(args.device)
    records = []
    for name, unit, expected, fn in CURVES:
        x, y = rendering_by_pixels(args.repeat, args.quick) if fn is None else fn(args.repeat, device, args.quick)
        if len(x) < 2:
            print(f"  {name}: skipped (no EGL context)", file=sys.stderr)
            continue
        records.append({"curve": name, "unit": unit, "x": [int(v) for v in x], "y": [float(v) for v in y],
                        "points": len(x), "slope": fit_slope(x, y), "expected": expected,
                        "first_s": float(y[0]), "last_s": float(y[-1])})
        print(f"  {name}: slope {records[-1]['slope']:.2f} (expected {expected:g})", file=sys.stderr, flush=True)
    if args.plot:
        plot(records, args.plot)
    return common.finish(info, records, COLUMNS, args.json)


if __name__ == "__main__":
    main()
