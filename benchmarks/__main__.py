"""python -m benchmarks [--quick] [--out FILE]: speed, side by side with IPOPT and Crocoddyl."""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import sys
from pathlib import Path

from . import cases


def machine() -> dict:
    info = {"python": platform.python_version(), "platform": platform.platform(),
            "cpus": os.cpu_count()}
    try:
        import numpy as np
        info["numpy"] = np.__version__
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


def fmt(t):
    return (f"{t['median'] * 1e3:9.1f} ms [{t['min'] * 1e3:.1f}, {t['max'] * 1e3:.1f}] "
            f"({t['page_faults_per_run']:.0f} page faults)")


def report(r):
    lines = []
    p1 = r["part1"]
    lines.append("1. Part 1 (N = 800)            time (median [min, max])        iters  cost")
    for m in ("hybrid", "ddp", "ilqr"):
        if m in p1:
            s = p1[m]
            sp = s["per_iteration_s"]
            lines.append(f"   core_ddp {m:<8} {fmt(s['time_s'])}  {s['iterations']:5d}  "
                         f"{s['cost']:.10g}   per iteration: derivatives {sp['derivatives'] * 1e3:.1f} "
                         f"ms, backward {sp['backward'] * 1e3:.1f} ms, rollouts {sp['rollout'] * 1e3:.1f} ms")
    ip = p1["ipopt"]
    if "skipped" in ip:
        lines.append(f"   IPOPT: skipped ({ip['skipped']})")
    else:
        lines.append(f"   CasADi+IPOPT     {fmt(ip['time_s'])}  {ip['iterations']:5d}  "
                     f"{ip['cost']:.10g}   IPOPT / ours = {ip['time_ratio_ipopt_over_ours']:.2f}, "
                     f"cost gap {ip['cost_gap_rel']:.2e} (setup {ip['setup_s']:.2f} s)")
    sc = r["scaling"]
    lines.append("2. Scaling: " + ", ".join(f"N={row['N']}: {row['time_per_iteration_s'] * 1e3:.1f} ms/it"
                                          for row in sc["rows"])
                 + f"; fitted exponent {sc['fitted_exponent']:.2f}")
    for name, m in r["mpc"].items():
        lines.append(f"3. MPC {name} (horizon {m['horizon']}, {m['iterations']} it/step): p50 "
                     f"{m['step_ms']['p50']:.2f} ms, p99 {m['step_ms']['p99']:.2f} ms, max "
                     f"{m['step_ms']['max']:.2f} ms, real-time factor {m['realtime_factor']:.2f}")
    p3 = r["part3"]
    lines.append(f"4. Part 3: {fmt(p3['time_s'])}, {p3['iterations']} iterations, "
                 f"{p3['multiple_of_part1']:.1f} x part 1")
    u = r["unicycle"]
    line = (f"5. Unicycle (N = 300): core_ddp ddp {fmt(u['ddp']['time_s'])}, {u['ddp']['iterations']} "
            f"it, J = {u['ddp']['cost']:.10g} (hybrid {u['hybrid']['time_s']['median'] * 1e3:.1f} ms, "
            f"{u['hybrid']['iterations']} it)")
    if "skipped" in u["crocoddyl"]:
        line += f"; Crocoddyl skipped ({u['crocoddyl']['skipped']})"
    else:
        c = u["crocoddyl"]
        line += (f"; Crocoddyl {fmt(c['time_s'])}, {c['iterations']} it, J = {c['cost']:.10g}; "
                 f"ours / Crocoddyl = {c['time_ratio_ours_over_crocoddyl']:.1f}, cost gap "
                 f"{c['cost_gap_rel']:.1e}")
    lines.append(line)
    ig = r["integrators"]
    lines.append("7. Part 1 by integrator: " + ", ".join(
        f"{k} {v['time_s']['median'] * 1e3:.1f} ms ({v['iterations']} it)"
        for k, v in ig.items() if isinstance(v, dict))
        + f"; RK4 / Euler = {ig['rk4_over_euler']:.2f}")
    hg = r["hand_vs_generated"]
    lines.append(f"8. Part 1, generated model {hg['generated']['time_s']['median'] * 1e3:.1f} ms "
                 f"against the former hand-written one {hg['hand']['time_s']['median'] * 1e3:.1f} "
                 f"ms: generated / hand = {hg['generated_over_hand']:.2f}")
    lines.append("9. Standard problems (core_ddp hybrid | IPOPT from the same guess | IPOPT "
                 "from ours):")
    for name, row in r["standard_problems"].items():
        ip = row["ipopt"]
        if "skipped" in ip:
            lines.append(f"   {name}: {row['time_s']['median'] * 1e3:.1f} ms, J = "
                         f"{row['cost']:.10g}; IPOPT skipped")
            continue
        lines.append(f"   {name:<20} {row['time_s']['median'] * 1e3:8.1f} ms {row['iterations']:4d} it "
                     f"J = {row['cost']:.10g} | {ip['time_s']['median'] * 1e3:8.1f} ms "
                     f"{ip['iterations']:4d} it J = {ip['cost']:.10g} ({ip['status']}) | "
                     f"J = {row['ipopt_from_ours']['cost']:.10g}")
    p3 = r["part3"]
    if "time_s" in p3.get("ipopt_warm", {}):
        w = p3["ipopt_warm"]
        lines.append(f"10. Part 3 against IPOPT on the constrained NLP (warm started from ours): "
                     f"{w['time_s']['median'] * 1e3:.0f} ms, {w['iterations']} it, J = "
                     f"{w['cost']:.6g}; IPOPT / ours = {w['ratio_ipopt_over_ours']:.2f}; our "
                     f"part-1 cost {p3['part1_cost']:.6g} is "
                     f"{100 * w['dbas_above_constrained_optimum']:.1f} % above its optimum")
    rb = r["robotarium"]
    lines.append(f"6. Robotarium: plan {fmt(rb['plan_time_s'])} ({rb['plan_iterations']} it), ffb loop "
                 f"compute p50 {rb['ffb_loop_ms']['p50']:.3f} ms, p99 {rb['ffb_loop_ms']['p99']:.3f} ms")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer runs and cases (a smoke test)")
    ap.add_argument("--runs", type=int, default=None, help="timed runs per figure (default 9)")
    ap.add_argument("--out", type=Path, default=Path("results/benchmarks.json"))
    ap.add_argument("--plain-allocator", action="store_true",
                    help="skip core_ddp.allocator.tune_allocator() (which the project's CLIs call)")
    args = ap.parse_args(argv)
    runs = args.runs or (2 if args.quick else 9)
    from core_ddp.allocator import tune_allocator
    tuned = False if args.plain_allocator else tune_allocator()
    r = {"machine": machine(), "runs": runs, "quick": args.quick, "allocator_tuned": tuned}
    for key, fn in (("part1", cases.quadrotor_part1), ("scaling", cases.scaling),
                    ("mpc", cases.mpc), ("unicycle", cases.unicycle),
                    ("robotarium", cases.robotarium), ("integrators", cases.integrators),
                    ("hand_vs_generated", cases.hand_vs_generated),
                    ("standard_problems", cases.standard_problems)):
        print(f"running {key} ...", file=sys.stderr, flush=True)
        gc.collect()
        gc.freeze()   # earlier cases' objects out of the collector's way
        r[key] = fn(runs, args.quick)
    print("running part3 ...", file=sys.stderr, flush=True)
    gc.collect()
    gc.freeze()
    r["part3"] = cases.part3(runs, args.quick, r["part1"]["hybrid"]["time_s"]["median"])
    text = report(r)
    print(text)
    print(f"allocator tuned (core_ddp.allocator.tune_allocator): {tuned}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(r, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
