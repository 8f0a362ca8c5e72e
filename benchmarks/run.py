"""Run every benchmark; write the raw records, each script's output, and RESULTS.md.

    python benchmarks/run.py [--quick] [--device D] [--out DIR] [--only SCRIPT ...] [--results-md PATH]

Each script runs in its own interpreter (a clean GL context and kernel state), with
``--quick`` passed through for a smoke run; the sampling benchmark runs twice, around the
straight axis and the bent one. Written:

- ``DIR/report.md``: each run's machine line and table, as the script printed them;
- ``DIR/results.json``: their raw records, by run (``{name: {"machine", "records"}}``);
- ``DIR/scaling.png``: the scaling plot;
- ``RESULTS.md`` (:func:`results_markdown`): this run's tables from its records, its
  machine line, and where each target stands, computed from the records. A full run
  writes ``benchmarks/RESULTS.md`` and copies the plot to ``docs/scaling.png``; a run with
  ``--quick`` or ``--only`` writes ``DIR/RESULTS.md``; ``--results-md`` says where instead.

Figures are as measured in this run; compare only figures from one run.

On a GPU lent for a few minutes, the runs that measure the CUDA path (half-lines per
second, interpolation against the copy bandwidth, the check, ``morph batch`` frames per
second) are::

    python benchmarks/run.py --device cuda --only bench_device.py bench_check.py bench_batch.py --out gpu
"""

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent
SCRIPTS = ["bench_sampling.py", "bench_interpolation.py", "bench_adjustment.py", "bench_fit_axis.py",
           "bench_export.py", "bench_check.py", "bench_flow.py", "bench_registration.py", "bench_render.py",
           "bench_end_to_end.py", "bench_batch.py", "bench_scaling.py", "bench_device.py"]
#: Each run: its name (its key in the results and its section), its script, the script's
#: own options, and the name of its record's file.
RUNS = [(script, script, [], script[:-3]) for script in SCRIPTS]
RUNS.insert(1, ("bench_sampling.py --axis bent", "bench_sampling.py", ["--axis", "bent"], "bench_sampling_bent"))
SAMPLING_RUNS = {"bench_sampling.py": "straight", "bench_sampling.py --axis bent": "bent"}

# The targets RESULTS.md reports on.
SAMPLING_RATIO = 1.5  # morph.sample against trimesh + embreex, on every row
INTERPOLATION_RATIO = 5.0  # Morph.vertices against numpy, on the largest row
INTERPOLATION_BOUND = 2.0  # its kernel against its bytes at the copy bandwidth
ADJUSTMENT_RATIO = 3.0  # adjustment time over its sampling's, on ADJUSTMENT_CASE
ADJUSTMENT_CASE = ("fandisk", "256x512")
RENDER_RATIO, RENDER_FPS = 2.5, 3.0  # viewer against pyrender, on RENDER_CASE
RENDER_CASE = ("3840x2160", 4)
BATCH_RENDER_RATIO, BATCH_RENDER_CASE = 5.0, ("1920x1080", 4)  # batch rendering at HD against pyrender
MATCHING_RATIO = 1.0  # matching and warping two objects' features over one sampling, on every row
END_TO_END_SHARE = 0.05  # "a small share": the in-betweens' part of the whole job
FIT_AXIS_RATIO = 10.0  # fit_axis against one sampling (and report) of its probe grid, on every mesh
EXPORT_SECONDS, EXPORT_CASE = 1.0, (49154, 120)  # a glb of 120 frames of 50k vertices, written in under 1 s
CHECK_RATIO, CHECK_CASE = 0.25, ("128x256+8", 300)  # morph.check over the rest of a morph run without rendering

#: RESULTS.md's sections: title, the runs whose records fill its tables, what is measured,
#: and its columns ``(key, header, format)``. Only record keys the scripts keep are used.
SECTIONS = [
    ("Sampling", list(SAMPLING_RUNS),
     "`morph.sample(..., through=\"rays\")` (one search; `\"auto\"` casts once more for the last crossings) against "
     "trimesh + embreex `intersects_location(..., multiple_hits=False)` on the same "
     "half-lines, ray construction included, on bumpy icospheres; ratio = embree time / `morph.sample` time.",
     [("faces", "faces", "d"), ("grid", "grid n x m + k", "s"), ("half_lines", "half-lines", "d"),
      ("warp_s", "morph.sample s", ".4f"), ("embree_s", "embree s", ".4f"), ("ratio", "ratio", ".2f")]),
    ("Interpolation", ["bench_interpolation.py"],
     "`Morph.vertices` for a batch of times against a vectorised numpy implementation of the same equations; "
     "ratio = numpy / Warp; `kernel` is the Warp launch alone, `bound` the time its bytes take at the copy "
     "bandwidth measured in the same run.",
     [("vertices", "vertices", "d"), ("times", "times", "d"), ("warp_s", "Warp s", ".4f"),
      ("numpy_s", "numpy s", ".4f"), ("warp_rate", "Warp vertices/s", ".3g"), ("ratio", "ratio", ".2f"),
      ("warp_kernel_s", "kernel s", ".4f"), ("bound_s", "bound s", ".4f"), ("bound_ratio", "kernel / bound", ".2f")]),
    ("Feature adjustment", ["bench_adjustment.py"],
     "the time adjustment adds to a plain sampling of the same grid; `covered` is the share of the reached "
     "sharp-edge length the adjusted mesh follows; `matching` is `morph.correspondence.correspond` of the mesh "
     "with a copy scaled by 1.5 (features matched, both lattice warps built), `matched` the features it placed.",
     [("mesh", "mesh", "s"), ("faces", "faces", "d"), ("grid", "grid", "s"), ("sampling_s", "sampling s", ".4f"),
      ("adjustment_s", "adjustment s", ".4f"), ("ratio", "adjustment / sampling", ".1f"), ("moved", "moved", "d"),
      ("conflicts", "conflicts", "d"), ("coverage", "covered", ".3f"), ("matching_s", "matching s", ".4f"),
      ("matching_ratio", "matching / sampling", ".2f"), ("matched", "matched", "d")]),
    ("Fitted axis", ["bench_fit_axis.py"],
     "`morph.fit_axis` (every candidate sampled and scored) against one sampling of its probe grid with its "
     "report, on shapes and the shared meshes; and the fitted axis's sampling beside the default axis's.",
     [("mesh", "mesh", "s"), ("faces", "faces", "d"), ("chosen", "winner", "s"), ("fit_s", "fit_axis s", ".3f"),
      ("probe_s", "probe + report s", ".3f"), ("ratio", "fit/probe", ".1f"), ("misses", "misses", "d"),
      ("multi_hits", "multi-hits", "d"), ("hausdorff", "Hausdorff", ".3f"), ("reached", "reached", ".3f"),
      ("default_hausdorff", "default Hausdorff", "s"), ("default_reached", "default reached", "s")]),
    ("Sampling through the flow", ["bench_flow.py"],
     "`morph.sample(..., through=\"rays\")` (the report's method) against `through=\"flow\"` (the object flowed to "
     "a star shape, the grid spread to equal area or nearly, every point carried back onto the input) at 128 x 256 + 32 "
     "around each mesh's fitted axis; `off input` is the largest distance of a sampled vertex from its barycentric "
     "point on its input triangle; `layout rounds` are those of the lattice laid out for area where the flow "
     "shrank thin parts beyond what the cartograms spread (`morph.layout`; 0: the flow's own lattice); `input's own` "
     "counts the input's own crossing triangle pairs, and `at input's crossings` the flipped faces and crossing pairs "
     "of the sampling that lie where the input crosses itself (`SamplingReport.flipped_at_input_crossings`, "
     "`self_intersections_at_input_crossings`); the spot rows subdivided show the flow's time against faces. Pictures of "
     "inputs beside both samplings: `docs/flow_*.png` (`viewer.figures.flow_pictures`); spot morphed into the "
     "cow through rays and through the flow: `docs/flow_spot_to_cow.png` (`viewer.figures.flow_morph_picture`). Rows noted `with features` are "
     "adjusted to every sharp edge both ways; `edges covered` is the share of their length the sampled mesh runs along; "
     "`spread` is the power of the density the grid was spread to equal (1: equal area; 0.8, 0.9 or 0.95 where "
     "equal area flipped faces, the first that flipped fewer, reaching as much: `morph.flow.spread_grid`).",
     [("mesh", "mesh", "s"), ("faces", "faces", "d"), ("through", "through", "s"), ("time_s", "time s", ".2f"),
      ("steps", "flow steps", "d"), ("layout", "layout rounds", "d"), ("exponent", "spread", "s"), ("misses", "misses", "d"),
      ("multi_hits", "rays' multi-hits", "d"), ("reached", "reached", ".3f"), ("hausdorff", "Hausdorff", ".4f"),
      ("flipped", "flipped", "d"), ("flipped_at", "flipped at input's crossings", "d"),
      ("crossing", "self-intersections", "d"), ("crossing_at", "self-intersections at input's crossings", "d"),
      ("input_crossing", "input's own", "d"), ("off_input", "off input", ".1e"), ("covered", "edges covered", ".3f"),
      ("note", "note", "s")]),
    ("Registration by tips", ["bench_registration.py"],
     "`morph.Morph(..., through=\"flow\", features=False)` without and with registration by tips "
     "(`register=\"auto\"`, `morph.registration`): tracks of matched tips registered (the others would fold a "
     "lattice), the time registering took beside the whole Morph's, `feet shared` the share of the grid vertices "
     "that are feet in either object (within 5% of its height of its lowest point) that are feet in both, the "
     "check of 9 in-betweens (the most reversing triangles and crossing pairs at one time, and the times with "
     "any) and each object's sampling's Hausdorff distance. Spot -> cow without and with it: "
     "`docs/registration_spot_to_cow.png` (`viewer.figures.registration_picture`).",
     [("pair", "pair", "s"), ("grid", "grid", "s"), ("register", "register", "s"),
      ("tracks", "tracks (registered / matched)", "s"), ("morph_s", "Morph s", ".2f"),
      ("registration_s", "registration s", ".2f"), ("feet", "feet shared", ".2f"),
      ("reversing", "most reversing", "d"), ("reversing_times", "times reversing", "d"),
      ("crossing", "most crossing pairs", "d"), ("crossing_times", "times crossing", "d"),
      ("source_hausdorff", "source Hausdorff", ".4f"), ("target_hausdorff", "target Hausdorff", ".4f")]),
    ("Export", ["bench_export.py"],
     "`morph.export` of a morph's in-betweens as one animated file: glTF morph targets (glb), USD time samples "
     "and a PC2 point cache, the in-betweens' own computation beside them.",
     [("vertices", "vertices", "d"), ("frames", "frames", "d"), ("compute_s", "in-betweens s", ".4f"),
      ("glb_s", "glb s", ".4f"), ("usd_s", "usd s", ".4f"), ("pc2_s", "pc2 s", ".4f"), ("glb_mb", "glb MB", ".1f"),
      ("usd_mb", "usd MB", ".1f"), ("pc2_mb", "pc2 MB", ".1f")]),
    ("Validity check", ["bench_check.py"],
     "`morph.check` of a cube-to-cone morph against the rest of `morph run --no-check` (reading, sampling, "
     "adjustment, PLY frames) on the same grid and frames, by stage; `exhaustive` is the check testing every "
     "time afresh, as it was; speed-up = exhaustive / check; peak MB = the memory the check adds at its peak, "
     "in a fresh process; the longer row is checked in chunks of times.",
     [("grid", "grid", "s"), ("triangles", "triangles", "d"), ("frames", "frames", "d"),
      ("run_s", "run --no-check s", ".2f"), ("check_s", "check s", ".2f"), ("between_s", "in-betweens s", ".3f"),
      ("sums_s", "sums s", ".3f"), ("crossings_s", "self-intersections s", ".2f"),
      ("exhaustive_s", "exhaustive s", ".2f"), ("ratio", "check / run", ".2f"), ("speedup", "speed-up", ".1f"),
      ("peak_mb", "peak MB", ".0f")]),
    ("Rendering", ["bench_render.py"],
     "`viewer.render_sequence` of a 100k-triangle morph, PNG files included, against pyrender's "
     "`OffscreenRenderer` (always 4x MSAA) on the same frames and camera; ratio = viewer fps / pyrender fps.",
     [("size", "size", "s"), ("samples", "MSAA", "d"), ("viewer_fps", "viewer fps", ".2f"),
      ("pyrender_fps", "pyrender fps", ".2f"), ("ratio", "ratio", ".2f")]),
    ("Rendering by stage", ["bench_render.py"],
     "one frame of the viewer's, each stage alone and waited for (median milliseconds): the in-between and its "
     "normals, upload, draw, MSAA resolve, read-back, PNG encoding (the up filter, zlib-ng level 1, run-length "
     "strategy) and the write, beside the pipelined frame of `render_sequence` and Pillow's default PNG writer.",
     [("size", "size", "s"), ("samples", "MSAA", "d"), ("between_ms", "in-between + normals ms", ".1f"),
      ("upload_ms", "upload ms", ".1f"), ("draw_ms", "draw ms", ".1f"), ("resolve_ms", "resolve ms", ".1f"),
      ("readback_ms", "read-back ms", ".1f"), ("encode_ms", "PNG encode ms", ".1f"), ("write_ms", "write ms", ".1f"),
      ("stages_ms", "sum ms", ".1f"), ("frame_ms", "pipelined frame ms", ".1f"), ("png_kb", "PNG kB", ".0f"),
      ("pillow_ms", "Pillow PNG ms", ".1f"), ("pillow_kb", "Pillow kB", ".0f")]),
    ("End to end", ["bench_end_to_end.py"],
     "a whole morph of two ~100k-face meshes by stage, rendered with 4x MSAA and written as PNGs; the share "
     "is the in-betweens' time over the whole job's.",
     [("faces", "faces", "s"), ("grid", "grid", "s"), ("frames", "frames", "d"), ("size", "size", "s"),
      ("bvh_s", "bvh s", ".3f"), ("sampling_s", "sampling s", ".3f"), ("adjustment_s", "adjustment s", ".3f"),
      ("in_betweens_s", "in-betweens s", ".3f"), ("render_png_s", "render + png s", ".2f"),
      ("total_s", "total s", ".2f"), ("compute_share", "in-betweens share", ".1%")]),
    ("Batch", ["bench_batch.py"],
     "`morph batch` of identical cube-to-cone jobs (PLY frames, rendered at 960x540 with contact sheet and video, "
     "checked), the batch command's and its job processes' start-up included: one local worker, the default "
     "workers, and a Dask `LocalCluster` of one single-threaded process per core through `--scheduler`; "
     "frames/s = jobs x frames / wall seconds; `same files` = every file but the manifests the same bytes as the "
     "one-worker run's.",
     [("mode", "mode", "s"), ("workers", "workers", "d"), ("jobs", "jobs", "d"), ("frames", "frames", "d"),
      ("seconds", "seconds", ".2f"), ("fps", "frames/s", ".2f"), ("speedup", "speed-up", ".2f"),
      ("same", "same files", "s")]),
    ("On one device", ["bench_device.py"],
     "the kernels on arrays already on the device, against that device's limits (its copy bandwidth, the bare "
     "Warp BVH query, the bytes a kernel must write); made for a GPU (`--device cuda`).",
     [("stage", "stage", "s"), ("size", "size", "s"), ("time_s", "time s", ".3g"), ("rate", "per second", ".3g"),
      ("unit", "of", "s"), ("limit", "limit", "s"), ("limit_s", "limit s", ".3g"), ("ratio", "time / limit", ".2f")]),
    ("Scaling", ["bench_scaling.py"],
     "cost against half-lines, faces, times x vertices and pixels, with the slope each should approach.",
     [("curve", "curve", "s"), ("slope", "measured slope", ".2f"), ("expected", "expected", "g")]),
]


def markdown_table(records, columns):
    """A Markdown table of ``records`` (dicts); ``columns`` is a list of ``(key, header, format)``.
    A missing key or a None value is shown as a dash."""
    def cell(record, key, fmt):
        value = record.get(key)
        return "-" if value is None else format(value, fmt)

    head = "| " + " | ".join(h for _, h, _ in columns) + " |"
    rule = "| " + " | ".join("---:" for _ in columns) + " |"
    rows = ["| " + " | ".join(cell(r, key, fmt) for key, _, fmt in columns) + " |" for r in records]
    return "\n".join([head, rule, *rows])


def machine_line(info):
    """One line of what a run was measured on, from a script's ``machine`` dict (keys it lacks are left out)."""
    parts = [f"{info['cpu']}, {info['cores']} cores" if "cores" in info else info.get("cpu", "unknown CPU")]
    if "warp_device" in info:
        parts.append(f"Warp device {info['warp_device']}")
    versions = [f"{name} {info[name]}" for name in ("python", "warp", "numpy", "trimesh", "embreex") if name in info]
    if versions:
        parts.append(", ".join(versions))
    return "; ".join(parts)


def _records(results, names):
    return [r for name in names if name in results for r in results[name]["records"]]


def _absent(names, results, failed):
    """Why the runs ``names`` have no records ("failed" or "not run"), or None when one has."""
    if any(name in results for name in names):
        return None
    return "failed" if any(name in failed for name in names) else "not run"


def _verdict(met):
    return "met" if met else "not met"


def sampling_standing(results, failed):
    why = _absent(SAMPLING_RUNS, results, failed)
    if why:
        return why
    rows = [(r, SAMPLING_RUNS[name]) for name in SAMPLING_RUNS if name in results for r in results[name]["records"]]
    if not rows:
        return "no rows"
    least, axis = min(rows, key=lambda row: row[0]["ratio"])
    missing = [f"{axis} axis {'failed' if name in failed else 'not run'}"
               for name, axis in SAMPLING_RUNS.items() if name not in results]
    return (f"least ratio {least['ratio']:.2f}x over {len(rows)} rows ({least['faces']} faces, {least['grid']}, "
            f"{axis} axis){''.join(f'; {m}' for m in missing)}: {_verdict(least['ratio'] >= SAMPLING_RATIO)}")


def interpolation_standing(results, failed):
    why = _absent(["bench_interpolation.py"], results, failed)
    if why:
        return why
    r = max(results["bench_interpolation.py"]["records"], key=lambda r: r["vertices"] * r["times"])
    met = r["ratio"] >= INTERPOLATION_RATIO and r["bound_ratio"] <= INTERPOLATION_BOUND
    return (f"{r['ratio']:.2f}x numpy at {r['vertices']} vertices x {r['times']} times, the kernel "
            f"{r['bound_ratio']:.2f}x its bound: {_verdict(met)}")


def adjustment_standing(results, failed):
    why = _absent(["bench_adjustment.py"], results, failed)
    if why:
        return why
    mesh, grid = ADJUSTMENT_CASE
    rows = [r for r in results["bench_adjustment.py"]["records"] if r["mesh"] == mesh and r["grid"].startswith(grid)]
    if not rows:
        return f"no {mesh} row at {grid} in this run"
    r = rows[0]
    return (f"{r['ratio']:.2f}x ({r['adjustment_s']:.4f} s against {r['sampling_s']:.4f} s): "
            f"{_verdict(r['ratio'] <= ADJUSTMENT_RATIO)}")


def matching_standing(results, failed):
    why = _absent(["bench_adjustment.py"], results, failed)
    if why:
        return why
    rows = [r for r in results["bench_adjustment.py"]["records"] if "matching_ratio" in r]
    if not rows:
        return "no matching timed in this run"
    worst = max(rows, key=lambda r: r["matching_ratio"])
    return (f"at most {worst['matching_ratio']:.2f}x ({worst['mesh']} at {worst['grid']}): "
            f"{_verdict(worst['matching_ratio'] <= MATCHING_RATIO)}")


def _render_row(results, failed, case):
    """``(row, why)``: the render benchmark's record at ``case`` (size, MSAA samples), or why none."""
    why = _absent(["bench_render.py"], results, failed)
    if why:
        return None, why
    size, samples = case
    rows = [r for r in results["bench_render.py"]["records"] if r["size"] == size and r["samples"] == samples]
    return (rows[0], "") if rows else (None, f"no row at {size} with {samples}x MSAA in this run")


def batch_render_standing(results, failed):
    r, why = _render_row(results, failed, BATCH_RENDER_CASE)
    if r is None or r.get("ratio") is None:
        return why or "pyrender not run"
    return f"{r['ratio']:.2f}x pyrender at {r['viewer_fps']:.2f} fps: {_verdict(r['ratio'] >= BATCH_RENDER_RATIO)}"


def render_standing(results, failed):
    r, why = _render_row(results, failed, RENDER_CASE)
    if r is None:
        return why
    if r.get("ratio") is None:
        return f"{r['viewer_fps']:.2f} fps, pyrender not run"
    met = r["ratio"] >= RENDER_RATIO and r["viewer_fps"] >= RENDER_FPS
    return f"{r['ratio']:.2f}x pyrender at {r['viewer_fps']:.2f} fps: {_verdict(met)}"


def end_to_end_standing(results, failed):
    why = _absent(["bench_end_to_end.py"], results, failed)
    if why:
        return why
    share = results["bench_end_to_end.py"]["records"][0]["compute_share"]
    return f"{share:.1%}: {_verdict(share < END_TO_END_SHARE)}"


def fit_axis_standing(results, failed):
    why = _absent(["bench_fit_axis.py"], results, failed)
    if why:
        return why
    worst = max(results["bench_fit_axis.py"]["records"], key=lambda r: r["ratio"])
    return f"at most {worst['ratio']:.1f}x ({worst['mesh']}): {_verdict(worst['ratio'] <= FIT_AXIS_RATIO)}"


def export_standing(results, failed):
    why = _absent(["bench_export.py"], results, failed)
    if why:
        return why
    vertices, frames = EXPORT_CASE
    rows = [r for r in results["bench_export.py"]["records"] if r["vertices"] == vertices and r["frames"] == frames]
    if not rows:
        return f"no row of {vertices} vertices x {frames} frames in this run"
    return f"{rows[0]['glb_s']:.2f} s: {_verdict(rows[0]['glb_s'] < EXPORT_SECONDS)}"


def check_standing(results, failed):
    why = _absent(["bench_check.py"], results, failed)
    if why:
        return why
    grid, frames = CHECK_CASE
    rows = [r for r in results["bench_check.py"]["records"] if r["grid"] == grid and r["frames"] == frames]
    if not rows:
        return f"no row at {grid} with {frames} frames in this run"
    r = rows[0]
    return (f"{r['ratio']:.2f}x ({r['check_s']:.2f} s against {r['run_s']:.2f} s), {r['speedup']:.1f}x the "
            f"exhaustive check: {_verdict(r['ratio'] <= CHECK_RATIO)}")


def standing(results, failed=()):
    """The paragraph on where each target stands, computed from ``results`` (by run name)."""
    return " ".join([
        f"Sampling (target: at least {SAMPLING_RATIO:g}x trimesh + embreex on every row): "
        f"{sampling_standing(results, failed)}.",
        f"Interpolation (target: at least {INTERPOLATION_RATIO:g}x numpy, the kernel within "
        f"{INTERPOLATION_BOUND:g}x of its bytes at copy bandwidth, on the largest row): "
        f"{interpolation_standing(results, failed)}.",
        f"Adjustment (target: at most {ADJUSTMENT_RATIO:g}x its sampling, {ADJUSTMENT_CASE[0]} at "
        f"{ADJUSTMENT_CASE[1]}): {adjustment_standing(results, failed)}.",
        f"Matching features (target: at most {MATCHING_RATIO:g}x one sampling, on every row): "
        f"{matching_standing(results, failed)}.",
        f"Fitted axis (target: at most {FIT_AXIS_RATIO:g}x one sampling of its probe grid, on every mesh): "
        f"{fit_axis_standing(results, failed)}.",
        f"Export (target: a glb of {EXPORT_CASE[1]} frames of {EXPORT_CASE[0]} vertices in under "
        f"{EXPORT_SECONDS:g} s): {export_standing(results, failed)}.",
        f"Validity check (target: at most {CHECK_RATIO:g}x the rest of a morph run without rendering, "
        f"{CHECK_CASE[0]}, {CHECK_CASE[1]} frames): {check_standing(results, failed)}.",
        f"Rendering (target: at least {RENDER_RATIO:g}x pyrender and {RENDER_FPS:g} fps at {RENDER_CASE[0]}, "
        f"{RENDER_CASE[1]}x MSAA): {render_standing(results, failed)}.",
        f"Batch rendering (target: at least {BATCH_RENDER_RATIO:g}x pyrender at {BATCH_RENDER_CASE[0]}, "
        f"{BATCH_RENDER_CASE[1]}x MSAA): {batch_render_standing(results, failed)}.",
        f"End to end (target: computing the in-betweens under {END_TO_END_SHARE:.0%} of the whole job): "
        f"{end_to_end_standing(results, failed)}.",
    ])


def results_markdown(results, failed=(), plot=None):
    """RESULTS.md of one run: its machine line(s), where each target stands, and its tables.

    Parameters
    ----------
    results : {run name: {"machine": dict, "records": [dict, ...]}}, as in results.json
    failed : names of the runs that failed
    plot : the scaling plot's path relative to RESULTS.md, or None
    """
    machines = []
    for name, _, _, _ in RUNS:
        if name in results and machine_line(results[name]["machine"]) not in machines:
            machines.append(machine_line(results[name]["machine"]))
    out = ["# Benchmark results", "",
           "Written by `python benchmarks/run.py` from the records of its latest run; each script also runs "
           "alone and prints its table. Times are the best of several runs after a warm-up, both sides of a "
           "ratio measured in the same run. Compare only figures from one run.", ""]
    for line in machines:
        out += [f"Machine: {line}.", ""]
    out += ["## Where each target stands", "", standing(results, failed), ""]
    for title, names, intro, columns in SECTIONS:
        script = names[0].split()[0]
        out += [f"## {title}", "", f"`{script}`: {intro}", ""]
        for name in names:
            label = f"Around the {SAMPLING_RUNS[name]} axis:" if name in SAMPLING_RUNS else None
            if name not in results:
                out += [f"{label + ' ' if label else ''}{'failed' if name in failed else 'not run'}.", ""]
                continue
            out += [label, ""] if label else []
            out += [markdown_table(results[name]["records"], columns), ""]
        if title == "Scaling" and plot and "bench_scaling.py" in results:
            out += [f"![scaling]({plot})", ""]
    return "\n".join(out)


def write_results_md(path, results, failed, plot_path=None):
    """Write :func:`results_markdown` to ``path``, the plot linked relative to it."""
    path = pathlib.Path(path)
    plot = None if plot_path is None else pathlib.Path(os.path.relpath(plot_path, path.parent)).as_posix()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(results_markdown(results, failed, plot), encoding="utf-8")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="every script at its smallest size")
    parser.add_argument("--device", default=None, help="Warp device passed to every script")
    parser.add_argument("--out", default=str(HERE / "results"), help="folder for report.md, results.json, scaling.png")
    parser.add_argument("--only", nargs="+", choices=SCRIPTS, help="run only these scripts")
    parser.add_argument("--results-md", default=None,
                        help="where to write RESULTS.md (default: benchmarks/RESULTS.md for a full run, "
                             "else DIR/RESULTS.md)")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    report, results, failed = [], {}, []
    for name, script, options, stem in RUNS:
        if args.only and script not in args.only:
            continue
        record = out / f"{stem}.json"
        cmd = [sys.executable, str(HERE / script), "--json", str(record), *options]
        cmd += ["--quick"] if args.quick else []
        cmd += ["--device", args.device] if args.device and script != "bench_render.py" else []
        cmd += ["--plot", str(out / "scaling.png")] if script == "bench_scaling.py" else []
        print(f"running {name} ...", file=sys.stderr, flush=True)
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=HERE)
        if proc.returncode != 0:
            failed.append(name)
            report.append(f"## {name}\n\nfailed (exit {proc.returncode}):\n\n```\n{proc.stderr[-2000:]}\n```\n")
            continue
        results[name] = json.loads(record.read_text(encoding="utf-8"))
        report.append(f"## {name}\n\n{proc.stdout.strip()}\n")
    (out / "report.md").write_text("\n".join(report), encoding="utf-8")
    (out / "results.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    full = not (args.quick or args.only)
    default_md = HERE / "RESULTS.md" if full else out / "RESULTS.md"
    results_md = pathlib.Path(args.results_md) if args.results_md else default_md
    plot = out / "scaling.png" if (out / "scaling.png").exists() and "bench_scaling.py" in results else None
    if plot is not None and full and not args.results_md:
        # The published page's plot must be a tracked file, not one in the ignored results folder.
        plot = pathlib.Path(shutil.copyfile(plot, ROOT / "docs" / "scaling.png"))
    write_results_md(results_md, results, failed, plot)
    print(f"wrote {out / 'report.md'}, {out / 'results.json'} and {results_md}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
