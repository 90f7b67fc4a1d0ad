"""The three commands as a hostile user drives them: every mistake is one line and exit
code 2 before any work, Ctrl-C and SIGTERM part-way leave the previous results byte for
byte, and --debug shows the traceback."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = {"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"}
SHORT = ["--set", "part1.N=200", "--set", "model.dt=0.04", "--set", "part2.seeds=2",
         "--set", "part2.horizon=25",
         "--no-video"]


def run(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True,
                          text=True, env=ENV, timeout=timeout)


def one_line_error(proc, expected, code=2):
    assert proc.returncode == code, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.count("\n") == 1 and expected in proc.stderr, proc.stderr


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def files(tmp_path):
    (tmp_path / "a_file").write_text("")
    bad_utf8 = tmp_path / "latin1.toml"
    bad_utf8.write_bytes(b"[part1]\nN = 200 # \xe9\n")
    section = tmp_path / "section.toml"
    section.write_text("plan = 3\n")
    return tmp_path


@pytest.mark.parametrize("args, expected", [
    (["quadrotor", "part1", "--out", "{tmp}/a_file"], "cannot write to the output folder"),
    (["quadrotor", "part1", "--set", "part1.N=1000000000", "--out", "{tmp}/o"],
     "part1.N = 1000000000 steps (n = 12, m = 4) need about"),
    (["quadrotor", "part3", "--set", "part1.x0=[2.2, 2.2, 1.0]", "--out", "{tmp}/o"],
     "part1.x0 (2.2, 2.2, 1) is inside sphere h1"),
    (["quadrotor", "all", "--set", "part1.goal=[0.0, -0.2, 0.5]", "--out", "{tmp}/o"],
     "part1.goal (0, -0.2, 0.5) is inside sphere h2"),
    (["quadrotor", "part2", "--set", "part1.N=200", "--set", "part2.horizon=500", "--set",
      "part2.shrink=false", "--out", "{tmp}/o"], "part2.horizon = 500 is longer than part1.N"),
    (["quadrotor", "part1", "--config", "{tmp}/latin1.toml", "--out", "{tmp}/o"],
     "latin1.toml is not UTF-8 text"),
    (["quadrotor", "part1", "--set", "model.theta_max_deg=100", "--out", "{tmp}/o"],
     "model.theta_max_deg must be at most 89.9, got 100"),
    (["quadrotor", "part2", "--set", "part2.seed=-1", "--out", "{tmp}/o"],
     "part2.seed must be >= 0, got -1"),
    (["quadrotor", "part1", "--set", "part1.x0=[-3, -2, -1, 0, 0, 0, 0, 0, 0, 0, 1, 0]",
      "--out", "{tmp}/o"], "part1.x0: the hover guess from it (the solver's first rollout) "
     "pitches past model.theta_max_deg = 85 degrees (theta = 85.4 at step 150, t = 1.50 s)"),
    (["robotarium_app", "--mode", "ff", "--video", "{tmp}/a_file/v.gif", "--out",
      "{tmp}/o"], "cannot write to the folder {tmp}/a_file of {tmp}/a_file/v.gif"),
    (["robotarium_app", "--video", "{tmp}/v.txt", "--out", "{tmp}/o"],
     "--video must end in .mp4 or .gif"),
    (["robotarium_app", "--set", "plan.wall_clearance=-1.0", "--set", "plan.start=[2.0, 0, 0]",
      "--out", "{tmp}/o"], "plan.wall_clearance must be >= 0, got -1.0"),
    (["robotarium_app", "--set", "plan.start=[2.0, 0, 0]", "--out", "{tmp}/o"],
     "plan.start (2.000, 0.000) is not safe: right wall"),
    (["robotarium_app", "--set", "plan.warmup_iterations=-5", "--out", "{tmp}/o"],
     "plan.warmup_iterations must be >= 0, got -5"),
    (["robotarium_app", "--mode", "both", "--set", "experiment.return_N=10", "--out",
      "{tmp}/o"], "experiment.return_N = 10 (0.3 s) is too short"),
    (["robotarium_app", "--config", "{tmp}/nope.toml", "--out", "{tmp}/o"], "cannot read"),
    (["robotarium_app", "--config", "{tmp}/section.toml", "--out", "{tmp}/o"],
     "[plan] in {tmp}/section.toml must map keys to values, got 3"),
    (["robotarium_app", "--out", "{tmp}/a_file"], "cannot write to the output folder"),
    (["robotarium_app", "--robots", "21", "--out", "{tmp}/o"],
     "fleet.robots must be at most 20, got 21"),
    (["robotarium_app", "--robots", "12", "--set", "fleet.margin=0.6", "--out", "{tmp}/o"],
     "12 robots do not fit the default layout"),
    (["robotarium_app", "--robots", "2", "--set", "fleet.starts=[[-1, -0.5, 0], [-1, 0.5, 0]]",
      "--set", "fleet.goals=[[1, 0.5, 0], [1, 0.5, 0]]", "--out", "{tmp}/o"],
     "fleet.goals[0] and fleet.goals[1] are the same position"),
    (["submission", "--out", "{tmp}/nope/main.py"], "the folder {tmp}/nope does not exist"),
    (["robotarium_app", "--robots", "2", "--set", "fleet.margin=0.1", "--out", "{tmp}/o"],
     "fleet.margin = 0.1 m is below the 0.12 m the Robotarium's barrier certificates need"),
    (["robotarium_app", "--robots", "3", "--set", "fleet.margin=1e-9", "--out", "{tmp}/o"],
     "fleet.margin = 1e-09 m is below the 0.12 m"),
    (["robotarium_app", "--set", "plan.N=1000000", "--out", "{tmp}/o"],
     "plan.N and experiment.return_N: the session would drive for"),
    (["robotarium_app", "--mode", "ffb", "--set", "plan.N=20000", "--out", "{tmp}/o"],
     "plan.N: the session would drive for 11.0 minutes"),
])
def test_a_mistake_is_one_line_before_any_work(files, args, expected):
    tmp = str(files)
    proc = run(*[a.replace("{tmp}", tmp) for a in args])
    one_line_error(proc, expected.replace("{tmp}", tmp))
    assert not (files / "o").exists() or not any((files / "o").iterdir())
    assert "part 1:" not in proc.stdout and "planned from" not in proc.stdout


def test_an_empty_out_is_refused_and_debug_shows_the_traceback(tmp_path):
    proc = run("quadrotor", "part1", "--out", "")
    assert proc.returncode == 2 and "--out: must name a folder" in proc.stderr
    proc = run("quadrotor", "part1", "--set", "part1.N=0", "--debug")
    assert proc.returncode == 1 and "Traceback" in proc.stderr
    assert "ValueError: part1.N must be positive, got 0" in proc.stderr


def test_submission_into_a_folder_writes_main_py_there(tmp_path):
    proc = run("submission", "--mode", "ff", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert '"mode": "ff",' in (tmp_path / "main.py").read_text()


def interrupt_after(args, marker, sig, delay=0.3):
    """Start `python -m args`, send `sig` `delay` s after `marker` appears on stdout."""
    proc = subprocess.Popen([sys.executable, "-u", "-m", *args], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = ""
    for line in proc.stdout:
        seen += line
        if marker in line:
            time.sleep(delay)
            proc.send_signal(sig)
            break
    out, err = proc.communicate(timeout=120)
    return proc.returncode, seen + out, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_run_leaves_the_previous_results_byte_for_byte(tmp_path, sig):
    good = tmp_path / "good"
    first = run("quadrotor", "all", *SHORT, "--out", str(good), timeout=300)
    assert first.returncode == 0, first.stderr
    before = snapshot(good)
    code, out, err = interrupt_after(["quadrotor", "all", *SHORT, "--set", "part1.N=250",
                                      "--out", str(good)], "part 1:", sig)
    assert code == 130, (out, err)
    assert err.strip() == f"interrupted: nothing of this run was written; {good} is as it was"
    assert snapshot(good) == before
    assert not [p for p in os.listdir(good) if p.startswith(".staging")]


def test_an_interrupted_robotarium_session_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"part1": {"cost": 1.0}}))
    before = snapshot(out)
    # mode both: after ff come the drive back and ffb, seconds of work for the signal to
    # land in (with ff alone the session could end before a loaded machine sent it)
    code, stdout, err = interrupt_after(["robotarium_app", "--mode", "both", "--no-video",
                                         "--out", str(out)], "experiment ff", signal.SIGINT)
    assert code == 130, (stdout, err)
    assert err.strip() == f"interrupted: nothing of this run was written; {out} is as it was"
    assert snapshot(out) == before


def test_a_complete_run_records_its_command_settings_versions_and_times(tmp_path):
    out = tmp_path / "o"
    proc = run("quadrotor", "part1", *SHORT, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    info = s["runs"][s["part1"]["run"]]
    assert info["command"].startswith("python -m quadrotor part1 --set part1.N=200")
    assert not list(out.glob("*.mp4"))                          # --no-video
    assert info["settings"]["part1"]["N"] == 200 and info["parts"] == ["part1"]
    assert {"python", "numpy", "core-ddp", "matplotlib"} <= set(info["versions"])
    assert not {"pytest", "ruff", "pdfplumber", "hypothesis"} & set(info["versions"])  # tools
    assert info["started"] <= info["ended"]
    manifest = json.loads((out / "report_sections" / "part1.json").read_text())
    assert manifest["run"] == s["part1"]["run"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupt_a_library_turns_into_its_own_error_is_still_an_interruption(sig, capsys):
    # numba's dispatcher, hit by Ctrl-C while it unboxes a compiled step, raised
    # "TypeError: _get_wrapper_address() missing 1 required positional argument" with the
    # KeyboardInterrupt gone from its context: the command still ends as interrupted.
    import argparse

    from appkit import cli

    def body(args):
        hit = False
        try:
            signal.raise_signal(sig)
        except KeyboardInterrupt:
            hit = True
        if hit:
            raise TypeError("_get_wrapper_address() missing 1 required positional argument")

    assert cli.run(argparse.ArgumentParser(prog="t"), body, [], backend=False) == 130
    assert capsys.readouterr().err.strip() == "interrupted: nothing was written"
    # and a later run in the same process is not taken for an interrupted one
    with pytest.raises(TypeError, match="a real bug"):
        cli.run(argparse.ArgumentParser(prog="t"), _raise_type_error, [], backend=False)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def _raise_type_error(args):
    raise TypeError("a real bug")


def test_an_interrupt_python_cannot_raise_still_ends_the_command(capsys):
    # A Ctrl-C whose handler runs inside a finalizer (here __del__; in a sweep, a weakref
    # callback of distributed's) is "Exception ignored in ..." to Python, which goes on:
    # the command printed that traceback and ended with exit 0.
    import argparse

    from appkit import cli

    class Finalized:
        def __del__(self):
            signal.raise_signal(signal.SIGINT)
            for _ in range(10_000):     # the handler runs at one of these back edges
                pass

    def body(args):
        Finalized()                     # freed at once, its __del__ interrupted
        return 0

    assert cli.run(argparse.ArgumentParser(prog="t"), body, [], backend=False) == 130
    assert capsys.readouterr().err == "interrupted: nothing was written\n"


def test_an_interrupt_after_the_commit_says_the_results_are_complete(tmp_path, capsys):
    import argparse

    from appkit import cli
    from appkit.output import Run

    def body(args):
        with Run(tmp_path / "o") as run:
            run.path("a.json").write_text("{}")
            run.commit()
        signal.raise_signal(signal.SIGTERM)       # after the commit, before the end
        return 0

    assert cli.run(argparse.ArgumentParser(prog="t"), body, [], backend=False) == 130
    assert capsys.readouterr().err == \
        f"interrupted: the results in {tmp_path / 'o'} are complete\n"
    assert (tmp_path / "o" / "a.json").read_text() == "{}"


APP = """
import atexit, sys, time
from appkit.cli import early_signals
early_signals()                               # as an app's __main__ does
import argparse
from appkit import cli
from appkit.output import Run


class Slow:            # freed when the interpreter finalizes __main__, after the exit
    def __del__(self):  # functions and after it has reset every signal handler
        time.sleep(3)


slow = Slow()


def body(args):
    with Run(args.out) as run:
        run.path("a.json").write_text("{}")
        run.commit()
    atexit.register(time.sleep, float(args.exit_s))   # an exit function: Dask closing, say
    print("committed", flush=True)
    return 0


ap = argparse.ArgumentParser(prog="app")
ap.add_argument("out")
ap.add_argument("exit_s")
sys.exit(cli.entry(lambda: cli.run(ap, body, backend=False)))
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("exit_s", [3.0, 0.0])
def test_a_signal_as_the_command_exits_is_one_line_and_130(tmp_path, sig, exit_s):
    """During the exit functions: exit 130 and the line (it used to be 130 and no line).
    After them, during the interpreter's finalization, the process was killed by the
    signal (exit -2 or -15, no line); now it is gone by then, with its own exit code."""
    script = tmp_path / "app.py"
    script.write_text(APP)
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, str(script), str(out), str(exit_s)], cwd=ROOT,
                            env={**ENV, "PYTHONPATH": str(ROOT)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "committed\n"
    time.sleep(0.5)                   # into the exit function's 3 s, or past its 0 s
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    line = f"interrupted: the results in {out} are complete\n"
    if exit_s:
        assert (proc.returncode, err) == (130, line)
    else:                             # exited before the signal, or (loaded) just after it
        assert (proc.returncode, err) in ((0, ""), (130, line)), (proc.returncode, err)
    assert (out / "a.json").read_text() == "{}"


def test_a_margin_the_comparison_runs_cannot_keep_is_refused_before_the_folder_exists(tmp_path):
    out = tmp_path / "o"
    proc = run("robotarium_app", "--robots", "4", "--set", "fleet.margin=0.1", "--out", str(out))
    one_line_error(proc, "fleet.margin = 0.1 m is below the 0.12 m the Robotarium's barrier "
                         "certificates need")
    assert not out.exists()


HALF_BUILT = """
import argparse, signal, sys
from appkit import cli
from appkit.output import raise_interrupt

class HalfBuilt:
    def __del__(self):
        self.expr is None                # never set: pyparsing's Forward.__del__ fails so

def body(args):
    part = HalfBuilt()                   # dropped as the interruption unwinds
    raise_interrupt(signal.SIGTERM, None)

sys.exit(cli.run(argparse.ArgumentParser(prog="app"), body, [], backend=False))
"""


def test_an_object_an_interruption_leaves_half_built_says_nothing_as_it_goes():
    """SIGTERM while a module builds an object (matplotlib's parser, as the imports run):
    the object's finalizer fails as the interruption unwinds, and Python would print its
    traceback ("Exception ignored in ..."); the command says one line, exit 130."""
    proc = subprocess.run([sys.executable, "-c", HALF_BUILT], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.startswith("interrupted") and proc.stderr.count("\n") == 1, proc.stderr
