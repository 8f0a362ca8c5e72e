"""Registration by tips: morphs through the flow without and with it.

    python benchmarks/bench_registration.py [--quick] [--json PATH] [--device D]

For each pair of objects and grid, ``morph.Morph(..., through="flow", features=False)`` with
``register="none"`` and with ``register="auto"`` (:mod:`morph.registration`):

- ``tracks``: the tracks of matched tips, and those registered (the others would have
  folded a lattice); ``registration s``: the time registering took (finding, matching,
  warping, spreading both grids again), beside the whole Morph's;
- ``feet shared``: of the grid vertices that are feet in either object (within 5% of its
  height above its lowest point), the share that are feet in both: where the in-betweens
  stand on the same half-lines throughout;
- the check of 9 in-betweens (``morph.check``): the most reversing triangles and
  self-intersecting pairs at any one time, and at how many times there are any;
- each object's Hausdorff distance from its sampling (over its diagonal).

Pairs: ``morph.shapes.quadruped()`` into ``quadruped(fore=14)`` (its fore legs under its
middle) and into ``quadruped(legs=18, neck=12)`` (figure 15's: through the flow its fore
feet lie on rings of the other's head) around their own axes, and ``../shared/meshes/spot.obj`` into ``cow.obj`` (both
y-up), fitted axes, normalized. ``--quick`` runs the quadrupeds at 32 x 64 only.
"""

import pathlib
import sys
import time
import warnings

import numpy as np

import common
import morph
from morph import shapes

SHARED = pathlib.Path(__file__).resolve().parents[2] / "shared" / "meshes"
TIMES = np.linspace(0.0, 1.0, 9)

COLUMNS = [
    ("pair", "pair", "s"),
    ("grid", "grid", "s"),
    ("register", "register", "s"),
    ("tracks", "tracks (registered / matched)", "s"),
    ("morph_s", "Morph s", ".2f"),
    ("registration_s", "registration s", ".2f"),
    ("feet", "feet shared", ".2f"),
    ("reversing", "most reversing", "d"),
    ("reversing_times", "times reversing", "d"),
    ("crossing", "most crossing pairs", "d"),
    ("crossing_times", "times crossing", "d"),
    ("source_hausdorff", "source Hausdorff", ".4f"),
    ("target_hausdorff", "target Hausdorff", ".4f"),
]


def pairs(quick):
    """``(name, source, target, source axis, target axis, up index, normalize, grids)``."""
    a, b = shapes.quadruped(), shapes.quadruped(fore=14)
    out = [("quadruped -> fore legs under the middle", a.mesh, b.mesh, a.axis, b.axis, 2, False,
            [(32, 64, 8)] if quick else [(32, 64, 8), (128, 256, 32)])]
    if not quick:
        tall = shapes.quadruped(legs=18, neck=12)
        out.append(("quadruped -> longer legs and neck (figure 15)", a.mesh, tall.mesh, a.axis, tall.axis, 2, False,
                    [(64, 128, 16)]))
    if not quick and (SHARED / "spot.obj").exists() and (SHARED / "cow.obj").exists():
        out.append(("spot -> cow", str(SHARED / "spot.obj"), str(SHARED / "cow.obj"), None, None, 1, True,
                    [(64, 128, 16), (128, 256, 32)]))
    elif not quick:
        print(f"  {SHARED} lacks spot.obj or cow.obj: spot -> cow skipped", file=sys.stderr)
    return out


def feet_shared(m, up):
    """Of the grid vertices that are feet in either object, the share that are feet in both."""
    count = m.grid.vertex_count
    first, last = (v[:count, up] for v in m.vertices([0.0, 1.0]))
    feet = [h <= h.min() + 0.05 * np.ptp(h) for h in (first, last)]
    return float((feet[0] & feet[1]).sum() / max((feet[0] | feet[1]).sum(), 1))


def run_case(name, source, target, source_axis, target_axis, up, normalize, grid, register, device):
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", morph.MorphWarning)
        m = morph.Morph(source, target, source_axis, target_axis, grid=grid, through="flow", features=False,
                        normalize=normalize, register=register, device=device)
    seconds = time.perf_counter() - start
    check = morph.check(m, TIMES)
    reversing = np.asarray(check.reversed)
    crossing = np.asarray(check.self_intersections)
    done = m.registration
    return {
        "pair": name,
        "grid": common.grid_label(grid),
        "register": register,
        "tracks": "-" if done is None else f"{len(done.tracks)} / {done.matched}",
        "morph_s": seconds,
        "registration_s": 0.0 if done is None else done.seconds,
        "feet": feet_shared(m, up),
        "reversing": int(reversing.max()),
        "reversing_times": int((reversing > 0).sum()),
        "crossing": int(crossing.max()),
        "crossing_times": int((crossing > 0).sum()),
        "source_hausdorff": m.reports["source"].fidelity.hausdorff,
        "target_hausdorff": m.reports["target"].fidelity.hausdorff,
    }


def parse_args(argv):
    return common.base_parser(__doc__, "the quadrupeds at 32 x 64 only (a few seconds)").parse_args(argv)


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    device, info = common.begin(args.device)
    records = []
    for name, source, target, source_axis, target_axis, up, normalize, grids in pairs(args.quick):
        for sections, angles, cap_rings in grids:
            for register in ("none", "auto"):
                record = run_case(name, source, target, source_axis, target_axis, up, normalize,
                                  morph.Grid(sections, angles, cap_rings), register, device)
                records.append(record)
                print(f"  {name} {record['grid']} register={register}: {record['morph_s']:.2f} s, "
                      f"feet shared {record['feet']:.2f}", file=sys.stderr, flush=True)
    return common.finish(info, records, COLUMNS, args.json)


if __name__ == "__main__":
    main()
