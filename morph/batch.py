"""``morph batch``: many morphs as one job, in parallel worker processes on this machine or
on an existing Dask distributed cluster.

    morph batch JOBS --out DIR [--workers N] [--scheduler tcp://HOST:PORT] [--resume | --overwrite]

``JOBS`` is a JSON file (a list of jobs, or ``{"jobs": [...]}``) or JSON Lines (one job per
line). A job is an object with the options of ``morph run`` under their long names with
underscores (``source``, ``target`` or ``meshes``, ``source_axis``, ``target_axis``,
``frames``, ``sections``, ``angles``, ``cap_rings``, ``render``, ``size``, ``format``,
``animation``, ...) and an optional ``name``. Flags take ``true``/``false``, a size ``"WxH"``
or ``[W, H]``, options given more than once (``axis``) a list. Unknown keys, bad values and
duplicate names are refused, naming the job and the key, before any job runs.

Each job is one ``morph run`` process writing its own folder ``DIR/<name>`` (the job's
``name``, else its index), so its files are the same bytes whichever way the batch ran.
Relative input paths are taken from the JOBS file's folder; a relative ``animation`` path
is inside the job's folder. ``DIR/batch.json`` records each job's exit class (``ok``,
``input``, ``internal``, ``interrupted``, ``not run``) and one line, rewritten as jobs end;
the command exits 2 if any job had bad input, else 1 if any failed internally, else 0 (130
when interrupted). ``--resume`` reruns only the jobs that are not complete (recorded ``ok``
for the same options, with a complete manifest), each resuming its own frames. Ctrl-C
stops every job; each leaves only complete files.

On this machine the jobs run in ``--workers`` processes at once (default: one per GPU where
Warp sees any, each given its own, else one per core, each held to its share of the
cores). Each is a long-lived worker (:mod:`morph.batch_worker`) running its jobs in turn,
so that Warp, trimesh and the kernels are loaded once rather than for every job (about two
seconds a job, as long as a short job's own work), replaced by a fresh one after
:data:`JOBS_PER_WORKER` jobs or when it dies. With ``--scheduler`` they run on a Dask
cluster (``pip install "axismorph[dask]"``): every Dask worker runs its jobs in such a job
process, kept for the batch, so the workers need this package, must read the inputs at the
same paths and write ``DIR`` on a shared file system. ``python -m morph.batch`` starts a
local cluster to try it.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

#: ``DIR/batch.json``: the jobs' records.
RECORD = "batch.json"
#: Exit status of a job -> its class in batch.json.
CLASSES = {0: "ok", 1: "internal", 2: "input", 130: "interrupted", 143: "interrupted"}
#: ``morph run`` options that the batch sets for every job, not the job.
RESERVED = {"out", "overwrite", "resume", "verbose", "quiet", "help"}
#: How long to try to reach a Dask scheduler.
CONNECT_TIMEOUT = "10s"
#: Seconds between looks at the jobs' folders for the progress bar.
POLL_S = 0.5
#: A job's folder name: no separators, nothing hidden, not the record.
NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.+-]*$")


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C during a batch; the message says how far it got."""


def add_parser(sub, common_options):
    """The ``batch`` sub-command's parser under ``sub`` (the ``morph`` sub-parsers)."""
    batch = sub.add_parser("batch", help="run many morphs (a JSON or JSON Lines file of morph run jobs), here or "
                                         "on a Dask cluster")
    batch.add_argument("jobs", help="JSON list of jobs (or JSON Lines), each with the options of morph run")
    batch.add_argument("--out", required=True, help="output folder: one folder per job and batch.json")
    batch.add_argument("--workers", type=int, default=None,
                       help="jobs at once on this machine (default: one per GPU, else one per core)")
    batch.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="run on this Dask scheduler, e.g. tcp://host:8786 (inputs and --out on shared paths)")
    batch.add_argument("--overwrite", action="store_true", help="replace what an earlier batch wrote in --out")
    batch.add_argument("--resume", action="store_true", help="run only the jobs an earlier batch did not complete")
    common_options(batch, argparse.SUPPRESS)
    return batch


# ---------------------------------------------------------------------------- the jobs


def run_options():
    """``{key: argparse action}`` of ``morph run``'s options a job may give, by ``dest``."""
    from .cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    options = {}
    for action in sub.choices["run"]._actions:
        # --no-features and the like: another way to give a key that a job gives by value.
        alias = type(action) is argparse._StoreConstAction
        if action.dest in RESERVED or action.dest in options or alias:
            continue
        options[action.dest] = action
    return options, sub.choices["run"]


def read_jobs(path):
    """The jobs of file ``path``: ``[dict, ...]``; InputError for a file that is not a JSON
    list of objects (or ``{"jobs": [...]}``) nor JSON Lines of objects."""
    from .errors import InputError

    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise InputError(f"cannot read jobs file {path}: {exc.strerror or exc}") from None
    try:
        data = json.loads(text)
    except ValueError:
        data = []
        for number, line in enumerate(text.splitlines(), 1):
            if line.strip():
                try:
                    data.append(json.loads(line))
                except ValueError as exc:
                    raise InputError(f"{path} is neither JSON nor JSON Lines: line {number}: {exc}") from None
    if isinstance(data, dict) and isinstance(data.get("jobs"), list):
        data = data["jobs"]
    if isinstance(data, dict):
        data = [data]
    if not isinstance(data, list) or not data:
        raise InputError(f"{path} holds no jobs: expected a JSON list of objects, one per morph")
    for index, job in enumerate(data):
        if not isinstance(job, dict):
            raise InputError(f"job {index} in {path} is not an object of morph run options")
    return data


def _label(index, job):
    return f"job {index}" + (f" ({job['name']})" if isinstance(job.get("name"), str) else "")


def _value_text(key, value, label):
    from .errors import InputError

    if key == "size" and isinstance(value, (list, tuple)) and len(value) == 2:
        return f"{value[0]}x{value[1]}"
    if isinstance(value, bool) or value is None or isinstance(value, (dict, list, tuple)):
        raise InputError(f"{label}: {key} must be a number or a text, got {json.dumps(value)}")
    return str(value)


def _resolve(path, base):
    return path if os.path.isabs(path) else os.path.normpath(os.path.join(base, path))


def job_argv(index, job, options, base, folder):
    """The ``morph run`` arguments of ``job`` writing ``folder``: its keys as options,
    relative inputs taken from ``base``, a relative animation inside ``folder``; InputError
    naming the job and key for a key ``morph run`` does not take or a value of the wrong kind."""
    from .errors import InputError

    label = _label(index, job)
    job = dict(job)
    job.pop("name", None)
    given = [k for k in ("source", "target") if k in job]
    positional = next((d for d, a in options.items() if not a.option_strings), None)
    if given and positional in job:
        raise InputError(f"{label}: give either source and target or {positional}, not both")
    if positional not in job:
        missing = [k for k in ("source", "target") if k not in job]
        if missing:
            raise InputError(f"{label}: no '{missing[0]}': give source and target (mesh paths), or {positional} "
                             "(a list of two or more)")
        for key in given:
            if not isinstance(job[key], str):
                raise InputError(f"{label}: '{key}' must be a mesh path (a text), got {json.dumps(job[key])}")
    meshes = [job.pop(k) for k in given]
    if meshes:
        job[positional] = meshes
    unknown = sorted(k for k in job if k not in options)
    if unknown:
        known = ", ".join(sorted(["name", "source", "target", *options]))
        raise InputError(f"{label}: unknown key '{unknown[0]}' (morph run takes: {known})")
    argv = []
    for key, value in job.items():
        action = options[key]
        if not action.option_strings:
            values = value if isinstance(value, list) else [value]
            argv += [_resolve(_value_text(key, v, label), base) for v in values]
            continue
        flag = action.option_strings[-1]
        if isinstance(action, argparse._StoreTrueAction):
            if not isinstance(value, bool):
                raise InputError(f"{label}: {key} must be true or false, got {json.dumps(value)}")
            argv += [flag] if value else []
            continue
        values = value if isinstance(value, list) and key != "size" else [value]
        if len(values) > 1 and not isinstance(action, argparse._AppendAction) and action.nargs not in ("+", "*"):
            raise InputError(f"{label}: {key} takes one value, got {json.dumps(value)}")
        texts = [_value_text(key, v, label) for v in values]
        if key.endswith("axis"):
            texts = [_resolve(t, base) for t in texts]
        elif key == "animation":
            texts = [t if os.path.isabs(t) else os.path.join(folder, t) for t in texts]
        if isinstance(action, argparse._AppendAction):
            for text in texts:
                argv += [flag, text]
        else:
            argv += [flag, *texts]
    return [*argv, "--out", folder]


def _names(jobs):
    """Each job's folder name: its ``name``, else its index (zero-padded to the same width)."""
    from .errors import InputError

    width = len(str(len(jobs) - 1))
    names = []
    for index, job in enumerate(jobs):
        name = job.get("name", f"{index:0{width}d}")
        if not isinstance(name, str) or not NAME.match(name) or name == RECORD:
            raise InputError(f"{_label(index, job)}: name must be a folder name of letters, digits and _ . + -, "
                             f"got {json.dumps(name)}")
        if name in names:
            raise InputError(f"{_label(index, job)}: name '{name}' is also job {names.index(name)}'s")
        names.append(name)
    return names


def plan(jobs_path, out):
    """``[(name, argv), ...]``: every job checked as ``morph run`` would check its options,
    before any runs; InputError naming the job and the key or value that is wrong."""
    from .errors import InputError

    jobs = read_jobs(jobs_path)
    options, parser = run_options()
    base = os.path.dirname(os.path.abspath(jobs_path))
    names = _names(jobs)
    planned = []
    for index, (name, job) in enumerate(zip(names, jobs)):
        argv = job_argv(index, job, options, base, os.path.join(os.path.abspath(out), name))
        with contextlib.redirect_stderr(_Lines()) as said:
            try:
                parser.parse_args(argv)
            except SystemExit:
                message = said.last().removeprefix("morph: error: ").removesuffix(" (see 'morph --help')")
                raise InputError(f"{_label(index, job)}: {message}") from None
        planned.append((name, argv))
    return planned


class _Lines:
    """A stderr stand-in keeping what was written, for its last line."""

    def __init__(self):
        self.parts = []

    def write(self, text):
        self.parts.append(text)
        return len(text)

    def flush(self):
        pass

    def last(self):
        lines = [line for line in "".join(self.parts).splitlines() if line.strip()]
        return lines[-1].strip() if lines else "invalid options"


# ---------------------------------------------------------------------------- one job


class _Worker:
    """A :mod:`morph.batch_worker` process on this machine, running the jobs it is given one
    at a time (Warp, trimesh and the kernels loaded once, not per job)."""

    def __init__(self, env, cores):
        # A session of its own: Ctrl-C in a terminal reaches the batch, which passes it on once.
        self.proc = subprocess.Popen([sys.executable, "-m", "morph.batch_worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env,
                                     start_new_session=True)
        if cores is not None and hasattr(os, "sched_setaffinity"):
            with contextlib.suppress(OSError):  # before it imports anything, let alone starts threads
                os.sched_setaffinity(self.proc.pid, cores)
        self.jobs = 0

    def run(self, argv):
        """``(exit status, one line)`` of the job ``morph run ARGV``; a worker that ends
        without a reply (killed, crashed) is an internal error, and is not used again."""
        self.jobs += 1
        try:
            self.proc.stdin.write(json.dumps(argv) + "\n")
            self.proc.stdin.flush()
            reply = self.proc.stdout.readline()
        except OSError:
            reply = ""
        if not reply:
            status = self.proc.wait()
            how = f"by signal {-status}" if status < 0 else f"with status {status}"
            return (status if status > 0 else 1), f"its worker process ended {how} before the job did"
        data = json.loads(reply)
        return data["status"], data["line"]

    @property
    def alive(self):
        return self.proc.poll() is None

    def interrupt(self):
        if self.alive:
            self.proc.send_signal(signal.SIGINT)

    def close(self, timeout=10.0):
        """End the worker (its stdin closed; killed if it does not end in ``timeout`` s)."""
        with contextlib.suppress(OSError):
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        with contextlib.suppress(OSError):
            self.proc.stdout.close()


# ---------------------------------------------------------------------------- the record


def _digest(argv):
    return hashlib.sha256(json.dumps(argv).encode()).hexdigest()[:16]


def read_record(out):
    """``{name: entry}`` of ``out/batch.json`` ({} where absent or unreadable)."""
    try:
        with open(os.path.join(out, RECORD), encoding="utf-8") as fh:
            data = json.load(fh)
        return {e["job"]: e for e in data.get("jobs", []) if isinstance(e, dict) and "job" in e}
    except (OSError, ValueError, AttributeError, TypeError):
        return {}


def _complete(out, name, argv, earlier):
    """Whether job ``name`` of ``argv`` is done: recorded ok for the same options, its
    manifest (where it writes frames) complete."""
    from .output import MANIFEST

    entry = earlier.get(name)
    if not entry or entry.get("status") != "ok" or entry.get("options") != _digest(argv):
        return False
    manifest = os.path.join(out, name, MANIFEST)
    if "--format" in argv and argv[argv.index("--format") + 1] == "none":
        return True
    try:
        with open(manifest, encoding="utf-8") as fh:
            return json.load(fh).get("complete") is True
    except (OSError, ValueError, AttributeError):
        return False


class Record:
    """``DIR/batch.json``, rewritten atomically as each job ends."""

    def __init__(self, out, planned, earlier):
        self.path = os.path.join(out, RECORD)
        self.entries = {}
        for name, argv in planned:  # what an earlier batch did with the same options stands
            entry = earlier.get(name)
            same = entry is not None and entry.get("options") == _digest(argv)
            self.entries[name] = entry if same else {"job": name, "status": "not run", "exit": None, "message": "",
                                                     "options": _digest(argv)}
        self.lock = threading.Lock()

    def set(self, name, status, message, argv):
        """Record job ``name``'s exit ``status`` (None: it never started) and its line."""
        kind = "not run" if status is None else CLASSES.get(status, "internal")
        with self.lock:
            self.entries[name] = {"job": name, "status": kind, "exit": status,
                                  "message": message, "options": _digest(argv)}
            self.save()

    def save(self):
        from .output import _write_json

        _write_json(self.path, {"jobs": list(self.entries.values()), "exit": self.status()})

    def status(self):
        """2 if any job had bad input, else 1 if any failed, else 130 if any was stopped, else 0."""
        kinds = {e["status"] for e in self.entries.values()}
        for kind, status in (("input", 2), ("internal", 1), ("interrupted", 130), ("not run", 130)):
            if kind in kinds:
                return status
        return 0

    def count(self, kind):
        return sum(e["status"] == kind for e in self.entries.values())


# ---------------------------------------------------------------------------- running


def _frames_expected(argv):
    """Frames a job's argv asks for (11, morph run's default, where it does not say)."""
    if "--format" in argv and argv[argv.index("--format") + 1] == "none":
        return 0
    if "--frames" in argv:
        return max(int(argv[argv.index("--frames") + 1]), 0)
    return 11


def _frames_written(folder):
    try:
        return sum(1 for n in os.listdir(folder) if n.startswith("frame_") and not n.endswith(".part"))
    except OSError:
        return 0


def cpu_slots(workers):
    """Cores for each of ``workers`` local job processes: an equal share each."""
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))
    if workers >= len(cores):
        return [{cores[k % len(cores)]} for k in range(workers)]
    return [set(cores[k * len(cores) // workers:(k + 1) * len(cores) // workers]) for k in range(workers)]


def gpu_count():
    """CUDA devices Warp sees (0 without any)."""
    from .device import resolve

    import warp as wp

    resolve()
    return wp.get_cuda_device_count() if wp.is_cuda_available() else 0


#: Jobs one local worker process runs before a fresh one takes its place: each job loads
#: its meshes anew, and a long batch should not rely on every library giving back all it
#: holds after each.
JOBS_PER_WORKER = 32


class LocalRunner:
    """Jobs in ``workers`` processes at once on this machine, each on its share of the
    cores or its own GPU (``CUDA_VISIBLE_DEVICES``): long-lived :mod:`morph.batch_worker`
    processes, each running up to :data:`JOBS_PER_WORKER` jobs in turn."""

    def __init__(self, workers):
        self.gpus = gpu_count()
        self.workers = workers or self.gpus or len(cpu_slots(os.cpu_count() or 1))
        self.slots = list(range(self.workers))
        self.cores = cpu_slots(self.workers)
        self.idle = {}  # slot -> its worker process, between jobs
        self.lock = threading.Lock()
        self.running = set()
        self.stopping = False
        self.pool = concurrent.futures.ThreadPoolExecutor(self.workers, thread_name_prefix="morph-batch")

    def submit(self, argv):
        return self.pool.submit(self._run, argv)

    def _worker(self, slot):
        env = dict(os.environ)
        if self.gpus:
            env["CUDA_VISIBLE_DEVICES"] = str(slot % self.gpus)
        return _Worker(env, None if self.gpus else self.cores[slot])

    def _run(self, argv):
        with self.lock:
            if self.stopping:
                return None, "not started: the batch was interrupted"
            slot = self.slots.pop()
            worker = self.idle.pop(slot, None)
        if worker is None or not worker.alive:
            worker = self._worker(slot)
        with self.lock:
            stopped = self.stopping
            if stopped:
                self.slots.append(slot)
            else:
                self.running.add(worker)
        if stopped:  # closed outside the lock: a fresh worker ends only once it has started
            worker.close()
            return None, "not started: the batch was interrupted"
        try:
            return worker.run(argv)
        finally:
            with self.lock:
                self.running.discard(worker)
                keep = worker.alive and worker.jobs < JOBS_PER_WORKER and not self.stopping
                if keep:
                    self.idle[slot] = worker
                self.slots.append(slot)
            if not keep:
                worker.close()

    def stop(self):
        """Ctrl-C to every running job (each stops, leaving only complete files); none starts."""
        with self.lock:
            self.stopping = True
            for worker in self.running:
                worker.interrupt()

    def close(self):
        self.pool.shutdown(wait=True)
        with self.lock:
            idle, self.idle = list(self.idle.values()), {}
        for worker in idle:
            worker.close()


#: On a Dask worker, its threads' own job processes (:func:`run_kept`), by thread, and how
#: many times they were closed (a job that began before the last close ends its process).
_kept = {}
_kept_closes = [0]
_kept_lock = threading.Lock()


def run_kept(argv):
    """What a Dask worker runs for a job: ``(exit status, one line)`` of ``morph run ARGV``
    in a :mod:`morph.batch_worker` process this worker thread keeps from job to job (made on
    its first job, replaced as :class:`LocalRunner` replaces its own)."""
    key = threading.get_ident()
    with _kept_lock:
        worker = _kept.pop(key, None)
        closes = _kept_closes[0]
    if worker is None or not worker.alive:
        worker = _Worker(dict(os.environ), None)
    try:
        return worker.run(argv)
    finally:
        with _kept_lock:
            # A job still running when its batch closed (interrupted) does not keep its process.
            keep = worker.alive and worker.jobs < JOBS_PER_WORKER and _kept_closes[0] == closes
            if keep:
                _kept[key] = worker
        if not keep:
            worker.close()


def close_kept():
    """End the job processes this Dask worker keeps (at the end of a batch)."""
    with _kept_lock:
        kept = list(_kept.values())
        _kept.clear()
        _kept_closes[0] += 1
    for worker in kept:
        worker.close()


class DaskRunner:
    """Jobs on an existing Dask distributed cluster: each run by a worker in a job process
    it keeps for the rest of the batch (:func:`run_kept`)."""

    def __init__(self, address):
        from .errors import InputError

        try:
            from distributed import Client
        except ImportError:
            raise InputError('--scheduler needs Dask: pip install "axismorph[dask]"') from None
        try:
            self.client = Client(address, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        self.futures = []

    def submit(self, argv):
        future = self.client.submit(run_kept, argv, pure=False)
        self.futures.append(future)
        return future

    def stop(self):
        """Cancel the jobs not started; those running finish (each writes only complete files)."""
        self.client.cancel(self.futures)

    def close(self):
        with contextlib.suppress(Exception):  # a worker gone: its job processes end with it
            self.client.run(close_kept)
        self.client.close()


def _result(future):
    """A job future's ``(status, line)``; a worker that failed is an internal error."""
    try:
        return future.result()
    except (KeyboardInterrupt, concurrent.futures.CancelledError):
        return 130, "interrupted"
    except Exception as exc:  # the worker, not the job: say which
        if type(exc).__name__ == "CancelledError":
            return 130, "cancelled"
        return 1, f"the worker failed: {type(exc).__name__}: {' '.join(str(exc).split())}"


def run_batch(planned, out, runner, record, progress):
    """Submit every job ``(name, argv, flags)`` of ``planned`` to ``runner`` (``morph run``
    with ``argv`` and ``flags``: --resume or --overwrite), record each as it ends, show one bar
    over jobs and frames; returns the batch's exit status. Ctrl-C stops them all
    (:class:`BatchInterrupted`, after the record is written)."""
    from tqdm import tqdm

    total = sum(_frames_expected(argv) for _, argv, _ in planned)
    pending = {runner.submit([*argv, *flags]): (name, argv) for name, argv, flags in planned}
    done_frames = {}
    with tqdm(total=total, desc="batch", unit="frame", disable=None if progress else True, leave=False) as bar:
        try:
            while pending:
                for future in [f for f in pending if f.done()]:
                    name, argv = pending.pop(future)
                    status, line = _result(future)
                    record.set(name, status, line, argv)
                    done_frames[name] = _frames_written(os.path.join(out, name))
                running = sum(_frames_written(os.path.join(out, n)) for n, _ in pending.values())
                bar.n = min(sum(done_frames.values()) + running, max(total, bar.n))
                bar.set_postfix_str(f"{len(planned) - len(pending)}/{len(planned)} jobs", refresh=False)
                bar.refresh()
                if pending:
                    time.sleep(POLL_S)
        except KeyboardInterrupt:
            runner.stop()
            for future, (name, argv) in pending.items():
                status, line = _result(future)
                record.set(name, status, line, argv)
            record.save()
            ok = record.count("ok")
            raise BatchInterrupted(f"interrupted: {ok} of {len(planned)} jobs complete in {out}; run the same "
                                   "command with --resume to finish") from None
    return record.status()


def _check_out(out, resume, overwrite):
    from .errors import InputError
    from .output import check_folder

    if resume and overwrite:
        raise InputError("--overwrite and --resume exclude each other: pick one")
    check_folder(out)
    held = os.listdir(out) if os.path.isdir(out) else []
    if held and not (resume or overwrite):
        raise InputError(f"output folder {out} already holds {len(held)} files; pass --resume to finish an earlier "
                         "batch or --overwrite to replace its jobs")


def cmd_batch(args):
    """``morph batch``: the jobs checked, then run; the exit status of the whole batch."""
    from .errors import InputError

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    if args.workers is not None and args.scheduler:
        raise InputError("--workers is for this machine; a Dask cluster has its own workers: pass one of them")
    planned = plan(args.jobs, args.out)
    _check_out(args.out, args.resume, args.overwrite)
    earlier = read_record(args.out) if args.resume else {}
    todo = []
    for name, argv in planned:
        folder = os.path.join(os.path.abspath(args.out), name)
        if args.resume and _complete(args.out, name, argv, earlier):
            continue
        flags = []
        if args.overwrite:
            flags = ["--overwrite"]
        elif args.resume and os.path.exists(os.path.join(folder, "manifest.json")):
            flags = ["--resume"]  # the job keeps the frames it wrote
        todo.append((name, argv, flags))
    os.makedirs(args.out, exist_ok=True)
    record = Record(args.out, planned, earlier)
    record.save()
    runner = DaskRunner(args.scheduler) if args.scheduler else LocalRunner(args.workers)
    if todo and not args.scheduler:
        from .device import say_compiling

        say_compiling()  # the workers compile them before their first frames
    try:
        status = run_batch(todo, args.out, runner, record, not args.quiet) if todo else record.status()
    finally:
        runner.close()
    if not args.quiet:
        counts = ", ".join(f"{record.count(k)} {k}" for k in ("ok", "input", "internal", "interrupted")
                           if record.count(k))
        print(f"ran {len(todo)} of {len(planned)} jobs ({counts}); see {os.path.join(args.out, RECORD)}")
    for entry in record.entries.values():
        if entry["status"] not in ("ok", "not run"):
            print(f"morph: job {entry['job']}: {entry['status']}: {entry['message']}", file=sys.stderr)
    return status


# ---------------------------------------------------------------------------- a local cluster


def main(argv=None):
    """``python -m morph.batch``: start a local Dask cluster to try ``morph batch
    --scheduler`` with, print its address and the command, and keep it up until Ctrl-C."""
    parser = argparse.ArgumentParser(prog="python -m morph.batch",
                                     description="Start a local Dask cluster to try 'morph batch --scheduler' with.")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--port", type=int, default=8786, help="scheduler port (default 8786)")
    args = parser.parse_args(argv)
    try:
        from distributed import LocalCluster
    except ImportError:
        print('morph: error: a cluster needs Dask: pip install "axismorph[dask]"', file=sys.stderr)
        return 2
    # Started in the background by a shell, SIGINT comes ignored; Ctrl-C and SIGTERM stop it.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, scheduler_port=args.port,
                      dashboard_address=None) as cluster:
        print(f"Dask scheduler at {cluster.scheduler_address} with {args.workers} workers; in another shell:\n"
              f"    morph batch jobs.json --out batch-out --scheduler {cluster.scheduler_address}\n"
              "(a cluster of several machines: 'dask scheduler' on one, 'dask worker tcp://HOST:8786' on each, "
              "with this package installed and the inputs and output folder on shared paths). Ctrl-C stops it.")
        with contextlib.suppress(KeyboardInterrupt):
            while True:
                time.sleep(1.0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
