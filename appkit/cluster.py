"""A Dask cluster for the apps: a LocalCluster of single-threaded worker processes on this
machine, or a running scheduler (`--scheduler tcp://host:8786`), and an executor over it.

    with cluster(workers=2) as client:
        results = executor(client)(fn, [(a, b), (c, d)])      # fn(a, b), fn(c, d), in order

The executor has the signature of `core_ddp.consensus.in_process`: whatever runs tasks
in this process runs them on the cluster unchanged, with the same results (the tasks are
the same, only where they run differs).
"""

from __future__ import annotations

import contextlib
import logging
import os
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


@contextlib.contextmanager
def cluster(workers: int | None = None, scheduler: str | None = None, timings: dict | None = None,
            connect_s: float = CONNECT_S):
    """A distributed Client: to the scheduler at `scheduler` (refused when it does not
    answer within connect_s), or to a LocalCluster of `workers` processes (default: one
    per core), closed on exit; timings: filled with the seconds the start took
    ('start_s')."""
    import dask
    from distributed import Client, LocalCluster
    t0 = time.perf_counter()
    local = None
    try:
        if scheduler:
            client = _connect(Client, scheduler, connect_s)
        else:
            with dask.config.set(QUIET_WORKERS):
                local = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                     threads_per_worker=1, processes=True,
                                     dashboard_address=":0", silence_logs=logging.ERROR)
            client = Client(local)
        if timings is not None:
            timings["start_s"] = time.perf_counter() - t0
        try:
            yield client
        finally:
            with contextlib.suppress(Exception):          # a dead scheduler: do not wait
                within(ANSWER_S, client.close, "")
    finally:
        if local is not None:
            local.close()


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
