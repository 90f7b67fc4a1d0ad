"""python -m benchmarks --quick runs every case and renders docs/performance.md's page; its
part-1 optimum agrees with IPOPT's and fatrop's, fatrop's part-3 optimum with IPOPT's (where
casadi is installed), and mim_solvers' MPC runs its short loop (where it is installed)."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quick_benchmarks_run_every_case_and_render_the_page(tmp_path):
    out, page = tmp_path / "b.json", tmp_path / "p.md"
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--runs", "1",
                           "--out", str(out), "--page", str(page)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600,
                          env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(out.read_text())
    text = page.read_text()
    for header in ("## Part 1", "## One iteration", "## Part 2", "## Part 3", "## Unicycle",
                   "## Robotarium", "## Several robots", "## Several robots: the joint plan "
                   "against the consensus", "## Swarms beyond the testbed", "## Sweeps on Dask",
                   "## Part 1 by integrator", "## Generated model", "## Standard problems"):
        assert header in text, header
    for peer in ("ipopt", "fatrop"):
        other = r["part1"][peer]
        if "skipped" not in other:
            assert abs(r["part1"]["hybrid"]["cost"] - other["cost"]) < 1e-8 * other["cost"]
    fatrop = r["part3"]["fatrop_warm"]
    if "skipped" not in fatrop:          # the constrained optimum IPOPT finds too
        assert fatrop["success"], fatrop["status"]
        assert abs(fatrop["cost"] - r["part3"]["ipopt_warm"]["cost"]) < 1e-6 * fatrop["cost"]
    mim = r["mpc"]["default"]["mim_solvers"]
    if "skipped" not in mim:
        assert mim["diverged_at"] is None and mim["steps"] == 100      # short in a quick run
        assert mim["p50_ratio_peer_over_ours"] > 0 and mim["p99_ratio_peer_over_ours"] > 0
        assert "mim_solvers / core_ddp per re-plan" in text
    # Rendering again from the JSON alone gives the same tables.
    again = tmp_path / "again.md"
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--page-from", str(out),
                           "--page", str(again)], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert again.read_text() == text
