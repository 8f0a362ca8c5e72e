"""Frames per second of ``morph batch``, on this machine's cores and through a Dask cluster.

    python benchmarks/bench_batch.py [--quick] [--json PATH] [--repeat K] [--device D]

JOBS jobs (6; 2 with ``--quick``), each the paper's cube into its cone (``morph.shapes.box``
and ``cone`` written as PLY files with their axis files) on ``morph run``'s default grid:
FRAMES in-betweens (36; 4 with ``--quick``) written as PLY, rendered at 960x540 (PNG frames,
contact sheet, video) and checked. Each way of running them writes a fresh folder:

- ``local``: ``morph batch JOBS --out DIR --workers W``, with one worker and with the default
  (one per core, or one per GPU);
- ``dask``: the same jobs through ``--scheduler`` on a ``dask.distributed.LocalCluster`` of
  one single-threaded worker process per core, started beforehand (where dask is installed;
  ``pip install "axismorph[dask]"``; not with ``--quick``).

``frames/s`` is jobs x frames over the batch's wall time (best of K, after a warm-up batch
that leaves the kernels in Warp's cache; none with ``--quick``), the batch command's and its
worker processes' start-up (interpreter, imports, kernels loaded) included;
``speed-up`` is against one local worker; ``same files`` says whether every file the jobs
wrote is the same bytes as the one-worker run's, ``manifest.json`` aside (it records times).
"""

import contextlib
import hashlib
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import common
import morph
from morph.batch import gpu_count

JOBS, FRAMES = 6, 36
QUICK_JOBS, QUICK_FRAMES = 2, 4

COLUMNS = [("mode", "mode", "s"), ("workers", "workers", "d"), ("jobs", "jobs", "d"), ("frames", "frames", "d"),
           ("seconds", "seconds", ".2f"), ("fps", "frames/s", ".2f"), ("speedup", "speed-up", ".2f"),
           ("same", "same files", "s")]


def write_jobs(folder, jobs, frames, device):
    """The cube and cone inputs and a JOBS file of ``jobs`` identical morphs; its path."""
    cube, cone = morph.shapes.box(), morph.shapes.cone()
    for name, shape in (("cube", cube), ("cone", cone)):
        shape.mesh.export(os.path.join(folder, f"{name}.ply"))
        shape.axis.save(os.path.join(folder, f"{name}_axis.json"))
    job = {"source": "cube.ply", "target": "cone.ply", "source_axis": "cube_axis.json",
           "target_axis": "cone_axis.json", "frames": frames, "render": True}
    if device is not None and device.is_cuda:
        job["device"] = device.alias
    path = os.path.join(folder, "jobs.json")
    with open(path, "w", encoding="utf-8") as fh:
        json.dump([dict(job, name=f"job{i}") for i in range(jobs)], fh)
    return path


def batch(jobs_path, out, extra):
    """Run ``morph batch`` into a fresh ``out``; its wall seconds."""
    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "morph", "--quiet", "batch", jobs_path, "--out", out, *extra], check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def digests(out):
    """``{relative path: sha1}`` of the files the jobs wrote, their manifests and the record aside."""
    root = pathlib.Path(out)
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name not in ("manifest.json", "batch.json")}


@contextlib.contextmanager
def local_cluster(workers):
    """The address of a local Dask cluster of ``workers`` single-threaded processes, or None
    where dask.distributed is not installed."""
    try:
        from dask.distributed import LocalCluster
    except ImportError:
        yield None
        return
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def run(jobs, frames, repeat, device, quick=False):
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    default = gpu_count() or cores  # morph batch's own default
    records = []
    with tempfile.TemporaryDirectory(dir=os.getcwd()) as folder:
        jobs_path = write_jobs(folder, jobs, frames, device)
        if not quick:
            batch(jobs_path, os.path.join(folder, "warm"), ["--workers", "1"])  # kernels compiled and cached
        ways = [("local", 1, ["--workers", "1"]), ("local", default, [])]
        reference = None
        with contextlib.ExitStack() as stack:
            address = None if quick else stack.enter_context(local_cluster(cores))
            if address is not None:
                ways.append(("dask", cores, ["--scheduler", address]))
            elif not quick:
                print("  dask.distributed is not installed: the dask row is left out", file=sys.stderr)
            for mode, workers, extra in ways:
                out = os.path.join(folder, f"{mode}{workers}")
                seconds = min(batch(jobs_path, out, extra) for _ in range(max(1, repeat)))
                files = digests(out)
                reference = files if reference is None else reference
                records.append({"mode": mode, "workers": workers, "jobs": jobs, "frames": jobs * frames,
                                "seconds": seconds, "fps": jobs * frames / seconds, "files": len(files),
                                "same": "yes" if files == reference else "no"})
    for record in records:
        record["speedup"] = records[0]["seconds"] / record["seconds"]
    return records


def parse_args(argv):
    parser = common.base_parser(__doc__, f"{QUICK_JOBS} jobs of {QUICK_FRAMES} frames", repeat=1)
    return parser.parse_args(argv)


def main(argv=None):
    """Run the benchmark, print the machine line and a Markdown table; return the records."""
    args = parse_args(argv)
    device, info = common.begin(args.device)
    jobs, frames = (QUICK_JOBS, QUICK_FRAMES) if args.quick else (JOBS, FRAMES)
    records = run(jobs, frames, args.repeat, device, quick=args.quick)
    for r in records:
        print(f"  {r['mode']} x{r['workers']}: {r['fps']:.2f} frames/s ({r['speedup']:.2f}x one worker), "
              f"files the same: {r['same']}", file=sys.stderr)
    return common.finish(info, records, COLUMNS, args.json)


if __name__ == "__main__":
    main()
