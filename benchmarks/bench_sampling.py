"""Half-lines per second of ``morph.sample`` against trimesh + embreex on the same half-lines.

    python benchmarks/bench_sampling.py [--quick] [--axis straight|bent] [--json PATH] [--repeat K]

Test meshes are deformed icospheres (1280 to 1310720 faces, ``common.deformed_icosphere``)
around a straight axis along z (``--axis bent``: a polyline bent in two directions,
``common.bent_axis``). For every mesh and grid, both sides start from the same axis and
grid:

- Warp: ``morph.sample(mesh, axis, grid, bvh=bvh, through="rays")`` with the mesh's
  ``SurfaceBVH`` made beforehand, i.e. resampling, frames, the casting kernel and the float64
  work on the hit triangles: the one search embree is set against (``through="auto"``, the
  default, casts once more for the last crossings, to see whether the object needs the flow). The column ``path`` is the search ``method="auto"`` takes
  (``SurfaceBVH.search``): on the CPU the wide tree, half-lines descending it four at a
  time. ``warp BVH path s`` times ``method="bvh"`` beside it: every half-line through
  Warp's BVH (``wp.mesh_query_ray``).
- embree: the same resampling and frames, ``morph.sampling.half_lines`` to build the
  half-lines, then ``RayMeshIntersector.intersects_location(..., multiple_hits=False)``
  with the intersector's scene built beforehand.

Each side is timed in its own run of repeats, not in turn with the other: an embree call
leaves the allocator and caches in a state that slows the Warp call after it, which would
charge one library for the other. Each side's runs are instead split in ``ROUNDS`` blocks,
the two sides' blocks in turn, each block repeating its call ``--repeat / ROUNDS`` times
(rounded up) and more until its runs add up to ``MIN_TIME / ROUNDS`` seconds (at most
``common.MAX_RUNS``), after a warm-up call; the best of all a side's runs is kept, so that
a slow spell of this shared machine falls on both sides, not on one. The two Warp
samplings (``path`` and the BVH path) are timed in turn, after two warm-up calls each.

Both BVH builds are timed separately (``SurfaceBVH(vertices, faces)`` and its Warp BVH,
``SurfaceBVH.mesh``, against creating the intersector and committing its scene with one
ray), and the wide tree (``SurfaceBVH.search("wide").tree``, built on first use) beside
them. Two more columns time the bare traversal on the prebuilt half-lines, triangle indices only: ``warp cast``
(``SurfaceBVH.cast``) and ``embree first`` (``intersects_first``); set against the full
times they show how much of each side is host work. Hit counts and the largest distance
between the two sides' hit points are printed as a sanity check; they are not timed.
"""

import statistics
import sys

import numpy as np

import common
import morph
from morph.search import SurfaceBVH
from morph.search.wide import build_tree
from morph.device import resolve
from morph.sampling import half_lines

#: Icosphere subdivisions of the test meshes: 1280, 5120, 20480, 81920, 327680, 1310720 faces.
SUBDIVISIONS = (3, 4, 5, 6, 7, 8)
#: ``(sections, angles)`` of the grids; cap rings are ``angles // 8``.
GRIDS = ((64, 128), (128, 256), (256, 512), (512, 1024))

COLUMNS = [
    ("faces", "faces", "d"),
    ("grid", "grid n x m + k", "s"),
    ("half_lines", "half-lines", "d"),
    ("warp_bvh_s", "warp BVH s", ".4f"),
    ("embree_bvh_s", "embree BVH s", ".4f"),
    ("warp_wide_tree_s", "wide tree s", ".4f"),
    ("path", "path", "s"),
    ("warp_s", "warp s", ".4f"),
    ("warp_bvh_path_s", "warp BVH path s", ".4f"),
    ("warp_cast_s", "warp cast s", ".4f"),
    ("embree_s", "embree s", ".4f"),
    ("embree_first_s", "embree first s", ".4f"),
    ("warp_rate", "warp half-lines/s", ".3g"),
    ("embree_rate", "embree half-lines/s", ".3g"),
    ("ratio", "embree/warp", ".2f"),
    ("hits_warp", "hits warp", "d"),
    ("hits_embree", "hits embree", "d"),
    ("max_distance", "max hit distance", ".1e"),
]


#: Seconds of timed runs each measured call is repeated for, at least (``common.measure``).
MIN_TIME = 0.2


#: Blocks each side's runs are split in, the sides' blocks taken in turn (``merged_rounds``).
ROUNDS = 3


def merged_rounds(blocks, rounds=ROUNDS):
    """Run each of ``blocks`` (callables returning lists of ``common.measure`` dicts)
    ``rounds`` times, in turn, and merge each measurement's runs over the rounds: a slow
    spell of the machine lasting seconds then falls on every side, not on one. Returns the
    merged dicts, in order (``result`` from the last round)."""
    merged = None
    for _ in range(rounds):
        measured = [m for block in blocks for m in block()]
        if merged is None:
            merged = [dict(m, runs=list(m["runs"])) for m in measured]
            continue
        for total, m in zip(merged, measured):
            total["runs"] += m["runs"]
            total["result"] = m["result"]
    for total in merged:
        total["best"], total["median"] = min(total["runs"]), statistics.median(total["runs"])
    return merged


def grid_for(sections, angles):
    return morph.Grid(sections, angles, angles // 8)


def with_warp_bvh(bvh):
    """``bvh`` with its Warp BVH built (it is otherwise built on first use)."""
    bvh.mesh
    return bvh


def embree_intersector(mesh):
    """A trimesh + embreex intersector with its scene built and committed."""
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    intersector = RayMeshIntersector(mesh)
    # The scene is built lazily and committed on its first query.
    intersector.intersects_first(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]))
    return intersector


def embree_first_hits(intersector, axis, grid):
    """First hits of the grid's half-lines by embree: ``(locations (H, 3), index_ray (H,), index_tri (H,))``."""
    points = axis.resample(grid.sections)
    frames = morph.rotation_minimizing_frames(points, axis.up)
    origins, directions = half_lines(points, frames, grid)
    return intersector.intersects_location(origins, directions, multiple_hits=False)


def compare(sampling, locations, index_ray, index_tri):
    """Hit counts of both sides and how far apart their hit points are (float64 units)."""
    same = sampling.face_index[index_ray] == index_tri
    gap = np.linalg.norm(sampling.vertices[index_ray] - locations, axis=1)
    return {
        "hits_warp": int(np.count_nonzero(sampling.face_index >= 0)),
        "hits_embree": int(len(index_ray)),
        "same_face_fraction": float(same.mean()) if len(same) else 1.0,
        "max_distance": float(gap.max()) if len(gap) else 0.0,
    }


AXES = {"straight": common.straight_axis, "bent": common.bent_axis}


def run_mesh(subdivisions, grids, repeat, device, axis_name="straight", min_time=MIN_TIME):
    """Records for one test mesh over every grid, each call timed for ``min_time`` seconds at least."""
    mesh = common.deformed_icosphere(subdivisions)
    axis = AXES[axis_name]()
    warp_bvh = common.measure(lambda: with_warp_bvh(SurfaceBVH(mesh.vertices, mesh.faces, device)), repeat,
                              device=device)
    embree_bvh = common.measure(lambda: embree_intersector(mesh), repeat)
    bvh, intersector = warp_bvh["result"], embree_bvh["result"]
    wide_tree = common.measure(lambda: build_tree(bvh.vertices_f64, bvh.indices, bvh.box, bvh.device), repeat,
                               device=device)
    records = []
    for sections, angles in grids:
        grid = grid_for(sections, angles)
        # The two Warp samplings in turn, so that a slow spell of the machine falls on both;
        # each side's runs in ROUNDS blocks, the sides' blocks in turn.
        repeat_block = -(-repeat // ROUNDS)
        warp, bvh_path, embree = merged_rounds([
            lambda: common.measure_interleaved(
                [lambda: morph.sample(mesh, axis, grid, device=device, bvh=bvh, through="rays"),
                 lambda: morph.sample(mesh, axis, grid, device=device, bvh=bvh, method="bvh", through="rays")],
                repeat_block, warmup=2, device=device, min_time=min_time / ROUNDS),
            lambda: [common.measure(lambda: embree_first_hits(intersector, axis, grid), repeat_block,
                                    min_time=min_time / ROUNDS)],
        ])
        sampling = warp["result"]
        origins, directions = half_lines(sampling.axis_points, sampling.axis_frames, grid)
        cast, first = merged_rounds([
            lambda: [common.measure(lambda: bvh.cast(origins, directions), repeat_block, device=device,
                                    min_time=min_time / ROUNDS)],
            lambda: [common.measure(lambda: intersector.intersects_first(origins, directions), repeat_block,
                                    min_time=min_time / ROUNDS)],
        ])
        count = grid.vertex_count
        record = {
            "faces": int(len(mesh.faces)),
            "subdivisions": subdivisions,
            "axis": axis_name,
            "grid": common.grid_label(grid),
            "sections": grid.sections,
            "angles": grid.angles,
            "cap_rings": grid.cap_rings,
            "half_lines": count,
            "warp_bvh_s": warp_bvh["best"],
            "warp_bvh_median_s": warp_bvh["median"],
            "embree_bvh_s": embree_bvh["best"],
            "embree_bvh_median_s": embree_bvh["median"],
            "warp_wide_tree_s": wide_tree["best"],
            "path": bvh.search("auto").name,
            "warp_s": warp["best"],
            "warp_bvh_path_s": bvh_path["best"],
            "warp_median_s": warp["median"],
            "warp_cast_s": cast["best"],
            "warp_cast_median_s": cast["median"],
            "embree_s": embree["best"],
            "embree_median_s": embree["median"],
            "embree_first_s": first["best"],
            "embree_first_median_s": first["median"],
            "warp_rate": count / warp["best"],
            "embree_rate": count / embree["best"],
            "ratio": embree["best"] / warp["best"],
            **compare(sampling, *embree["result"]),
            "cast_agrees": bool(np.array_equal(cast["result"] >= 0, first["result"] >= 0)),
        }
        records.append(record)
        print(
            f"  {record['faces']} faces, grid {record['grid']}: warp {record['warp_s']:.4f} s, "
            f"embree {record['embree_s']:.4f} s",
            file=sys.stderr,
            flush=True,
        )
    return records


def parse_args(argv):
    parser = common.base_parser(__doc__, "only the smallest mesh and grid (a few seconds)", repeat=5)
    parser.add_argument("--axis", choices=sorted(AXES), default="straight", help="the axis (default straight)")
    parser.add_argument("--subdivisions", type=int, nargs="+", choices=range(1, 10), metavar="S",
                        help=f"icosphere subdivisions to run (default {' '.join(map(str, SUBDIVISIONS))})")
    return parser.parse_args(argv)


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    device = resolve(args.device)
    subdivisions = SUBDIVISIONS[:1] if args.quick else tuple(args.subdivisions or SUBDIVISIONS)
    grids = GRIDS[:1] if args.quick else GRIDS
    info = common.machine(device)
    print(common.machine_line(info))
    print(f"axis: {args.axis}")
    records = []
    for s in subdivisions:
        records.extend(run_mesh(s, grids, args.repeat, device, args.axis, 0.0 if args.quick else MIN_TIME))
    return common.finish(info, records, COLUMNS, args.json)


if __name__ == "__main__":
    main()
