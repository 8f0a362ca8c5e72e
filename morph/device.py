"""Warp start-up, device choice and launching over every CPU core, in one place."""

import ctypes
import functools
import json
import math
import mmap
import os
import shutil
import sys
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor

import warp as wp

from .errors import InputError

# Warp's start-up banner and per-module compile lines are noise to users of a library.
wp.config.log_level = wp.LOG_ERROR

#: Below this many items a CPU launch is not split: thread start-up would cost more.
MIN_ITEMS_PER_THREAD = 8192
#: Items one BVH query (a ray cast or a closest-point search) stands for in that count: a
#: query costs about a microsecond, as much as a few dozen element-wise items, so even a
#: launch of a few thousand queries is worth splitting.
BVH_QUERY_ITEMS = 32

#: Size of the pages a large host array asks the kernel for (``madvise``: transparent huge
#: pages), and the size from which an array asks: below it the rounding up would waste more.
HUGE_PAGE = 2 << 20
MIN_HUGE_BYTES = 4 * HUGE_PAGE

_threads = {"count": None, "pool": None}
_lock = threading.Lock()
# While run_parts packs the launches of parallel ranges: the list they are recorded in.
_recording = threading.local()


#: Set to 1 to let Warp's native start-up line about a missing CUDA driver through.
SHOW_WARP_MESSAGES = "AXISMORPH_WARP_MESSAGES"
#: What Warp's native library writes when it finds no CUDA driver (on every CPU-only
#: machine), by version, in lower case; its other messages (a driver too old) stay visible.
_NO_DRIVER = ("could not find or load the nvidia cuda driver", "could not open libcuda", "failed to load cuda driver",
              "cuda driver is a stub library", "cuda driver not found", "could not find the cuda driver")


@functools.lru_cache(maxsize=None)
def _init():
    """Start Warp once (:func:`_start_warp`), then drop this project's broken kernel-cache entries."""
    _start_warp()
    repair_kernel_cache()
    return True


def _start_warp():
    """Start Warp. Its native library writes straight to file descriptor 2 that it found
    no CUDA driver, which a library's users should not see on every CPU-only machine: that
    line is dropped and anything else it writes passed on to ``sys.stderr``. With
    ``AXISMORPH_WARP_MESSAGES=1`` nothing is hidden; a program that starts Warp itself
    first (``wp.init()``, as ``morph --verbose`` does) sees Warp's messages as they come."""
    if os.environ.get(SHOW_WARP_MESSAGES) == "1":
        wp.init()
        return True
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (AttributeError, OSError, ValueError):  # no usable stderr: nothing to hide it from
        wp.init()
        return True
    with tempfile.TemporaryFile() as caught:
        try:
            os.dup2(caught.fileno(), 2)
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            _pass_on(caught)  # also when Warp fails to start: its reasons may be among them
    return True


#: The first bytes of a CPU object file Warp writes on Linux (ELF).
_ELF = b"\x7fELF"
#: Prefixes of the folders of this project's modules in Warp's kernel cache (``wp_<module>_<hash>``).
PROJECT_CACHE_PREFIXES = ("wp_kernels.", "wp_morph.", "wp_viewer.")


def _broken_cache_entry(folder):
    """Whether a module folder of Warp's kernel cache holds a file Warp would fail to load:
    metadata that is not JSON, or a CPU object file that is not one."""
    for name in os.listdir(folder):
        path = os.path.join(folder, name)
        try:
            if name.endswith(".meta"):
                with open(path, encoding="utf-8") as fh:
                    json.load(fh)
            elif name.endswith(".o") and _broken_object(path):
                return True
        except (OSError, ValueError):
            return True
    return False


def _broken_object(path):
    """Whether the object file ``path`` is empty or, on Linux, not a whole 64-bit ELF file
    (its section headers, which end it, must lie within it: a file cut short fails this)."""
    with open(path, "rb") as fh:
        head = fh.read(64)
    if not sys.platform.startswith("linux"):
        return len(head) == 0
    if len(head) < 64 or head[:4] != _ELF or head[4] != 2:
        return True
    order = "little" if head[5] == 1 else "big"
    sections_at = int.from_bytes(head[0x28:0x30], order)
    size, count = int.from_bytes(head[0x3A:0x3C], order), int.from_bytes(head[0x3C:0x3E], order)
    return sections_at + size * count > os.path.getsize(path)


def project_cache_entries():
    """Paths of this project's module folders in Warp's kernel cache (after Warp started)."""
    root = wp.config.kernel_cache_dir
    try:
        names = sorted(os.listdir(root)) if root else []
    except OSError:
        return []
    return [os.path.join(root, n) for n in names if n.startswith(PROJECT_CACHE_PREFIXES)
            and os.path.isdir(os.path.join(root, n))]


#: Whether the next kernel launch is to say first that the kernels are being compiled
#: (:func:`note_first_compile`).
_compile_note = {"pending": False}


def note_first_compile(wanted=True):
    """Have the next kernel launch of this process say, in one line on stderr, that Warp
    compiles the kernels where its cache holds none of this package's (a fresh machine, or
    a new Warp): a first run spends tens of seconds there, in silence otherwise. Like a
    progress bar, the line is for a terminal: a command whose stderr is a pipe or a file
    (a script, a log) writes only its own lines, and one that ends before any launch (bad
    input) only its own line anywhere. Called by every command (``wanted`` False when
    quiet), so that none inherits an earlier one's."""
    _compile_note["pending"] = bool(wanted) and _on_terminal(sys.stderr) and not project_cache_entries()


def _on_terminal(stream):
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no stream, or a closed one
        return False


def say_compiling():
    """The line of :func:`note_first_compile`, where it is due and not said yet."""
    if _compile_note["pending"]:
        _compile_note["pending"] = False
        print("morph: compiling the Warp kernels for this machine: once, a few tens of seconds", file=sys.stderr,
              flush=True)


def repair_kernel_cache():
    """Remove this project's kernel-cache entries that Warp could not load (a file cut short
    or overwritten), so that Warp compiles them again instead of failing; returns their paths."""
    removed = []
    for folder in project_cache_entries():
        try:
            if _broken_cache_entry(folder):
                shutil.rmtree(folder)
                removed.append(folder)
        except OSError:
            pass  # not ours to remove (read-only cache): loading it will say so
    if removed:
        from .log import logger

        logger.warning("removed broken Warp kernel-cache entries: %s", ", ".join(removed))
    return removed


def cache_failure(exc):
    """A one-line explanation when ``exc`` is Warp failing to load a compiled module from its
    kernel cache, naming the folder to clear; None for any other error."""
    text = str(exc)
    if not (text.startswith(("Failed to load CPU module", "Failed to load CUDA module"))
            or "was not found in the cache" in text):
        return None
    return (f"Warp could not load a compiled kernel module from its cache ({' '.join(text.split())}): "
            f"delete the folder {wp.config.kernel_cache_dir} (or its wp_kernels.* entries) and run again")


def _pass_on(caught):
    """Write what Warp's start-up wrote into the file ``caught`` to ``sys.stderr``, less the no-driver lines."""
    caught.seek(0)
    lines = caught.read().decode(errors="replace").splitlines(keepends=True)
    kept = [line for line in lines if not any(words in line.lower() for words in _NO_DRIVER)]
    if kept:
        sys.stderr.write("".join(kept))
        sys.stderr.flush()


def resolve(device=None):
    """A Warp device: ``None`` picks CUDA when Warp sees a GPU, else the CPU.

    Raises InputError for a device Warp does not know (e.g. "cuda" on a machine without one).
    """
    _init()
    if device is None:
        return wp.get_device("cuda" if wp.is_cuda_available() else "cpu")
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError) as exc:
        raise InputError(f"unknown or unavailable device {device!r}: {exc}; use 'cpu' or None") from None


#: Where the memory limit of this process's control group is read: cgroup v2 files, then v1.
CGROUP_FILES = (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes"))


def _read_int(path):
    """The whole number a one-line file holds; None for "max", a number meaning no limit (v1
    writes about 2**63), or a file that cannot be read."""
    try:
        with open(path, encoding="ascii") as fh:
            text = fh.read().strip()
    except (OSError, ValueError):
        return None
    return int(text) if text.isdigit() and int(text) < 2**60 else None


def free_physical_memory():
    """Bytes of physical memory available now: MemAvailable (free and reclaimable cache), or
    the free pages where /proc/meminfo does not say; None where the system does not say."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def address_space_headroom():
    """Bytes this process may still map under its RLIMIT_AS soft limit (None without one)."""
    try:
        import resource

        limit, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError):
        return None
    if limit == resource.RLIM_INFINITY:
        return None
    size = _status_bytes("VmSize")
    return limit if size is None else max(0, limit - size)


def cgroup_headroom(files=CGROUP_FILES):
    """Bytes left under this process's control group memory limit (None without one);
    ``files`` are ``(limit, usage)`` file pairs, the first pair with a limit used."""
    for limit_file, usage_file in files:
        limit = _read_int(limit_file)
        if limit is not None:
            return max(0, limit - (_read_int(usage_file) or 0))
    return None


def _status_bytes(field):
    """Bytes of ``field`` (a kB line such as ``VmSize``) of /proc/self/status; None where the
    system does not say."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            return next(int(line.split()[1]) * 1024 for line in fh if line.startswith(f"{field}:"))
    except (OSError, ValueError, IndexError, StopIteration):
        return None


def anonymous_memory():
    """Bytes of this process's anonymous resident memory (RssAnon of /proc/self/status: its
    own arrays, Warp's included, without the shared libraries' pages); None where the
    system does not say."""
    return _status_bytes("RssAnon")


def peak_memory(fn, interval=0.0005):
    """``(fn(), bytes)``: what ``fn`` returns and the most anonymous memory
    (:func:`anonymous_memory`) it added while it ran, polled every ``interval`` seconds on a
    thread (Warp's allocations are invisible to tracemalloc, and ru_maxrss counts shared
    pages, which a busy machine may evict meanwhile). Raises OSError where the system does
    not say."""
    before = anonymous_memory()
    if before is None:
        raise OSError("this system does not report a process's anonymous memory (/proc/self/status)")
    peak, done = [before], threading.Event()

    def watch():
        while not done.is_set():
            peak[0] = max(peak[0], anonymous_memory() or 0)
            done.wait(interval)

    watcher = threading.Thread(target=watch, name="morph-memory", daemon=True)
    watcher.start()
    try:
        result = fn()
    finally:
        done.set()
        watcher.join()
    return result, max(peak[0], anonymous_memory() or 0) - before


def available_memory():
    """Bytes this process can still allocate: the least of the free physical memory, the
    headroom under its address-space limit (RLIMIT_AS) and under its control group's memory
    limit; None where none of them is known."""
    known = [b for b in (free_physical_memory(), address_space_headroom(), cgroup_headroom()) if b is not None]
    return min(known) if known else None


def ensure_fits(nbytes, what, advice):
    """Raise InputError, with the estimate, when ``nbytes`` will not fit in the memory this
    process can still allocate (:func:`available_memory`)."""
    free = available_memory()
    if free is not None and nbytes > free:
        raise InputError(f"{what} needs about {nbytes / 2**30:.1f} GiB but {free / 2**30:.1f} GiB is free; "
                         f"{advice}")


#: Peak bytes per half-line of a whole morph, measured as the process's anonymous resident
#: memory (tests/test_memory.py): one object sampled, features, adjustment and its report
#: (the samplings are made one after the other, so this counts once) ...
SAMPLING_BYTES = 1024
#: ... each object's sampling kept, before and in the common topology, with its attributes ...
KEPT_BYTES = 400
#: ... one float64 in-between position ...
FRAME_BYTES = 24
#: ... and an export's float32 frames, split vertices and normals on their way to the file.
EXPORT_BYTES = 288


def morph_bytes(half_lines: int, objects: int = 2, chunk: int = 32) -> int:
    """Estimated peak memory of a whole morph of ``objects`` objects on a grid of
    ``half_lines`` vertices: sampling (with adjustment and its report), the samplings kept,
    a chunk of ``chunk`` in-betweens (the command line's and the exports' frames per launch,
    :data:`morph.output.FRAME_CHUNK`) and their export or render. Within 1.5x of the measured
    peak (tests/test_memory.py)."""
    return int(half_lines) * (SAMPLING_BYTES + int(objects) * KEPT_BYTES + int(chunk) * FRAME_BYTES + EXPORT_BYTES)


def ensure_morph_fits(grid, objects: int) -> None:
    """InputError, with the estimate (:func:`morph_bytes`), where a morph of ``objects``
    objects on ``grid`` would not fit in the memory left; checked before anything is made."""
    from .output import FRAME_CHUNK

    ensure_fits(morph_bytes(grid.vertex_count, objects, FRAME_CHUNK),
                f"a morph of {objects} objects on a grid of {grid.vertex_count} half-lines (sampling, adjustment, "
                f"{FRAME_CHUNK} in-betweens at a time and their export)", "use a coarser grid")


def cpu_threads():
    """How many CPU threads a CPU launch is split over (default: the cores this process may use)."""
    if _threads["count"] is None:
        _threads["count"] = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return _threads["count"]


def set_cpu_threads(count):
    """Split CPU launches over ``count`` threads (1 runs each launch on one thread, as Warp does)."""
    if int(count) < 1:
        raise InputError(f"CPU threads must be at least 1, got {count}")
    with _lock:
        _threads["count"] = int(count)
        if _threads["pool"] is not None:
            _threads["pool"].shutdown()
            _threads["pool"] = None


def _pool():
    with _lock:
        if _threads["pool"] is None:
            _threads["pool"] = ThreadPoolExecutor(cpu_threads(), thread_name_prefix="morph-cpu")
        return _threads["pool"]


def cpu_parts(count, device, items_per_unit=1):
    """Contiguous ranges ``[(start, stop), ...]`` covering ``[0, count)``: one on a GPU or for
    a launch too small to split, else one per CPU thread. ``items_per_unit`` is how many
    threads of the kernel one unit of ``count`` stands for (e.g. the vertices of one time;
    a fraction for a unit cheaper than an element-wise item), to judge whether splitting pays."""
    if count <= 0:
        return []
    threads = min(cpu_threads(), count, max(1, int(count * items_per_unit) // MIN_ITEMS_PER_THREAD))
    if device.is_cuda or threads == 1:
        return [(0, count)]
    bounds = [count * k // threads for k in range(threads + 1)]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def launch(kernel, dim, inputs, outputs=(), device=None):
    """``wp.launch``, or, while :func:`run_parts` packs the launches of ranges it runs at
    once, recorded for it to run (the ``launch_part`` it is given launches through this)."""
    commands = getattr(_recording, "commands", None)
    say_compiling()
    if commands is None:
        wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=device)
    else:
        commands.append(wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=device, record_cmd=True))


def _recorded(launch_part, index, a, b):
    """The launches ``launch_part(index, a, b)`` makes through :func:`launch`, packed, not run."""
    _recording.commands = []
    try:
        launch_part(index, a, b)
        return _recording.commands
    finally:
        _recording.commands = None


def _run_commands(commands):
    for command in commands:
        command.launch()


def run_parts(kernel, parts, launch_part, device, parallel=True):
    """Run ``launch_part(index, start, stop)`` for every range of :func:`cpu_parts`, the
    ranges at once on the CPU threads (one after the other on this thread when not
    ``parallel``: ranges that must stay apart but are too small to be worth a thread each).
    ``launch_part`` launches through :func:`launch`, and must not read what it launches.

    Warp runs a CPU launch on one thread; its native call releases the GIL, so ranges
    launched from a thread pool run on all cores. Their launches are packed here first, on
    this thread, and only run on the threads: packing holds the interpreter's lock, so
    ranges packed on the threads would wait for each other and start late.
    """
    if len(parts) <= 1 or not parallel:
        for index, (a, b) in enumerate(parts):
            launch_part(index, a, b)
        return
    say_compiling()
    wp.load_module(kernel.module, device=device)  # compile once, before the threads race to
    commands = [_recorded(launch_part, index, a, b) for index, (a, b) in enumerate(parts)]
    # The first range runs on this thread: waking a pool thread costs tens of microseconds.
    futures = [_pool().submit(_run_commands, part) for part in commands[1:]]
    try:
        _run_commands(commands[0])
    finally:
        for future in futures:
            future.result()


def launch_split(kernel, count, launch_range, device, items_per_unit=1):
    """Run ``launch_range(start, stop)`` over ``[0, count)``: once on a GPU, or in contiguous
    ranges on every CPU thread (:func:`cpu_parts`). Each output item is written by exactly
    one range, so the result does not depend on the split.
    """
    parts = cpu_parts(count, device, items_per_unit)
    run_parts(kernel, parts, lambda index, a, b: launch_range(a, b), device)


def launch_items(kernel, count, inputs, outputs, device, items_per_unit=1, base=0):
    """Launch an element-wise kernel over items ``base .. base + count - 1``, split over the
    CPU threads (:func:`launch_split`); each range's first item follows ``inputs``."""
    def launch_range(a, b):
        launch(kernel, b - a, [*inputs, base + a], outputs, device)

    launch_split(kernel, count, launch_range, device, items_per_unit=items_per_unit)


def zeros(shape, dtype, device):
    """A zeroed Warp array, as ``wp.zeros``; on the CPU, one of :data:`MIN_HUGE_BYTES` or more
    lies in memory the kernel is asked to back with 2 MB pages where it can (Linux's
    transparent huge pages), so that a search reading it at random (the wide tree) misses
    the TLB far less. Elsewhere, or where the system does not offer it, a plain ``wp.zeros``."""
    count = math.prod(shape) if isinstance(shape, tuple) else int(shape)
    nbytes = count * wp.types.type_size_in_bytes(dtype)
    if device.is_cuda or nbytes < MIN_HUGE_BYTES or not hasattr(mmap, "MADV_HUGEPAGE"):
        return wp.zeros(shape, dtype=dtype, device=device)
    try:
        pages = mmap.mmap(-1, nbytes + HUGE_PAGE, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
        start = ctypes.addressof(ctypes.c_char.from_buffer(pages))
        skip = -start % HUGE_PAGE  # huge pages need 2 MB-aligned addresses
        pages.madvise(mmap.MADV_HUGEPAGE, skip, nbytes + HUGE_PAGE - skip)
    except (OSError, ValueError):
        return wp.zeros(shape, dtype=dtype, device=device)
    # Anonymous memory comes zeroed; the array borrows it and keeps the mapping alive.
    out = wp.array(ptr=start + skip, dtype=dtype, shape=shape, device=device)
    out._pages = pages
    return out
