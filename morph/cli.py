"""The ``morph`` command line: ``morph demo``, ``morph run``, ``morph info``, ``morph gallery``,
``morph batch`` (:mod:`morph.batch`).

Errors the library raises on purpose become one line on stderr and exit status 2; any
other failure is exit status 1 (with the traceback under ``--verbose``); Ctrl-C is 130 and
SIGTERM 143, at any moment, with one line saying what was interrupted (:mod:`morph._entry`).
``--verbose`` and ``--quiet`` may come before the subcommand or after it.
"""

import argparse
import contextlib
import logging
import os
import sys
import warnings

import numpy as np

from . import __version__, log
from .errors import MorphError

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
#: ``--features`` as the library takes it.
FEATURES = {"auto": "auto", "all": True, "none": False}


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
    parser.add_argument("--frames", type=int, default=None,
                        help=f"in-betweens written, t from 0 to 1 (default {frames}; or --seconds)")
    timing = parser.add_argument_group("timing")
    timing.add_argument("--seconds", type=float, default=None,
                        help="the morph's length in seconds instead of --frames: seconds x fps + 1 frames")
    timing.add_argument("--fps", type=float, default=None, help="frames per second of --animation and --seconds "
                        "(default 24) and of --render's video (default 8)")
    timing.add_argument("--ease", default="linear", choices=("linear", "smooth", "in", "out"),
                        help="how the morph's time runs over the frames: smooth starts and stops at rest, in starts, "
                             "out stops (default linear)")
    timing.add_argument("--hold", type=int, default=0, metavar="N",
                        help="N more frames resting at each key: the inputs (default 0)")
    parser.add_argument("--format", default="ply", choices=("ply", "obj", "glb", "stl", "off", "none"),
                        help="mesh file format of the frames (none: no frames, only --animation)")
    parser.add_argument("--animation", metavar="PATH",
                        help="also write one animated file: .glb/.gltf morph targets, .usd/.usda/.usdc or .pc2")
    parser.add_argument("--out", default=out, required=out is None, help="output folder" + (f" (default {out})" if out else ""))
    parser.add_argument("--overwrite", action="store_true", help="replace what the output folder holds")
    parser.add_argument("--resume", action="store_true", help="keep the frames an interrupted run wrote, write the rest")
    parser.add_argument("--no-check", action="store_true", help="skip the validity check of the written in-betweens")
    parser.add_argument("--size", type=_size, default=(960, 540), metavar="WxH",
                        help="rendered frame size (default 960x540)")


def _common_options(parser, default):
    """``--verbose`` and ``--quiet``: on the main parser with ``default`` False, on each
    subcommand with ``argparse.SUPPRESS``, so that an option given before the subcommand is
    not reset by the subcommand's default after it."""
    parser.add_argument("--verbose", action="store_true", default=default,
                        help="show tracebacks, Warp's messages and the library's log (timings)")
    parser.add_argument("--quiet", action="store_true", default=default, help="no progress bar or summary")


def _sampling_options(parser, on_miss):
    parser.add_argument("--on-miss", default=on_miss, choices=("raise", "fill", "auto"),
                        help="half-lines that miss the surface: fail, fill them from their neighbours, or auto: fill "
                             f"through the holes of an open mesh, fail on a closed one (default {on_miss})")
    parser.add_argument("--hit", default="auto", choices=("first", "last", "auto"),
                        help="which crossing of the surface each half-line keeps; auto: the first, or the last where "
                             "the first enters a closed surface (inner shells, self-intersections) (default auto)")
    parser.add_argument("--through", default="auto", choices=("rays", "flow", "auto"),
                        help="rays: half-lines against the object (the report's method); flow: against the object "
                             "flowed to a star shape, each point carried back onto it (legs and ears represented); "
                             "auto: the flow only where rays cross the surface more than once (default auto)")
    parser.add_argument("--features", default="auto", choices=("auto", "all", "none"),
                        help="sharp-edge adjustment: auto (CAD-like objects only), all detected, or none (default auto)")
    parser.add_argument("--no-features", action="store_const", const="none", dest="features",
                        help="the same as --features none")


def _morph_options(parser):
    _sampling_options(parser, "auto")
    parser.add_argument("--anchor", default="start", choices=("start", "middle", "end"), help="axis section interpolated directly")
    parser.add_argument("--turn", default="short", choices=("short", "long"), help="arc the anchor frame turns along")
    parser.add_argument("--device", default=None, help="Warp device, e.g. cpu or cuda:0 (default: CUDA if present)")
    parser.add_argument("--normalize", action="store_true",
                        help="move both inputs to the origin and scale them to a unit diagonal before the morph")
    parser.add_argument("--correspond", default="auto", choices=("auto", "none"),
                        help="auto: match the two objects' rims and edges and put them on the same grid vertices, so "
                             "they stay sharp and whole through the morph (objects sampled through rays; the flow "
                             "registers tips instead); none: the report's sampling (default auto)")
    parser.add_argument("--register", default="auto", choices=("auto", "none"),
                        help="auto: where both objects are sampled through the flow, match their tips (legs, ears, "
                             "horns, tails) and put them on the same grid vertices, so legs morph into legs; none: "
                             "each object's own spread (default auto)")


def _size(text):
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a size like 1920x1080, got {text!r}") from None
    if not (0 < width <= 16384 and 0 < height <= 16384):
        raise argparse.ArgumentTypeError(f"a size must lie between 1x1 and 16384x16384, got {text}")
    return width, height


def _keys(text):
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected times like 0,0.4,1, got {text!r}") from None


def build_parser():
    parser = _Parser(prog="morph", description="Morph one triangle mesh into another around two axes (Lazarus & Verroust).")
    parser.add_argument("--version", action="version", version=f"morph {__version__}")
    _common_options(parser, False)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    demo = sub.add_parser("demo", help="morph the paper's cube into its cone: meshes, frames, contact sheet, video")
    _grid_options(demo, 7, 16, 3)
    _output_options(demo, 11, "morph-demo")
    _morph_options(demo)
    demo.add_argument("--no-render", action="store_true", help="write the meshes only, no images or video")

    run = sub.add_parser("run", help="morph SOURCE into TARGET (or through A B C ...) and write the in-between meshes")
    run.add_argument("meshes", nargs="+", metavar="MESH",
                     help="mesh files (OBJ, PLY, STL, GLB, OFF): SOURCE TARGET, or three or more to morph through "
                          "them in turn")
    run.add_argument("--source-axis", help='axis file: JSON {"points": [[x, y, z], ...], "up": [x, y, z]}')
    run.add_argument("--target-axis", help="axis file of the target")
    run.add_argument("--axis", action="append", metavar="FILE",
                     help="axis file of each mesh in turn, once per mesh ('fit' fits that one)")
    run.add_argument("--keys", type=_keys, default=None, metavar="T0,T1,...",
                     help="times at which each mesh is reached, increasing from 0 to 1 (default evenly spaced)")
    _grid_options(run, 32, 64, 8)
    _output_options(run, 11, None)
    _morph_options(run)
    run.add_argument("--render", action="store_true", help="also render frames, a contact sheet and a video")
    run.add_argument("--attributes", action="store_true",
                     help="carry the inputs' vertex colours, textures (an OBJ's map_Kd image) and UVs through the "
                          "morph: written to .glb/.usd exports and drawn in renders")
    run.add_argument("--up", choices=("x", "y", "z", "-x", "-y", "-z"), default=None,
                     help="the world's up in renders and --animation files (default: y where the objects are taller in y than "
                          "in z, else z)")

    info = sub.add_parser("info", help="sample a mesh and report vertex count, misses and fidelity")
    info.add_argument("mesh", help="mesh file")
    info.add_argument("--axis", help="axis file (default: an axis fitted to the mesh, morph.fit_axis)")
    info.add_argument("--write-axis", metavar="FILE", help="write the axis used as an axis file, to edit")
    _grid_options(info, 32, 64, 8)
    _sampling_options(info, "fill")
    info.add_argument("--image", help="also write a PNG of the sampled mesh, problems marked")
    info.add_argument("--overwrite", action="store_true", help="replace the files of --image and --write-axis")
    info.add_argument("--device", default=None, help="Warp device (default: CUDA if present)")

    gallery = sub.add_parser("gallery", help="reproduce the paper's figures as contact sheets")
    gallery.add_argument("--out", required=True, help="output folder")
    gallery.add_argument("--size", type=_size, default=(320, 240), metavar="WxH", help="size of each cell (default 320x240)")
    gallery.add_argument("--overwrite", action="store_true", help="write into a folder that holds files, replacing "
                         "the figures of the same names")
    gallery.add_argument("--figures", type=int, nargs="+", metavar="N", help="only these figures (default: all)")
    for command in (demo, run, info, gallery):
        _common_options(command, argparse.SUPPRESS)
    from .batch import add_parser as add_batch  # after run: a batch's jobs take run's options

    add_batch(sub, _common_options)
    return parser


def _init_warp(device, verbose):
    """Start Warp. The library hides Warp's native line saying it found no CUDA driver;
    verbose, Warp is started here first, so that its messages all show."""
    from . import device as devices

    if verbose:
        import warp as wp

        wp.init()
    return devices.resolve(device)


def _grid(args):
    from .grid import Grid

    return Grid(args.sections, args.angles, args.cap_rings)


def _summary(morph, paths, out):
    g = morph.grid
    done = getattr(morph, "registration", None)
    registered = "" if done is None or not done.tracks else \
        f"; {len(done.tracks)} tips (feet, horns, ...) registered on shared grid vertices"
    return (f"wrote {len(paths)} in-betweens ({g.vertex_count} vertices, {len(morph.faces)} triangles each) "
            f"to {out}{registered}")


@contextlib.contextmanager
def _user_os_errors(what):
    """Turn an OSError of the user's file system (read-only, full, a path through a file) into
    an InputError that starts with ``what``; other OSErrors stay bugs."""
    from .output import user_os_error

    try:
        yield
    except OSError as exc:
        error = user_os_error(exc, what)
        if error is None:
            raise
        raise error from None


def _write(morph, args, render, inputs=None):
    """Write the frames, the animation and the renders the options ask for, holding the
    output folder's lock throughout; ``inputs`` as :func:`morph.output.write_sequence` takes it."""
    from . import output
    from .errors import InputError
    from .export import check_destination, export

    if args.overwrite and args.resume:
        raise InputError("--overwrite and --resume exclude each other: pick one")
    if args.format == "none" and not args.animation:
        raise InputError("--format none writes no frames: pass --animation PATH to write one animated file")
    from .timing import frame_count, frame_times

    frames = args.format != "none"
    if frames or render:
        output.check_folder(args.out)
    keys = getattr(morph, "keys", (0.0, 1.0))
    fps = _fps(args)
    count = frame_count(args.frames, args.seconds, fps, args.hold, keys)
    if frames and not args.resume:
        output.check_room(morph, count, args.out, args.format)  # before the times are even made
    times = frame_times(args.frames, args.seconds, fps, args.ease, args.hold, keys)
    # A resumed run writes again the animation that the run it resumes wrote.
    replace = args.overwrite or bool(args.resume and args.animation and output.recorded(args.out, args.animation))
    if args.animation:
        check_destination(args.animation, replace)  # refused before any frame is written
    inputs = {**(inputs or {}), "features": args.features, "normalize": args.normalize,
              "attributes": getattr(args, "attributes", False), "correspond": getattr(args, "correspond", "auto"),
              "register": getattr(args, "register", "auto")}
    with output.locked(args.out) if frames or render else contextlib.nullcontext():
        paths = [] if not frames else _write_frames(morph, times, args, inputs)
        if not args.quiet and paths:
            print(_summary(morph, paths, args.out))
        if args.animation:
            with _user_os_errors(f"cannot write {args.animation}"):
                export(morph, args.animation, times, fps=fps, overwrite=replace, up=_up(morph, args))
                if frames:
                    output.record_written(args.out, [args.animation])
            if not args.quiet:
                print(f"wrote {args.animation} ({len(times)} frames at {fps:g} fps)")
        if render:
            with _user_os_errors(f"cannot write the renders in {args.out}"):
                done = _render(morph, args, times)
                if frames:
                    output.record_written(args.out, [*done.frames, done.contact_sheet, done.video])
    if not args.no_check:
        from .check import check

        report = check(morph, times, progress=not args.quiet)
        if not args.quiet or not report.ok:
            print(("" if report.ok else "warning: ") + report.summary(), file=sys.stdout if report.ok else sys.stderr)
    return EXIT_OK


def _write_frames(morph, times, args, inputs):
    from .output import write_sequence

    return write_sequence(morph, times, args.out, args.format, args.quiet, args.overwrite, args.resume,
                          inputs=inputs)


def _morph(source, target, source_axis, target_axis, args):
    """The Morph of the options; its warnings (an unfaithful sampling) printed one line each."""
    from .api import Morph
    from .errors import MorphWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MorphWarning)
        morph = Morph(source, target, source_axis, target_axis, grid=_grid(args), anchor=args.anchor,
                      turn=args.turn, device=args.device, features=FEATURES[args.features], on_miss=args.on_miss,
                      hit=args.hit, normalize=args.normalize, attributes=getattr(args, "attributes", False),
                      correspond=getattr(args, "correspond", "auto"), through=getattr(args, "through", "auto"),
                      register=getattr(args, "register", "auto"))
    _print_warnings(caught)
    return morph


def _print_warnings(caught):
    """Print the library's warnings among ``caught`` one line each; pass the others on."""
    from .errors import MorphWarning

    for warning in caught:
        if issubclass(warning.category, MorphWarning):
            print(f"morph: warning: {' '.join(str(warning.message).split())}", file=sys.stderr)
        else:
            warnings.showwarning(warning.message, warning.category, warning.filename, warning.lineno)


def _viewer():
    """The viewer package, or a MorphError saying why images cannot be made here."""
    import viewer

    available, reason = viewer.context_available()
    if not available:
        raise MorphError(f"cannot render: no headless EGL context ({reason}); install Mesa's EGL "
                         "('apt-get install libegl1 libgl1-mesa-dri') or pass --no-render")
    return viewer


def _guessed_up(morph):
    """``"y"`` where the objects together are taller in y than in z (most OBJ files are
    y-up), else ``"z"``."""
    extent = np.ptp(np.concatenate([s.vertices for s in morph.samplings]), axis=0)
    return "y" if extent[1] > extent[2] else "z"


def _up(morph, args):
    """The world's up of renders and exports: ``--up``, else :func:`_guessed_up`."""
    return getattr(args, "up", None) or _guessed_up(morph)


def _render(morph, args, times):
    from .errors import MorphWarning

    up = _up(morph, args)
    video = {} if args.fps is None else {"fps": args.fps}  # else the video's own default
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MorphWarning)
        done = _viewer().demo_render(morph, os.path.join(args.out, "render"), size=args.size, times=times,
                                     progress=not args.quiet, up=up, **video)
    _print_warnings(caught)
    if not args.quiet:
        print(f"rendered {len(done.frames)} frames at {args.size[0]}x{args.size[1]}, {done.contact_sheet} "
              f"and {done.video}")
    return done


def _check_timing(args):
    """Refuse bad timing options before anything is sampled."""
    from .timing import frame_count

    frame_count(args.frames, args.seconds, _fps(args), args.hold)


def _fps(args):
    """``--fps``, else the animations' 24."""
    from .timing import DEFAULT_FPS

    return DEFAULT_FPS if args.fps is None else args.fps


def cmd_demo(args):
    from . import shapes

    _check_timing(args)
    cube, cone = shapes.box(), shapes.cone()
    # In-memory inputs: the resume fingerprint takes their arrays' bytes.
    inputs = {"source": cube.mesh, "target": cone.mesh,
              "source_axis": np.asarray(cube.axis.points), "target_axis": np.asarray(cone.axis.points)}
    return _write(_morph(cube.mesh, cone.mesh, cube.axis, cone.axis, args), args, not args.no_render, inputs)


def _run_axes(args):
    """The axis file of each mesh (None: fitted), from ``--axis`` or ``--source-axis`` and
    ``--target-axis``; InputError where they do not fit the meshes."""
    from .errors import InputError

    count = len(args.meshes)
    if args.axis is None:
        if count > 2 and (args.source_axis or args.target_axis):
            raise InputError("--source-axis and --target-axis name the axes of two meshes: with "
                             f"{count} give --axis once per mesh")
        return [args.source_axis, args.target_axis] + [None] * (count - 2)
    if args.source_axis or args.target_axis:
        raise InputError("give the axes by --axis or by --source-axis and --target-axis, not both")
    if len(args.axis) != count:
        raise InputError(f"--axis given {len(args.axis)} times for {count} meshes: give it once per mesh, "
                         "'fit' for one to fit")
    return [None if a == "fit" else a for a in args.axis]


def cmd_run(args):
    import pathlib

    from .errors import InputError

    if len(args.meshes) < 2:
        raise InputError(f"morph run needs two or more meshes, got {len(args.meshes)}")
    _check_timing(args)
    if args.keys is not None and len(args.meshes) == 2 and args.keys != [0.0, 1.0]:
        raise InputError("--keys of two meshes are 0,1: the source at t = 0, the target at t = 1")
    axes = _run_axes(args)
    if len(args.meshes) == 2:
        source, target = args.meshes
        # The files, by their bytes: --resume after an input changed must not mix two morphs.
        inputs = {role: None if path is None else pathlib.Path(path) for role, path in
                  (("source", source), ("target", target), ("source_axis", axes[0]), ("target_axis", axes[1]))}
        morph = _morph(source, target, axes[0], axes[1], args)
    else:
        inputs = {f"shape_{i}": pathlib.Path(path) for i, path in enumerate(args.meshes)}
        inputs.update({f"axis_{i}": None if a is None else pathlib.Path(a) for i, a in enumerate(axes)})
        inputs["keys"] = args.keys
        morph = _sequence(args.meshes, axes, args)
    return _write(morph, args, args.render, inputs)


def _sequence(meshes, axes, args):
    """The Sequence of the options; its warnings printed one line each."""
    from .errors import MorphWarning
    from .sequence import Sequence

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MorphWarning)
        sequence = Sequence(meshes, axes, keys=args.keys, grid=_grid(args), anchor=args.anchor, turn=args.turn,
                            device=args.device, features=FEATURES[args.features], on_miss=args.on_miss, hit=args.hit,
                            normalize=args.normalize, attributes=args.attributes,
                            correspond=getattr(args, "correspond", "auto"), through=getattr(args, "through", "auto"),
                            register=getattr(args, "register", "auto"))
    _print_warnings(caught)
    return sequence


def cmd_gallery(args):
    from .errors import InputError
    from .output import check_folder

    known = sorted(_viewer().FIGURES)
    unknown = sorted(set(args.figures or ()) - set(known))
    if unknown:
        raise InputError(f"there is no figure {', '.join(map(str, unknown))}; the figures are "
                         f"{', '.join(map(str, known))}")
    check_folder(args.out)
    held = os.listdir(args.out) if os.path.isdir(args.out) else []
    if held and not args.overwrite:
        raise InputError(f"output folder {args.out} already holds {len(held)} files; pass --overwrite to replace "
                         "the figures in it")
    with _user_os_errors(f"cannot write the figures in {args.out}"):
        paths = _viewer().gallery(args.out, size=args.size, figures=sorted(set(args.figures)) if args.figures else None)
    if not args.quiet:
        print(f"wrote {len(paths)} figures to {args.out}")
    return EXIT_OK


def _refuse_existing(path, overwrite):
    """InputError for an output file ``path`` that is a folder, or that exists, unless ``overwrite``."""
    from .errors import InputError

    if path and os.path.isdir(path):
        raise InputError(f"cannot write {path}: it is a folder; name a file in it")
    if path and os.path.exists(path) and not overwrite:
        raise InputError(f"{path} exists: pass --overwrite to replace it")


def _check_image_path(path):
    """InputError for an ``--image`` path that cannot be written: a folder, or in a folder
    that is missing or a file; checked before anything is sampled."""
    from .errors import InputError

    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(f"cannot write image {path}: its folder {folder} " +
                         ("is a file" if os.path.exists(folder) else "does not exist"))
    if os.path.isdir(path):
        raise InputError(f"cannot write image {path}: it is a folder")


def cmd_info(args):
    from .api import unfaithful_advice
    from .axis import as_axis
    from .fitting import fit_axis
    from .io import load_mesh
    from .sampling import sample

    mesh = load_mesh(args.mesh)
    grid = _grid(args)
    for path in (args.image, args.write_axis):
        _refuse_existing(path, args.overwrite)
    if args.image:
        _check_image_path(args.image)
    axis = fit_axis(mesh, device=args.device) if args.axis is None else as_axis(args.axis)
    if args.write_axis:
        with _user_os_errors(f"cannot write {args.write_axis}"):
            axis.save(args.write_axis)  # first: a user whose sampling fails still gets the axis to edit
    sampling = sample(mesh, axis, grid, args.device, features=FEATURES[args.features], on_miss=args.on_miss,
                      hit=args.hit, through=args.through)
    report = sampling.report
    rows = [("mesh", f"{args.mesh}: {len(mesh.vertices)} vertices, {len(mesh.faces)} triangles"),
            ("grid", f"{grid.sections} sections x {grid.angles} angles, {grid.cap_rings} cap rings"),
            ("sampling vertices", str(len(sampling.vertices))),
            ("sampling triangles", str(len(sampling.faces))),
            ("axis", f"{len(sampling.axis.points)} points, length {sampling.axis.length:.6g}"),
            *report.rows(),
            ("verdict", "; ".join(report.problems) if report.problems else "clean")]
    advice = unfaithful_advice(sampling)
    if advice is not None:
        rows.append(("what to try", advice))
    if args.write_axis:
        rows.append(("axis file", args.write_axis))
    if args.image:
        with _user_os_errors(f"cannot write {args.image}"):
            rows.append(("image", _problem_image(sampling, args.image)))
    _print_table(rows)
    return EXIT_OK


#: Colours of the problems in ``morph info --image``.
PROBLEM_COLOURS = {"flipped or degenerate faces": (0.90, 0.15, 0.10), "missed half-lines (filled)": (0.10, 0.35, 0.95),
                   "multi-hit half-lines": (1.00, 0.55, 0.00)}


def _problem_image(sampling, path):
    """A PNG of the sampled mesh (grey, with its grid), each kind of problem in its colour:
    flipped and degenerate faces red, filled (missed) vertices blue, vertices whose
    half-lines cross the surface more than once orange (not through the flow, which sees
    past them)."""
    from .report import against_input, face_problems

    viewer = _viewer()
    colours = list(PROBLEM_COLOURS.values())
    degenerate, flipped = face_problems(sampling.vertices, sampling.faces, sampling.axis_points, sampling.attachment)
    flowed = sampling.through == "flow"
    if flowed:
        flipped = ~degenerate & against_input(sampling)
    bad = sampling.faces[degenerate | flipped]
    base_style = viewer.WIREFRAME.replace(points=False, features=False, diagonals=False, color=(0.80, 0.80, 0.80))
    models = [viewer.sampling_model(sampling, base_style)]
    styles = [base_style]
    if len(bad):
        models.append(viewer.Model(sampling.vertices, bad))
        styles.append(viewer.Style(color=colours[0], cull_back_faces=False))
    hidden = np.zeros(len(sampling.vertices), dtype=bool) if flowed else _crossings(sampling) > 1
    for mask, colour in ((sampling.filled, colours[1]), (hidden, colours[2])):
        if np.any(mask):
            models.append(viewer.Model(sampling.vertices, sampling.faces, points=np.flatnonzero(mask)))
            styles.append(viewer.Style(shading="none", points=True, point_color=colour, point_size=6.0))
    with viewer.Renderer(960, 720, samples=4) as renderer:
        camera = viewer.Camera.fit_points(sampling.vertices, viewer.constants.DEFAULT_VIEW, aspect=960 / 720)
        color, _ = renderer.render(models, camera, styles)
    viewer.save_image(color, path)
    legend = ", ".join(f"{name} {'red blue orange'.split()[i]}" for i, name in enumerate(PROBLEM_COLOURS))
    return f"{path} ({legend})"


def _crossings(sampling):
    from .search import SurfaceBVH

    bvh = SurfaceBVH(sampling.mesh.vertices, sampling.mesh.faces)
    return bvh.crossings(sampling.axis_points, sampling.axis_frames, sampling.grid)


def _print_table(rows):
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")


def cmd_batch(args):
    from .batch import cmd_batch as batch

    return batch(args)


COMMANDS = {"demo": cmd_demo, "run": cmd_run, "info": cmd_info, "gallery": cmd_gallery, "batch": cmd_batch}


def _interrupted(exc, command):
    """The exit status of an interrupted run, after one line saying what was running and how far it got."""
    from . import _entry

    step = log.interrupted_step() or f"running morph {command}"
    # Steps are logged as "sampling the source" or as "common topology".
    what = f"while {step}" if step.split()[0].endswith("ing") else f"during {step}"
    return _entry.interrupted(" ".join(str(exc).split()) or f"interrupted {what}")


def main(argv=None):
    """Entry point of the ``morph`` command line; returns the exit status. Signals are turned
    into KeyboardInterrupt by the console script (:mod:`morph._entry`), not here."""
    from . import _entry

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or a bad invocation already reported in one line
        return exc.code
    log.interrupted_step(reset=True)
    try:
        with log.to_stderr(logging.DEBUG) if args.verbose else contextlib.nullcontext():
            with log.timed("starting Warp"):
                _init_warp(getattr(args, "device", None), args.verbose)
            from .device import note_first_compile

            note_first_compile(not args.quiet)
            status = COMMANDS[args.command](args)
    except MorphError as exc:
        if args.verbose:
            raise
        print(f"morph: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt as exc:
        return _interrupted(exc, args.command)
    except Exception as exc:  # a bug: say so in one line, keep the traceback for --verbose
        from .device import cache_failure

        if cache_failure(exc):  # a kernel cache broken in a way repair_kernel_cache cannot see
            print(f"morph: error: {cache_failure(exc)}", file=sys.stderr)
            return EXIT_INPUT
        if args.verbose:
            raise
        print(f"morph: internal error: {type(exc).__name__}: {' '.join(str(exc).split())} "
              "(run with --verbose for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL
    if _entry.received() is not None:  # a KeyboardInterrupt was swallowed on the way
        return _interrupted("", args.command)
    return status


if __name__ == "__main__":
    sys.exit(main())
