"""The ``morph`` command line: ``morph demo``, ``morph run``, ``morph info``.

Errors the library raises on purpose become one line on stderr and exit status 2; any
other failure is exit status 1 (with the traceback under ``--verbose``); Ctrl-C is 130.
"""

import argparse
import json
import os
import sys

import numpy as np

from .errors import MorphError

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

#: Frames computed per kernel launch when writing a sequence, bounding memory.
FRAME_CHUNK = 32


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        # argparse prints its usage block too; a bad invocation deserves one line.
        self.exit(EXIT_INPUT, f"morph: error: {message} (see 'morph --help')\n")


def _grid_options(parser, sections, angles, cap_rings):
    group = parser.add_argument_group("grid")
    group.add_argument("--sections", type=int, default=sections, help=f"axis sections n (default {sections})")
    group.add_argument("--angles", type=int, default=angles, help=f"angles per ring m (default {angles})")
    group.add_argument("--cap-rings", type=int, default=cap_rings, help=f"rings per cap k (default {cap_rings})")


def _output_options(parser, frames, out):
    parser.add_argument("--frames", type=int, default=frames, help=f"in-betweens written, t from 0 to 1 (default {frames})")
    parser.add_argument("--format", default="ply", choices=("ply", "obj", "glb", "stl", "off"), help="mesh file format")
    parser.add_argument("--out", default=out, required=out is None, help="output folder" + (f" (default {out})" if out else ""))
    parser.add_argument("--quiet", action="store_true", help="no progress bar or summary")


def _morph_options(parser):
    parser.add_argument("--anchor", default="start", choices=("start", "middle", "end"), help="axis section interpolated directly")
    parser.add_argument("--turn", default="short", choices=("short", "long"), help="arc the anchor frame turns along")
    parser.add_argument("--device", default=None, help="Warp device, e.g. cpu or cuda:0 (default: CUDA if present)")


def build_parser():
    parser = _Parser(prog="morph", description="Morph one triangle mesh into another around two axes (Lazarus & Verroust).")
    parser.add_argument("--verbose", action="store_true", help="show tracebacks and Warp's messages")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    demo = sub.add_parser("demo", help="morph the paper's cube into its cone")
    _grid_options(demo, 7, 16, 3)
    _output_options(demo, 11, "morph-demo")
    _morph_options(demo)

    run = sub.add_parser("run", help="morph SOURCE into TARGET and write the in-between meshes")
    run.add_argument("source", help="source mesh file (OBJ, PLY, STL, GLB, OFF)")
    run.add_argument("target", help="target mesh file")
    run.add_argument("--source-axis", help='axis file: JSON {"points": [[x, y, z], ...], "up": [x, y, z]}')
    run.add_argument("--target-axis", help="axis file of the target")
    _grid_options(run, 32, 64, 8)
    _output_options(run, 11, None)
    _morph_options(run)

    info = sub.add_parser("info", help="sample a mesh and report vertex count, misses and fidelity")
    info.add_argument("mesh", help="mesh file")
    info.add_argument("--axis", help="axis file (default: the principal direction through the centroid)")
    _grid_options(info, 32, 64, 8)
    info.add_argument("--device", default=None, help="Warp device (default: CUDA if present)")
    return parser


def _init_warp(device, verbose):
    """Start Warp; unless verbose, hide the native 'no CUDA driver' line it prints on CPU machines."""
    from . import device as devices

    if verbose:
        return devices.resolve(device)
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            return devices.resolve(device)
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _grid(args):
    from .grid import Grid

    return Grid(args.sections, args.angles, args.cap_rings)


def _frame_times(count):
    from .errors import InputError

    if count < 1:
        raise InputError(f"--frames must be at least 1, got {count}")
    return np.linspace(0.0, 1.0, count) if count > 1 else np.zeros(1)


def write_sequence(morph, times, out, fmt, quiet=False):
    """Write the in-betweens at ``times`` into folder ``out`` as ``frame_0000.<fmt>``, ...

    Frames are computed in chunks of FRAME_CHUNK per launch and each file is written to a
    temporary name and renamed, so an interrupted run leaves only complete files. A
    ``manifest.json`` lists the files and their times. Returns the list of paths.
    """
    import trimesh
    from tqdm import tqdm

    from .io import write_mesh

    os.makedirs(out, exist_ok=True)
    digits = max(4, len(str(len(times) - 1)))
    paths = []
    faces = np.array(morph.faces)
    with tqdm(total=len(times), desc="writing", unit="frame", disable=True if quiet else None, leave=False) as bar:
        for start in range(0, len(times), FRAME_CHUNK):
            batch = morph.vertices(times[start:start + FRAME_CHUNK])
            for offset, vertices in enumerate(batch):
                path = os.path.join(out, f"frame_{start + offset:0{digits}d}.{fmt}")
                write_mesh(trimesh.Trimesh(vertices, faces, process=False), path)
                paths.append(path)
                bar.update(1)
    manifest = {
        "frames": [{"file": os.path.basename(p), "t": float(t)} for p, t in zip(paths, times)],
        "grid": {"sections": morph.grid.sections, "angles": morph.grid.angles, "cap_rings": morph.grid.cap_rings},
        "anchor": morph.anchor,
        "turn": morph.turn,
    }
    tmp = os.path.join(out, "manifest.json.part")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(manifest, fh, indent=1)
    os.replace(tmp, os.path.join(out, "manifest.json"))
    return paths


def _summary(morph, paths, out):
    g = morph.grid
    return (f"wrote {len(paths)} in-betweens ({g.vertex_count} vertices, {len(morph.faces)} triangles each) "
            f"to {out}")


def cmd_demo(args):
    from . import shapes
    from .api import Morph

    cube, cone = shapes.box(), shapes.cone()
    morph = Morph(cube.mesh, cone.mesh, cube.axis, cone.axis, grid=_grid(args),
                  anchor=args.anchor, turn=args.turn, device=args.device)
    paths = write_sequence(morph, _frame_times(args.frames), args.out, args.format, args.quiet)
    if not args.quiet:
        print(_summary(morph, paths, args.out))
    return EXIT_OK


def cmd_run(args):
    from .api import Morph

    morph = Morph(args.source, args.target, args.source_axis, args.target_axis, grid=_grid(args),
                  anchor=args.anchor, turn=args.turn, device=args.device)
    paths = write_sequence(morph, _frame_times(args.frames), args.out, args.format, args.quiet)
    if not args.quiet:
        print(_summary(morph, paths, args.out))
    return EXIT_OK


def cmd_info(args):
    from .errors import SamplingError
    from .io import load_mesh
    from .metrics import fidelity
    from .sampling import sample

    mesh = load_mesh(args.mesh)
    grid = _grid(args)
    rows = [("mesh", f"{args.mesh}: {len(mesh.vertices)} vertices, {len(mesh.faces)} triangles"),
            ("grid", f"{grid.sections} sections x {grid.angles} angles, {grid.cap_rings} cap rings"),
            ("sampling vertices", str(grid.vertex_count)),
            ("sampling triangles", str(grid.triangle_count))]
    try:
        sampling = sample(mesh, args.axis, grid, args.device)
    except SamplingError as exc:
        rows.append(("misses", str(len(exc.misses))))
        _print_table(rows)
        raise
    fid = fidelity(sampling, mesh)
    rows += [("misses", "0"),
             ("axis", f"{len(sampling.axis.points)} points, length {sampling.axis.length:.6g}"),
             ("fidelity (/ diagonal)", f"Hausdorff {fid.hausdorff:.3g}, mean {fid.mean:.3g}, RMS {fid.rms:.3g}")]
    _print_table(rows)
    return EXIT_OK


def _print_table(rows):
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")


COMMANDS = {"demo": cmd_demo, "run": cmd_run, "info": cmd_info}


def main(argv=None):
    """Entry point of the ``morph`` console script; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or a bad invocation already reported in one line
        return exc.code
    try:
        _init_warp(getattr(args, "device", None), args.verbose)
        return COMMANDS[args.command](args)
    except MorphError as exc:
        if args.verbose:
            raise
        print(f"morph: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("morph: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a bug: say so in one line, keep the traceback for --verbose
        if args.verbose:
            raise
        print(f"morph: internal error: {type(exc).__name__}: {' '.join(str(exc).split())} "
              "(run with --verbose for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
