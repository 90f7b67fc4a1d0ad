"""Run the parts, write the figures, report.pdf, trajectories and summary.json."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import mpc, part1, plots, report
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
        plots.thrusts(t, U, prob.model.params.hover_thrust, "Part 1: rotor thrusts",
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
        plots.compare_controls(t, runs, prob.model.params.hover_thrust, "Part 2: controls",
                               "part2_controls", f"Rotor thrusts applied by each controller. {tag}"),
        plots.step_times(stats.step_time_s, cfg.model.dt, "Part 2: MPC planning time per step",
                         "part2_step_times",
                         f"Wall time of each re-plan (estimate, warm start, DDP, first control); "
                         f"real-time factor {summary['mpc']['realtime_factor']:.2f}. {tag}"),
    ]


def print_part1(s):
    print(f"part 1: {s['iterations']} iterations, {s['solve_time_s']:.3f} s, cost {s['cost']:.6g}, "
          f"converged {s['converged']} ({s['reason']})")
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
    for _, figures in sections:
        for name, fig, _ in figures:
            fig.savefig(out / f"{name}.png", dpi=110)
    report.save_json(out / "summary.json", summary)
    report.write(out / "report.pdf", sections, summary, cfg.as_dict(), close=not keep_figures)
    print(f"wrote {out}/: report.pdf, summary.json, trajectory npz files and "
          f"{sum(len(f) for _, f in sections)} figures")
    return summary
