"""An output folder that holds whole runs: one writer at a time, and a run's files land
together or not at all.

One writer: a run (or a sweep) takes the folder's lock (an flock on the folder, held for
the run's life, released by the kernel when its process dies, so a stale lock is never
in the way) before any work; a second run into the same folder waits for it, saying so.

Whole runs: a run writes its files into a staging folder inside the output folder
(`Run.path(name)`). `Run.commit` first checks that every destination can be replaced
(none is a directory or a file that cannot be written), then writes a journal of the
renames it is about to make (fsynced, made visible by one rename), makes them, and
deletes the journal; SIGINT and SIGTERM wait until it is done. An exception during the
renames puts the earlier files back (each was linked aside first). A process killed
during the renames (SIGKILL, power loss) leaves its journal: the next run into the
folder completes those renames before anything else, so the folder holds the whole new
run, or, killed before the journal existed, exactly the old one. Files of other commands
that share the folder (report sections, summary.json entries) are merged by the caller.
Ctrl-C and SIGTERM during a commit are recorded and acted on once it is done.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path

STAGING = ".staging-"
JOURNAL = ".journal-"
FILE_SUFFIXES = {".png", ".pdf", ".json", ".npz", ".mp4", ".gif", ".csv", ".md"}


def writable_folder(out, what: str | None = None) -> Path:
    """`out` created if needed and checked writable; ValueError naming it (or `what`)."""
    out = Path(out)
    what = what or f"the output folder {out}"
    if out.exists() and not out.is_dir():
        raise ValueError(f"cannot write to {what}: it is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"cannot write to {what}: {exc.strerror or exc}") from None
    return out


@contextlib.contextmanager
def folder_lock(out: Path, say=None):
    """Hold `out`'s lock (an flock on the folder itself: no file is left behind, and the
    kernel releases it when the process dies): wait, saying so once on stderr, while
    another process holds it."""
    say = say or (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as exc:
        raise ValueError(f"cannot lock {out}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            say(f"waiting: {out} is being written by another run (pid {_holder(fd)}); this "
                f"one starts when it ends (Ctrl-C to give up)")
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)                                   # releases the lock


def _holder(fd) -> str:
    """The pid holding an flock on the file of `fd`, from /proc/locks ("?" if unknown)."""
    st = os.fstat(fd)
    try:
        for line in Path("/proc/locks").read_text().splitlines():
            f = line.split()
            if len(f) > 5 and f[1] == "FLOCK" and f[5].rsplit(":", 1)[-1] == str(st.st_ino):
                return f[4]
    except OSError:
        pass
    return "?"


class Run:
    """Files of one run, staged in `out/.staging-<pid>` and moved into `out` by `commit`.

        with Run(out) as run:
            np.savez(run.path("trajectory.npz"), ...)
            run.commit()

    id: this run's identifier (its start time and process id), which the files it
    writes can carry; started: its start, seconds since the epoch.
    """

    def __init__(self, out, say=None):
        self.out = writable_folder(out).resolve()      # journals name absolute paths
        self.say = say
        self.started = time.time()
        self.id = time.strftime("%Y%m%dT%H%M%S", time.localtime(self.started)) + \
            f"-{os.getpid()}"
        self.staging = self.out / f"{STAGING}{os.getpid()}"
        self._outside = {}            # staged file -> its place outside the output folder
        self._remove = set()          # committed files this run replaces by nothing
        self._aside = {}              # committed file -> where it is set aside at commit
        self.committed = False

    def __enter__(self) -> "Run":
        self._lock = folder_lock(self.out, self.say)
        self._lock.__enter__()
        try:
            try:
                recover(self.out)
            except OSError as exc:
                raise ValueError(f"cannot complete the commit an earlier run left in "
                                 f"{self.out}: {exc.strerror or exc}") from None
            check_in_the_way(self.out)
            self.staging.mkdir()
        except BaseException:
            self._lock.__exit__(None, None, None)
            raise
        self._previous = signal.getsignal(signal.SIGTERM)
        if self._previous in (signal.SIG_DFL, None):     # SIGTERM ends the run like Ctrl-C
            signal.signal(signal.SIGTERM, raise_interrupt)
        return self

    def __exit__(self, kind, value, tb):
        if self._previous in (signal.SIG_DFL, None):
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
        shutil.rmtree(self.staging, ignore_errors=True)
        self._lock.__exit__(None, None, None)
        if value is not None:                  # for the one line the CLI prints
            value.run_state = (f"the results in {self.out} are complete" if self.committed
                               else f"nothing of this run was written; {self.out} is as it was")
        return False

    def _committed(self):
        self.committed = True
        LEFT.append(f"the results in {self.out} are complete")   # for a later interruption

    def path(self, name) -> Path:
        """Where to write `name` during the run: a path relative to the output folder, or
        an absolute path anywhere (a video the user placed elsewhere; its folder is
        checked now, and the file moved there by `commit`)."""
        name = Path(name)
        if not name.is_absolute() and ".." in name.parts:
            raise ValueError(f"a run's file must stay inside its folder, got {name}")
        try:
            name = name.resolve().relative_to(self.out) if name.is_absolute() else name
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
        """The committed file `name` of an earlier run (to merge with); a file set aside
        is not there."""
        if name in self._aside:
            return self.staging / ".absent" / name
        return self.out / name

    def remove(self, name: str):
        """Delete the earlier run's file `name` at commit (this run has no such file)."""
        self._remove.add(name)

    def set_aside(self, name: str) -> str:
        """Keep the committed file `name` (unreadable, say) as `name.corrupt-<time>` at
        commit, and treat it as absent until then; returns the name it will have."""
        kept = f"{name}.corrupt-{time.strftime('%Y%m%dT%H%M%S', time.localtime(self.started))}"
        self._aside[name] = kept
        return kept

    def commit(self) -> list[Path]:
        """Move every staged file into place, remove what `remove` named, all or nothing;
        returns the final paths. Ctrl-C and SIGTERM wait until it is done (whichever
        thread the kernel hands them to). ValueError naming a destination that cannot be
        replaced, with the folder as it was."""
        check_interrupted()            # one Python could not raise: this run does not land
        with _signals_held():
            moves = []
            for src in sorted(p for p in self.staging.rglob("*") if p.is_file()):
                moves.append((src, self._outside.get(src) or
                              self.out / src.relative_to(self.staging)))
            placed = {d for _, d in moves}
            removals = [self.out / n for n in sorted(self._remove) if self.out / n not in placed]
            removals += [self.out / a for a in self._aside if self.out / a not in placed]
            for _, dst in moves:
                check_replaceable(dst)
            kept, copies = [], []
            try:
                for name, aside in self._aside.items():    # the old file, linked aside
                    if os.path.lexists(self.out / name):
                        _link_or_copy(self.out / name, self.out / aside)
                        kept.append(self.out / aside)
                for i, (src, dst) in enumerate(moves):
                    if src in self._outside:   # maybe another file system: copy beside first
                        tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
                        copies.append(tmp)     # removed below, however far the copy got
                        try:
                            shutil.copyfile(src, tmp)
                        except OSError as exc:     # a full disk there, say
                            raise ValueError(f"cannot write {dst}: {exc.strerror or exc}; "
                                             f"{self.out} and {dst.parent} are as they "
                                             f"were") from None
                        moves[i] = (tmp, dst)
                for src, _ in moves:
                    _fsync(src)
                _apply(self.out, moves, removals)
            except BaseException:
                for p in kept:
                    p.unlink(missing_ok=True)
                raise
            finally:
                for tmp in copies:
                    tmp.unlink(missing_ok=True)
            self._committed()
            return [dst for _, dst in moves]


@contextlib.contextmanager
def _signals_held():
    """SIGINT and SIGTERM recorded, not acted on, until the block ends; then the first one
    acts as it would have (a handler that raises, raises here)."""
    got = []
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in previous:
        signal.signal(s, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if got:
            h = previous[got[0]]
            if callable(h):
                h(got[0], None)
            elif h == signal.SIG_DFL:
                signal.raise_signal(got[0])


def _link_or_copy(src: Path, dst: Path):
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:                          # another file system, or no hard links there
        shutil.copy2(src, dst, follow_symlinks=False)


def _write_journal(out: Path, data: dict):
    """The journal, made visible by one rename once it is on disk."""
    tmp = out / f".{JOURNAL}{os.getpid()}.tmp"
    tmp.write_text(json.dumps(data))
    _fsync(tmp)
    os.replace(tmp, out / f"{JOURNAL}{os.getpid()}")
    _fsync(out)


def _apply(out: Path, moves, removals):
    """The renames and removals, journaled first. Each replaced file is linked aside
    beside itself; on an exception the journal turns into one that restores them, the
    folder is put back, and a ValueError names the file."""
    journal = out / f"{JOURNAL}{os.getpid()}"
    _write_journal(out, {"moves": [[str(s), str(d)] for s, d in moves],
                         "remove": [str(r) for r in removals]})
    done, saved = [], {}
    try:
        for src, dst in moves + [(None, r) for r in removals]:
            if os.path.lexists(dst) and not dst.is_dir():
                saved[dst] = dst.with_name(f".{dst.name}.{os.getpid()}.before")
                _link_or_copy(dst, saved[dst])
            if src is None:
                dst.unlink(missing_ok=True)
            else:
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
            done.append(dst)
    except BaseException as exc:
        _write_journal(out, {"restore": [[str(saved[d]), str(d)] for d in done if d in saved],
                             "unlink": [str(d) for d in done if d not in saved]})
        _restore(out, [(saved[d], d) for d in done if d in saved],
                 [d for d in done if d not in saved])
        for b in saved.values():
            b.unlink(missing_ok=True)
        journal.unlink(missing_ok=True)
        if not isinstance(exc, OSError):
            raise
        raise ValueError(f"cannot write {exc.filename or out}: {exc.strerror or exc}; "
                         f"{out} is as it was") from None
    for folder in {d.parent for d in done} | {out}:
        _fsync(folder)
    journal.unlink()
    for b in saved.values():
        b.unlink(missing_ok=True)
    _fsync(out)


def _restore(out: Path, restore, unlink):
    for backup, dst in restore:
        if os.path.lexists(backup):
            os.replace(backup, dst)
    for d in unlink:
        Path(d).unlink(missing_ok=True)
    _fsync(out)


def recover(out: Path):
    """Complete the commits that a killed process journaled (its renames made, its
    removals done), or finish putting a folder back when it was killed while restoring
    one; then remove the staging folders and leftovers of runs that no longer run. Called
    with the folder's lock held, so no other writer is at work."""
    for journal in sorted(out.glob(f"{JOURNAL}*")):
        try:
            data = json.loads(journal.read_text())
            moves, removals = data.get("moves", []), data.get("remove", [])
            restore, unlink = data.get("restore", []), data.get("unlink", [])
        except (OSError, ValueError, AttributeError):
            journal.unlink(missing_ok=True)            # not one we finished writing
            continue
        folders = {out}
        for src, dst in moves:
            if Path(src).exists():
                Path(dst).parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
            folders.add(Path(dst).parent)
        for r in removals:
            Path(r).unlink(missing_ok=True)
        _restore(out, [(Path(b), Path(d)) for b, d in restore], unlink)
        for folder in folders:
            if folder.is_dir():
                _fsync(folder)
        journal.unlink()
        _fsync(out)
    leftovers = list(out.glob(f"{STAGING}*")) + list(out.glob(f".{JOURNAL}*.tmp")) + \
        [p for p in out.rglob(".*.before") if p.is_file()]
    for leftover in leftovers:
        if leftover.is_dir():
            shutil.rmtree(leftover, ignore_errors=True)
        else:
            leftover.unlink(missing_ok=True)


def check_in_the_way(out: Path):
    """ValueError, before any work, for what would stop a commit into `out`: a folder
    where a file of a run goes (a name with a file's suffix), report_sections as a file,
    or a file the run may replace that cannot be written."""
    sections = out / "report_sections"
    if sections.exists() and not sections.is_dir():
        raise ValueError(f"{sections} is a file where the report's sections go; move it "
                         f"away or choose another --out")
    candidates = list(out.iterdir()) + (list(sections.iterdir()) if sections.is_dir() else [])
    for p in candidates:
        if p.name.startswith("."):
            continue
        if p.is_dir() and p.suffix in FILE_SUFFIXES:
            raise ValueError(f"{p} is a folder where a run writes a file; move it away or "
                             f"choose another --out")
        if p.is_file() and p.suffix in FILE_SUFFIXES:
            check_replaceable(p)


def replace_whole(path: Path, write, mode="w", **kwargs):
    """`path` replaced by what write(fh) writes to a temporary file beside it (open(tmp,
    mode, **kwargs)), in one rename: an error or an interruption leaves the old file and
    no temporary one. For a file written outside a `Run` (a sweep's table and page)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, mode, **kwargs) as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def check_replaceable(dst: Path):
    """ValueError unless a rename can put a new file at `dst`."""
    if dst.is_dir():
        raise ValueError(f"{dst} is a folder where a file goes; move it away or choose "
                         f"another --out")
    if dst.is_file():
        try:
            os.close(os.open(dst, os.O_WRONLY))       # immutable or read-only: refused
        except OSError as exc:
            raise ValueError(f"cannot replace {dst}: {exc.strerror or exc}; the folder is "
                             f"as it was") from None


def _fsync(path: Path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


INTERRUPTS: list = []   # the signals `raise_interrupt` has acted on in this process
LOST: list = []         # those whose KeyboardInterrupt Python could not raise (`lost`)
LEFT: list = []         # what the command has left so far, for the line of an interruption


def raise_interrupt(signum, frame):
    """A signal handler: Ctrl-C and SIGTERM end a run alike, as a KeyboardInterrupt, and are
    remembered in INTERRUPTS (numba can turn the exception into an error of its own when it
    lands in its dispatcher; `appkit.cli.run` still knows it was an interruption)."""
    INTERRUPTS.append(signum)
    raise KeyboardInterrupt(f"signal {signum}")


def lost(unraisable) -> bool:
    """Whether `unraisable` (what `sys.unraisablehook` gets) is a Ctrl-C or SIGTERM that
    landed in a finalizer or a weakref callback, where Python prints "Exception ignored in"
    and goes on; it is recorded, and `check_interrupted` raises it at the next checkpoint."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt):
        LOST.append(unraisable.exc_value)
        return True
    return False


def check_interrupted():
    """Raise the interruption `lost` recorded, if any (a checkpoint: before a commit, after
    each task of a sweep, when a command ends)."""
    if LOST:
        exc = LOST[0]
        LOST.clear()
        raise KeyboardInterrupt(*exc.args)


def left() -> str:
    """What an interruption now leaves, in words: the last state recorded in LEFT (a
    committed run, a sweep's table), else that nothing was written."""
    return LEFT[-1] if LEFT else "nothing was written"
