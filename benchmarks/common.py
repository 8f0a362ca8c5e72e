"""Shared helpers of the benchmark scripts: machine line, timing, tables, test meshes.

The scripts import this module as ``common``: run them as ``python benchmarks/bench_X.py``,
which puts this folder first on the module search path.
"""

import argparse
import json
import os
import platform
import statistics
import time
from importlib import metadata

import numpy as np
import trimesh
import warp as wp

import morph
from morph.device import resolve


def cpu_model():
    """The CPU's model name from /proc/cpuinfo, else what ``platform`` reports."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(package):
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "absent"


def machine(device=None):
    """What the numbers were measured on, as a dict of strings and ints."""
    dev = resolve(device)
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {
        "cpu": cpu_model(),
        "cores": usable,
        "warp_device": f"{dev.alias} ({dev.name})",
        "python": platform.python_version(),
        "warp": wp.config.version,
        "numpy": np.__version__,
        "trimesh": trimesh.__version__,
        "embreex": _version("embreex"),
    }


def machine_line(info):
    return (
        f"machine: {info['cpu']}, {info['cores']} cores; Warp device {info['warp_device']}; "
        f"python {info['python']}, warp {info['warp']}, numpy {info['numpy']}, "
        f"trimesh {info['trimesh']}, embreex {info['embreex']}"
    )


#: Timed runs at most, however short the call (:func:`measure`'s ``min_time``).
MAX_RUNS = 100


def _more_runs(runs, repeat, min_time):
    """Whether to time another run: fewer than ``repeat`` so far, or fewer than
    :data:`MAX_RUNS` that add up to less than ``min_time`` seconds."""
    return len(runs) < max(1, repeat) or (len(runs) < MAX_RUNS and sum(runs) < min_time)


def measure(fn, repeat=3, warmup=1, device=None, min_time=0.0):
    """Time ``fn()`` with ``time.perf_counter``.

    ``warmup`` calls run first and are not timed, so Warp's kernel compilation and
    trimesh's cached properties are out of the numbers. When ``device`` is given, the
    device is synchronised before the clock starts and before it stops, so queued
    launches are counted where they run. It runs ``repeat`` times, and more while the runs
    add up to less than ``min_time`` seconds (at most :data:`MAX_RUNS`): on a shared
    machine the best of a few millisecond-long runs often all fall in one slow spell.

    Returns
    -------
    dict with ``best`` and ``median`` seconds, ``runs`` (every timed run), and ``result``,
    the return value of the last call.
    """
    result = None
    for _ in range(warmup):
        result = None
        result = fn()
    runs = []
    while _more_runs(runs, repeat, min_time):
        result = None  # free the last result first, so runs do not hold two outputs at once
        if device is not None:
            wp.synchronize_device(device)
        start = time.perf_counter()
        result = fn()
        if device is not None:
            wp.synchronize_device(device)
        runs.append(time.perf_counter() - start)
    return {"best": min(runs), "median": statistics.median(runs), "runs": runs, "result": result}


def measure_interleaved(fns, repeat=3, warmup=1, device=None, min_time=0.0):
    """:func:`measure` for several functions whose times are compared, called in turn
    (a, b, a, b, ...) so that a slow spell of a shared machine falls on all of them;
    ``min_time`` counts the first function's runs.

    Returns one :func:`measure` dict per function, in order.
    """
    results = [None] * len(fns)
    for _ in range(warmup):
        for k, fn in enumerate(fns):
            results[k] = None
            results[k] = fn()
    runs = [[] for _ in fns]
    while _more_runs(runs[0], repeat, min_time):
        for k, fn in enumerate(fns):
            results[k] = None
            if device is not None:
                wp.synchronize_device(device)
            start = time.perf_counter()
            results[k] = fn()
            if device is not None:
                wp.synchronize_device(device)
            runs[k].append(time.perf_counter() - start)
    return [{"best": min(r), "median": statistics.median(r), "runs": r, "result": res} for r, res in zip(runs, results)]


def markdown_table(records, columns):
    """A Markdown table of ``records`` (dicts); ``columns`` is a list of ``(key, header, format)``.
    A missing key or a None value is shown as a dash (a case that was refused)."""
    def cell(record, key, fmt):
        value = record.get(key)
        return "-" if value is None else format(value, fmt)

    head = "| " + " | ".join(h for _, h, _ in columns) + " |"
    rule = "| " + " | ".join("---:" for _ in columns) + " |"
    rows = ["| " + " | ".join(cell(r, key, fmt) for key, _, fmt in columns) + " |" for r in records]
    return "\n".join([head, rule, *rows])


def write_json(path, machine_info, records):
    """Write ``{"machine": ..., "records": [...]}`` to ``path``."""
    with open(path, "w", encoding="utf-8") as fh:
        json.dump({"machine": machine_info, "records": records}, fh, indent=1)


def deformed_icosphere(subdivisions):
    """A deformed icosphere of ``20 * 4**subdivisions`` faces, about 2 units across.

    The unit icosphere is scaled radially by ``1 + 0.2 sin(3x) cos(2y)``, so it is not a
    sphere (no half-line is a symmetry line) yet stays star-shaped around :func:`straight_axis`.
    """
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = mesh.vertices
    scale = 1.0 + 0.2 * np.sin(3.0 * v[:, 0]) * np.cos(2.0 * v[:, 1])
    return trimesh.Trimesh(v * scale[:, None], mesh.faces, process=False)


def straight_axis(half_length=0.4):
    """A straight axis along z, from ``z = -half_length`` to ``+half_length``."""
    return morph.Axis([[0.0, 0.0, -half_length], [0.0, 0.0, half_length]])


def bent_axis(half_length=0.4):
    """A polyline from ``z = -half_length`` to ``+half_length`` bent off z in two directions,
    inside every :func:`deformed_icosphere`: its sections' frames turn."""
    return morph.Axis([[0.0, 0.0, -half_length], [0.05, 0.03, 0.0], [0.0, 0.06, half_length]])


def grid_label(grid):
    return f"{grid.sections}x{grid.angles}+{grid.cap_rings}"


def base_parser(doc, quick_help, repeat=5):
    """The options every benchmark takes: --quick, --json, --repeat, --device."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--json", metavar="PATH", help="write the machine and the raw records to PATH")
    parser.add_argument("--repeat", type=int, default=repeat, help="timed runs per measurement, after one warm-up")
    parser.add_argument("--device", default=None, help="Warp device (default: CUDA when available, else CPU)")
    return parser


def begin(device_name):
    """The Warp device and the machine description, whose line is printed first."""
    from morph.device import resolve

    device = resolve(device_name)
    info = machine(device)
    print(machine_line(info))
    return device, info


def finish(info, records, columns, json_path):
    """Print the Markdown table of ``records``, write the JSON record if asked; return the records."""
    print()
    print(markdown_table(records, columns))
    if json_path:
        write_json(json_path, info, records)
    return records
