"""Robustness sweeps: a grid of settings times a number of seeds, every run one task on
Dask distributed, one row per run in a CSV table written as tasks finish.

    python -m <app> sweep SPEC.toml [--out DIR] [--workers N | --scheduler ADDRESS
        [--connect-timeout SECONDS]]

An app serves sweeps through a task module (a `SweepTask`: its runs, seed key, metrics,
success bounds, figure panels, and load / run_one / warm), named by its import path so
that every worker process imports it. A spec (TOML):

    run = "..."                            # one of the task's RUNS
    seeds = 100                            # seeds 0..99 per cell, or a list [3, 7, 11]
    [set]                                  # settings of every cell
    "section.key" = 400
    [grid]                                 # every combination is one cell
    "section.other" = [0.9, 1.0, 1.1, 1.2]
    [success]                              # what "works" means (default: the task's own)
    final_position_error_m = 0.02          # an upper bound (LOWER_BOUNDS: a lower bound)

Each task is a pure function of (settings, seed), `run_task`, that returns one row and
never raises (an exception is recorded in the row's `error` column). Results are CSV
(`rows.csv`): one line appended and flushed per finished task, so an interruption loses
at most the line being written (a partial last line is dropped when read), and a re-run
of the same spec skips the tasks already there; at the end the table is rewritten in
(cell, seed) order, so the same spec gives the same rows whatever the number of
workers, apart from the measured times after the `error` column and `worker`. CSV
over Parquet: appending a line is atomic enough for resuming, floats written with
`repr` read back bit for bit, and the table opens anywhere.

The engine is Dask distributed: by default a `LocalCluster` with one single-threaded
worker process per core; `--scheduler tcp://host:8786` uses a running cluster (a
`dask scheduler` with `dask worker`s, dask-jobqueue, Kubernetes) whose workers have
this project installed. A worker that dies mid-task loses nothing: the scheduler runs
its tasks again elsewhere, and a task's row is written once, when its result arrives.
"""

from __future__ import annotations

import csv
import hashlib
import importlib
import itertools
import json
import math
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

from .output import LEFT, check_interrupted, replace_whole

SPEC_KEYS = ("run", "seeds", "set", "grid", "success")
ROWS = "rows.csv"
OUTPUTS = (ROWS, "cells.csv", "sweep.png", "sweep.pdf")     # the files a sweep writes
MAX_TASKS = 100_000      # runs in one sweep: a spec asking for more is refused, named


@runtime_checkable
class SweepTask(Protocol):
    """What an app's task module declares (module-level names), for `read_spec` and the
    workers. A run is a pure function of (settings, seed): `run_one(load(overrides, run),
    run)` returns one row of metrics."""

    RUNS: tuple              # the runs a spec may name; the first is the default
    SEED_KEY: str            # "section.key" that the seeds set
    METRICS: dict            # {run: (metric, ...)}: the row's columns, deterministic
    TIMINGS: tuple           # measured columns (they differ from run to run)
    SUCCESS: dict            # {run: {metric: bound}}: what "works" means by default
    LOWER_BOUNDS: tuple      # metrics whose bound is a lower bound (the rest: upper)
    PANELS: tuple            # the page's panels: (title, [(column, scale, axis label,
    #                          legend name or None, colour or None), ...])

    def load(self, overrides: dict, run: str):
        """The checked config of one cell; ValueError naming a bad key or value."""

    def run_one(self, cfg, run: str) -> dict:
        """The metrics of one run."""

    def warm(self) -> float:
        """A short run that loads the compiled code (every worker, before any task)."""


def task_module(app: str) -> SweepTask:
    """The app's task module `app` (an import path), checked against `SweepTask`."""
    module = importlib.import_module(app)
    if not isinstance(module, SweepTask):
        missing = [name for name in ("RUNS", "SEED_KEY", "METRICS", "TIMINGS", "SUCCESS",
                                     "LOWER_BOUNDS", "PANELS", "load", "run_one", "warm")
                   if not hasattr(module, name)]
        raise TypeError(f"{app} is not a sweep task: it lacks {', '.join(missing)}")
    return module


@dataclass(frozen=True)
class Task:
    id: str            # a hash of (app, run, overrides): the row's key for resuming
    cell: int
    seed: int
    overrides: dict
    values: dict       # {"section.key": value} of the cell's grid keys


@dataclass(frozen=True)
class Spec:
    app: str           # the import path of the app's task module (a `SweepTask`)
    run: str
    seeds: tuple
    fixed: dict        # {"section.key": value}
    grid: dict         # {"section.key": (values, ...)}
    success: dict      # {metric: bound}
    source: str

    @property
    def module(self) -> SweepTask:
        return task_module(self.app)

    def cells(self) -> list[dict]:
        """Every combination of the grid, in order: [{"section.key": value}]."""
        keys = list(self.grid)
        return [dict(zip(keys, values)) for values in itertools.product(*self.grid.values())]

    def overrides(self, cell: dict, seed: int) -> dict:
        """{section: {key: value}} of one run: [set], the cell, the seed."""
        out: dict = {}
        for dotted, value in {**self.fixed, **cell, self.module.SEED_KEY: seed}.items():
            section, key = dotted.split(".", 1)
            out.setdefault(section, {})[key] = value
        return out

    def tasks(self) -> list[Task]:
        out = []
        for i, cell in enumerate(self.cells()):
            for seed in self.seeds:
                ov = self.overrides(cell, seed)
                text = json.dumps([self.app, self.run, ov], sort_keys=True)
                out.append(Task(hashlib.sha1(text.encode()).hexdigest()[:16], i, seed, ov,
                                cell))
        return out

    def columns(self) -> list[str]:
        """The table's columns: the same values whatever ran them up to "error"; measured
        times and the worker after it."""
        return (["task", "cell", "seed"] + list(self.grid) + list(self.module.METRICS[self.run])
                + ["success", "error"] + list(self.module.TIMINGS) + ["wall_s", "worker"])


def read_spec(path, app: str) -> Spec:
    """The spec at `path` for the task module `app`, every value checked and every cell's
    settings loaded (so a bad key or value is refused, named, before any task starts)."""
    from .settings import read_toml
    data = read_toml(path)
    src = str(path)
    unknown = sorted(set(data) - set(SPEC_KEYS))
    if unknown:
        raise ValueError(f"{src}: unknown key {unknown[0]!r} (a spec has {', '.join(SPEC_KEYS)})")
    module = task_module(app)
    run = data.get("run", module.RUNS[0])
    if run not in module.RUNS:
        raise ValueError(f"{src}: run must be one of {module.RUNS}, got {run!r}")
    seeds = data.get("seeds", 1)
    if isinstance(seeds, bool) or not (
            isinstance(seeds, int) and seeds > 0 or isinstance(seeds, list) and seeds and all(
                isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise ValueError(f"{src}: seeds must be a positive number of seeds or a non-empty "
                         f"list of integers >= 0, got {seeds!r}")
    fixed, grid = _flat(data.get("set", {}), f"{src} [set]"), \
        _flat(data.get("grid", {}), f"{src} [grid]")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{src} [grid] {key!r} must be a non-empty list of values, got "
                             f"{values!r}")
    n_seeds = seeds if isinstance(seeds, int) else len(set(seeds))
    n_cells = math.prod(len(v) for v in grid.values())
    if n_seeds * n_cells > MAX_TASKS:
        raise ValueError(f"{src}: {n_cells} cells of [grid] x {n_seeds} seeds = "
                         f"{n_seeds * n_cells} runs, more than a sweep takes ({MAX_TASKS}); "
                         f"fewer seeds or a smaller [grid]")
    seeds = tuple(range(seeds)) if isinstance(seeds, int) else tuple(dict.fromkeys(seeds))
    grid = {k: tuple(v) for k, v in grid.items()}
    if module.SEED_KEY in fixed or module.SEED_KEY in grid:
        raise ValueError(f"{src}: {module.SEED_KEY} is set by seeds, not by [set] or [grid]")
    success = dict(module.SUCCESS[run])
    for key, bound in data.get("success", {}).items():
        if key not in module.METRICS[run]:
            raise ValueError(f"{src} [success] {key!r} is not a metric of {run} (one of "
                             f"{', '.join(module.METRICS[run])})")
        if isinstance(bound, bool) or not isinstance(bound, (int, float)) or \
                not math.isfinite(bound):
            raise ValueError(f"{src} [success] {key} must be a finite number, got {bound!r}")
        success[key] = bound
    spec = Spec(app, run, seeds, fixed, grid, success, src)
    for cell in spec.cells():
        try:
            module.load(spec.overrides(cell, seeds[0]), run)
        except ValueError as exc:
            where = ", ".join(f"{k} = {v!r}" for k, v in cell.items()) or "every cell"
            raise ValueError(f"{src} ({where}): {exc}") from None
    return spec


def _flat(table, where) -> dict:
    """{"section.key": value} from a TOML table with dotted keys (quoted or nested)."""
    if not isinstance(table, dict):
        raise ValueError(f"{where} must be a table of \"section.key\" = value")
    out = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update({f"{k}.{kk}": vv for kk, vv in v.items()})
        else:
            out[k] = v
    for k in out:
        if k.count(".") != 1:
            raise ValueError(f"{where}: {k!r} must be section.key")
    return out


# ---- one task ----------------------------------------------------------------------------
def run_task(app: str, run: str, overrides: dict) -> dict:
    """The row of one run: its metrics, or the exception's message in `error`; wall_s and
    the worker that ran it. Never raises."""
    t0 = time.perf_counter()
    module = task_module(app)
    try:
        row, error = module.run_one(module.load(overrides, run), run), ""
    except Exception as exc:                                   # recorded, not raised
        row, error = {}, f"{type(exc).__name__}: {exc}"
    return {**row, "error": error, "wall_s": time.perf_counter() - t0, "worker": _worker()}


def _worker() -> str:
    try:
        from distributed import get_worker
        w = get_worker()
        return f"{w.name}@{socket.gethostname()}:{os.getpid()}"
    except (ImportError, ValueError):
        return f"serial@{socket.gethostname()}:{os.getpid()}"


def succeeded(row: dict, success: dict, lower=()) -> bool:
    """Every bound of `success` holds for the row's metrics (no error, nothing missing)."""
    if row.get("error"):
        return False
    for key, bound in success.items():
        value = row.get(key)
        if value is None or value == "" or (isinstance(value, float) and math.isnan(value)):
            return False
        value = float(value)
        if not (value > bound if key in lower else value <= bound):
            return False
    return True


# ---- the table -----------------------------------------------------------------------------
def _cell_text(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return repr(value)                 # shortest text that reads back bit for bit
    return json.dumps(value) if isinstance(value, (list, dict)) else str(value)


def read_rows(path: Path, columns: list[str]) -> dict:
    """{task id: row} of the complete lines of an existing table (a partial last line is
    dropped); ValueError naming the file (and the line) for a table of other columns, one
    that is not UTF-8 text or a row whose cell, seed or success is not one of a sweep's."""
    if not path.exists() and not path.is_symlink():
        return {}
    if path.is_dir():
        raise ValueError(f"{path} is a folder where the sweep's table goes; move it away or "
                         f"choose another --out")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            lines = fh.read().splitlines(keepends=True)
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path} is not a sweep's table (not UTF-8 text: byte "
                         f"{exc.start}); move it away or choose another --out") from None
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not lines:
        return {}
    try:
        header = next(csv.reader([lines[0]]))
    except csv.Error:
        header = None
    if header != columns:
        raise ValueError(f"{path} holds another sweep's columns; move it away or choose "
                         f"another --out")
    rows = {}
    for number, line in enumerate(lines[1:], start=2):
        if not line.endswith("\n"):
            break                                       # cut off by an interruption
        try:
            values = next(csv.reader([line]))
        except csv.Error as exc:                        # a field beyond csv's limit
            raise ValueError(f"{path}, line {number}: not a row of a sweep's table ({exc}); "
                             f"move the file away or choose another --out") from None
        if len(values) != len(columns):
            continue
        row = dict(zip(columns, values))
        if not (row["cell"].isdigit() and row["seed"].isdigit() and
                row["success"] in ("true", "false")):
            raise ValueError(f"{path}, line {number}: not a row of a sweep's table (cell "
                             f"{row['cell']!r}, seed {row['seed']!r}, success "
                             f"{row['success']!r}); move the file away or choose another "
                             f"--out")
        rows[values[0]] = row
    return rows


class Table:
    """rows.csv, appended to and flushed line by line; `finish` rewrites it in order."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = path, columns
        self.rows = read_rows(path, columns)
        self._rewrite(sorted(self.rows.values(), key=_order))     # drop a partial last line
        self.fh = open(path, "a", newline="")
        self.writer = csv.writer(self.fh)

    def add(self, task: Task, spec: Spec, result: dict):
        row = {"task": task.id, "cell": task.cell, "seed": task.seed, **task.values, **result}
        row["success"] = succeeded(row, spec.success, spec.module.LOWER_BOUNDS)
        text = {c: _cell_text(row.get(c, "")) for c in self.columns}
        self.writer.writerow([text[c] for c in self.columns])
        self.fh.flush()
        self.rows[task.id] = text
        check_interrupted()            # one Python could not raise: the sweep stops here

    def finish(self):
        self.fh.close()
        self._rewrite(sorted(self.rows.values(), key=_order))

    def _rewrite(self, rows):
        def write(fh):
            w = csv.writer(fh)
            w.writerow(self.columns)
            for r in rows:
                w.writerow([r[c] for c in self.columns])
        replace_whole(self.path, write, newline="")


def check_outputs(out: Path):
    """ValueError, before any run, for what would stop the sweep's files landing in `out`
    (a folder in the place of one of them, a file that cannot be replaced)."""
    from .output import check_replaceable
    for name in OUTPUTS:
        check_replaceable(out / name)


def _order(row):
    return int(row["cell"]), int(row["seed"])


# ---- the engine ----------------------------------------------------------------------------
def run_serial(spec: Spec, out: Path, say=print) -> Table:
    """Every task of the spec in this process, one after the other (the reference)."""
    out.mkdir(parents=True, exist_ok=True)
    table = Table(out / ROWS, spec.columns())
    try:
        for task in spec.tasks():
            if task.id not in table.rows:
                table.add(task, spec, run_task(spec.app, spec.run, task.overrides))
    finally:
        table.finish()
    return table


def run_dask(spec: Spec, out: Path, workers: int | None = None, scheduler: str | None = None,
             say=print, progress=True, connect_s: float | None = None) -> Table:
    """The tasks not yet in out/rows.csv on a Dask cluster (a LocalCluster of `workers`
    single-threaded processes, or the scheduler at `scheduler`, which must answer within
    connect_s: default `cluster.CONNECT_S`), each worker warmed up first; rows written as
    tasks finish."""
    from .cluster import ANSWER_S, CONNECT_S, cluster, finished, within
    from .progress import progress as bar
    out.mkdir(parents=True, exist_ok=True)
    table = Table(out / ROWS, spec.columns())
    todo = [t for t in spec.tasks() if t.id not in table.rows]
    say(f"sweep {spec.source}: {len(spec.cells())} cells x {len(spec.seeds)} seeds = "
        f"{len(spec.tasks())} runs, {len(spec.tasks()) - len(todo)} already in "
        f"{out / ROWS}")
    table.timings = {}                 # s: cluster start, warm-up, the tasks (benchmarks)
    if not todo:
        table.finish()
        return table
    try:
        with cluster(workers, scheduler, table.timings,
                     CONNECT_S if connect_s is None else connect_s) as client:
            t1 = time.perf_counter()
            names = list(within(ANSWER_S, client.scheduler_info, "the scheduler stopped "
                                "answering")["workers"])
            warm = [client.submit(_warm, spec.app, workers=[w], allow_other_workers=False,
                                  pure=False, key=f"warm-{w}") for w in names]
            for f in finished(client, warm):   # compiled code cached on every worker
                f.result()
                check_interrupted()
            t2 = time.perf_counter()
            say(f"{len(names)} workers warm; running {len(todo)} tasks")
            futures = {client.submit(run_task, spec.app, spec.run, t.overrides,
                                     key=f"sweep-{t.id}"): t for t in todo}
            with bar(len(todo), "sweep", unit="run", enabled=progress) as b:
                for future in finished(client, futures):
                    table.add(futures[future], spec, future.result())
                    b.update(1)
            table.timings.update(warm_s=t2 - t1, tasks_s=time.perf_counter() - t2)
    finally:
        table.finish()
    return table


def _sweep(args, spec: Spec, out: Path, sweep_page) -> int:
    """The sweep's runs, its table and its page (with the folder's lock held)."""
    if args.serial:
        table = run_serial(spec, out)
    else:
        table = run_dask(spec, out, args.workers, args.scheduler,
                         connect_s=args.connect_timeout)
    rows = [table.rows[t.id] for t in spec.tasks() if t.id in table.rows]
    if len(table.rows) > len(rows):
        print(f"note: {out / ROWS} also keeps {len(table.rows) - len(rows)} runs of other "
              f"settings (an earlier spec); they are not on the page")
    written = sweep_page.write(spec, rows, out)
    LEFT.append(f"the sweep's {len(rows)} runs are in {out / ROWS}, with its page")
    failed = sum(bool(r["error"]) for r in rows)
    ok = sum(r["success"] == "true" for r in rows)
    print(f"{len(rows)} runs, {ok} succeeded, {failed} raised an error; wrote "
          f"{out / ROWS}, " + ", ".join(str(p) for p in written))
    return 0


def _warm(app: str):
    """On every worker: the allocator tuned as in the commands (core_ddp/allocator.py), and
    a short run of the app, so compiled code is loaded before any task is timed."""
    from core_ddp.allocator import tune_allocator
    tune_allocator()
    return task_module(app).warm()


# ---- the command ---------------------------------------------------------------------------
def main(argv, app: str, prog: str) -> int:
    """`<prog> sweep SPEC.toml [--out DIR] [--workers N | --scheduler ADDRESS] [--serial]`
    of the app whose task module is `app`."""
    import argparse

    from . import cli
    ap = argparse.ArgumentParser(prog=f"{prog} sweep", description="A robustness sweep: a "
                                 "grid of settings x seeds on Dask (appkit/sweep.py).")
    ap.add_argument("spec", type=Path, help="the sweep's TOML spec")
    ap.add_argument("--out", type=cli.folder, help="output folder (default "
                    "results/sweep-<spec name>/); a re-run skips the rows already there")
    ap.add_argument("--workers", type=int, help="LocalCluster worker processes (default: "
                    "one per core)")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, "
                    "e.g. tcp://10.0.0.5:8786, instead of a LocalCluster")
    ap.add_argument("--connect-timeout", type=float, metavar="SECONDS", help="how long "
                    "--scheduler may take to answer before the sweep is refused (default "
                    "30)")
    ap.add_argument("--serial", action="store_true", help="run every task in this process, "
                    "without Dask (the reference)")
    cli.add_debug(ap)

    def body(args) -> int:
        from . import sweep_page
        from .cluster import check_workers
        if not args.serial and not args.scheduler:
            check_workers(args.workers)
        if args.connect_timeout is not None and not 0 < args.connect_timeout < 3600:
            raise ValueError(f"--connect-timeout must be in (0, 3600) seconds, got "
                             f"{args.connect_timeout:g}")
        spec = read_spec(args.spec, app)
        from .output import writable_folder
        out = writable_folder(args.out or Path("results") / f"sweep-{args.spec.stem}")
        from .output import folder_lock
        try:                                # SIGTERM arrives as Ctrl-C (cli.run)
            with folder_lock(out):          # one sweep at a time into a folder, page too
                check_outputs(out)
                read_rows(out / ROWS, spec.columns())      # a table it cannot resume
                return _sweep(args, spec, out, sweep_page)
        except (KeyboardInterrupt, Exception) as exc:
            interrupt = cli.interruption(exc)
            if interrupt is None:
                raise
            try:
                kept = len(read_rows(out / ROWS, spec.columns()))
            except ValueError:                  # interrupted before it was read
                kept = 0
            interrupt.run_state = (f"{kept} finished runs kept in {out / ROWS}; the same "
                                   f"command resumes")
            raise interrupt from None

    return cli.run(ap, body, argv)

