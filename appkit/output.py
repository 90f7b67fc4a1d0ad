"""An output folder that is written completely or not at all.

A run writes its files into a staging folder inside the output folder
(`Run.path(name)`); when the run ends well, `Run.commit` moves them into place
one by one (each `os.replace` atomic), so an interrupted run (Ctrl-C, SIGTERM,
an exception) leaves the folder as it was. Files of other commands that share
the folder (report sections, summary.json keys) are merged, not replaced.
"""

from __future__ import annotations

import os
import shutil
import signal
from pathlib import Path


def writable_folder(out, what: str | None = None) -> Path:
    """`out` created if needed and checked writable; ValueError naming it (or `what`)."""
    out = Path(out)
    what = what or f"the output folder {out}"
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"cannot write to {what}: {exc.strerror or exc}") from None
    return out


class Run:
    """Files of one run, staged in `out/.staging-<pid>` and moved into `out` by `commit`.

        with Run(out) as run:
            np.savez(run.path("trajectory.npz"), ...)
            run.commit()
    """

    def __init__(self, out):
        self.out = writable_folder(out)
        self.staging = self.out / f".staging-{os.getpid()}"
        self._outside = {}            # staged file -> its place outside the output folder
        self._committed = False

    def __enter__(self) -> "Run":
        shutil.rmtree(self.staging, ignore_errors=True)
        self.staging.mkdir()
        self._previous = signal.getsignal(signal.SIGTERM)
        if self._previous in (signal.SIG_DFL, None):     # SIGTERM ends the run like Ctrl-C
            signal.signal(signal.SIGTERM, _raise_interrupt)
        return self

    def __exit__(self, kind, value, tb):
        if self._previous in (signal.SIG_DFL, None):
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
        shutil.rmtree(self.staging, ignore_errors=True)
        return False

    def path(self, name) -> Path:
        """Where to write `name` during the run: a path relative to the output folder, or
        an absolute path anywhere (a video the user placed elsewhere; its folder is
        checked now, and the file moved there by `commit`)."""
        name = Path(name)
        try:
            name = name.resolve().relative_to(self.out.resolve()) if name.is_absolute() \
                else name
        except ValueError:                             # outside the output folder
            final = writable_folder(name.parent, f"the folder {name.parent} of {name}") / name.name
            p = self.staging / ".outside" / f"{len(self._outside)}-{name.name}"
            p.parent.mkdir(parents=True, exist_ok=True)
            self._outside[p] = final
            return p
        p = self.staging / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def existing(self, name: str) -> Path:
        """The committed file `name` of an earlier run (to merge with)."""
        return self.out / name

    def commit(self) -> list[Path]:
        """Move every staged file into the output folder; returns their final paths."""
        moved = []
        for src in sorted(p for p in self.staging.rglob("*") if p.is_file()):
            dst = self._outside.get(src)
            if dst is not None:          # maybe another file system: copy beside, then rename
                tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
                shutil.copyfile(src, tmp)
                src = tmp
            else:
                dst = self.out / src.relative_to(self.staging)
                dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
            moved.append(dst)
        self._committed = True
        return moved


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")
