"""Results that survive what a careless user and a flaky machine do, with real processes:
two runs into one folder at once, SIGKILL in the middle of a commit, corrupt or
unwritable files left in the folder, a plan that misses its goal, a scheduler that
accepts a connection and never answers, a sweep too large to run, signals at any time.
The oracle is the folder itself: the hash of every file before and after."""

import hashlib
import json
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = {"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"}
QUICK = ["--set", "part1.N=100", "--set", "model.dt=0.08", "--no-video"]


def run(*args, timeout=240):
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True,
                          text=True, env=ENV, timeout=timeout)


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def one_line(proc, expected, code):
    assert proc.returncode == code, proc.stdout[-1500:] + proc.stderr[-1500:]
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and expected in lines[0], proc.stderr


def consistent(folder: Path):
    """summary.json and every report section name the same run for each part."""
    summary = json.loads((folder / "summary.json").read_text())
    for p in (folder / "report_sections").glob("*.json"):
        if p.stem == "report":
            continue
        section = json.loads(p.read_text())
        entry = summary[p.stem if p.stem in summary else next(iter(
            k for k in summary if k.startswith(p.stem)))]
        assert section["run"] == entry["run"] and entry["run"] in summary["runs"], p


def test_two_runs_into_one_folder_take_turns_and_both_land(tmp_path):
    out = tmp_path / "D"
    first = subprocess.Popen([sys.executable, "-m", "quadrotor", "part2", "--no-video",
                              "--set", "part2.tradeoff_horizons=[25, 50]", "--out", str(out)],
                             cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    deadline = time.monotonic() + 60
    while not list(out.glob(".staging-*")) and time.monotonic() < deadline:
        time.sleep(0.1)                                  # the first run is at work
    time.sleep(1.0)
    second = run("quadrotor", "part1", *QUICK, "--out", str(out))
    _, err = first.communicate(timeout=240)
    assert first.returncode == 0, err
    assert second.returncode == 0, second.stderr
    assert f"(pid {first.pid})" in second.stderr             # it waited for its turn
    summary = json.loads((out / "summary.json").read_text())
    assert summary["part1"]["run"] != summary["part2"]["run"]   # the second run's part 1
    assert set(summary["runs"]) == {summary["part1"]["run"], summary["part2"]["run"]}
    consistent(out)


KILL_AT = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    from appkit import output
    out, where, n = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    count = [0]
    real = os.replace if where == "rename" else output._fsync

    def dying(*a, **k):
        count[0] += 1
        if count[0] > n:
            os.kill(os.getpid(), signal.SIGKILL)
        return real(*a, **k)

    if where == "rename":
        os.replace = dying
    else:
        output._fsync = dying
    with output.Run(out) as run:
        for i in range(10):
            run.path(f"f{i}.json").write_text(f"new {i}")
        run.commit()
""")


@pytest.mark.parametrize("where, n, expect", [("rename", 4, "new"), ("fsync", 3, "old")])
def test_sigkill_in_a_commit_leaves_one_whole_run(tmp_path, where, n, expect):
    """Killed after the journal (during the renames): the next run completes the commit.
    Killed before it (while the staged files are synced): the folder is the old run."""
    out = tmp_path / "D"
    out.mkdir()
    for i in range(10):
        (out / f"f{i}.json").write_text(f"old {i}")
    script = tmp_path / "kill.py"
    script.write_text(KILL_AT)
    proc = subprocess.run([sys.executable, str(script), str(out), where, str(n)], cwd=ROOT,
                          env={**ENV, "PYTHONPATH": str(ROOT)}, capture_output=True)
    assert proc.returncode == -signal.SIGKILL
    nxt = subprocess.run([sys.executable, "-c", "from appkit import output; import sys\n"
                          "with output.Run(sys.argv[1]):\n    pass", str(out)], cwd=ROOT,
                         env={**ENV, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True)
    assert nxt.returncode == 0, nxt.stderr
    assert [(out / f"f{i}.json").read_text() for i in range(10)] == \
        [f"{expect} {i}" for i in range(10)]
    assert not list(out.glob(".journal-*")) and not list(out.glob(".staging-*"))


@pytest.fixture(scope="module")
def seeded(tmp_path_factory):
    """A folder with a whole run of part 1."""
    out = tmp_path_factory.mktemp("seeded") / "D"
    proc = run("quadrotor", "part1", *QUICK, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return out


def copy(src: Path, dst: Path) -> Path:
    subprocess.run(["cp", "-a", str(src), str(dst)], check=True)
    return dst


@pytest.mark.parametrize("name, content", [
    ("summary.json", "[]"), ("summary.json", "null"), ("summary.json", '{"runs": []}'),
    ("summary.json", '{"part2": "x"}'), ("summary.json", '{"part1": '),
    ("report_sections/part1.json", "[1, 2]"), ("report_sections/report.json", "[]"),
    ("summary.json", None),                                   # deleted, the sections kept
    ("summary.json", "->nowhere"),                            # a dangling symlink
])
def test_a_corrupt_file_is_set_aside_and_the_run_lands(tmp_path, seeded, name, content):
    out = copy(seeded, tmp_path / "D")
    path = out / name
    path.unlink()
    if content == "->nowhere":
        path.symlink_to(out / "nowhere.json")
    elif content is not None:
        path.write_text(content)
    proc = run("quadrotor", "part1", *QUICK, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["part1"]["run"] in summary["runs"]
    consistent(out)
    if content not in (None, "->nowhere"):
        assert "is not valid" in proc.stdout
        kept = list(path.parent.glob(path.name + ".corrupt-*"))
        assert len(kept) == 1 and kept[0].read_text() == content


@pytest.mark.parametrize("make, expected", [
    (lambda d: ((d / "report_sections").rename(d / "rs"), (d / "report_sections").write_text(
        "")), "report_sections is a file"),
    (lambda d: ((d / "report.pdf").unlink(), (d / "report.pdf").mkdir()),
     "report.pdf is a folder"),
    (lambda d: ((d / "trajectory_part1.npz").unlink(), (d / "trajectory_part1.npz").mkdir()),
     "trajectory_part1.npz is a folder"),
])
def test_something_in_the_way_is_refused_before_work_and_the_folder_kept(
        tmp_path, seeded, make, expected):
    out = copy(seeded, tmp_path / "D")
    make(out)
    before = snapshot(out)
    proc = run("quadrotor", "part1", *QUICK, "--out", str(out))
    one_line(proc, expected, 2)
    assert "part 1:" not in proc.stdout                     # refused before the solve
    assert snapshot(out) == before


def test_an_immutable_summary_is_refused_and_the_folder_kept(tmp_path, seeded):
    out = copy(seeded, tmp_path / "D")
    if subprocess.run(["chattr", "+i", str(out / "summary.json")],
                      capture_output=True).returncode != 0:
        pytest.skip("chattr +i is not available here")
    try:
        before = snapshot(out)
        proc = run("quadrotor", "part1", *QUICK, "--out", str(out))
        one_line(proc, "cannot replace", 2)
        assert snapshot(out) == before
    finally:
        subprocess.run(["chattr", "-i", str(out / "summary.json")])


@pytest.mark.parametrize("sets, expected", [
    (["part1.N=1"], "part 1 ends 9.9 m from the goal"),
    (["part1.max_iter=1", "part1.N=100", "model.dt=0.08"], "part 1 did not converge"),
])
def test_a_plan_that_misses_its_goal_fails_and_says_so(tmp_path, sets, expected):
    out = tmp_path / "D"
    proc = run("quadrotor", "part1", "--no-video", *[a for s in sets for a in ("--set", s)],
               "--out", str(out))
    assert proc.returncode == 1, proc.stderr
    assert [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")] and \
        expected in proc.stderr, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert any(expected in f for f in summary["part1"]["failed"])
    section = json.loads((out / "report_sections" / "part1.json").read_text())
    assert section["text"][0].startswith("This part failed")


def test_a_scheduler_that_never_answers_is_refused_in_one_line(tmp_path):
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(8)
    held, accepted = [], []

    def hold():
        for _ in range(8):
            held.append(listener.accept())
            accepted.append(time.monotonic())

    threading.Thread(target=hold, daemon=True).start()
    port = listener.getsockname()[1]
    proc = run("quadrotor", "sweep", str(ROOT / "examples" / "sweep_part2.toml"),
               "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", "4",
               "--out", str(tmp_path / "s"), timeout=120)
    done = time.monotonic()
    one_line(proc, f"tcp://127.0.0.1:{port}: no answer within 4 s", 2)
    # A hang guard, not a speed test, timed from the moment the command connected (its
    # imports, which a loaded machine slows, come before): from there it only waits, for at
    # most the 4 s it was given + 5 s (`appkit.cluster._connect` gives up at 9 s; it takes
    # about 10 s to exit here), then exits; 45 s is 5x that.
    assert accepted, "the command never connected to the scheduler"
    assert done - accepted[0] < 45, done - accepted[0]
    listener.close()


def test_a_sweep_too_large_is_refused_naming_seeds_and_grid(tmp_path):
    spec = tmp_path / "huge.toml"
    spec.write_text('run = "part2"\nseeds = 1000000000000\n[grid]\n"part2.mass_scale" = '
                    '[1.0, 1.1]\n')
    proc = run("quadrotor", "sweep", str(spec), "--serial", "--out", str(tmp_path / "s"),
               timeout=60)
    one_line(proc, "2 cells of [grid] x 1000000000000 seeds = 2000000000000 runs", 2)


def handles_sigterm(pid: int) -> bool:
    """Whether process pid has its own SIGTERM handler (bit 15 of SigCgt in
    /proc/PID/status; Python installs none of its own)."""
    status = Path(f"/proc/{pid}/status").read_text()
    caught = next(ln for ln in status.splitlines() if ln.startswith("SigCgt:"))
    return bool(int(caught.split()[1], 16) >> (signal.SIGTERM - 1) & 1)


@pytest.mark.parametrize("delay", [0.4, 1.5])
def test_sigterm_at_start_exits_130_in_one_line(tmp_path, delay):
    """SIGTERM `delay` s after the command's handler is in place (`appkit.cli.early_signals`,
    before the heavy imports): timed from there, not from the launch, so that a loaded
    machine, slow to start the interpreter, cannot send it before there is a handler."""
    proc = subprocess.Popen([sys.executable, "-m", "quadrotor", "part1", *QUICK, "--out",
                             str(tmp_path / "D")], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60                     # a hang guard only
    while proc.poll() is None and not handles_sigterm(proc.pid) \
            and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None and handles_sigterm(proc.pid), "no SIGTERM handler in 60 s"
    time.sleep(delay)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.strip().startswith("interrupted"), err
    leftovers = list((tmp_path / "D").glob(".*")) if (tmp_path / "D").exists() else []
    assert not leftovers


def test_a_full_disk_outside_the_folder_leaves_nothing_there(tmp_path, monkeypatch):
    """A video placed outside the output folder is copied beside its destination at commit;
    ENOSPC part-way through the copy left that partial `.v.mp4.<pid>.tmp` there, and the
    error named the staged source. Now: the destination named, both folders as they were."""
    import errno
    import shutil

    from appkit import output
    out, elsewhere = tmp_path / "D", tmp_path / "videos"
    out.mkdir()
    elsewhere.mkdir()
    (out / "summary.json").write_text("{}")
    before = snapshot(out)

    def full_disk(src, dst, **kwargs):
        Path(dst).write_bytes(Path(src).read_bytes()[:100])     # part of it, then no space
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(shutil, "copyfile", full_disk)
    with pytest.raises(ValueError) as err:
        with output.Run(out) as run:
            run.path(elsewhere / "v.mp4").write_bytes(b"\0" * 1000)
            run.path("summary.json").write_text('{"new": {}}')
            run.commit()
    assert str(err.value) == f"cannot write {elsewhere / 'v.mp4'}: No space left on device; " \
        f"{out} and {elsewhere} are as they were"
    assert list(elsewhere.iterdir()) == []
    assert snapshot(out) == before and not list(out.glob(".*"))


@pytest.mark.parametrize("make, expected", [
    (lambda p: p.mkdir(), "summary.json is a folder where a file goes"),
    (lambda p: p.write_text('{"part1": '), "summary.json is not readable JSON"),
])
def test_a_summary_replaced_during_the_run_is_named(tmp_path, make, expected):
    """summary.json checked at the start, then a folder (or a file cut short) in its place
    while the run works: the merge said "Is a directory" or "Expecting value: line 1 column
    11 (char 10)"; now it names the file, and the folder holds what it held."""
    from appkit import output, report
    out = tmp_path / "D"
    out.mkdir()
    with pytest.raises(ValueError) as err:
        with output.Run(out) as run:
            make(out / "summary.json")
            report.update_summary(run, {"part1": {"cost": 1.0}}, run_id=run.id)
    assert str(err.value).startswith(f"{out / 'summary.json'}{expected[len('summary.json'):]}")
    assert not list(out.glob(".*"))
