"""Time of ``morph.fit_axis`` against one sampling of its probe grid, with the report.

    python benchmarks/bench_fit_axis.py [--quick] [--json PATH] [--repeat K] [--device D]

For each mesh:

- ``fit_axis``: ``morph.fit_axis(mesh)``, all its candidates included (the voxel grid of
  the inside, the curve skeleton, every candidate's probe sampling and quick measures,
  the full report of the finalists);
- ``probe``: ``morph.sample(mesh, axis, Grid(16, 32, 4), on_miss="fill")`` around the
  fitted axis followed by its ``report`` (``hit="last"`` where ``hit="first"`` is refused,
  as for the self-intersecting cow): the unit the target is set in, fit_axis at most 10x
  one probe sampling;
- ``ratio`` is fit_axis / probe. The two are timed in turn and the best of each is kept.

Beside the times: the candidate that won (:func:`morph.fitting.fit_candidates`) and the
probe sampling's misses, multi-hit half-lines, Hausdorff distance (over the diagonal) and
reached area, and the same two measures around ``morph.default_axis`` where it works
("-" where it refuses the mesh).

Meshes: shapes of ``morph.shapes`` (a long box, a cylinder, the fish, the sickle, a tube
bent along a half circle) and, where ``../shared/meshes`` exists, cow, spot, teapot,
fandisk and the Stanford bunny. ``--quick`` times the fish only.
"""

import pathlib
import sys

import numpy as np

import common
import morph
from morph import fitting

SHARED = pathlib.Path(__file__).resolve().parents[2] / "shared" / "meshes"
SHARED_MESHES = ("cow", "spot", "teapot", "fandisk", "stanford-bunny")

COLUMNS = [
    ("mesh", "mesh", "s"),
    ("faces", "faces", "d"),
    ("chosen", "winner", "s"),
    ("fit_s", "fit_axis s", ".3f"),
    ("probe_s", "probe + report s", ".3f"),
    ("ratio", "fit/probe", ".1f"),
    ("misses", "misses", "d"),
    ("multi_hits", "multi-hits", "d"),
    ("hausdorff", "Hausdorff", ".3f"),
    ("reached", "reached", ".3f"),
    ("default_hausdorff", "default Hausdorff", "s"),
    ("default_reached", "default reached", "s"),
]


def bent_tube():
    """A round tube of radius 0.3 swept along a half circle of radius 1.5."""
    t = np.linspace(0.0, np.pi, 48)
    curve = np.stack([1.5 * np.cos(t), 1.5 * np.sin(t), np.zeros_like(t)], axis=1)
    theta = np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False)
    profile = 0.3 * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    return morph.shapes.generalized_cylinder(curve, profile, samples=64).mesh


def meshes(quick):
    out = [("fish", morph.shapes.fish().mesh)]
    if quick:
        return out
    out += [("long box", morph.shapes.box((4.0, 1.0, 1.0)).mesh), ("cylinder", morph.shapes.cylinder().mesh),
            ("sickle", morph.shapes.sickle().mesh), ("bent tube", bent_tube())]
    for name in SHARED_MESHES:
        path = SHARED / f"{name}.obj"
        if path.exists():
            out.append((name, morph.io.load_mesh(path)))
        else:
            print(f"  {path} is absent: {name} skipped", file=sys.stderr)
    return out


def probe_hit(mesh, axis):
    """"first", or "last" where the probe sampling refuses "first"."""
    try:
        morph.sample(mesh, axis, fitting.PROBE_GRID, on_miss="fill")
        return "first"
    except morph.SamplingError:
        return "last"


def default_measures(mesh):
    """(Hausdorff, reached) of the probe sampling around default_axis, as text; "-" where it fails."""
    try:
        axis = morph.default_axis(mesh)
        report = morph.sample(mesh, axis, fitting.PROBE_GRID, on_miss="fill", hit=probe_hit(mesh, axis)).report
    except (morph.InputError, morph.SamplingError):
        return "-", "-"
    return f"{report.fidelity.hausdorff:.3f}", f"{report.reached_area:.3f}"


def run_case(name, mesh, repeat, device):
    axis = morph.fit_axis(mesh, device=device)
    hit = probe_hit(mesh, axis)

    def probe():
        sampling = morph.sample(mesh, axis, fitting.PROBE_GRID, device=device, on_miss="fill", hit=hit)
        return sampling.report

    fit, sampled = common.measure_interleaved([lambda: morph.fit_axis(mesh, device=device), probe], repeat=repeat,
                                              device=device)
    report = sampled["result"]
    chosen = next(c for c in fitting.fit_candidates(mesh, device=device) if c.chosen)
    default_h, default_r = default_measures(mesh)
    return {
        "mesh": name,
        "faces": len(mesh.faces),
        "chosen": chosen.name,
        "points": len(axis.points),
        "fit_s": fit["best"],
        "fit_median_s": fit["median"],
        "probe_s": sampled["best"],
        "probe_median_s": sampled["median"],
        "ratio": fit["best"] / sampled["best"],
        "hit": hit,
        "misses": report.misses,
        "multi_hits": report.multi_hits,
        "hausdorff": report.fidelity.hausdorff,
        "reached": report.reached_area,
        "default_hausdorff": default_h,
        "default_reached": default_r,
    }


def parse_args(argv):
    parser = common.base_parser(__doc__, "only the fish (a few seconds)", repeat=3)
    return parser.parse_args(argv)


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    device, info = common.begin(args.device)
    records = []
    for name, mesh in meshes(args.quick):
        record = run_case(name, mesh, args.repeat, device)
        records.append(record)
        print(f"  {name}: fit_axis {record['fit_s']:.3f} s, probe {record['probe_s']:.3f} s, "
              f"ratio {record['ratio']:.1f}", file=sys.stderr, flush=True)
    return common.finish(info, records, COLUMNS, args.json)


if __name__ == "__main__":
    main()
