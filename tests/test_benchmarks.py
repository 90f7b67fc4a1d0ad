"""python -m benchmarks --quick runs every case and renders docs/performance.md's page; its
part-1 optimum agrees with IPOPT's and fatrop's, fatrop's part-3 optimum with IPOPT's, and
mim_solvers' MPC runs its short loop. Each peer's check is its own test, reported as skipped
(naming what is missing) where its package is not installed; where it is, the benchmark
must have run it."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import peers

ROOT = Path(__file__).resolve().parents[1]
HEADERS = ("## Part 1", "## One iteration", "## Part 2", "## Part 3", "## Unicycle",
           "## Robotarium", "## Several robots", "## Several robots: the joint plan against "
           "the consensus", "## Swarms beyond the testbed", "## Sweeps on Dask",
           "## Part 1 by integrator", "## Generated model", "## Standard problems")

no_casadi = pytest.mark.skipif(not peers.have("casadi"),
                               reason=f"casadi is not installed: no IPOPT ({peers.INSTALL})")
no_fatrop = pytest.mark.skipif(not peers.have_fatrop(), reason="casadi's fatrop plugin is not "
                               f"installed: no fatrop ({peers.INSTALL})")
no_mim = pytest.mark.skipif(                  # crocoddyl first: mim_solvers needs it loaded
    not all(peers.have(m) for m in ("crocoddyl", "pinocchio", "mim_solvers")),
    reason=f"crocoddyl, pinocchio or mim_solvers is not installed ({peers.INSTALL})")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One quick run of every case: (results, the page's text, the results' file)."""
    folder = tmp_path_factory.mktemp("bench")
    out, page = folder / "b.json", folder / "p.md"
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--runs", "1",
                           "--out", str(out), "--page", str(page)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600,
                          env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text()), page.read_text(), out


def ran(entry: dict) -> dict:
    """A peer's entry, which must not say it was skipped: its package is installed."""
    assert "skipped" not in entry, entry["skipped"]
    return entry


def test_quick_benchmarks_run_every_case_and_render_the_page(quick, tmp_path):
    _, text, out = quick
    for header in HEADERS:
        assert header in text, header
    # Rendering again from the JSON alone gives the same tables.
    again = tmp_path / "again.md"
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--page-from", str(out),
                           "--page", str(again)], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert again.read_text() == text


@no_casadi
def test_part1_optimum_agrees_with_ipopts(quick):
    r = quick[0]["part1"]
    other = ran(r["ipopt"])
    assert abs(r["hybrid"]["cost"] - other["cost"]) < 1e-8 * other["cost"]


@no_fatrop
def test_part1_optimum_agrees_with_fatrops_and_its_part3_optimum_with_ipopts(quick):
    r = quick[0]
    other = ran(r["part1"]["fatrop"])
    assert abs(r["part1"]["hybrid"]["cost"] - other["cost"]) < 1e-8 * other["cost"]
    fatrop = ran(r["part3"]["fatrop_warm"])          # the constrained optimum IPOPT finds too
    assert fatrop["success"], fatrop["status"]
    assert abs(fatrop["cost"] - ran(r["part3"]["ipopt_warm"])["cost"]) < 1e-6 * fatrop["cost"]


@no_mim
def test_mim_solvers_runs_the_short_mpc_loop(quick):
    r, text, _ = quick
    mim = ran(r["mpc"]["default"]["mim_solvers"])
    assert mim["diverged_at"] is None and mim["steps"] == 100      # short in a quick run
    assert mim["p50_ratio_peer_over_ours"] > 0 and mim["p99_ratio_peer_over_ours"] > 0
    assert "mim_solvers / core_ddp per re-plan" in text


def test_several_runs_head_the_page_with_their_headline_figures_and_median(quick, tmp_path):
    """--page-from with three runs: each headline figure of each run and their median (by
    statistics.median), against its goal; a run whose peer was skipped shows "-"."""
    import statistics
    r, _, _ = quick
    paths, ratios = [], [9.0, 12.0, 10.5]
    for i, ratio in enumerate(ratios):
        run = json.loads(json.dumps(r))
        run["part1"]["fatrop"]["time_ratio_fatrop_over_ours"] = ratio
        if i == 2:
            run["mpc"]["default"]["mim_solvers"] = {"skipped": "not installed"}
        paths.append(tmp_path / f"run{i + 1}.json")
        paths[-1].write_text(json.dumps(run))
    page = tmp_path / "p.md"
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--page-from", *map(str, paths),
                           "--page", str(page)], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rows = {line.split(" | ")[0].strip("| "): [c.strip() for c in line.strip("|").split("|")]
            for line in page.read_text().splitlines() if line.startswith("| ")}
    part1 = rows["part 1: fatrop / ours"]
    assert part1[1:4] == [f"{v:.2f}" for v in ratios]
    assert part1[4] == f"{statistics.median(ratios):.2f}" and part1[5:] == [">= 10", "yes"]
    p50 = rows["MPC re-plan p50: mim_solvers / ours"]
    assert p50[3] == "-"
    if "skipped" not in r["mpc"]["default"]["mim_solvers"]:
        got = [r["mpc"]["default"]["mim_solvers"]["p50_ratio_peer_over_ours"]] * 2
        assert p50[4] == f"{statistics.median(got):.2f}"
    bad = subprocess.run([sys.executable, "-m", "benchmarks", "--page-from", str(paths[0]),
                          str(tmp_path / "missing.json"), "--page", str(page)], cwd=ROOT,
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "missing.json: cannot read it" in bad.stderr
    (tmp_path / "list.json").write_text("[]")
    bad = subprocess.run([sys.executable, "-m", "benchmarks", "--page-from", str(paths[0]),
                          str(tmp_path / "list.json"), "--page", str(page)], cwd=ROOT,
                         capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr
    assert "list.json: not the results of python -m benchmarks" in bad.stderr
