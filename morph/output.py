"""Writing a sequence of in-betweens without losing anything: atomic files, no silent
overwrite, resumable, interruptible."""

import contextlib
import errno
import fcntl
import json
import os
import pathlib
import shutil
import time

import numpy as np
import xxhash

from .errors import InputError
from .io import write_mesh

#: Frames computed per kernel launch when writing a sequence, bounding memory.
FRAME_CHUNK = 32
MANIFEST = "manifest.json"
#: The lock file that keeps two runs out of one folder at once.
LOCK = ".morph.lock"
#: Seconds between manifest rewrites while frames are written (the manifest is also written
#: at the end and when a run stops), so a long sequence does not rewrite it after every frame.
MANIFEST_EVERY = 5.0
#: Rough size on disk of a frame: bytes per vertex and per triangle, by format (ASCII
#: formats at about 12 significant digits); the estimate refuses runs that cannot fit.
FRAME_BYTES = {"ply": (24, 13), "obj": (30, 18), "off": (30, 18), "stl": (0, 50), "glb": (24, 12)}
#: Python memory a frame costs while a sequence is written (its time, name, manifest entry).
FRAME_BOOKKEEPING = 1024
#: errno values that mean the user's file system refused, not a bug: read-only, permissions,
#: full disk or quota, a path through a file, a name too long, a folder removed meanwhile.
USER_ERRNOS = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.ENOTDIR, errno.EEXIST,
               errno.EISDIR, errno.ENAMETOOLONG, errno.ENOENT}
#: Output folders (real paths) whose lock this process holds: a nested hold (the command line
#: around write_sequence) must not lock itself out, as a second flock on a new descriptor would.
_HELD = set()


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a sequence; the message says how far it got."""


def user_os_error(exc, what):
    """The InputError of an OSError the user's file system raised (read-only, full, ...), with
    ``what`` said first; None for any other OSError (a bug, left to surface)."""
    if isinstance(exc, OSError) and exc.errno in USER_ERRNOS:
        where = f": {exc.filename}" if exc.filename else ""
        return InputError(f"{what}: {exc.strerror or exc}{where}")
    return None


def check_folder(out):
    """Raise InputError unless ``out`` can be an output folder: not empty, not a file, not
    under a file."""
    if out is None or not os.fspath(out):
        raise InputError("the output folder is empty: pass --out FOLDER")
    out = os.path.abspath(os.fspath(out))
    if os.path.exists(out) and not os.path.isdir(out):
        raise InputError(f"output path {out} is a file, not a folder")
    parent = os.path.dirname(out)
    while parent and not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if parent and not os.path.isdir(parent):
        raise InputError(f"output folder {out} cannot be made: {parent} is a file")


@contextlib.contextmanager
def locked(out):
    """Hold ``out/.morph.lock`` exclusively for the block, creating ``out`` if missing (and
    removing it again if it is left empty). Re-entrant within a process; InputError when
    another run holds it."""
    check_folder(out)
    key = os.path.realpath(out)
    if key in _HELD:
        yield
        return
    created = not os.path.exists(out)
    path = os.path.join(out, LOCK)
    try:
        os.makedirs(out, exist_ok=True)
        fd = _lock_file(path, out)
    except OSError as exc:
        if created:
            _remove_empty(out)
        error = user_os_error(exc, f"cannot write to output folder {out}")
        if error is None:
            raise
        raise error from None
    _HELD.add(key)
    try:
        yield
    finally:
        _HELD.discard(key)
        with contextlib.suppress(OSError):
            os.remove(path)
        os.close(fd)
        if created:
            _remove_empty(out)


def _lock_file(path, out):
    """An open descriptor of ``path`` holding its exclusive flock; the file is recreated if
    the previous holder removed it between our open and our lock."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise InputError(f"output folder {out} is in use by another morph run ({path} is locked); "
                             "wait for it or use another folder") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


def _remove_empty(folder):
    with contextlib.suppress(OSError):
        os.rmdir(folder)


def _digest(hasher, value):
    """Feed ``value`` to ``hasher``: a path by its file's bytes, an array by dtype, shape and
    bytes, a mesh by its vertices and faces, containers item by item, the rest as JSON."""
    if isinstance(value, os.PathLike):
        with open(value, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                hasher.update(block)
    elif isinstance(value, (bytes, bytearray, memoryview)):
        hasher.update(bytes(value))
    elif isinstance(value, np.ndarray):
        hasher.update(f"{value.dtype.str}{value.shape}".encode())
        hasher.update(np.ascontiguousarray(value).tobytes())
    elif hasattr(value, "vertices") and hasattr(value, "faces"):
        _digest(hasher, np.asarray(value.vertices))
        _digest(hasher, np.asarray(value.faces))
    elif isinstance(value, dict):
        for key in sorted(value):
            hasher.update(repr(key).encode())
            _digest(hasher, value[key])
    elif isinstance(value, (list, tuple)):
        hasher.update(f"[{len(value)}".encode())
        for item in value:
            _digest(hasher, item)
    else:
        hasher.update(json.dumps(value, sort_keys=True, default=repr).encode())


def fingerprint(morph, times, fmt, inputs=None):
    """``{part: hex digest}`` of everything that determines the frames: the inputs (files by
    their bytes, in-memory meshes and axes by their arrays), the axes used (points, up), the
    grid, the options and the format and times. Two runs with equal fingerprints write the same
    files."""
    axes = {role: (np.asarray(s.axis.points), None if s.axis.up is None else np.asarray(s.axis.up))
            for role, s in zip(morph.roles, morph.samplings)}
    options = {k: getattr(morph, k, None) for k in ("anchor", "turn", "on_miss", "hit", "extrapolate", "through")}
    if getattr(morph, "keys", None) is not None:  # a Sequence's key times
        options["keys"] = np.asarray(morph.keys, dtype=np.float64)
    parts = {"inputs": inputs or {}, "axes": axes,
             "grid": (morph.grid.sections, morph.grid.angles, morph.grid.cap_rings), "options": options,
             "transforms": {r: np.asarray(m, dtype=np.float64) for r, m in morph.transforms.items()},
             "format": fmt, "times": np.asarray(times, dtype=np.float64)}
    out = {}
    for name, value in parts.items():
        hasher = xxhash.xxh3_64()
        try:
            _digest(hasher, value)
        except OSError as exc:
            error = user_os_error(exc, "cannot read an input")
            if error is None:
                raise
            raise error from None
        out[name] = hasher.hexdigest()
    return out


def file_digest(path):
    """``(size, xxh3_64 hex)`` of the file at ``path``."""
    hasher = xxhash.xxh3_64()
    _digest(hasher, pathlib.Path(path))
    return os.path.getsize(path), hasher.hexdigest()


def check_room(morph, count, out, fmt):
    """Raise InputError when ``count`` frames in ``fmt`` will not fit on the disk of ``out`` or
    their bookkeeping in memory, with the estimates, before anything is computed."""
    from .device import ensure_fits

    per_vertex, per_face = FRAME_BYTES.get(fmt, (30, 50))
    frame = 256 + per_vertex * len(morph.source.vertices) + per_face * len(morph.faces) + 200  # + manifest entry
    need = count * frame
    probe = os.path.abspath(out)
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    free = shutil.disk_usage(probe).free
    if need > free:
        raise InputError(f"{count} frames need about {need / 2**30:.3g} GiB on disk but {free / 2**30:.3g} GiB is "
                         f"free in {probe}; write fewer frames, a coarser grid or to another disk")
    ensure_fits(count * FRAME_BOOKKEEPING, f"writing {count} frames", "write fewer frames")


def _manifest(morph, times, fmt, files, complete, fingerprint=None):
    return {
        "complete": complete,
        "format": fmt,
        "fingerprint": fingerprint,
        "grid": {"sections": morph.grid.sections, "angles": morph.grid.angles, "cap_rings": morph.grid.cap_rings},
        "anchor": morph.anchor,
        "turn": morph.turn,
        "vertices": int(len(morph.source.vertices)),
        "frames": [{"file": f, "t": float(t)} for f, t in zip(files, times)],
        # Every file and folder this run wrote in the folder (relative), so that --overwrite
        # removes exactly those and never the user's other files.
        "written": list(files),
        # What each input was moved and scaled by (the identity without normalize), and
        # how faithfully each was sampled.
        "transforms": {role: np.asarray(m).tolist() for role, m in morph.transforms.items()},
        "reports": {role: r.to_dict() for role, r in morph.reports.items()},
    }


def _write_json(path, data):
    """Write ``data`` as JSON to ``path`` atomically: under ``<path>.part``, then renamed, with
    SIGINT and SIGTERM held until the file is in place (or the part removed), so that a
    signal never leaves a half-written manifest or its ``.part`` behind; it is handled when
    the write is done."""
    from ._entry import deferred

    tmp = f"{path}.part"
    with deferred():
        try:
            with open(tmp, "w", encoding="utf-8") as fh:
                json.dump(data, fh, indent=1)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)


def read_manifest(out):
    """The manifest in ``out`` as a dict; InputError where it is unreadable or not a JSON object."""
    path = os.path.join(out, MANIFEST)
    try:
        with open(path, encoding="utf-8") as fh:
            found = json.load(fh)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path} cannot be read ({exc})") from None
    if not isinstance(found, dict) or not isinstance(found.get("frames", []), list):
        raise InputError(f"{path} is not a morph manifest (expected a JSON object with a frames list)")
    return found


def _resumable(out, wanted):
    """The manifest in ``out``; InputError unless it is of the same sequence as ``wanted``."""
    if not os.path.exists(os.path.join(out, MANIFEST)):
        raise InputError(f"cannot resume in {out}: no {MANIFEST} there; start afresh with --overwrite")
    found = read_manifest(out)
    theirs = found.get("fingerprint") if isinstance(found.get("fingerprint"), dict) else {}
    different = [k for k, v in wanted["fingerprint"].items() if theirs.get(k) != v]
    if different:
        raise InputError(f"cannot resume in {out}: it holds a different sequence ({', '.join(different)} "
                         "differ); use another folder or --overwrite")
    return found


def _inside(out, name):
    """``out/name`` where ``name`` is a relative path that stays inside ``out``, else None."""
    if not isinstance(name, str) or not name or os.path.isabs(name):
        return None
    path = os.path.normpath(os.path.join(out, name))
    root = os.path.normpath(out)
    return path if os.path.commonpath([root, path]) == root and path != root else None


def remove_earlier(out):
    """Remove what an earlier run recorded in ``out``'s manifest (its files, then its folders
    where they are left empty) and the manifest itself; the user's other files stay."""
    if not os.path.exists(os.path.join(out, MANIFEST)):
        return
    try:
        found = read_manifest(out)
    except InputError:
        return  # not ours to interpret: same-named files are replaced as they are written
    names = found.get("written") or [f.get("file") for f in found["frames"] if isinstance(f, dict)]
    paths = [p for p in (_inside(out, n) for n in names) if p]
    for path in paths:
        if os.path.isfile(path) or os.path.islink(path):
            os.remove(path)
    for path in sorted(paths, key=len, reverse=True):
        if os.path.isdir(path):
            _remove_empty(path)
    os.remove(os.path.join(out, MANIFEST))


def recorded(out, path):
    """Whether ``path`` is among the files an earlier run recorded in ``out``'s manifest (so
    that a resumed run may replace it)."""
    if not os.path.exists(os.path.join(out, MANIFEST)):
        return False
    try:
        written = read_manifest(out).get("written", [])
    except InputError:
        return False
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(out))
    return not rel.startswith(os.pardir) and rel in written


def record_written(out, paths):
    """Add ``paths`` (those inside ``out``, with their folders) to the manifest's written list."""
    if not os.path.exists(os.path.join(out, MANIFEST)):
        return
    found = read_manifest(out)
    written = list(found.get("written", []))
    root = os.path.abspath(out)
    for path in paths:
        rel = os.path.relpath(os.path.abspath(path), root)
        if rel.startswith(os.pardir):
            continue
        folders = [os.path.join(*rel.split(os.sep)[:k]) + "/" for k in range(1, len(rel.split(os.sep)))]
        written += [n for n in (*folders, rel) if n not in written]
    _write_json(os.path.join(out, MANIFEST), {**found, "written": written})


def _intact(path, entry):
    """Whether the frame at ``path`` has the size and hash its manifest ``entry`` recorded."""
    if not isinstance(entry, dict) or "size" not in entry or "xxh3" not in entry:
        return False
    try:
        return os.path.getsize(path) == entry["size"] and file_digest(path)[1] == entry["xxh3"]
    except OSError:
        return False


def write_sequence(morph, times, out, fmt="ply", quiet=False, overwrite=False, resume=False, inputs=None):
    """Write the in-betweens at ``times`` into folder ``out`` as ``frame_0000.<fmt>``, ...

    Each file is written under a temporary name and renamed, so an interrupted run leaves
    only complete files; ``manifest.json`` lists files, times, sizes and hashes, every file the
    run wrote, a fingerprint of what determines the frames, and whether the sequence is
    complete. Frames are computed FRAME_CHUNK at a time (one kernel launch each), so memory
    stays bounded however many there are. ``out/.morph.lock`` is held while writing.

    Parameters
    ----------
    overwrite : remove what an earlier run wrote in ``out`` (as its manifest lists it) and
        write afresh; without it a folder that holds files is refused
    resume : keep the intact frames already written by the same sequence, write the rest
    inputs : what the morph was made from, for the fingerprint: ``{name: value}``, a value an
        ``os.PathLike`` (hashed by the file's bytes), an array, a mesh, or a JSON value (options)

    Returns the list of paths. Raises InputError for a folder that holds other files (or a
    different sequence, with ``resume``), for both ``overwrite`` and ``resume``, for a run that
    will not fit on disk, and for a file system that refuses the writes (read-only, full),
    saying how far it got; :class:`Interrupted` on Ctrl-C, saying how far it got.
    """
    if overwrite and resume:
        raise InputError("--overwrite and --resume exclude each other: pick one")
    check_folder(out)
    times = np.asarray(times, dtype=np.float64)
    with locked(out):
        return _write_locked(morph, times, out, fmt, quiet, overwrite, resume, inputs)


def _write_locked(morph, times, out, fmt, quiet, overwrite, resume, inputs):
    from tqdm import tqdm

    digits = max(4, len(str(len(times) - 1)))
    files = [f"frame_{i:0{digits}d}.{fmt}" for i in range(len(times))]
    wanted = _manifest(morph, times, fmt, files, False, fingerprint(morph, times, fmt, inputs))
    existing = [n for n in os.listdir(out) if n != LOCK]
    earlier = {}
    if existing and resume:
        found = _resumable(out, wanted)
        earlier = {f.get("file"): f for f in found["frames"] if isinstance(f, dict)}
        # What the interrupted run wrote besides the frames (renders, animation) stays recorded.
        wanted["written"] += [n for n in found.get("written", []) if isinstance(n, str) and n not in files]
    elif existing and not overwrite:
        raise InputError(f"output folder {out} already holds {len(existing)} files; pass --overwrite to replace "
                         "them or --resume to continue an interrupted run")
    paths = [os.path.join(out, f) for f in files]
    entries = wanted["frames"]
    todo = []
    for i, path in enumerate(paths):
        if resume and _intact(path, earlier.get(files[i])):
            entries[i].update(size=earlier[files[i]]["size"], xxh3=earlier[files[i]]["xxh3"])
        else:
            todo.append(i)
    check_room(morph, len(todo), out, fmt)
    done = len(times) - len(todo)
    manifest = os.path.join(out, MANIFEST)
    try:
        if overwrite:
            remove_earlier(out)
        _write_json(manifest, wanted)
        faces = np.array(morph.faces)
        saved = time.monotonic()
        with tqdm(total=len(times), initial=done, desc="writing", unit="frame", disable=True if quiet else None,
                  leave=False) as bar:
            for start in range(0, len(todo), FRAME_CHUNK):
                chunk = todo[start:start + FRAME_CHUNK]
                for i, vertices in zip(chunk, morph.vertices(times[chunk])):
                    write_mesh(_trimesh(vertices, faces), paths[i])
                    size, digest = file_digest(paths[i])
                    entries[i].update(size=size, xxh3=digest)
                    done += 1
                    bar.update(1)
                if time.monotonic() - saved > MANIFEST_EVERY:
                    _write_json(manifest, wanted)
                    saved = time.monotonic()
    except KeyboardInterrupt:
        _save_quietly(manifest, wanted)
        raise Interrupted(f"interrupted after {done} of {len(times)} frames in {out}; "
                          "run the same command with --resume to finish") from None
    except OSError as exc:
        error = user_os_error(exc, f"cannot write in {out} (after {done} of {len(times)} frames; free space or "
                                   "fix the folder, then run the same command with --resume to finish)")
        if error is None:
            raise
        _save_quietly(manifest, wanted)
        raise error from None
    _write_json(manifest, {**wanted, "complete": True})
    return paths


def _save_quietly(path, data):
    """Record the frames written so far where the disk still lets us; a run stopped by a full
    disk may not be able to, and then --resume rewrites the frames it cannot vouch for."""
    with contextlib.suppress(OSError):
        _write_json(path, data)


def _trimesh(vertices, faces):
    import trimesh

    return trimesh.Trimesh(vertices, faces, process=False)
