"""Sampling through the flow against plain rays: what each represents, and the flow's time.

    python benchmarks/bench_flow.py [--quick] [--json PATH] [--repeat K] [--device D]

For each mesh, at ``Grid(128, 256, 32)`` around its fitted axis (the shapes' own axes for
``morph.shapes``' quadruped, the quadruped on legs 28 voxels long, elbow, mushroom, bracket
and sharp-rimmed mushroom), two
samplings (both with ``features=True`` for the bracket, the sharp mushroom and the fandisk):

- ``rays``: ``morph.sample(..., through="rays", on_miss="fill", hit="auto")``, the report's
  method (the last crossing where the first enters a closed surface);
- ``flow``: ``morph.sample(..., through="flow")``, the object flowed to a star shape and
  every point carried back (:mod:`morph.flow`).

Beside each: its time (the flow's, best of ``--repeat``), flow steps, the rounds of the
lattice's area-balanced layout (:mod:`morph.layout`; 0 where the flow's own was kept), the spread kept
(``density^1``, equal area, or a relaxed one, ``density^0.8``, ``^0.9`` or ``^0.95``:
:func:`morph.flow.spread_grid`),
misses, the rays'
multi-hit half-lines, the share of the surface reached, the Hausdorff distance over the
diagonal (the bunny's through the flow to its input with its holes closed as the flow
closes them), flipped faces (once quads folded across their usual diagonal are split the other
way), self-intersecting triangle pairs (beside the input's own: the cow's tail passes into
its rump), of each the ones that lie where the input crosses itself (``at input's
crossings``: ``SamplingReport.flipped_at_input_crossings`` and
``self_intersections_at_input_crossings``), and the largest distance of a
sampled vertex from its input triangle (over the diagonal: 0 up to rounding, as every
point is a barycentric combination of an input triangle's corners); with features, the share
of the sharp-edge length the sampled mesh runs along (``morph.metrics.feature_coverage``).

The flow's time against faces: spot, subdivided once and twice (about 23k and 94k faces),
and the Stanford bunny (69k faces, holes closed for the flow). ``--quick`` runs the
mushroom at 32 x 64 only.
"""

import pathlib
import sys
import warnings

import numpy as np
import trimesh

import common
import morph
from morph import shapes
from morph.grid import Grid

SHARED = pathlib.Path(__file__).resolve().parents[2] / "shared" / "meshes"
SHARED_MESHES = ("spot", "cow", "stanford-bunny", "suzanne", "fandisk")

COLUMNS = [
    ("mesh", "mesh", "s"),
    ("faces", "faces", "d"),
    ("through", "through", "s"),
    ("time_s", "time s", ".2f"),
    ("steps", "flow steps", "d"),
    ("layout", "layout rounds", "d"),
    ("exponent", "spread", "s"),
    ("misses", "misses", "d"),
    ("multi_hits", "rays' multi-hits", "d"),
    ("reached", "reached", ".3f"),
    ("hausdorff", "Hausdorff", ".4f"),
    ("flipped", "flipped", "d"),
    ("flipped_at", "flipped at input's crossings", "d"),
    ("crossing", "self-intersections", "d"),
    ("crossing_at", "self-intersections at input's crossings", "d"),
    ("input_crossing", "input's own", "d"),
    ("off_input", "off input", ".1e"),
    ("covered", "edges covered", ".3f"),
    ("note", "note", "s"),
]
#: Made shapes with sharp edges, sampled with features=True both ways.
SHARP = (("bracket", shapes.bracket), ("sharp mushroom", lambda: shapes.mushroom(rounded=False)))


def cases(quick):
    """``(name, mesh, axis or None, features)``: axis None is fitted; features True for the
    sharp shapes and the fandisk (adjusted both ways), None for the others."""
    if quick:
        shape = shapes.mushroom()
        return [("mushroom", shape.mesh, shape.axis, None)]
    out = [(name, make().mesh, make().axis, None) for name, make in
           (("quadruped", shapes.quadruped), ("long-legged quadruped", lambda: shapes.quadruped(legs=28)),
            ("elbow", shapes.elbow), ("mushroom", shapes.mushroom))]
    out += [(name, make().mesh, make().axis, True) for name, make in SHARP]
    for name in SHARED_MESHES:
        path = SHARED / f"{name}.obj"
        if not path.exists():
            print(f"  {path} is absent: {name} skipped", file=sys.stderr)
            continue
        mesh = morph.io.load_mesh(path)
        out.append((name, mesh, None, True if name == "fandisk" else None))
        if name == "spot":
            for times in (1, 2):
                vertices, faces = trimesh.remesh.subdivide_loop(mesh.vertices, mesh.faces, iterations=times)
                out.append((f"spot x{4 ** times}", trimesh.Trimesh(vertices, faces, process=False), None, None))
    return out


def input_crossings(mesh):
    """Pairs of the input's own triangles sharing no vertex that cross (the cow's tail passes
    into its rump): a sampling that follows the input closely crosses there too."""
    return morph.report.crossing_count(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces))


def off_input(sampling):
    """Largest distance of a sampled vertex from its barycentric point on its input triangle, over the diagonal."""
    mesh = sampling.mesh
    corners = np.asarray(mesh.vertices)[np.asarray(mesh.faces)[sampling.face_index]]
    exact = np.einsum("kc,kcd->kd", sampling.barycentric, corners)
    filled = sampling.filled
    gap = np.linalg.norm(sampling.vertices - exact, axis=1)[~filled]
    diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    return float(gap.max() / diagonal) if len(gap) else 0.0


def sampled(mesh, axis, grid, through, device, features=None):
    if through == "flow":
        return morph.sample(mesh, axis, grid, device, through="flow", features=features)
    return morph.sample(mesh, axis, grid, device, through="rays", on_miss="fill", hit="auto", features=features)


def run_case(name, mesh, axis, grid, through, repeat, device, features=None):
    try:
        timing = common.measure(lambda: sampled(mesh, axis, grid, through, device, features), repeat=repeat,
                                warmup=0, device=device)
    except morph.MorphError as error:
        return {"mesh": name, "faces": len(mesh.faces), "through": through, "note": str(error).split(";")[0][:120]}
    sampling = timing["result"]
    report = sampling.report
    covered = None
    if features:
        coverage = morph.metrics.feature_coverage(sampling, sampling.features, mesh, device=device)
        covered = float(coverage.covered.sum() / max(coverage.length.sum(), 1e-300))
    return {
        "mesh": name,
        "faces": len(mesh.faces),
        "grid": common.grid_label(grid),
        "through": sampling.through,
        "time_s": timing["best"],
        "steps": 0 if sampling.flow is None else sampling.flow.steps,
        "layout": 0 if sampling.flow is None else sampling.flow.layout_rounds,
        "exponent": "-" if sampling.flow is None else f"density^{sampling.flow.exponent:g}",
        "misses": report.misses,
        "multi_hits": report.multi_hits,
        "reached": report.reached_area,
        "hausdorff": report.fidelity.hausdorff,
        "flipped": report.flipped_faces,
        "flipped_at": report.flipped_at_input_crossings,
        "crossing": report.self_intersections,
        "crossing_at": report.self_intersections_at_input_crossings,
        "input_crossing": input_crossings(mesh),
        "off_input": off_input(sampling),
        "covered": covered,
        "note": "with features" if features else "",
    }


def parse_args(argv):
    parser = common.base_parser(__doc__, "the mushroom at 32 x 64 only (seconds)", repeat=2)
    return parser.parse_args(argv)


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    device, info = common.begin(args.device)
    grid = Grid(32, 64, 8) if args.quick else Grid(128, 256, 32)
    records = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.MorphWarning)
        for name, mesh, axis, features in cases(args.quick):
            axis = morph.fit_axis(mesh, device=device) if axis is None else axis
            for through in ("rays", "flow"):
                record = run_case(name, mesh, axis, grid, through, args.repeat, device, features)
                records.append(record)
                print(f"  {name} {through}: {record.get('time_s', float('nan')):.2f} s, Hausdorff "
                      f"{record.get('hausdorff', float('nan')):.4f} {record['note']}", file=sys.stderr, flush=True)
    return common.finish(info, records, COLUMNS, args.json)


if __name__ == "__main__":
    main()
