"""Robustness sweeps on Dask: the same rows as the same runs done serially in this process,
resuming, a worker killed mid-sweep, an exception in one task, bad specs, and the Wilson
interval against scipy's."""

import csv
import os

import pytest

from appkit import sweep, sweep_page

SPEC = """
run = "part2"
seeds = {seeds}
[set]
"part1.N" = 200
"part2.horizon" = 30
[grid]
"part2.mass_scale" = [1.0, 1.2]
"""


def spec(tmp_path, seeds=3, text=SPEC, name="s.toml"):
    path = tmp_path / name
    path.write_text(text.format(seeds=seeds))
    return sweep.read_spec(path, "quadrotor.sweep_task")


def rows(folder):
    with open(folder / sweep.ROWS, newline="") as fh:
        return list(csv.DictReader(fh))


def same_values(row):
    """The columns that do not depend on who ran the task, or when."""
    keys = list(row)
    return tuple(row[k] for k in keys[: keys.index("error") + 1])


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    sweep.run_serial(spec(out), out)
    return out


def test_a_local_cluster_gives_the_rows_of_the_serial_runs(serial, tmp_path):
    s = spec(tmp_path)
    sweep.run_dask(s, tmp_path / "dask", workers=2, say=lambda line: None, progress=False)
    got, want = rows(tmp_path / "dask"), rows(serial)
    assert len(want) == 6 and [same_values(r) for r in got] == [same_values(r) for r in want]
    assert len({r["worker"].split("@")[0] for r in got}) == 2      # both workers took tasks
    assert all(r["error"] == "" for r in got)


def test_a_rerun_skips_finished_rows_and_a_cut_off_line(serial, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    text = (serial / sweep.ROWS).read_text()
    lines = text.splitlines(keepends=True)
    # The first three rows, then half of the fourth: an interruption mid-write.
    (out / sweep.ROWS).write_text("".join(lines[:4]) + lines[4][:25])
    ran = []
    real = sweep.run_task

    def counting(app, run, overrides):
        ran.append(overrides["part2"]["seed"])
        return real(app, run, overrides)

    sweep.run_task = counting
    try:
        sweep.run_serial(spec(tmp_path), out)
    finally:
        sweep.run_task = real
    assert len(ran) == 3                                  # the cut-off row ran again
    got = rows(out)
    assert [same_values(r) for r in got] == [same_values(r) for r in rows(serial)]
    assert [r["wall_s"] for r in got[:3]] == [r["wall_s"] for r in rows(serial)[:3]]
    # More seeds later: only the new ones run.
    ran.clear()
    sweep.run_task = counting
    try:
        sweep.run_serial(spec(tmp_path, seeds=4), out)
    finally:
        sweep.run_task = real
    assert ran == [3, 3] and len(rows(out)) == 8


def test_a_killed_worker_loses_and_duplicates_nothing(serial, tmp_path, monkeypatch):
    from distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    client = Client(cluster)
    pids = list(client.run(os.getpid).values())
    killed = []
    add = sweep.Table.add

    def add_then_kill(table, *args):
        # Killed when the second row is in (not after a time: a loaded machine would shift
        # it), so ten of the twelve tasks are left, queued or running on both workers.
        add(table, *args)
        if len(table.rows) == 2 and not killed:
            os.kill(pids[0], 9)
            killed.append(len(table.rows))

    monkeypatch.setattr(sweep.Table, "add", add_then_kill)
    s = spec(tmp_path, seeds=6, text=SPEC.replace('"part1.N" = 200', '"part1.N" = 400'))
    try:
        sweep.run_dask(s, tmp_path / "k", scheduler=cluster.scheduler_address,
                       say=lambda line: None, progress=False)
    finally:
        client.close()
        cluster.close()
    assert killed == [2], killed                           # killed while tasks were left
    got = rows(tmp_path / "k")
    assert sorted((r["cell"], r["seed"]) for r in got) == \
        [(c, s) for c in "01" for s in "012345"]         # every row once
    assert all(r["error"] == "" for r in got)


def test_an_exception_is_recorded_in_its_row(tmp_path, monkeypatch):
    from quadrotor import sweep_task
    real = sweep_task.run_one

    def flaky(cfg, run):
        if cfg.part2.seed == 1:
            raise RuntimeError("the plant caught fire")
        return real(cfg, run)

    monkeypatch.setattr(sweep_task, "run_one", flaky)
    sweep.run_serial(spec(tmp_path), tmp_path / "e")
    got = rows(tmp_path / "e")
    assert len(got) == 6
    bad = [r for r in got if r["error"]]
    assert [r["seed"] for r in bad] == ["1", "1"]
    assert bad[0]["error"] == "RuntimeError: the plant caught fire"
    assert all(r["success"] == "false" for r in bad)
    assert all(r["final_position_error_m"] for r in got if not r["error"])


@pytest.mark.parametrize("text, message", [
    (SPEC.replace('"part2.mass_scale"', '"part2.mass_scal"'), "unknown"),
    (SPEC.replace("[1.0, 1.2]", "[]"), "'part2.mass_scale' must be a non-empty list"),
    (SPEC.replace("seeds = {seeds}", 'seeds = "many"'), "seeds must be a positive number"),
    (SPEC.replace("seeds = {seeds}", "seeds = [1, 2.5]"), "seeds must be a positive number"),
    (SPEC.replace("[1.0, 1.2]", "[1.0, -1.0]"),
     "part2.mass_scale = -1.0): part2.mass_scale must be positive, got -1.0"),
    (SPEC + '[success]\nfinal_error = 0.02\n', "'final_error' is not a metric of part2"),
    ("colour = 3\n" + SPEC, "unknown key 'colour'"),
    (SPEC.replace('run = "part2"', 'run = "part9"'), "run must be one of"),
    (SPEC.replace('"part2.horizon" = 30', '"part2.seed" = 3'), "part2.seed is set by seeds"),
])
def test_a_bad_spec_is_refused_naming_the_key_before_any_task(tmp_path, text, message):
    with pytest.raises(ValueError, match=None) as err:
        spec(tmp_path, text=text)
    assert message in str(err.value), str(err.value)
    assert not (tmp_path / sweep.ROWS).exists()


def test_wilson_interval_is_scipys():
    from scipy.stats import binomtest
    for k, n in ((0, 10), (3, 10), (10, 10), (517, 1000), (1, 3)):
        ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
        lo, hi = sweep_page.wilson(k, n)
        assert lo == pytest.approx(ci.low, abs=1e-12) and hi == pytest.approx(ci.high, abs=1e-12)


def test_the_command_writes_the_table_and_the_page(tmp_path):
    import subprocess
    import sys
    path = tmp_path / "s.toml"
    path.write_text(SPEC.format(seeds=2))
    # timeouts: hang guards only (4 runs of 2 s and the imports here take 20 s; 300 s
    # leaves room for a cold compile cache on a loaded machine)
    proc = subprocess.run([sys.executable, "-m", "quadrotor", "sweep", str(path), "--serial",
                           "--out", str(tmp_path / "o")], capture_output=True, text=True,
                          env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"}, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("rows.csv", "cells.csv", "sweep.png", "sweep.pdf"):
        assert (tmp_path / "o" / name).stat().st_size > 100, name
    proc = subprocess.run([sys.executable, "-m", "quadrotor", "sweep", str(path), "--workers",
                           "0"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.strip() == "error: --workers must be at " \
        "least 1, got 0"


def test_a_robotarium_sweep_compares_ff_and_ffb_under_the_same_draws(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text('seeds = [4, 9]\n[grid]\n"disturbance.velocity_noise" = '
                    '[[0.0, 0.0], [0.01, 0.05]]\n')
    s = sweep.read_spec(path, "robotarium_app.local.sweep_task")
    sweep.run_serial(s, tmp_path / "o")
    got = rows(tmp_path / "o")
    assert len(got) == 4 and all(r["error"] == "" for r in got)
    for r in got:   # the simulator's own error counts, and ffb's 5 cm
        assert r["ff.simulator_errors"] == r["ffb.simulator_errors"] == "0"
        assert float(r["ffb.final_position_error_m"]) < 0.05 < \
            float(r["ff.final_position_error_m"])
        assert r["success"] == "true"
    # No noise: the two seeds are the same run; with noise they differ.
    assert got[0]["ff.final_position_error_m"] == got[1]["ff.final_position_error_m"]
    assert got[2]["ff.final_position_error_m"] != got[3]["ff.final_position_error_m"]
    from appkit import sweep_page
    written = sweep_page.write(s, got, tmp_path / "o")
    assert all(p.stat().st_size > 100 for p in written)


# ---- the command as a hostile user drives it -------------------------------------------
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = {"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"}


def workers_spawned(pid: int) -> bool:
    """Whether process pid has a child that is a multiprocessing worker (spawn_main)."""
    from pathlib import Path
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids += (task / "children").read_text().split()
    for kid in kids:
        try:
            if b"spawn_main" in Path(f"/proc/{kid}/cmdline").read_bytes():
                return True
        except OSError:                                    # gone meanwhile
            pass
    return False


@pytest.mark.parametrize("marker, sig, group", [
    ("already in", "SIGINT", True),     # Ctrl-C at a terminal (every process of the group)
    ("workers warm", "SIGINT", True),   # while the cluster starts, while the tasks run
    ("already in", "SIGTERM", False),   # SIGTERM to the command alone, while it starts
])
def test_an_interrupted_sweep_is_one_line_exit_130_and_a_whole_table(tmp_path, marker, sig,
                                                                     group):
    """No traceback, neither from distributed closing a cluster whose start was cut short
    nor from the worker processes (a terminal's Ctrl-C reaches them too); the finished rows
    kept, nothing else left in the folder. While the cluster starts: once its first worker
    process exists (a state, not a time, so that a loaded machine lands it there too)."""
    import re
    import signal
    import subprocess
    import sys
    import time
    path = tmp_path / "s.toml"
    path.write_text(SPEC.format(seeds=20))
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-u", "-m", "quadrotor", "sweep", str(path),
                             "--workers", "2", "--out", str(out)], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    for line in proc.stdout:
        if marker in line:
            deadline = time.monotonic() + 120                  # a hang guard only
            while marker == "already in" and not workers_spawned(proc.pid) and \
                    time.monotonic() < deadline:
                time.sleep(0.01)
            if group:
                os.killpg(proc.pid, getattr(signal, sig))
            else:
                proc.send_signal(getattr(signal, sig))
            break
    else:
        pytest.fail(f"no {marker!r} line")
    _, err = proc.communicate(timeout=180)                 # a hang guard only
    assert proc.returncode == 130, err
    assert re.fullmatch(r"interrupted: \d+ finished runs kept in .*rows\.csv; the same "
                        r"command resumes\n", err), err
    kept = rows(out)
    assert int(err.split()[1]) == len(kept) < 40 and all(r["error"] == "" for r in kept)
    assert os.listdir(out) == [sweep.ROWS]                 # no page, no temporary file


def test_more_workers_than_cores_are_refused_in_one_line_before_any_work(tmp_path):
    import subprocess
    import sys

    from appkit.cluster import cores
    path = tmp_path / "s.toml"
    path.write_text(SPEC.format(seeds=2))
    n = max(40, cores() + 1)
    proc = subprocess.run([sys.executable, "-m", "quadrotor", "sweep", str(path), "--workers",
                           str(n), "--out", str(tmp_path / "o")], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=120)   # a hang guard
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == f"error: --workers {n} is more than the {cores()} cores this " \
        f"machine gives the command (a local cluster's tasks are single-threaded: more " \
        f"processes only share the cores); at most {cores()}, or --scheduler ADDRESS for " \
        f"a cluster of more machines\n"
    assert not (tmp_path / "o").exists()


def header(tmp_path) -> str:
    return ",".join(spec(tmp_path).columns())


@pytest.mark.parametrize("make, message", [
    (lambda o, h: (o / "rows.csv").write_bytes(b"\xff\xfe a table?\n"),
     "rows.csv is not a sweep's table (not UTF-8 text: byte 0)"),
    (lambda o, h: (o / "rows.csv").write_text(f"{h}\n" + "x," * h.count(",") + "x\n"),
     "rows.csv, line 2: not a row of a sweep's table (cell 'x', seed 'x', success 'x')"),
    (lambda o, h: (o / "rows.csv").write_text(f"{h}\n{'x' * 200_000}\n"),
     "rows.csv, line 2: not a row of a sweep's table (field larger than field limit"),
    (lambda o, h: (o / "rows.csv").mkdir(), "rows.csv is a folder where a file goes"),
    (lambda o, h: (o / "sweep.png").mkdir(), "sweep.png is a folder where a file goes"),
])
def test_a_table_it_cannot_resume_or_a_folder_in_the_way_is_named_before_any_run(
        tmp_path, monkeypatch, capsys, make, message):
    out = tmp_path / "o"
    out.mkdir()
    make(out, header(tmp_path))
    ran = []
    monkeypatch.setattr(sweep, "run_task", lambda *a: ran.append(a))
    monkeypatch.setattr("core_ddp.allocator.tune_allocator", lambda: False)   # process-wide
    path = tmp_path / "s.toml"
    path.write_text(SPEC.format(seeds=2))
    code = sweep.main([str(path), "--serial", "--out", str(out)], "quadrotor.sweep_task",
                      "python -m quadrotor")
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: "), err
    assert f"{out}/{message}" in err, err
    assert not ran
