"""The skeleton both command lines share: common options, one-line errors, the backend.

    def main(argv=None):
        return cli.run(parser(), body, argv)

`run` parses, sets matplotlib's backend (Agg unless --show), tunes the allocator, calls
`body(args)`, and turns what a user can cause (ValueError, OSError, Ctrl-C) into one line
on stderr and an exit code: 2 for a bad setting, 130 for an interruption.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_common(ap: argparse.ArgumentParser, out_default="results",
               show_help="also open the figures in windows"):
    """--config, --set, --out and --show, the options of every command."""
    ap.add_argument("--config", type=Path, help="TOML file overriding the defaults")
    ap.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                    help="override one setting (repeatable; after --config), e.g. "
                         "--set part1.N=400")
    ap.add_argument("--out", type=Path, default=Path(out_default),
                    help=f"output folder (default {out_default}/)")
    ap.add_argument("--show", action="store_true", help=show_help)


def run(ap: argparse.ArgumentParser, body, argv=None) -> int:
    args = ap.parse_args(argv)
    import matplotlib
    if not getattr(args, "show", False):
        matplotlib.use("Agg")
    from core_ddp.allocator import tune_allocator
    tune_allocator()           # fewer page faults per solver iteration (core_ddp/allocator.py)
    try:
        try:
            return body(args) or 0
        except SystemError as exc:     # Ctrl-C inside a numba kernel arrives wrapped
            if _interrupted(exc):
                raise KeyboardInterrupt from None
            raise
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc.strerror or exc}{f': {exc.filename}' if exc.filename else ''}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: nothing of this run was written", file=sys.stderr)
        return 130


def _interrupted(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is among the causes of `exc`."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False
