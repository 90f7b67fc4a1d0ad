"""The skeleton the command lines share: common options, one-line errors, the backend.

    def main(argv=None):
        return cli.run(parser(), body, argv)

`run` parses, sets matplotlib's backend (Agg unless --show), tunes the allocator, calls
`body(args)`, and turns what a user can cause (ValueError, OSError, MemoryError, Ctrl-C
or SIGTERM) into one line on stderr and an exit code: 2 for a bad setting or file, 130
for an interruption. --debug shows the traceback instead.
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
from pathlib import Path

from .output import INTERRUPTS, raise_interrupt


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
    previous = signal.getsignal(signal.SIGTERM)
    ours = previous in (signal.SIG_DFL, None) or getattr(previous, "__qualname__", "") \
        .startswith("early_signals")
    if ours:                                         # SIGTERM ends a command like Ctrl-C
        INTERRUPTS.clear()
        signal.signal(signal.SIGTERM, raise_interrupt)
        signal.signal(signal.SIGINT, raise_interrupt)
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
            return body(args) or 0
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
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.signal(signal.SIGINT, signal.default_int_handler)


def early_signals():
    """Ctrl-C and SIGTERM while an app's modules are still importing (before `run` takes
    them over): one line and exit 130, nothing having been written."""
    def stop(signum, frame):
        os.write(2, b"interrupted: nothing was written\n")
        os._exit(130)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)


def entry(main) -> int:
    """An app's `__main__` exit code: main()'s, and 130 for a Ctrl-C or SIGTERM that comes
    before or after `run` catches them (while the imports run, at exit)."""
    try:
        code = main()
    except KeyboardInterrupt:
        print("interrupted: nothing was written", file=sys.stderr)
        return 130
    for sig in (signal.SIGINT, signal.SIGTERM):      # during the interpreter's shutdown
        signal.signal(sig, lambda signum, frame: os._exit(130))
    return code


def _one_line(exc) -> tuple[int, str]:
    if isinstance(exc, KeyboardInterrupt):
        return 130, f"interrupted: {getattr(exc, 'run_state', None) or 'nothing was written'}"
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
