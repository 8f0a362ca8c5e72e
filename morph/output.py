"""Writing a sequence of in-betweens without losing anything: atomic files, no silent
overwrite, resumable, interruptible."""

import json
import os

import numpy as np

from .errors import InputError
from .io import write_mesh

#: Frames computed per kernel launch when writing a sequence, bounding memory.
FRAME_CHUNK = 32
MANIFEST = "manifest.json"


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a sequence; the message says how far it got."""


def _manifest(morph, times, fmt, files, complete):
    return {
        "complete": complete,
        "format": fmt,
        "grid": {"sections": morph.grid.sections, "angles": morph.grid.angles, "cap_rings": morph.grid.cap_rings},
        "anchor": morph.anchor,
        "turn": morph.turn,
        "vertices": int(len(morph.source.vertices)),
        "frames": [{"file": f, "t": float(t)} for f, t in zip(files, times)],
        # What each input was moved and scaled by (the identity without normalize), and
        # how faithfully each was sampled.
        "transforms": {role: np.asarray(m).tolist() for role, m in morph.transforms.items()},
        "reports": {role: r.to_dict() for role, r in morph.reports.items()},
    }


def _write_json(path, data):
    tmp = f"{path}.part"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=1)
    os.replace(tmp, path)


def _resumable(out, wanted):
    """Raise InputError unless ``out`` holds a manifest for the same sequence as ``wanted``."""
    path = os.path.join(out, MANIFEST)
    try:
        with open(path, encoding="utf-8") as fh:
            found = json.load(fh)
    except (OSError, json.JSONDecodeError):
        raise InputError(f"cannot resume in {out}: no readable {MANIFEST} there; start afresh with --overwrite") from None
    keys = ("format", "grid", "anchor", "turn", "vertices", "frames")
    if any(found.get(k) != wanted[k] for k in keys):
        different = next(k for k in keys if found.get(k) != wanted[k])
        raise InputError(f"cannot resume in {out}: it holds a different sequence ({different} differs); "
                         "use another folder or --overwrite")


def write_sequence(morph, times, out, fmt="ply", quiet=False, overwrite=False, resume=False):
    """Write the in-betweens at ``times`` into folder ``out`` as ``frame_0000.<fmt>``, ...

    Each file is written under a temporary name and renamed, so an interrupted run leaves
    only complete files; ``manifest.json`` lists files and times and says whether the
    sequence is complete. Frames are computed FRAME_CHUNK at a time (one kernel launch
    each), so memory stays bounded however many there are.

    Parameters
    ----------
    overwrite : replace what ``out`` holds; without it a folder that holds files is refused
    resume : keep the frames already written by the same sequence and write the rest

    Returns the list of paths. Raises InputError for a folder that holds other files (or a
    different sequence, with ``resume``); :class:`Interrupted` on Ctrl-C, saying how far it got.
    """
    from tqdm import tqdm

    times = np.asarray(times, dtype=np.float64)
    digits = max(4, len(str(len(times) - 1)))
    files = [f"frame_{i:0{digits}d}.{fmt}" for i in range(len(times))]
    wanted = _manifest(morph, times, fmt, files, False)
    if os.path.exists(out) and not os.path.isdir(out):
        raise InputError(f"output path {out} is a file, not a folder")
    existing = os.listdir(out) if os.path.isdir(out) else []
    if existing and resume:
        _resumable(out, wanted)
    elif existing and not overwrite:
        raise InputError(f"output folder {out} already holds {len(existing)} files; pass --overwrite to replace "
                         "them or --resume to continue an interrupted run")
    os.makedirs(out, exist_ok=True)
    paths = [os.path.join(out, f) for f in files]
    todo = [i for i, p in enumerate(paths) if not (resume and os.path.exists(p))]
    _write_json(os.path.join(out, MANIFEST), wanted)
    faces = np.array(morph.faces)
    done = len(times) - len(todo)
    try:
        with tqdm(total=len(times), initial=done, desc="writing", unit="frame", disable=True if quiet else None,
                  leave=False) as bar:
            for start in range(0, len(todo), FRAME_CHUNK):
                chunk = todo[start:start + FRAME_CHUNK]
                for i, vertices in zip(chunk, morph.vertices(times[chunk])):
                    write_mesh(_trimesh(vertices, faces), paths[i])
                    done += 1
                    bar.update(1)
    except KeyboardInterrupt:
        raise Interrupted(f"interrupted after {done} of {len(times)} frames in {out}; "
                          "run the same command with --resume to finish") from None
    _write_json(os.path.join(out, MANIFEST), {**wanted, "complete": True})
    return paths


def _trimesh(vertices, faces):
    import trimesh

    return trimesh.Trimesh(vertices, faces, process=False)
