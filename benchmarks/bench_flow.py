"""Sampling through the flow against plain rays: what each represents, and the flow's time.

    python benchmarks/bench_flow.py [--quick] [--json PATH] [--repeat K] [--device D]

For each mesh, at ``Grid(128, 256, 32)`` around its fitted axis (the shapes' own axes for
``morph.shapes``' quadruped, elbow and mushroom), two samplings:

- ``rays``: ``morph.sample(..., through="rays", on_miss="fill", hit="auto")``, the report's
  method (the last crossing where the first enters a closed surface);
- ``flow``: ``morph.sample(..., through="flow")``, the object flowed to a star shape and
  every point carried back (:mod:`morph.flow`).

Beside each: its time (the flow's, best of ``--repeat``), flow steps, misses, the rays'
multi-hit half-lines, the share of the surface reached, the Hausdorff distance over the
diagonal, flipped faces, self-intersecting triangle pairs and the largest distance of a
sampled vertex from its input triangle (over the diagonal: 0 up to rounding, as every
point is a barycentric combination of an input triangle's corners).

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
SHARED_MESHES = ("spot", "cow", "stanford-bunny", "suzanne")

COLUMNS = [
    ("mesh", "mesh", "s"),
    ("faces", "faces", "d"),
    ("through", "through", "s"),
    ("time_s", "time s", ".2f"),
    ("steps", "flow steps", "d"),
    ("misses", "misses", "d"),
    ("multi_hits", "rays' multi-hits", "d"),
    ("reached", "reached", ".3f"),
    ("hausdorff", "Hausdorff", ".4f"),
    ("flipped", "flipped", "d"),
    ("crossing", "self-intersections", "d"),
    ("off_input", "off input", ".1e"),
    ("note", "note", "s"),
]


def cases(quick):
    """``(name, mesh, axis or None)``: None is fitted."""
    if quick:
        shape = shapes.mushroom()
        return [("mushroom", shape.mesh, shape.axis)]
    out = [(name, make().mesh, make().axis) for name, make in
           (("quadruped", shapes.quadruped), ("elbow", shapes.elbow), ("mushroom", shapes.mushroom))]
    for name in SHARED_MESHES:
        path = SHARED / f"{name}.obj"
        if not path.exists():
            print(f"  {path} is absent: {name} skipped", file=sys.stderr)
            continue
        mesh = morph.io.load_mesh(path)
        out.append((name, mesh, None))
        if name == "spot":
            for times in (1, 2):
                vertices, faces = trimesh.remesh.subdivide_loop(mesh.vertices, mesh.faces, iterations=times)
                out.append((f"spot x{4 ** times}", trimesh.Trimesh(vertices, faces, process=False), None))
    return out


def off_input(sampling):
    """Largest distance of a sampled vertex from its barycentric point on its input triangle, over the diagonal."""
    mesh = sampling.mesh
    corners = np.asarray(mesh.vertices)[np.asarray(mesh.faces)[sampling.face_index]]
    exact = np.einsum("kc,kcd->kd", sampling.barycentric, corners)
    filled = sampling.filled
    gap = np.linalg.norm(sampling.vertices - exact, axis=1)[~filled]
    diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    return float(gap.max() / diagonal) if len(gap) else 0.0


def sampled(mesh, axis, grid, through, device):
    if through == "flow":
        return morph.sample(mesh, axis, grid, device, through="flow")
    return morph.sample(mesh, axis, grid, device, through="rays", on_miss="fill", hit="auto")


def run_case(name, mesh, axis, grid, through, repeat, device):
    try:
        timing = common.measure(lambda: sampled(mesh, axis, grid, through, device), repeat=repeat, warmup=0,
                                device=device)
    except morph.MorphError as error:
        return {"mesh": name, "faces": len(mesh.faces), "through": through, "note": str(error).split(";")[0][:120]}
    sampling = timing["result"]
    report = sampling.report
    return {
        "mesh": name,
        "faces": len(mesh.faces),
        "grid": common.grid_label(grid),
        "through": sampling.through,
        "time_s": timing["best"],
        "steps": 0 if sampling.flow is None else sampling.flow.steps,
        "misses": report.misses,
        "multi_hits": report.multi_hits,
        "reached": report.reached_area,
        "hausdorff": report.fidelity.hausdorff,
        "flipped": report.flipped_faces,
        "crossing": report.self_intersections,
        "off_input": off_input(sampling),
        "note": "",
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
        for name, mesh, axis in cases(args.quick):
            axis = morph.fit_axis(mesh, device=device) if axis is None else axis
            for through in ("rays", "flow"):
                record = run_case(name, mesh, axis, grid, through, args.repeat, device)
                records.append(record)
                print(f"  {name} {through}: {record.get('time_s', float('nan')):.2f} s, Hausdorff "
                      f"{record.get('hausdorff', float('nan')):.4f} {record['note']}", file=sys.stderr, flush=True)
    return common.finish(info, records, COLUMNS, args.json)


if __name__ == "__main__":
    main()
