"""Run the parts, write the figures, report.pdf, trajectories and summary.json."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from . import mpc, part1, part3, plots, report
from .config import Config


def _reading(cfg: Config) -> str:
    return {"transposed": "rotation: C^T with the sheet's typo fixed (body-to-inertial, default)",
            "printed": "rotation: the sheet's matrix as printed, untransposed"}[cfg.model.rotation]


def part1_figures(cfg, prob, res, summary):
    t, X, U = prob.t, res.X, res.U
    tag = f"{_reading(cfg)}; {cfg.model.integrator} dt = {cfg.model.dt} s; method {summary['method']}"
    return [
        plots.states(t, X, "Part 1: states of the DDP trajectory", "part1_states",
                     f"The 12 states against time. Final position error "
                     f"{summary['final_position_error_m'] * 100:.3f} cm, final speed "
                     f"{summary['final_speed_mps'] * 100:.3f} cm/s. {tag}."),
        plots.thrusts(t, U, prob.params.hover_thrust, "Part 1: rotor thrusts",
                      "part1_thrusts", f"The four rotor thrusts u1..u4 against time; the dotted "
                      f"line is the hover thrust m g / 4. {tag}."),
        plots.path3d({"DDP path": (X, {"color": "tab:blue"})}, prob.x0, prob.goal,
                     "Part 1: 3D position trajectory", "part1_path3d",
                     f"Position from (-3, -2, -1) to the goal (5, 3, 2) in {t[-1]:.2f} s. {tag}."),
        plots.convergence(res, "Part 1: convergence history", "part1_convergence",
                          f"Cost per iteration (log scale), accepted line-search step size and "
                          f"regularization mu; {summary['iterations']} iterations, "
                          f"{summary['solve_time_s']:.2f} s, stop reason: {summary['reason']}. "
                          f"{tag}."),
    ]


def part2_figures(cfg, prob, plan, runs, summary, stats):
    t = prob.t
    d = summary["disturbances"]
    tag = (f"Plant: mass x{d['mass_scale']}, inertia x{d['inertia_scale']}, wind {d['wind_N']} N, "
           f"noise std {d['noise_std']}, seed {d['seed']} (disturbances "
           f"{'on' if d['enabled'] else 'off'}); MPC horizon {summary['horizon']} steps, "
           f"{summary['iterations']} iteration(s) per step, shrink {summary['shrink']}; "
           f"{_reading(cfg)}.")
    errs = ", ".join(f"{plots.LABELS[k]} {summary[k]['final_position_error_m'] * 100:.2f} cm"
                     + (f" (diverged at {summary[k]['diverged_at_s']:.2f} s)"
                        if summary[k]["diverged_at_s"] is not None else "")
                     for k in runs)
    paths = {"part-1 plan": (plan.X, {"color": plots.COLORS["plan"], "lw": 3, "alpha": 0.5})}
    paths.update({plots.LABELS[k]: (X, {"color": plots.COLORS[k]}) for k, (X, _) in runs.items()})
    return [
        plots.path3d(paths, prob.x0, prob.goal, "Part 2: paths on the disturbed plant",
                     "part2_path3d", f"3D paths of the three controllers. Final errors: {errs}. {tag}",
                     zoom_on=plan.X),
        plots.compare_positions(t, runs, plan.X, "Part 2: positions against time",
                                "part2_positions", f"x, y, z of each controller and the plan. {tag}"),
        plots.tracking_error(t, runs, plan.X, prob.goal, "Part 2: tracking error",
                             "part2_tracking_error",
                             f"Distance of the true position to the part-1 plan and to the goal. {tag}"),
        plots.compare_controls(t, runs, prob.params.hover_thrust, "Part 2: controls",
                               "part2_controls", f"Rotor thrusts applied by each controller. {tag}"),
        plots.step_times(stats.step_time_s, cfg.model.dt, "Part 2: MPC planning time per step",
                         "part2_step_times",
                         f"Wall time of each re-plan (estimate, warm start, DDP, first control); "
                         f"real-time factor {summary['mpc']['realtime_factor']:.2f}. {tag}"),
    ]


def part3_figures(cfg, prob, plan1, res, s3, other, mpc_run):
    t = prob.t
    c = s3
    tag = (f"Barrier {c['barrier']}, combine {c['combine']} ({c['barrier_states']} barrier "
           f"state(s)), alpha = {c['alpha']}, method {c['method']} with {c['regularization']} "
           f"regularization; {_reading(cfg)}.")
    mh = ", ".join(f"{v:.3f}" for v in c["min_h"])
    p1 = ", ".join(f"{v:.3f}" for v in c["part1_min_h"])
    X = res.X[:, :12]
    paths = {f"DBaS DDP ({c['combine']})": (X, {"color": "tab:blue", "lw": 2}),
             "part 1 (no obstacles)": (plan1.X, {"color": "0.5", "ls": "--"})}
    dist_runs = {f"DBaS DDP ({c['combine']})": X, "part 1": plan1.X}
    W_runs = {c["combine"]: res.X[:, 12:]}
    if other is not None:
        paths[f"DBaS DDP ({s3['comparison']['combine']})"] = (other[1].X[:, :12],
                                                             {"color": "tab:green"})
        dist_runs[f"DBaS DDP ({s3['comparison']['combine']})"] = other[1].X[:, :12]
        W_runs[s3["comparison"]["combine"]] = other[1].X[:, 12:]
    if mpc_run is not None:
        paths["recursive MPC with DBaS (disturbed plant)"] = (mpc_run[0], {"color": "tab:red"})
        dist_runs["MPC with DBaS"] = mpc_run[0]
    spheres = [(np.array(cc), r) for cc, r, _ in part3.SPHERES]
    cmp = ""
    if other is not None:
        o = s3["comparison"]
        cmp = (f" Comparison, combine {o['combine']} ({o['regularization']} regularization): "
               f"cost {o['cost']:.4g}, {o['iterations']} "
               f"iterations, {o['solve_time_s']:.2f} s, min h ({', '.join(f'{v:.3f}' for v in o['min_h'])}).")
    return [
        plots.path3d(paths, prob.x0, prob.goal, "Part 3: obstacle avoidance with barrier states",
                     "part3_path3d", f"Paths around the spheres h1, h2, h3 (surfaces). Minimum h "
                     f"along the DBaS path: ({mh}); part 1's path has ({p1}), so it crosses "
                     f"obstacles wherever a value is negative.{cmp} {tag}", spheres=spheres),
        plots.sphere_distances(t, dist_runs, part3.SPHERES, "Part 3: distance to each sphere",
                               "part3_distances", f"||p - c_i|| - 1 against time; below zero "
                               f"is inside sphere i. {tag}"),
        plots.barrier_states(t, W_runs, "Part 3: barrier states", "part3_barrier_states",
                             f"The barrier states w of eq. 15 along the solutions. {tag}"),
        plots.states(t, X, "Part 3: states of the DBaS trajectory", "part3_states",
                     f"The 12 quadrotor states. Final position error "
                     f"{c['final_position_error_m'] * 100:.3f} cm, final speed "
                     f"{c['final_speed_mps'] * 100:.3f} cm/s. {tag}"),
        plots.thrusts(t, res.U, prob.params.hover_thrust, "Part 3: rotor thrusts",
                      "part3_thrusts", f"Rotor thrusts of the DBaS solution. {tag}"),
        plots.convergence(res, "Part 3: convergence history", "part3_convergence",
                          f"{c['iterations']} iterations, {c['solve_time_s']:.2f} s, stop "
                          f"reason: {c['reason']}. {tag}"),
    ]


def print_part3(s):
    print(f"part 3: {s['iterations']} iterations, {s['solve_time_s']:.3f} s, cost {s['cost']:.6g}, "
          f"converged {s['converged']} ({s['reason']})")
    print(f"        final position error {s['final_position_error_m'] * 100:.3f} cm, final speed "
          f"{s['final_speed_mps'] * 100:.3f} cm/s; min h {[round(v, 4) for v in s['min_h']]} "
          f"(part 1: {[round(v, 4) for v in s['part1_min_h']]})")
    if "comparison" in s:
        o = s["comparison"]
        print(f"        combine {o['combine']}: cost {o['cost']:.6g}, {o['iterations']} iterations, "
              f"{o['solve_time_s']:.3f} s, min h {[round(v, 4) for v in o['min_h']]}")


def print_part1(s):
    print(f"part 1: {s['iterations']} iterations, {s['solve_time_s']:.3f} s, cost {s['cost']:.6g}, "
          f"converged {s['converged']} ({s['reason']})")
    if s.get("compile_s", 0.0) + s.get("generation_s", 0.0) > 0.5:
        print(f"        (before that, once per machine: model code generated in "
              f"{s.get('generation_s', 0.0):.1f} s, compiled by numba in {s['compile_s']:.1f} s; "
              f"later runs load both from their caches)")
    print(f"        final position error {s['final_position_error_m'] * 100:.3f} cm, "
          f"final speed {s['final_speed_mps'] * 100:.3f} cm/s")


def print_part2(s):
    print("part 2 (disturbed plant)        final error (cm)   final speed (cm/s)   note")
    for k in ("open_loop", "feedback", "mpc"):
        r = s[k]
        note = f"diverged at {r['diverged_at_s']:.2f} s" if r["diverged_at_s"] is not None else ""
        print(f"  {plots.LABELS[k]:<28} {r['final_position_error_m'] * 100:>16.3f} "
              f"{r['final_speed_mps'] * 100:>20.3f}   {note}")
    m = s["mpc"]["step_time_ms"]
    print(f"  MPC step time p50 {m['p50']:.2f} ms, p99 {m['p99']:.2f} ms, max {m['max']:.2f} ms; "
          f"real-time factor {s['mpc']['realtime_factor']:.2f}; "
          f"re-plan failures {s['mpc']['replan_failures']}")


def run_tasks(cfg: Config, task: str, out: Path, verbose=False, keep_figures=False):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary, sections = {}, []
    prob, plan, s1 = part1.run(cfg, verbose=verbose)
    summary["part1"] = s1
    print_part1(s1)
    if not s1["converged"]:
        print(f"warning: part 1 did not converge: {s1['reason']}")
    np.savez(out / "trajectory_part1.npz", t=prob.t, X=plan.X, U=plan.U, K=plan.K, k=plan.k)
    sections.append(("Part 1", part1_figures(cfg, prob, plan, s1)))
    if task in ("part2", "all"):
        runs, s2, stats = mpc.run(cfg, prob, plan)
        summary["part2"] = s2
        print_part2(s2)
        arrays = {"t": prob.t, "X_plan": plan.X, "U_plan": plan.U}
        for k, (X, U) in runs.items():
            arrays[f"X_{k}"], arrays[f"U_{k}"] = X, U
        arrays["mpc_step_time_s"] = np.array(stats.step_time_s)
        np.savez(out / "trajectory_part2.npz", **arrays)
        sections.append(("Part 2", part2_figures(cfg, prob, plan, runs, s2, stats)))
    if task in ("part3", "all"):
        prob3, g, res3, s3, other = part3.run(cfg, plan.X, verbose=verbose)
        summary["part3"] = s3
        print_part3(s3)
        if not s3["strictly_safe"] or not s3["converged"]:
            print(f"warning: part 3 converged {s3['converged']}, strictly safe {s3['strictly_safe']}")
        np.savez(out / "trajectory_part3.npz", t=prob3.t, X=res3.X[:, :12], W=res3.X[:, 12:],
                 U=res3.U)
        mpc_run = None
        if cfg.part3.mpc:
            X, U, diverged_at, ctrl, wall = mpc.run_mpc_only(
                cfg, prob3, res3, augment=part3.augmenter(cfg, prob3.goal), alpha=cfg.part3.alpha)
            s3m = mpc.mpc_summary(cfg, prob3, X, diverged_at, ctrl, wall, res3.U.shape[0])
            s3m["min_h"] = part3.min_h(X)
            s3m["strictly_safe"] = bool(min(s3m["min_h"]) > 0)
            summary["part3_mpc"] = s3m
            print(f"part 3 MPC: final error {s3m['final_position_error_m'] * 100:.3f} cm, "
                  f"min h {[round(v, 4) for v in s3m['min_h']]}, step time p50 "
                  f"{s3m['step_time_ms']['p50']:.2f} ms, re-plan failures {s3m['replan_failures']}")
            np.savez(out / "trajectory_part3_mpc.npz", t=prob3.t[: X.shape[0]], X=X, U=U)
            mpc_run = (X, U)
        sections.append(("Part 3", part3_figures(cfg, prob3, plan, res3, s3, other, mpc_run)))
    settings = cfg.as_dict()
    keys = {"Part 1": "part1", "Part 2": "part2", "Part 3": "part3"}
    for title, figures in sections:
        section_settings = {"model": settings["model"], "part1": settings["part1"]}
        if keys[title] != "part1":
            section_settings[keys[title]] = settings[keys[title]]
        report.save_section(out, keys[title], title, figures, section_settings)
        if not keep_figures:
            for _, fig, _ in figures:
                plt.close(fig)
    # This run's parts replace their earlier entries; other parts' entries stay.
    remove = ["part3_mpc"] if task in ("part3", "all") and not cfg.part3.mpc else []
    report.update_summary(out, summary, remove)
    report.build(out)
    print(f"wrote {out}/: report.pdf, summary.json, trajectory npz files and "
          f"{sum(len(f) for _, f in sections)} figures")
    return summary
