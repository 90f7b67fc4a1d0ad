"""A Dask cluster for the apps: a LocalCluster of single-threaded worker processes on this
machine, or a running scheduler (`--scheduler tcp://host:8786`), and an executor over it.

    with cluster(workers=2) as client:
        results = executor(client)(fn, [(a, b), (c, d)])      # fn(a, b), fn(c, d), in order

The executor has the signature of `core_ddp.consensus.in_process`: whatever runs tasks
in this process runs them on the cluster unchanged, with the same results (the tasks are
the same, only where they run differs).

Interruptions: the LocalCluster starts and the cluster closes in a thread that Ctrl-C
cannot cut short (a start cancelled half-way left workers that distributed's own exit
hook then failed to close, with a traceback); a Ctrl-C or SIGTERM meanwhile is raised
once that is done. The worker processes are started with SIGINT and SIGTERM blocked, so
a Ctrl-C at the terminal (or `timeout`'s SIGTERM), which reaches every process of the
group, interrupts this one only, and it closes them. Dask's own log lines stay quiet (a
worker whose scheduler closes first logs a traceback): what goes wrong reaches the
caller as an exception.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import time

# Our LocalCluster's workers: the statistical profiler (a stack sample every 10 ms), the
# event-loop tick (20 ms) and the system and memory monitors (0.5 s, 0.1 s) take the GIL
# from a CPU-bound Python task often enough to cost it 10 to 20 % on this 2-core
# machine (docs/performance.md); tasks of a second need none of them that often.
QUIET_WORKERS = {"distributed.worker.profile.enabled": False,
                 "distributed.admin.tick.interval": "1s",
                 "distributed.admin.system-monitor.interval": "5s",
                 "distributed.worker.memory.monitor-interval": "5s"}
CONNECT_S = 30.0                 # a scheduler that does not answer: refused after this
ANSWER_S = 10.0                  # while tasks run, the scheduler must answer a ping in this
POLL_S = 5.0                     # time between those pings
START_S = 300.0                  # a LocalCluster's start (workers spawned and connected)
CLOSE_S = 30.0                   # a LocalCluster's close (its workers stopped)


def cores() -> int:
    """The cores this process may run on (its CPU affinity, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def check_workers(workers: int | None):
    """ValueError naming --workers unless it is None (one per core) or 1 to `cores()`: the
    tasks are single-threaded, so more processes than cores only share them, each with its
    own memory, and starve the scheduler (40 on 2 cores: it stopped answering)."""
    if workers is None:
        return
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    if workers > cores():
        raise ValueError(f"--workers {workers} is more than the {cores()} cores this machine "
                         f"gives the command (a local cluster's tasks are single-threaded: "
                         f"more processes only share the cores); at most {cores()}, or "
                         f"--scheduler ADDRESS for a cluster of more machines")


@contextlib.contextmanager
def cluster(workers: int | None = None, scheduler: str | None = None, timings: dict | None = None,
            connect_s: float = CONNECT_S):
    """A distributed Client: to the scheduler at `scheduler` (refused when it does not
    answer within connect_s), or to a LocalCluster of `workers` processes (default: one
    per core; ValueError naming --workers beyond the cores, `check_workers`), closed on
    exit; timings: filled with the seconds the start took ('start_s')."""
    import dask
    from distributed import Client, LocalCluster
    t0 = time.perf_counter()
    made = {}

    def start():
        with dask.config.set(QUIET_WORKERS):
            made["local"] = LocalCluster(n_workers=workers or cores(), threads_per_worker=1,
                                         processes=True, dashboard_address=":0",
                                         silence_logs=logging.CRITICAL)
        made["client"] = Client(made["local"])

    def close():
        if "client" in made:
            with contextlib.suppress(Exception):          # a dead scheduler: do not wait
                made["client"].close(timeout=ANSWER_S)
        if "local" in made:
            with contextlib.suppress(Exception):
                made["local"].close(timeout=CLOSE_S)

    try:
        if scheduler:
            made["client"] = _connect(Client, scheduler, connect_s)
        else:
            check_workers(workers)
            # multiprocessing's resource tracker unblocks SIGINT in the thread that starts
            # it: started here, it leaves the mask of `start`'s threads as `shielded` sets it
            from multiprocessing import resource_tracker
            resource_tracker.ensure_running()
            shielded(start, START_S, f"the local cluster of {workers or cores()} workers did "
                     f"not start within {START_S:.0f} s")
        if timings is not None:
            timings["start_s"] = time.perf_counter() - t0
        yield made["client"]
    finally:
        shielded(close, ANSWER_S + CLOSE_S + 5.0)


def shielded(fn, seconds: float, what: str | None = None):
    """fn() in a thread of its own, which neither Ctrl-C nor SIGTERM cut short: one that
    comes meanwhile is raised when fn is done. Both are blocked in that thread, so in the
    threads it starts and in the processes they spawn (a LocalCluster's loop, its workers,
    which their nanny stops through a queue, or with SIGKILL, never with either).
    After `seconds`: ValueError(what), or, with what None, return (fn goes on, a daemon)."""
    box = {}

    def target():
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            box["value"] = fn()
        except BaseException as exc:                    # handed to the caller
            box["error"] = exc

    t = threading.Thread(target=target, daemon=True)
    deadline = time.monotonic() + seconds
    interrupt = None
    t.start()
    while t.is_alive() and time.monotonic() < deadline:
        try:
            t.join(max(0.0, min(1.0, deadline - time.monotonic())))
        except KeyboardInterrupt as exc:                # raised once fn is done
            interrupt = interrupt or exc
    if interrupt is not None:
        raise interrupt
    if t.is_alive():
        if what is None:
            return None
        raise ValueError(what)
    if "error" in box:
        raise box["error"]
    return box.get("value")


def within(seconds: float, fn, what: str):
    """fn() in a daemon thread: its result, or ValueError(what) when it takes longer (a
    scheduler that accepts a connection and never answers must not hang the command)."""
    box = {}

    def target():
        try:
            box["value"] = fn()
        except BaseException as exc:                    # handed to the caller
            box["error"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    if t.is_alive():
        raise ValueError(what)
    if "error" in box:
        raise box["error"]
    return box["value"]


def _connect(Client, scheduler: str, connect_s: float = CONNECT_S):
    """A Client of the scheduler at `scheduler`; ValueError naming it when it cannot be
    reached or does not answer within connect_s."""
    try:
        return within(connect_s + 5, lambda: Client(scheduler, timeout=f"{connect_s}s"),
                      f"--scheduler {scheduler}: no answer within {connect_s:g} s (is a "
                      f"Dask scheduler listening there?)")
    except ValueError:
        raise
    except MemoryError:                # a reply read as a huge length: not Dask's protocol
        raise ValueError(f"--scheduler {scheduler}: cannot connect: what answers there is "
                         f"not a Dask scheduler (its reply is not Dask's protocol)") from None
    except Exception as exc:           # OSError, TimeoutError, a bad address, ...
        first = (str(exc).splitlines() or [""])[0][:160]
        raise ValueError(f"--scheduler {scheduler}: cannot connect "
                         f"({type(exc).__name__}{': ' + first if first else ''})") from None


def alive(client):
    """ValueError unless the scheduler answers within ANSWER_S."""
    address = getattr(client.scheduler, "address", "?")
    within(ANSWER_S, client.scheduler_info, f"the scheduler at {address} stopped answering "
           f"(no reply in {ANSWER_S:.0f} s); the tasks in flight are lost")


def finished(client, futures):
    """The futures as they finish; while none does, the scheduler is pinged every POLL_S
    (ValueError when it stops answering)."""
    from distributed import wait
    pending = set(futures)
    while pending:
        try:
            done, pending = wait(pending, timeout=POLL_S, return_when="FIRST_COMPLETED")
        except TimeoutError:
            alive(client)
            continue
        yield from done


def executor(client):
    """fn, [args, ...] -> [fn(*args), ...] on the cluster's workers, in order. An argument
    that several tasks share (the same object: a model, say) is sent to every worker once,
    and kept there for the next calls."""
    sent = {}                                    # id -> (the object, its future)

    def run(fn, tasks):
        counts = {}
        for args in tasks:
            for a in args:
                counts[id(a)] = counts.get(id(a), 0) + 1
        for args in tasks:
            for a in args:
                if counts[id(a)] > 1 and id(a) not in sent:
                    sent[id(a)] = (a, client.scatter(a, broadcast=True))
        futures = [client.submit(fn, *[sent[id(a)][1] if id(a) in sent else a for a in args],
                                 pure=False) for args in tasks]
        for _ in finished(client, futures):
            pass
        return [f.result() for f in futures]
    return run
