"""An output folder that holds whole runs: a run's files land together or not at all.

A run writes its files into a staging folder inside the output folder
(`Run.path(name)`). When every file is written, `Run.commit` moves them into
place, each with an atomic `os.replace`, with SIGINT and SIGTERM held back
until the last one is in place. So an interrupted run (Ctrl-C, SIGTERM, an
exception) leaves the folder as it was, and a reader never sees half of one
run beside half of another. Files of other commands that share the folder
(report sections, summary.json entries) are merged by the caller, not replaced.
A staging folder left by a killed process (SIGKILL, power loss) is removed by
the next run.
"""

from __future__ import annotations

import os
import shutil
import signal
import time
from pathlib import Path

STAGING = ".staging-"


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

    id: this run's identifier (its start time and process id), which the files it
    writes can carry; started: its start, seconds since the epoch.
    """

    def __init__(self, out):
        self.out = writable_folder(out)
        self.started = time.time()
        self.id = time.strftime("%Y%m%dT%H%M%S", time.localtime(self.started)) + \
            f"-{os.getpid()}"
        self.staging = self.out / f"{STAGING}{os.getpid()}"
        self._outside = {}            # staged file -> its place outside the output folder
        self._remove = set()          # committed files this run replaces by nothing
        self.committed = False

    def __enter__(self) -> "Run":
        _remove_abandoned(self.out)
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
        if value is not None:                  # for the one line the CLI prints
            value.run_state = (f"the results in {self.out} are complete" if self.committed
                               else f"nothing of this run was written; {self.out} is as it was")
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
            final = writable_folder(name.parent, f"the folder {name.parent} of {name}") \
                / name.name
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

    def remove(self, name: str):
        """Delete the earlier run's file `name` at commit (this run has no such file)."""
        self._remove.add(name)

    def commit(self) -> list[Path]:
        """Move every staged file into place, remove what `remove` named; returns the final
        paths. SIGINT and SIGTERM wait until it is done."""
        held = {signal.SIGINT, signal.SIGTERM}
        old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            moved = []
            for src in sorted(p for p in self.staging.rglob("*") if p.is_file()):
                dst = self._outside.get(src)
                if dst is not None:      # maybe another file system: copy beside, then rename
                    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
                    shutil.copyfile(src, tmp)
                    src = tmp
                else:
                    dst = self.out / src.relative_to(self.staging)
                    dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
                moved.append(dst)
            for name in self._remove - {str(p.relative_to(self.out)) for p in moved
                                        if p.is_relative_to(self.out)}:
                (self.out / name).unlink(missing_ok=True)
            self.committed = True
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        return moved


def _remove_abandoned(out: Path):
    """Staging folders of processes that no longer exist."""
    for d in out.glob(f"{STAGING}*"):
        try:
            pid = int(d.name[len(STAGING):])
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except (ValueError, PermissionError):
            continue


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")
