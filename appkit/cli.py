"""The skeleton the command lines share: common options, one-line errors, the backend.

    def main(argv=None):
        return cli.run(parser(), body, argv)

`run` parses, sets matplotlib's backend (Agg unless --show), tunes the allocator, calls
`body(args)`, and turns what a user can cause (ValueError, OSError, MemoryError, Ctrl-C
or SIGTERM) into one line on stderr and an exit code: 2 for a bad setting or file, 130
for an interruption. --debug shows the traceback instead.

An interruption is one line and exit code 130 whenever it comes: while the app's modules
import and after `run`, until the process is gone (`early_signals`, `entry`), the line
saying what the command had left (`appkit.output.left`: nothing, a committed run, a
sweep's table); during `run`, also when it lands where Python cannot raise it (a
finalizer: `appkit.output.lost`), at the next checkpoint.
"""

from __future__ import annotations

import argparse
import atexit
import os
import shlex
import signal
import sys
from pathlib import Path

from .output import INTERRUPTS, LEFT, LOST, check_interrupted, left, lost, raise_interrupt


def folder(text: str) -> Path:
    """An --out value: a folder name, not empty."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must name a folder, got ''")
    return Path(text)


def add_common(ap: argparse.ArgumentParser, out_default="results",
               show_help="also open the figures in windows"):
    """--config, --set, --out, --show and --debug, the options of every command."""
    ap.add_argument("--config", type=Path, help="TOML file overriding the defaults")
    ap.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                    help="override one setting (repeatable; after --config); VALUE in "
                         "TOML syntax: 400, 0.02, [5, 3, 2], \"rk4\"")
    ap.add_argument("--out", type=folder, default=Path(out_default),
                    help=f"output folder (default {out_default}/)")
    ap.add_argument("--show", action="store_true", help=show_help)
    add_debug(ap)


def add_debug(ap: argparse.ArgumentParser):
    ap.add_argument("--debug", action="store_true",
                    help="show the traceback of an error instead of one line")


def run(ap: argparse.ArgumentParser, body, argv=None, backend=True) -> int:
    """Parse `argv`, run `body(args)`; one line on stderr and an exit code for what a user
    can cause. backend: set matplotlib's backend and tune the allocator first."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = argparse.Namespace(debug="--debug" in argv)
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    ours = previous[signal.SIGTERM] in (signal.SIG_DFL, None, _stop)
    hook = sys.unraisablehook
    if ours:                                         # SIGTERM ends a command like Ctrl-C
        for record in (INTERRUPTS, LOST, LEFT):
            record.clear()
        signal.signal(signal.SIGTERM, raise_interrupt)
        signal.signal(signal.SIGINT, raise_interrupt)
        # a Ctrl-C Python cannot raise is kept for later (`lost`); a finalizer that fails
        # while an interruption unwinds (an object it left half-built, as pyparsing's
        # Forward while matplotlib imports) says nothing: the one line says it all
        sys.unraisablehook = lambda u: lost(u) or bool(INTERRUPTS) or hook(u)
    try:
        try:
            args = ap.parse_args(argv)
            args.command = f"{ap.prog} {shlex.join(argv)}".strip()
            if backend:
                import matplotlib
                if not getattr(args, "show", False):
                    matplotlib.use("Agg")
                from core_ddp.allocator import tune_allocator
                tune_allocator()   # fewer page faults per solver iteration (allocator.py)
            code = body(args) or 0
            check_interrupted()
            return code
        except Exception as exc:
            interrupt = interruption(exc)
            if interrupt is None:
                raise
            raise interrupt from None
    except (ValueError, OSError, MemoryError, KeyboardInterrupt) as exc:
        if getattr(args, "debug", False) and not isinstance(exc, KeyboardInterrupt):
            raise
        code, line = _one_line(exc)
        print(line, file=sys.stderr)
        return code
    finally:
        if ours:
            sys.unraisablehook = hook
            for sig, handler in previous.items():   # _stop after an app's run
                signal.signal(sig, signal.SIG_DFL if handler is None else handler)


def early_signals():
    """Ctrl-C and SIGTERM outside `run`, from now until the process is gone: one line and
    exit 130 (`_stop`). Called by an app's `__main__` before its heavy imports."""
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    atexit.register(_leave)      # the first registered: the last to run


_EXIT: list = []     # the exit code `entry` returns, for `_leave`


def entry(main) -> int:
    """An app's `__main__` exit code: main()'s, and 130 for a Ctrl-C or SIGTERM that comes
    before or after `run` catches them (while the imports run, at exit)."""
    try:
        code = main()
    except KeyboardInterrupt:                 # between run's end and here: rare
        print(f"interrupted: {left()}", file=sys.stderr)
        code = 130
    for sig in (signal.SIGINT, signal.SIGTERM):      # an app without early_signals too
        signal.signal(sig, _stop)
    _EXIT[:] = [code]
    return code


def _stop(signum, frame):
    """Ctrl-C or SIGTERM outside `run`: what the command left, in one line, and exit 130."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()        # what it printed before (a pipe holds it in a buffer)
        except Exception:         # noqa: BLE001 (a closed pipe, a print cut in half)
            pass
    os.write(2, f"interrupted: {left()}\n".encode())
    os._exit(130)


def _leave():
    """The interpreter's last exit function (after Dask's and multiprocessing's): the exit
    code, without the finalization after it, which resets every signal handler to the
    default (a Ctrl-C or SIGTERM there killed the process silently, exit -2 or -15) and
    only frees memory."""
    if not _EXIT:
        return
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:         # noqa: BLE001 (a closed pipe)
            pass
    code = _EXIT[0]
    os._exit(code if isinstance(code, int) else 1)


def _one_line(exc) -> tuple[int, str]:
    if isinstance(exc, KeyboardInterrupt):
        return 130, f"interrupted: {getattr(exc, 'run_state', None) or left()}"
    if isinstance(exc, MemoryError):
        return 2, (f"error: out of memory{f' ({exc})' if str(exc) else ''}; a smaller horizon "
                   f"or fewer steps would fit")
    if isinstance(exc, OSError):
        where = f": {exc.filename}" if exc.filename else ""
        return 2, f"error: {exc.strerror or exc}{where}"
    return 2, f"error: {exc}"


def interruption(exc: BaseException) -> KeyboardInterrupt | None:
    """The interruption `exc` stands for: itself when a KeyboardInterrupt; a new one with its
    run_state when a KeyboardInterrupt is among its causes or a Ctrl-C or SIGTERM came
    first (numba wraps Ctrl-C in a SystemError, or raises its own error in its place when it
    lands in its dispatcher); None for any other error."""
    if isinstance(exc, KeyboardInterrupt):
        return exc
    if not (INTERRUPTS or _interrupted(exc)):
        return None
    interrupt = KeyboardInterrupt()
    interrupt.run_state = getattr(exc, "run_state", None)
    return interrupt


def _interrupted(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is among the causes of `exc`."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False
