"""The ``morph`` command's first code: Ctrl-C and SIGTERM handlers, installed before the
heavy imports (Warp, trimesh, numpy take about a second), so that a signal at any moment
ends the command with one line and exit status 130 (143 for SIGTERM).

Only the standard library here: this module must load in milliseconds.
"""

import contextlib
import os
import signal
import sys
import threading

#: Exit status of a command ended by a signal: 128 + the signal's number.
EXIT_SIGINT, EXIT_SIGTERM = 128 + signal.SIGINT, 128 + signal.SIGTERM

#: The first signal received (``None`` until one is). Kept because some optional imports
#: of our dependencies catch every exception, KeyboardInterrupt included, and go on.
_received = {"signal": None}


def _raise(signum, frame):
    if _received["signal"] is None:
        _received["signal"] = signum
    raise KeyboardInterrupt


def _exit_at_start_up(signum, frame):
    # Nothing is written before the command line runs, so there is nothing to clean up, and
    # a KeyboardInterrupt raised in the middle of the imports may be swallowed by one.
    _received["signal"] = signum
    os.write(2, b"morph: interrupted while starting up\n")
    os._exit(exit_status())


#: Python's options that take the next argument as their value.
_OPTIONS_WITH_VALUE = ("-W", "-X", "--check-hash-based-pycs")


def is_command_line(argv=None):
    """Whether this process is the ``morph`` command: ``python -m morph`` or the console
    script ``morph``, read from Python's own command line (``sys.orig_argv``), so that a
    program that imports the library (``python -m other_tool``) is left alone."""
    argv = list(getattr(sys, "orig_argv", None) or [sys.executable, *sys.argv]) if argv is None else list(argv)
    args = iter(argv[1:])
    for arg in args:
        if arg in _OPTIONS_WITH_VALUE:
            next(args, None)
        elif arg == "-m" or arg.startswith("-m") and not arg.startswith("--"):
            module = next(args, None) if arg == "-m" else arg[2:]
            return module == "morph"
        elif arg == "-c" or arg == "-" or arg.startswith("-c"):
            return False
        elif not arg.startswith("-"):
            return os.path.splitext(os.path.basename(arg))[0] in ("morph", "morph-script")
    return False


def install():
    """Until :func:`arm`, SIGINT and SIGTERM end the process at once with one line."""
    if signal.getsignal(signal.SIGTERM) is not _raise:
        signal.signal(signal.SIGINT, _exit_at_start_up)
        signal.signal(signal.SIGTERM, _exit_at_start_up)


def arm():
    """From now on SIGINT and SIGTERM raise KeyboardInterrupt, remembering which came."""
    signal.signal(signal.SIGINT, _raise)
    signal.signal(signal.SIGTERM, _raise)
    if sys.unraisablehook is not _quiet_unraisable:
        _hooks["previous"] = sys.unraisablehook
        sys.unraisablehook = _quiet_unraisable


_hooks = {"previous": sys.unraisablehook}


def _quiet_unraisable(unraisable):
    # A signal that lands in a destructor (Warp's Mesh.__del__, run by the collector) raises
    # its KeyboardInterrupt where Python cannot pass it on and prints it as ignored. It is
    # recorded, and the library's next step raises it again (morph.log.timed), so the one
    # line the command ends with is all the user sees.
    if isinstance(unraisable.exc_value, KeyboardInterrupt) and _received["signal"] is not None:
        return
    _hooks["previous"](unraisable)


@contextlib.contextmanager
def deferred():
    """Hold SIGINT and SIGTERM for the block (a write that must not be cut in half, such as
    the manifest's rename into place): a signal that comes meanwhile is handled as it would
    have been once the block ends. Only Python-level handlers are held (the default
    KeyboardInterrupt one, or :func:`arm`'s), and only in the main thread, where Python runs
    them; elsewhere the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    held = [s for s, handler in previous.items() if callable(handler)]
    pending = []
    for s in held:
        signal.signal(s, lambda signum, frame: pending.append((signum, frame)))
    try:
        yield
    finally:
        for s in held:
            signal.signal(s, previous[s])
        if pending:
            signum, frame = pending[0]
            previous[signum](signum, frame)


def reset():
    """Forget the signal received: a process that runs one command after another (a batch
    worker) starts each as a fresh one would."""
    _received["signal"] = None


def received():
    """The number of the signal received since :func:`install` (None if none)."""
    return _received["signal"]


def exit_status():
    """130 after SIGINT (or a plain KeyboardInterrupt), 143 after SIGTERM."""
    return EXIT_SIGTERM if _received["signal"] == signal.SIGTERM else EXIT_SIGINT


def interrupted(message):
    """Print ``morph: <message>`` on stderr; the exit status for the signal received."""
    try:
        print(f"morph: {message}", file=sys.stderr, flush=True)
    except (KeyboardInterrupt, OSError, ValueError):  # a second signal, or stderr gone
        pass
    return exit_status()


#: Options that only print text: the command line asking for one of them needs none of the
#: heavy imports.
_TEXT_ONLY = ("-h", "--help", "--version")


def only_text(args):
    """Whether command-line ``args`` (without the program) ask only for help, the version or
    nothing at all (the usage), before any ``--``."""
    args = list(args)
    if "--" in args:
        args = args[:args.index("--")]
    return not args or any(arg in _TEXT_ONLY for arg in args)


def run():
    """The console script (and ``python -m morph``): the handlers first, then the imports,
    then the command line. The library's modules are loaded here, where a signal still ends
    the process at once (a KeyboardInterrupt in the middle of an import may be swallowed by
    it), unless the command line asks only for text."""
    install()
    from .cli import main

    if not only_text(sys.argv[1:]):
        import morph

        for name in morph.__all__:
            getattr(morph, name)
    arm()
    try:
        status = main()
    except KeyboardInterrupt:  # before main's own handling starts (parsing the options)
        status = interrupted("interrupted while starting up")
    # The status is decided: a signal now must not turn into a traceback at exit.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return status
