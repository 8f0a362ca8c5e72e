"""Feature adjustment time beside plain sampling time on CAD meshes.

    python benchmarks/bench_adjustment.py [--quick] [--json PATH] [--repeat K] [--device D]

For each mesh and grid, with the mesh's BVH and its features (``morph.detect_features``)
computed beforehand:

- ``sampling``: ``morph.sample(mesh, axis, grid, bvh=bvh, through="rays")``, the plain sampling;
- ``adjusted``: ``morph.sample(..., features=features)``, the same sampling adjusted;
- ``adjustment`` is their difference, the time the adjustment adds; ``ratio`` is
  adjustment / sampling;
- ``matching``: ``morph.correspondence.correspond`` of the mesh with a copy of itself
  scaled by 1.5 (its features found beforehand too), the time matching the two objects'
  features and building both lattice warps takes; ``matching/sampling`` is its ratio to
  the plain sampling (the goal: at most 1, one more sampling's time).

The two are timed in turn (plain, adjusted, plain, ...) and the best of each is kept, so a
slow spell of the machine falls on both; the plain sampling is also timed alone, back to
back, and the faster of its two timings is the one used.

Meshes: ``../shared/meshes/fandisk.obj`` (12946 faces, where that folder exists) around
its default axis, and a gear-like prism of about 100k faces (48 teeth swept straight,
flat caps) around its own axis. The coverage of the sharp-edge length each adjusted
sampling reaches is printed beside the times (``morph.metrics.feature_coverage``).
"""

import pathlib
import sys

import numpy as np
import trimesh

import common
import morph
from morph.search import SurfaceBVH

SHARED = pathlib.Path(__file__).resolve().parents[2] / "shared" / "meshes"
GRIDS = ((64, 128, 16), (256, 512, 64))

COLUMNS = [
    ("mesh", "mesh", "s"),
    ("faces", "faces", "d"),
    ("grid", "grid n x m + k", "s"),
    ("sampling_s", "sampling s", ".4f"),
    ("adjusted_s", "adjusted s", ".4f"),
    ("adjustment_s", "adjustment s", ".4f"),
    ("ratio", "adjustment/sampling", ".1f"),
    ("matching_s", "matching s", ".4f"),
    ("matching_ratio", "matching/sampling", ".2f"),
    ("matched", "matched", "d"),
    ("moved", "moved vertices", "d"),
    ("conflicts", "conflicts", "d"),
    ("coverage", "covered", ".3f"),
]


def gear(teeth=48, samples=520, radius=1.0, depth=0.12, height=3.0):
    """A prism with a toothed profile: a CAD-like part with many sharp edges, ~4·teeth·samples faces."""
    angle = np.linspace(0.0, 2.0 * np.pi, 2 * teeth, endpoint=False)
    r = np.where(np.arange(2 * teeth) % 2 == 0, radius, radius - depth)
    profile = np.stack([r * np.cos(angle), r * np.sin(angle)], axis=1)
    curve = np.stack([np.zeros(2), np.zeros(2), np.array([-0.5, 0.5]) * height], axis=1)
    shape = morph.shapes.generalized_cylinder(curve, profile, samples=samples, caps="flat")
    return shape.mesh, shape.axis


def meshes(quick):
    out = []
    if (SHARED / "fandisk.obj").exists():
        fandisk = trimesh.load(SHARED / "fandisk.obj", process=True)
        out.append(("fandisk", fandisk, morph.default_axis(fandisk)))
    else:
        print(f"  {SHARED / 'fandisk.obj'} is absent: fandisk skipped", file=sys.stderr)
    mesh, axis = gear(samples=60 if quick else 520)
    out.append(("gear", mesh, axis))
    return out[:1] if quick else out


def run_case(name, mesh, axis, grid, repeat, device):
    bvh = SurfaceBVH(mesh.vertices, mesh.faces, device)
    features = morph.detect_features(mesh)
    # Through rays (the report's sampling, and the one adjustment follows), whatever "auto"
    # would choose for a mesh its half-lines cross more than once.
    def plain_sampling():
        return morph.sample(mesh, axis, grid, bvh=bvh, through="rays")

    alone = common.measure(plain_sampling, repeat=repeat, device=device)
    plain, adjusted = common.measure_interleaved(
        [plain_sampling, lambda: morph.sample(mesh, axis, grid, bvh=bvh, features=features, through="rays")],
        repeat=repeat, device=device)
    # After an adjustment the plain sampling runs on colder caches; the faster of the two
    # plain timings is the one the ratio is taken against (the larger ratio).
    plain = min(alone, plain, key=lambda m: m["best"])
    sampling = adjusted["result"]
    coverage = morph.metrics.feature_coverage(sampling, features, mesh, device=device)
    extra = max(adjusted["best"] - plain["best"], 0.0)
    matching = time_matching(mesh, axis, features, grid, repeat, device)
    return {
        "mesh": name,
        "faces": len(mesh.faces),
        "grid": common.grid_label(grid),
        "sampling_s": plain["best"],
        "sampling_median_s": plain["median"],
        "adjusted_s": adjusted["best"],
        "adjusted_median_s": adjusted["median"],
        "adjustment_s": extra,
        "ratio": extra / plain["best"],
        "moved": int(sampling.moved.sum()),
        "conflicts": int(len(sampling.adjustment.conflicts)),
        "coverage": coverage.fraction,
        "matching_s": matching["best"],
        "matching_ratio": matching["best"] / plain["best"],
        "matched": len(matching["result"].pairs),
    }


def time_matching(mesh, axis, features, grid, repeat, device):
    """:func:`common.measure` of matching ``mesh``'s features with those of a copy scaled by
    1.5 and warping both lattices (``morph.correspondence.correspond``)."""
    from morph.correspondence import correspond

    copy = mesh.copy()
    copy.apply_scale(1.5)
    copy_axis = axis.transformed(np.diag([1.5, 1.5, 1.5, 1.0]))
    copy_features = morph.detect_features(copy)
    bvhs = (SurfaceBVH(mesh.vertices, mesh.faces, device), SurfaceBVH(copy.vertices, copy.faces, device))
    return common.measure(lambda: correspond(mesh, axis, features, copy, copy_axis, copy_features, grid,
                                             device=device, bvhs=bvhs), repeat=repeat, device=device)


def parse_args(argv):
    parser = common.base_parser(__doc__, "only the smallest mesh and grid (a few seconds)", repeat=7)
    return parser.parse_args(argv)


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    device, info = common.begin(args.device)
    records = []
    for name, mesh, axis in meshes(args.quick):
        for sections, angles, cap_rings in GRIDS[:1] if args.quick else GRIDS:
            record = run_case(name, mesh, axis, morph.Grid(sections, angles, cap_rings), args.repeat, device)
            records.append(record)
            print(f"  {name} {record['grid']}: sampling {record['sampling_s']:.4f} s, "
                  f"adjustment {record['adjustment_s']:.4f} s, matching {record['matching_s']:.4f} s",
                  file=sys.stderr, flush=True)
    return common.finish(info, records, COLUMNS, args.json)


if __name__ == "__main__":
    main()
