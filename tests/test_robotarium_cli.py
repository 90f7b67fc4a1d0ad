"""python -m robotarium_app writes its figures, video, data files and summary entry."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pdfplumber
import pytest

from robotarium_app.local.metrics import FINAL_TURN_S

ROOT = Path(__file__).resolve().parents[1]


def test_cli_writes_every_promised_file_and_key(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "robotarium_app", "--mode", "both", "--out",
                           str(out)], cwd=ROOT, capture_output=True, text=True,
                          env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"}, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    for name in ("robotarium_paths.png", "robotarium_tracking_error.png",
                 "robotarium_commands.png", "robotarium.mp4", "robotarium_ff.npz",
                 "robotarium_ffb.npz", "robotarium_return.npz", "report.pdf"):
        assert (out / name).stat().st_size > 1000, name
    s = json.loads((out / "summary.json").read_text())["robotarium"]
    assert s["video"] == "robotarium.mp4"
    for exp in ("ff", "ffb"):
        for key in ("final_position_error_m", "final_heading_error_rad", "rms_tracking_error_m",
                    "max_tracking_error_m", "simulator_errors", "loop_time_ms"):
            assert key in s[exp], (exp, key)
        assert s[exp]["simulator_errors"] == {"boundary": 0, "collision": 0, "actuator": 0}
        assert {"p50", "p99", "max"} <= set(s[exp]["loop_time_ms"])
    assert s["ffb"]["final_position_error_m"] < 0.05
    assert s["ff"]["final_position_error_m"] > 5 * s["ffb"]["final_position_error_m"]
    # the plan's final turn, as the unicycle's own step gives it (psi' = psi + dt omega) and
    # as the report says it
    d = np.load(out / "robotarium_ffb.npz")
    n = round(FINAL_TURN_S / s["model"]["time_step_s"])
    omega = d["V_plan"][-n:, 1]
    turn = abs(omega.sum() * s["model"]["time_step_s"])
    assert abs(d["X_plan"][-1, 2] - d["X_plan"][-1 - n, 2]) == pytest.approx(turn, abs=1e-9)
    assert s["ffb"]["plan_final_turn_rad"] == pytest.approx(turn, abs=1e-9)
    assert s["ffb"]["plan_final_turn_rate_radps"] == pytest.approx(abs(omega).max(), rel=1e-12)
    with pdfplumber.open(out / "report.pdf") as pdf:
        text = " ".join((p.extract_text() or "").replace("\n", " ") for p in pdf.pages)
    assert (f"ffb's plan turns the heading by {turn:.2f} rad, at up to "
            f"{abs(omega).max():.2f} rad/s, to the goal's") in text
    # the planning limit in rad/s, and the simulator's own axle as its Robotarium class has it
    import inspect

    import rps.robotarium_abc as abc
    m = s["model"]
    assert m["plan_limit_radps"] == pytest.approx(s["plan"]["wheel_margin"]
                                                  * m["wheel_limit_radps"], rel=1e-12)
    assert f"self.base_length = {m['simulator_axle_length_m']}" in inspect.getsource(abc)
    assert f"its own axle, {m['simulator_axle_length_m']} m, only to count" in text
    r = abc.RobotariumABC.__init__.__code__.co_consts            # the class's own numbers
    v, w = m["simulator_limits"]
    assert v in r and w == pytest.approx(2 * (0.016 / 0.11) * (v / 0.016), rel=1e-12)
    assert f"clips the speed at {v:.3g} m/s and the turn rate at {w:.3g} rad/s" in text
    assert f"{m['plan_limit_radps']:.4g} rad/s" in text


def test_cli_refuses_a_bad_start(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[plan]\nstart = [0.0, 0.0, 0.0]\n")
    proc = subprocess.run([sys.executable, "-m", "robotarium_app", "--config", str(cfg), "--out",
                           str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True,
                          env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2
    assert "plan.start (0.000, 0.000) is not safe: obstacle 1" in proc.stderr


def test_cli_with_several_robots_writes_the_fleet_section(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "robotarium_app", "--robots", "3", "--mode",
                           "ffb", "--no-video", "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True,
                          env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"}, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    for name in ("fleet_paths.png", "fleet_swap_paths.png", "fleet_pair_distance.png",
                 "fleet_ffb.npz", "fleet_independent.npz", "fleet_certificates.npz",
                 "fleet_swap.npz", "fleet_swap_certificates.npz", "report.pdf"):
        assert (out / name).stat().st_size > 1000, name
    assert not (out / "robotarium_ffb.npz").exists()
    s = json.loads((out / "summary.json").read_text())["fleet"]
    assert s["robots"] == 3 and s["planner"] == "joint"
    assert set(s) >= {"ffb", "independent", "certificates", "swap", "swap_certificates"}
    # the swap has no obstacle; the planners side by side at the session's 3 robots
    assert s["swap"]["min_obstacle_clearance_m"] is None
    assert s["swap"]["simulator_errors"] == {"boundary": 0, "collision": 0, "actuator": 0}
    assert [(r["robots"], r["planner"]) for r in s["planners"]] == [(3, "joint"),
                                                                    (3, "consensus")]
    assert s["ffb"]["simulator_errors"] == {"boundary": 0, "collision": 0, "actuator": 0}
    assert s["ffb"]["min_pair_distance_m"] > 0.11
    assert len(s["ffb"]["final_position_errors_m"]) == 3
