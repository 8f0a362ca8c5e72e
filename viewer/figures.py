"""The report's figures as contact sheets, and the renders of the ``morph demo`` command.

Figure numbers follow Lazarus & Verroust, INRIA RR-2264 (1994): 3, sampling before and
after adjustment; 7, cube and cone around one vertical axis; 8 and 9, with an oblique
curved axis for the cube, the anchor frame turning one way (``turn="short"``) and the
other (``turn="long"``); 10, three objects and the three morphs between them; 11, two
generalized cylinders around different curves, front and top views; 12, fish and sickle.
Figure 13 is the extension the report's conclusion names: one sequence through three
objects (fish, cube, cone) with spline interpolation (:class:`morph.Sequence`); figure 14
shows corresponding features (:mod:`morph.correspondence`) off and on.
"""

import pathlib
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from tqdm import tqdm

import morph
from morph import shapes

from . import constants
from .camera import Camera, view_for_up
from .model import as_model, morph_model
from .renderer import Renderer
from .sequence import render_sequence, sequence_points
from .sheet import contact_sheet, save_image
from .style import SHADED, WIREFRAME
from .video import write_video

#: The report's grid (7 sections, 16 angles) with 3 cap rings, for the cube and the cone.
PAPER_GRID = morph.Grid(7, 16, 3)
#: A finer grid for the curved objects (fish, sickle, generalized cylinders).
FINE_GRID = morph.Grid(32, 24, 4)
#: Times of the in-betweens shown in a row.
TIMES = (0.0, 0.25, 0.5, 0.75, 1.0)
#: Shaded surfaces with the axis drawn over them (no frames).
WITH_AXIS = SHADED.replace(axis=True, frames=False)
#: The wireframe rows: quads, diagonals, features, moved vertices, the axis and its frames.
WIRE_AXIS = WIREFRAME.replace(axis=True)
#: Wireframe rows of the finer grid: no vertex dots nor frames, which would crowd it.
FINE_WIRE = WIREFRAME.replace(points=False, axis=True, frames=False, wire_color=(0.25, 0.27, 0.32))


def oblique_axis():
    """A curved axis crossing the cube of :func:`morph.shapes.box` obliquely (bent in the xz plane): ``(9, 3)``."""
    s = np.linspace(0.0, 1.0, 9)
    return np.stack([-0.45 + 0.9 * s, np.zeros_like(s), -0.35 + 0.7 * s + 0.05 * np.sin(np.pi * s)], axis=1)


def _cube_cone(turn="short", oblique=False):
    cube, cone = shapes.box(), shapes.cone()
    axis = oblique_axis() if oblique else cube.axis
    return morph.Morph(cube.mesh, cone.mesh, axis, cone.axis, grid=PAPER_GRID, turn=turn)


def _points_of(models):
    return [m.all_points() for m in models]


def _in_betweens(m, times, style):
    """Models of ``m`` at ``times``: the common topology with each in-between's vertices and axis."""
    base = morph_model(m, style)
    points, frames = m.axis_at(list(times))
    return [replace(base, vertices=v, axis_points=points[k], axis_frames=frames[k])
            for k, v in enumerate(m.vertices(list(times)))]


def scaled(style, height):
    """``style`` with its line widths and point size scaled for images ``height`` pixels tall
    (the defaults suit about 360), never below one pixel."""
    f = height / 360.0
    return style.replace(wire_width=max(1.0, style.wire_width * min(f, 2.0)),
                         feature_width=max(1.0, style.feature_width * f), point_size=max(1.5, style.point_size * f),
                         axis_width=max(1.0, style.axis_width * f))


def _draw(renderer, model, camera, style):
    return renderer.render_color(model, camera, scaled(style, renderer.height))


def _row(renderer, m, times, style, camera):
    return [_draw(renderer, model, camera, style) for model in _in_betweens(m, times, style)]


def _fitted(renderer, points, direction=constants.DEFAULT_VIEW, up=(0.0, 0.0, 1.0)):
    """The camera framing ``points`` (an array or a list of them), centred (:meth:`Camera.fit_points`)."""
    return Camera.fit_points(points, direction, up=up, aspect=renderer.width / renderer.height)


def figure_3(renderer):
    """A cube sampled before and after adjustment, from the side and from above."""
    cube = shapes.box()
    plain = morph.sample(cube.mesh, cube.axis, PAPER_GRID)
    adjusted = morph.sample(cube.mesh, cube.axis, PAPER_GRID, features=True)
    models = [as_model(s, WIREFRAME) for s in (plain, adjusted)]
    points = _points_of(models)
    images, labels = [], []
    for view, direction in (("side", constants.DEFAULT_VIEW), ("top", (-0.3, 0.45, -1.0))):
        camera = _fitted(renderer, points, direction)
        for name, model in zip(("sampled", "adjusted"), models):
            images.append(_draw(renderer, model, camera, WIREFRAME))
            labels.append(f"{name}, {view}")
    return images, labels, 4, "Fig. 3: cube sampled on 7x16+3, before and after adjustment"


def _shaded_and_wire(renderer, m, title, wire=WIRE_AXIS):
    times = TIMES
    camera = _fitted(renderer, list(sequence_points(m, times, axis=True)))
    images = _row(renderer, m, times, SHADED, camera) + _row(renderer, m, times, wire, camera)
    labels = [f"t = {t:.2f}" for t in times] * 2
    return images, labels, len(times), title


def figure_7(renderer):
    """Cube to cone around the same vertical axis: shaded, then wireframe with the axis."""
    return _shaded_and_wire(renderer, _cube_cone(), "Fig. 7: cube -> cone, one vertical axis")


def figure_8(renderer):
    """Cube (oblique curved axis) to cone (vertical axis), the anchor turning the short way."""
    return _shaded_and_wire(renderer, _cube_cone("short", oblique=True),
                            "Fig. 8: cube with an oblique curved axis -> cone, turn = short")


def figure_9(renderer):
    """As figure 8, the anchor frame turning the other (long) way round."""
    return _shaded_and_wire(renderer, _cube_cone("long", oblique=True),
                            "Fig. 9: cube with an oblique curved axis -> cone, turn = long")


def figure_10(renderer):
    """Three objects and three morphs, one per column: fish -> cube, cube -> cone, cone -> fish."""
    objects = {"fish": shapes.fish(), "cube": shapes.box(), "cone": shapes.cone()}
    pairs = (("fish", "cube"), ("cube", "cone"), ("cone", "fish"))
    morphs = [morph.Morph(objects[a].mesh, objects[b].mesh, objects[a].axis, objects[b].axis, grid=FINE_GRID)
              for a, b in pairs]
    columns = []
    for (a, b), m in zip(pairs, morphs):
        camera = _fitted(renderer, list(sequence_points(m, TIMES)))
        columns.append([(img, f"{a}->{b} t={t:.2f}") for img, t in zip(_row(renderer, m, TIMES, SHADED, camera), TIMES)])
    cells = [columns[c][r] for r in range(len(TIMES)) for c in range(len(pairs))]
    return [c[0] for c in cells], [c[1] for c in cells], len(pairs), "Fig. 10: three objects, three morphs"


def generalized_cylinders():
    """Two generalized cylinders around different curves: a round tube along an S bending in
    the xz plane, and a square tube along an arc bending in the xy plane."""
    s = np.linspace(0.0, 1.0, 64)
    theta = 2.0 * np.pi * np.arange(32) / 32
    round_profile = 0.28 * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    s_curve = np.stack([-1.0 + 2.0 * s, np.zeros_like(s), 0.35 * np.sin(2.0 * np.pi * s)], axis=1)
    square = 0.25 * np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [-1.0, 1.0], [-1.0, 0.0], [-1.0, -1.0],
                              [0.0, -1.0], [1.0, -1.0]])
    phi = np.radians(100.0) * (s - 0.5)
    arc = np.stack([1.15 * np.sin(phi), 1.15 * (1.0 - np.cos(phi)) - 0.3, np.zeros_like(s)], axis=1)
    first = shapes.generalized_cylinder(s_curve, round_profile, up=(0.0, 0.0, 1.0))
    second = shapes.generalized_cylinder(arc, square, up=(0.0, 0.0, 1.0))
    return first, second


def figure_11(renderer):
    """Two generalized cylinders around different curves, from the front and from above."""
    a, b = generalized_cylinders()
    m = morph.Morph(a.mesh, b.mesh, a.axis, b.axis, grid=FINE_GRID)
    points = list(sequence_points(m, TIMES, axis=True))
    images, labels = [], []
    for view, direction, up in (("front", (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), ("top", (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))):
        images += _row(renderer, m, TIMES, WITH_AXIS, _fitted(renderer, points, direction, up))
        labels += [f"{view}, t = {t:.2f}" for t in TIMES]
    return images, labels, len(TIMES), "Fig. 11: generalized cylinders around different curves"


def figure_12(renderer):
    """The fish into the sickle: shaded, then wireframe with the axis."""
    fish, sickle = shapes.fish(), shapes.sickle()
    m = morph.Morph(fish.mesh, sickle.mesh, fish.axis, sickle.axis, grid=FINE_GRID)
    return _shaded_and_wire(renderer, m, "Fig. 12: fish -> sickle", FINE_WIRE)


#: Times of figure 13's columns: the three keys (0, 0.5, 1) and two in-betweens between each.
SEQUENCE_TIMES = tuple(np.linspace(0.0, 1.0, 7))


def figure_13(renderer):
    """One sequence through the fish, the cube and the cone (keys at t = 0, 0.5, 1), C1 at the
    cube: shaded, then wireframe with the axis."""
    objects = [shapes.fish(), shapes.box(), shapes.cone()]
    m = morph.Sequence([o.mesh for o in objects], [o.axis for o in objects], grid=FINE_GRID)
    times = SEQUENCE_TIMES
    camera = _fitted(renderer, list(sequence_points(m, times, axis=True)))
    images = _row(renderer, m, times, SHADED, camera) + _row(renderer, m, times, FINE_WIRE, camera)
    keys = {0.0: "fish", 0.5: "cube", 1.0: "cone"}
    labels = [f"t = {t:.2f}" + (f" ({keys[round(t, 2)]})" if round(t, 2) in keys else "") for t in times] * 2
    return images, labels, len(times), "Fig. 13: one sequence fish -> cube -> cone, splines through the keys"


#: Figure number -> function of a Renderer returning (images, labels, columns, title).
def figure_14(renderer):
    """Corresponding features off and on: a cube into a box of other proportions, the cube
    into the cone, and a prism kinked along a slanted loop into a narrower one (the kink's
    ring tilted to follow it), each with ``correspond="none"`` (the report's sampling: the two
    objects' features on different grid vertices, so the in-betweens tear and chamfer)
    then ``correspond="auto"``; shaded, sharp edges drawn bold."""
    cube, box, cone = shapes.box(), shapes.box((1.0, 2.0, 3.0)), shapes.cone()
    kinked, narrower = shapes.kinked_prism(), shapes.kinked_prism(0.75)
    style = SHADED.replace(features=True, feature_width=2.0)
    images, labels = [], []
    # The kinked prism's kink turns by less than mode="auto" takes for a CAD part's edge: every
    # sharp edge is its feature.
    for name, (source, target), features in (("cube->box", (cube, box), "auto"), ("cube->cone", (cube, cone), "auto"),
                                             ("kinked prism", (kinked, narrower), True)):
        for correspond in ("none", "auto"):
            m = morph.Morph(source.mesh, target.mesh, source.axis, target.axis, grid=PAPER_GRID, correspond=correspond,
                            features=features)
            camera = _fitted(renderer, list(sequence_points(m, TIMES)))
            images += _row(renderer, m, TIMES, style, camera)
            labels += [f"{name}, {'off' if correspond == 'none' else 'on'}, t={t:.2f}" for t in TIMES]
    return images, labels, len(TIMES), ("Fig. 14: corresponding features off and on (cube -> box, cube -> cone, "
                                        "a kinked prism)")


#: The grid of figure 15: fine enough for legs, coarse enough to render in seconds.
FLOW_GRID = morph.Grid(64, 128, 16)
#: The rows of figure 15 and :func:`flow_morph_picture`: rays (the last crossing of each
#: half-line) then the flow, as ``(label, Morph options)``.
RAYS_AND_FLOW = [("through rays", {"through": "rays", "hit": "last"}), ("through flow", {"through": "flow"})]


def figure_15(renderer):
    """A four-legged animal into a longer-legged, longer-necked one, sampled through rays (the
    report's method: legs hidden from the axis come out as blades) then through the flow
    (each object flowed to a star shape first: legs stay legs); shaded."""
    short, tall = shapes.quadruped(), shapes.quadruped(legs=18, neck=12)
    images, labels = _morph_rows(renderer, short.mesh, tall.mesh, short.axis, tall.axis, FLOW_GRID, RAYS_AND_FLOW)
    return images, labels, len(TIMES), "Fig. 15: legs through rays and through the flow (quadruped -> quadruped)"


def _morph_rows(renderer, source, target, source_axis, target_axis, grid, rows, normalize=False, up="z",
                direction=constants.DEFAULT_VIEW):
    """One row of in-betweens at :data:`TIMES` per ``(label, Morph options)`` of ``rows``,
    shaded, features off and misses filled; the images and their labels."""
    import warnings

    images, labels = [], []
    direction, up_vector = view_for_up(up, direction)
    for label, options in rows:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", morph.MorphWarning)  # the figure shows what they warn of
            m = morph.Morph(source, target, source_axis, target_axis, grid=grid, features=False, on_miss="fill",
                            normalize=normalize, **options)
        camera = _fitted(renderer, list(sequence_points(m, TIMES)), direction, up_vector)
        images += _row(renderer, m, TIMES, SHADED, camera)
        labels += [f"{label}, t={t:.2f}" for t in TIMES]
    return images, labels


def flow_morph_picture(source, target, path, grid=FLOW_GRID, size=(320, 240), samples=4, backend="egl", up="z",
                       direction=constants.DEFAULT_VIEW):
    """Two mesh files (or meshes) morphed through rays and through the flow, their axes
    fitted and both scaled to one size, as one sheet at ``path`` (rows as in figure 15),
    seen with the world's ``up`` ("y" for spot and the cow, as most OBJ files are) along
    ``direction`` (as :func:`viewer.render_sequence` takes them); returns the path. For
    meshes a user brings, as figure 15 is for shapes the package makes (spot -> cow in the
    docs)."""
    return _pair_sheet(source, target, (None, None), path, RAYS_AND_FLOW, "through rays and through the flow", grid,
                       size, samples, backend, up, direction)


def registration_picture(source, target, path, grid=FLOW_GRID, size=(320, 240), samples=4, backend="egl", up="z",
                         direction=constants.DEFAULT_VIEW, axes=(None, None)):
    """Two mesh files (or meshes) morphed through the flow, around ``axes`` (fitted where
    None) and both scaled to one size, without then with registration by their tips (:mod:`morph.registration`),
    as one sheet at ``path``, seen with the world's ``up`` along ``direction`` (as
    :func:`viewer.render_sequence` takes them); returns the path (spot -> cow in
    the docs: unregistered, the fore legs of one shrink into the other's belly)."""
    rows = [("not registered", {"through": "flow", "register": "none"}),
            ("registered", {"through": "flow", "register": "auto"})]
    return _pair_sheet(source, target, axes, path, rows,
                       "through the flow, without and with registration by their tips", grid, size, samples, backend,
                       up, direction)


def _pair_sheet(source, target, axes, path, rows, what, grid, size, samples, backend, up, direction):
    """Two mesh files (or meshes) morphed around ``axes`` (fitted where None), normalized,
    one row of in-betweens per ``rows`` entry (:func:`_morph_rows`), as one sheet at
    ``path`` titled with their names and ``what``; returns the path."""
    source, target = morph.io.load_mesh(source), morph.io.load_mesh(target)
    names = [m.metadata.get("file_name", "mesh") for m in (source, target)]
    with Renderer(*size, samples, backend) as renderer:
        images, labels = _morph_rows(renderer, source, target, *axes, grid, rows, normalize=True, up=up,
                                     direction=direction)
    title = f"{names[0]} -> {names[1]} {what} ({grid.sections} x {grid.angles})"
    return save_image(contact_sheet(images, len(TIMES), labels, pad=PAD, title=title), pathlib.Path(path))


FIGURES = {3: figure_3, 7: figure_7, 8: figure_8, 9: figure_9, 10: figure_10, 11: figure_11, 12: figure_12,
           13: figure_13, 14: figure_14, 15: figure_15}
#: Columns of each figure's sheet (to size cells for a given sheet width).
COLUMNS = {3: 4, 7: 5, 8: 5, 9: 5, 10: 3, 11: 5, 12: 5, 13: 7, 14: 5, 15: 5}
#: Pixels around and between the cells of a sheet.
PAD = 8


def gallery(out_dir, size=(320, 240), samples=4, figures=None, sheet_width=None, backend="egl", progress=False):
    """Render the report's figures as contact sheets ``out_dir/figure_03.png``, ...; returns their paths.

    Parameters
    ----------
    out_dir : folder, created if missing
    size : (width, height) of each cell in pixels
    samples : MSAA samples
    figures : figure numbers to render (default all of :data:`FIGURES`)
    sheet_width : when given, cells are sized (aspect of ``size`` kept) so that each sheet
        is this many pixels wide
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    numbers = sorted(FIGURES) if figures is None else list(figures)
    unknown = [n for n in numbers if n not in FIGURES]
    if unknown:
        raise ValueError(f"no figure {unknown}; the figures are {sorted(FIGURES)}")
    paths = []
    for number in tqdm(numbers, disable=not progress, unit="figure", desc="gallery"):
        w, h = (int(x) for x in size)
        if sheet_width is not None:
            cols = COLUMNS[number]
            w = (int(sheet_width) - PAD * (cols + 1)) // cols
            h = max(1, round(w * size[1] / size[0]))
        with Renderer(w, h, samples, backend) as renderer:
            images, labels, columns, title = FIGURES[number](renderer)
        sheet = contact_sheet(images, columns, labels, pad=PAD, title=title)
        paths.append(save_image(sheet, out_dir / f"figure_{number:02d}.png"))
    return paths


class DemoRender(NamedTuple):
    """What :func:`demo_render` wrote: the frame paths, the contact sheet and the video (MP4,
    or GIF where imageio-ffmpeg is missing: see the suffix)."""

    frames: list
    contact_sheet: pathlib.Path
    video: pathlib.Path


def demo_morph():
    """The demo's morph: the report's cube into its cone, on the report's grid."""
    return _cube_cone()


def demo_render(m, out_dir, size=(960, 540), frames=11, samples=4, style=None, fps=8, progress=True,
                backend="egl", up="z", times=None):
    """Render ``frames`` in-betweens of morph ``m`` (evenly spaced over [0, 1]), or those at
    ``times`` where given (a Morph or a Sequence), into ``out_dir``:
    ``frame_0000.png``, ..., ``contact_sheet.png`` (cells at most 320 px wide, labelled with
    their times) and ``morph.mp4`` (``morph.gif`` without imageio-ffmpeg), the world's ``up`` as
    :func:`viewer.render_sequence` takes it. Returns a :class:`DemoRender`."""
    out_dir = pathlib.Path(out_dir)
    if times is None:
        if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
            raise ValueError(f"frames must be a whole number of at least 1, got {frames!r}")
        times = np.linspace(0.0, 1.0, frames) if frames > 1 else np.zeros(1)
    paths = render_sequence(m, times, out_dir, size=size, samples=samples, style=style, progress=progress,
                            backend=backend, up=up)
    cell_w = min(int(size[0]), 320)
    cell = (cell_w, max(1, round(cell_w * size[1] / size[0])))
    sheet = contact_sheet(paths, "auto", [f"t = {t:.2f}" for t in times], cell_size=cell)
    sheet_path = save_image(sheet, out_dir / "contact_sheet.png")
    video = write_video(paths, out_dir / "morph.mp4", fps=fps)
    return DemoRender(paths, sheet_path, video)


def flow_pictures(objects, out_dir, grid=FLOW_GRID, size=(320, 320), samples=4, backend="egl"):
    """For each ``(name, mesh, axis)``: the input beside its sampling through rays (the
    report's method) and through the flow (:mod:`morph.flow`), shaded, one sheet per object
    ``out_dir/flow_<name>.png`` with the samplings' Hausdorff distances and reached areas in
    the labels; returns the paths. ``axis`` None is fitted."""
    import warnings

    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, mesh, axis in objects:
        mesh = morph.io.load_mesh(mesh)
        axis = morph.fit_axis(mesh) if axis is None else axis
        shown, labels = [mesh], ["input"]
        for through in ("rays", "flow"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", morph.MorphWarning)
                try:
                    s = morph.sample(mesh, axis, grid, through=through, on_miss="fill")
                except morph.SamplingError:
                    s = morph.sample(mesh, axis, grid, through=through, on_miss="fill", hit="last")
            report = s.report
            shown.append(s.to_trimesh())
            labels.append(f"{through}: Hausdorff {report.fidelity.hausdorff:.1%}, reached {report.reached_area:.1%}")
        with Renderer(*size, samples, backend) as renderer:
            camera = _fitted(renderer, np.asarray(mesh.vertices, dtype=np.float64))
            images = [_draw(renderer, as_model(m, SHADED), camera, SHADED) for m in shown]
        sheet = contact_sheet(images, 3, labels, pad=PAD, title=f"{name}: the input, through rays, through the flow "
                                                                 f"({grid.sections} x {grid.angles})")
        paths.append(save_image(sheet, out_dir / f"flow_{name}.png"))
    return paths
