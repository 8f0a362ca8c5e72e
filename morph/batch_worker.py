"""A ``morph batch`` worker on this machine: one process that runs jobs one after another.

    python -m morph.batch_worker

A job started as a fresh ``morph run`` process spends about two seconds importing Warp,
trimesh and numpy and loading kernels before it reads a mesh: for the short jobs of a large
batch, as long as the job itself. A worker pays that once and then runs each job it is given
as ``morph --quiet run ARGV`` in this process (:func:`morph.cli.main`), writing the same files.

Protocol: a job is one line of JSON on stdin, the list ``ARGV``; the reply, once it ends, is
one line of JSON on the worker's original stdout, ``{"status": exit status, "line": ...}``
(``line``: the job's last ``morph:`` line on stderr, its error, empty on success). Anything
else written to stdout goes nowhere, so that prints cannot mix with the replies. The worker
ends at the end of stdin.

Signals: SIGINT or SIGTERM while a job runs interrupt it as they would ``morph run`` (it
leaves only complete files and ends with status 130 or 143); between jobs they are ignored
(the batch ends a worker by closing its stdin), as during start-up, where they end it at once.
"""

import contextlib
import io
import json
import os
import signal
import sys

from . import _entry


def one_line(status, err):
    """What a job that ended with ``status`` says in one line: its last ``morph:`` line on
    stderr ``err`` (text), else its last line, without the prefixes; empty on success."""
    if status == 0:
        return ""
    lines = [line.strip() for line in err.splitlines() if line.strip()]
    said = [line for line in lines if line.startswith("morph:")]
    line = (said or lines or [f"exited with status {status}"])[-1]
    return line.removeprefix("morph: ").removeprefix("error: ")


def _run(cli, argv):
    """``(status, stderr text)`` of one job, run here with the signals armed."""
    err = io.StringIO()
    _entry.reset()
    with contextlib.redirect_stderr(err):
        _entry.arm()
        try:
            status = cli.main(["--quiet", "run", *argv])
        except KeyboardInterrupt:  # before main's own handling starts
            status = _entry.interrupted("interrupted while starting the job")
        finally:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return status, err.getvalue()


def serve():
    """Run the jobs read from stdin until it ends; the worker's exit status (0)."""
    _entry.install()
    replies = os.fdopen(os.dup(1), "w", encoding="utf-8")
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)  # prints, Python's and the libraries' own, go nowhere
    os.close(null)
    sys.stdout = open(os.devnull, "w", encoding="utf-8")
    from . import cli

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    for text in sys.stdin:
        if not text.strip():
            continue
        status, err = _run(cli, json.loads(text))
        replies.write(json.dumps({"status": status, "line": one_line(status, err)}) + "\n")
        replies.flush()
    return 0


if __name__ == "__main__":
    sys.exit(serve())
