"""The Robotarium section of report.pdf: text, table and captions as templates that quote the
session's summary.json entry (`key`: "robotarium" for one robot, "fleet" for several)."""

from __future__ import annotations

from appkit.document import Table
from robotarium_app.onboard.safety import PROJECTION, SEPARATION

from . import swap
from .figures import label
from .metrics import FINAL_TURN_S, GOAL_TOLERANCE

ONE_ROBOT = [
    "One Robotarium robot, a unicycle driven by its two wheel speeds, drives from its start "
    "pose to a goal pose around a disc on the arena floor. The same DDP solver as in parts 1 "
    "to 3 plans its path. The model is the simulator's own Euler step of the unicycle, and "
    "the controls are the wheel speeds $u = (\\Omega_R, \\Omega_L)$. In this section the state is "
    "the pose $\\xi_t = (x_t, y_t, \\psi_t)$, with $x_t$ and $y_t$ its coordinates:",
    "$$x_{t+1} = x_t + \\Delta t\\,v_t \\cos\\psi_t, \\quad y_{t+1} = y_t + \\Delta t\\,v_t "
    "\\sin\\psi_t, \\quad \\psi_{t+1} = \\psi_t + \\Delta t\\,\\omega_t$$ #unicycle",
    "$$v = \\frac{r_w}{2}(\\Omega_R + \\Omega_L), \\qquad \\omega = \\frac{r_w}{L}(\\Omega_R - "
    "\\Omega_L)$$ #wheels",
    "with the heading $\\psi$. The wheel radius $r_w$ = {robotarium.model.wheel_radius_m} "
    "m, the axle length $L$ = {robotarium.model.axle_length_m} m and the step $\\Delta t$ = "
    "{robotarium.model.time_step_s} s are the constants of Robotarium 2.1.0, the version the "
    "testbed runs [@robotarium210]. There the axle length and the robot's diameter are both "
    "0.11 m. The runs of this report are in the Robotarium's Python simulator as the "
    "package registry ships it: its only release there, numbered 0.0.0 and uploaded on 4 "
    "March 2020 (the Python Package Index's record of the package). The program plans and "
    "tracks in wheel speeds. It turns them "
    "into $(v, \\omega)$ by [#wheels], with the testbed's $L$, and sends $(v, \\omega)$. "
    "The simulator of the 2020 release clips the speed at "
    "{robotarium.model.simulator_limits.0:.3g} m/s and the turn rate at "
    "{robotarium.model.simulator_limits.1:.3g} rad/s, each on its own, and moves the robot "
    "by what is left. It turns each command back into wheel speeds with its own axle, "
    "{robotarium.model.simulator_axle_length_m} m, only to count a wheel speed over its "
    "limit as an actuator error. The testbed's 2.1.0 clips the wheel speeds themselves, "
    "with its axle of 0.11 m [@robotarium210]. So in the 2020 release the axle never changes "
    "how the robot moves. In 2.1.0 it does so only where a wheel speed reaches its limit, "
    "and there it is the program's own $L$. The wheel-speed limit, "
    "{robotarium.model.wheel_limit_radps} rad/s, is a box on the controls, handled by "
    "the control-limited backward pass [@tassa2014]. Barrier states keep the robot off the "
    "four walls and the obstacle. Each experiment is planned from the pose measured at its "
    "start, before the robot moves. DRAWN",
    "The task chosen here goes from the pose ({robotarium.starts.0}) to "
    "({robotarium.goals.0}), with x and y in m and the heading in rad, in N = "
    "{robotarium.plan.N} steps ({robotarium.plan.horizon_s:.1f} s), AROUND. Its cost is",
    "$$J = \\sum_{t=0}^{N-1} \\left(\\frac{1}{2}\\|\\xi_t - \\xi_g\\|^2_{W_x} + \\frac{1}{2}"
    "\\|u_t\\|^2_{W_u} + \\alpha \\|w_t\\|^2\\right) + \\frac{1}{2}\\|\\xi_N - \\xi_g\\|^2_{W_N} + "
    "\\alpha \\|w_N\\|^2$$ #unicyclecost",
    "with the pose $\\xi_t = (x_t, y_t, \\psi_t)$, the goal's pose $\\xi_g$, $W_x$ = "
    "diag({robotarium.plan.Q}), $W_u$ = diag({robotarium.plan.R}), $W_N$ = "
    "diag({robotarium.plan.Qf}) and $\\alpha$ = {robotarium.plan.alpha}. The barrier states "
    "$w$ are zero at the goal. The plan keeps the wheel speeds within "
    "{robotarium.plan.wheel_margin:.0%} of their limit. It is found in two stages. The first "
    "is {robotarium.plan.warmup_iterations:#Gauss-Newton iteration} on the same cost with "
    "$W_N$ scaled by {robotarium.plan.warmup_scale}. Under that softer pull to the goal, the "
    "path finds its way around the obstacle. The second stage is at most "
    "{robotarium.plan.max_iter:#iteration} of the hybrid DDP of part 1 on the full cost, "
    "from there. Each barrier state is the {robotarium.plan.barrier} barrier $B(h)$ of part "
    "3 on one safety function $h$. The safety functions keep the four walls of "
    "the arena $[x_{min}, x_{max}] \\times [y_{min}, y_{max}]$ = "
    "[{robotarium.model.arena_m.0}, {robotarium.model.arena_m.1}] m $\\times$ "
    "[{robotarium.model.arena_m.2}, {robotarium.model.arena_m.3}] m at the robot's "
    "radius $\\rho_r$ = {robotarium.model.robot_radius_m} m plus a clearance $\\Delta_w$ = "
    "{robotarium.plan.wall_clearance_m} m, and the disc of center $o$ and radius $\\rho_o$ "
    "at $\\rho_r$ plus $\\Delta_o$ = {robotarium.plan.obstacle_clearance_m} m:",
    "$$h_{w1} = x - x_{min} - \\rho_r - \\Delta_w, \\qquad h_{w2} = x_{max} - x - \\rho_r - "
    "\\Delta_w, \\qquad h_o = \\|(x, y) - o\\|^2 - (\\rho_o + \\rho_r + \\Delta_o)^2$$ "
    "#unicyclesafety",
    "with $h_{w3}$ and $h_{w4}$ the same in $y$. The wheel-speed box changes the backward "
    "pass of part 1 [@tassa2014]. The feed-forward gain solves a box QP, and the "
    "feedback gains act only through the wheels it leaves off their bounds:",
    "$$k_t = \\arg\\min_{\\|\\bar u_t + k\\|_\\infty \\leq \\Omega_{plan}} \\frac{1}{2}\\, "
    "k^T Q^\\mu_{uu} k + Q_u^T k, \\qquad K_t^{\\mathrm{free}} = "
    "-\\left[(Q^\\mu_{uu})_{\\mathrm{free}}\\right]^{-1} "
    "Q^\\mu_{ux,\\mathrm{free}}, \\qquad K_t^{\\mathrm{clamped}} = 0$$ #boxqp",
    "Here $\\Omega_{plan}$ is the planning limit. A wheel is free where $k_t$ leaves it off "
    "its bounds. It is clamped where $k_t$ holds it at a bound. The subscript free selects "
    "the rows and columns of the free wheels.",
    "The sheet asks for two experiments. Feed-forward only (ff) replays the planned wheel "
    "speeds $\\bar u_t$. Feed-forward plus feedback (ffb) adds the DDP gains:",
    "$$u_t = \\mathrm{clip}\\left(\\bar u_t + K_t\\,(\\xi_t - \\bar \\xi_t),\\ "
    "\\pm\\Omega_{max}\\right)$$ #feedback",
    "with the heading error wrapped to $(-\\pi, \\pi]$ and each wheel speed clipped at the "
    "limit $\\Omega_{max}$.",
]
BETWEEN = [
    "One session runs ff, then drives the robot back to its start, then runs ffb. The drive "
    "back follows a plan of its own, tracked with feedback. It is the middle row of "
    "[#tab:robotarium_runs], not an experiment.",
]
DISTURBED = [
    "A simulator is ideal, so the local run adds seeded imperfections. The wheel speeds "
    "(left, right) are scaled by ({robotarium.disturbance.wheel_scale}) and biased by "
    "({robotarium.disturbance.wheel_bias}) rad/s. The commands $(v, \\omega)$ carry noise of "
    "standard deviations {robotarium.disturbance.velocity_noise.0} m/s and "
    "{robotarium.disturbance.velocity_noise.1} rad/s. The robot starts "
    "{robotarium.disturbance.pose_offset.0} m, {robotarium.disturbance.pose_offset.1} m and "
    "{robotarium.disturbance.pose_offset.2} rad away from the chosen start pose in x, y "
    "and heading, and the first plan starts where the robot is.",
]

UNDISTURBED = [     # the first paragraph of ONE_ROBOT_DISCUSSION, disturbances off
    "Without the disturbances the simulator steps the very model the plan was made on, "
    "from the planned start. So feed-forward alone follows the plan. Its tracking error "
    "reaches {robotarium.ff.max_tracking_error_m:.2cm} (RMS "
    "{robotarium.ff.rms_tracking_error_m:.2cm}), and the robot ends "
    "{robotarium.ff.final_position_error_m:.2cm} from the goal. With the DDP gains it ends "
    "{robotarium.ffb.final_position_error_m:.2cm} from it.",
]
ONE_ROBOT_DISCUSSION = [
    "Feed-forward alone cannot correct anything. The wheel asymmetry and bias turn the "
    "heading a little at every step. A heading error turns into a position error that "
    "grows with the distance driven ([#fig:robotarium_paths] and [#fig:robotarium_states]). "
    "The tracking error of ff ([#fig:robotarium_tracking_error]) reaches "
    "{robotarium.ff.max_tracking_error_m:.2cm}. With the DDP gains, ffb "
    "corrects the same disturbances as they arise, and its tracking error stays at "
    "{robotarium.ffb.rms_tracking_error_m:.2cm} RMS. [#tab:robotarium_runs] gives both final "
    "errors.",
    "The feedback costs wheel-speed margin ([#fig:robotarium_commands]). The plan's largest "
    "wheel speed, which ff replays, is {robotarium.ff.max_wheel_speed_radps:.2f} rad/s, "
    "against the {robotarium.model.wheel_limit_radps} rad/s limit. The corrections of ffb use "
    "part of the rest, up to {robotarium.ffb.max_wheel_speed_radps:.2f} rad/sCLIPPED. The "
    "simulator counts three kinds of error. A boundary error is a robot outside the arena, "
    "a collision error two robots too close, and an actuator error a wheel speed over its "
    "limit. It counted COUNTED. Its collision counter knows only robots, so the clearance "
    "from the obstacle is measured on the path. Between the robot's edge and the obstacle "
    "it is {robotarium.ffb.min_obstacle_clearance_m:.3f} m with feedback and "
    "{robotarium.ff.min_obstacle_clearance_m:.3f} m without.",
    "The sharp turn at the end of both runs ([#fig:robotarium_states] and "
    "[#fig:robotarium_commands]) is the plan's own. In its last "
    f"{FINAL_TURN_S:g} s, ffb's plan turns the heading by "
    "{robotarium.ffb.plan_final_turn_rad:.2f} rad, at up to "
    "{robotarium.ffb.plan_final_turn_rate_radps:.2f} rad/s, to the goal's. The goal's "
    "heading enters the cost only at the end, through $W_N$. A unicycle moves only along its "
    "heading. So the plan keeps the heading its path needs while distance remains, and "
    "turns where little is left.",
]

FLEET = [
    "{fleet.robots} robots start in columns, at least 0.5 m apart. That spread lets the "
    "testbed's initializer bring them there from their chargers. The two robots of each "
    "column swap places across the arena's horizontal center line. They pass each other, "
    "with the obstacle at the center. One barrier state on the product of a robot's safety "
    "functions keeps it off the walls and the obstacle. The plans keep the centers of every "
    "pair more than {fleet.margin_m} m apart. A plan whose robots start closer first takes "
    "them apart. The cost takes each robot to its goal in N = {fleet.plan.N} steps "
    "({fleet.plan.horizon_s:.1f} s).",
    "On the robots, a safety layer filters the commands of the uploaded program's "
    "experiments, the runs planned together (ff and ffb) and the drive back. The other runs "
    "are comparisons in the simulator alone, without the layer, which the table marks by a "
    "dash in its column. The layer acts where the "
    f"commands would bring two robots' centers within {100 * (SEPARATION - 2 * PROJECTION):.0f}"
    " cm of each other, or a robot to the arena's edge or onto the obstacle. There a small QP "
    "changes the commands as little as it can, within the wheel-speed limit. The QP is a "
    f"control barrier function on points {100 * PROJECTION:.0f} cm ahead of the robots. "
    "Elsewhere the commands go out as planned. So the feed-forward run stays feed-forward "
    "where the layer is idle. The table counts the steps in which the layer acted.",
]
JOINT = [
    "They are planned jointly with the DDP solver of the one-robot plan, as one system. The "
    "state stacks every "
    "robot's pose $(x, y, \\psi)$. The controls stack every robot's two wheel speeds. Every "
    "pair of robots has one barrier state on its squared center distance. So the state of M "
    "robots has $3M + M + M(M-1)/2$ entries, and the backward pass grows as its cube. This "
    "planner serves a few robots. By default it plans up to four.",
]
CONSENSUS = [
    "They are planned by consensus. Each robot has one small DDP, on its pose and its one "
    "barrier state. ADMM [@boyd2011] coordinates these DDPs on the pairs of robots that can "
    "come within reach of each other over the horizon. A bound from the robots' speed, "
    "starts and goals finds those pairs. For each such pair, the consensus keeps a copy of "
    "each of the two robots' paths, and keeps the two copies at least the margin apart. That "
    "separation is linearized about the robots' arrangement. "
    "Each robot's DDP pulls its path towards its copies. The primal residual measures how "
    "far the paths and their copies disagree. The dual residual measures how far the copies "
    "still move. The consensus stops when both are within 5 mm. Before any robot moves, the "
    "plan is checked against every pair's margin. All the robots' DDP problems have one "
    "shape. So each iteration solves them together, as one batch.",
]
RUNS_TEXT = [
    "The same scenario runs two more ways. Each runs in a fresh simulator under the same "
    "seeded disturbances. In the first, every robot is planned as if alone and run with "
    "feedback (independent). The second is the Robotarium's own answer. Its pose controller "
    "is filtered at every step by its barrier certificates [@wang2017]. The certificates "
    "are a QP on the commands. The QP keeps points a few centimeters ahead of the robots "
    "{fleet.margin_m} m apart, and inside the arena. So the robots' centers may come closer "
    "than that. The certificates do not know the floor obstacle. In this scenario they "
    "therefore solve a different problem. The robots also swap places across a circle with "
    "nothing on the floor. That is the certificates' own scenario, where both solve the same "
    "problem.",
]

FLEET_DISCUSSION = [
    "Planned alone, the robots meet in the middle. Their closest pair comes within "
    "{fleet.independent.min_pair_distance_m:.3f} m, and the simulator counts "
    "{fleet.independent.simulator_errors.collision} collision steps. Planned together, the "
    "closest pair keeps {fleet.ffb.min_pair_distance_m:.3f} m with feedback and "
    "{fleet.ff.min_pair_distance_m:.3f} m without. With feedback the simulator counts "
    "{fleet.ffb.simulator_errors.collision:#collision|collisions|no collisions}. With "
    "feedback every robot ends within {fleet.ffb.final_position_error_m:.2cm} of its goal, "
    "and without it within "
    "{fleet.ff.final_position_error_m:.2cm}. Under the barrier certificates the closest "
    "pair comes {fleet.certificates.min_pair_distance_m:.4f} m apart. The robot farthest "
    "from its goal ends {fleet.certificates.final_position_error_m:.2cm} from it. The "
    "obstacle is not in the certificates' model. Their closest approach to it is "
    "{fleet.certificates.min_obstacle_clearance_m:.3f} m, against "
    "{fleet.ffb.min_obstacle_clearance_m:.3f} m for the planned robots with feedback. A "
    "negative clearance is a robot over the obstacle.",
]
RETURN_DISCUSSION = [
    "The drive back starts where the feed-forward run left the robots. There the closest "
    "pair is {fleet.return.start_pair_distance_m:.3f} m apart. On the way back the closest "
    "pair keeps {fleet.return.min_pair_distance_m:.3f} m.",
]
SWAP_DISCUSSION = [
    "The swap across a circle is planned over {fleet.plan.swap_N} steps "
    "({fleet.plan.swap_horizon_s:.1f} s). That is longer than the columns' N, because the "
    "robots pass one after another at the center. Each robot adds "
    f"{swap.STEPS_PER_ROBOT} steps. In that swap both solve the same problem. The planned "
    "robots keep {fleet.swap.min_pair_distance_m:.3f} m apart and end within "
    "{fleet.swap.final_position_error_m:.2cm} of their goals. The certificates keep "
    "{fleet.swap_certificates.min_pair_distance_m:.3f} m and end within "
    "{fleet.swap_certificates.final_position_error_m:.2cm}.",
]


REFERENCES = {
    "robotarium210": "The Robotarium Python simulator, version 2.1.0, the version the testbed "
                     "runs (upstream commit b23069e4, April 2026): the physical constants of "
                     "its simulator's base class (time step 0.033 s, wheel radius 0.016 m, "
                     "base length 0.11 m, robot diameter 0.11 m).",
    "tassa2014": "Y. Tassa, N. Mansard and E. Todorov. Control-limited differential dynamic "
                 "programming. IEEE International Conference on Robotics and Automation "
                 "(ICRA), 2014.",
    "wilson2020": "S. Wilson, P. Glotfelter, L. Wang, S. Mayya, G. Notomista, M. Mote and M. "
                  "Egerstedt. The Robotarium: globally impactful opportunities, challenges, "
                  "and lessons learned in remote-access, distributed control of multirobot "
                  "systems. IEEE Control Systems Magazine, 2020.",
    "boyd2011": "S. Boyd, N. Parikh, E. Chu, B. Peleato and J. Eckstein. Distributed "
                "optimization and statistical learning via the alternating direction method "
                "of multipliers. Foundations and Trends in Machine Learning, 2011.",
    "wang2017": "L. Wang, A. D. Ames and M. Egerstedt. Safety barrier certificates for "
                "collisions-free multirobot systems. IEEE Transactions on Robotics, 2017.",
}


def parameters(key: str) -> list:
    """Appendix A's rows of a session: the unicycle."""
    return [["$r_w$", "wheel radius", f"{{{key}.model.wheel_radius_m}}", "m"],
            ["$L$", "axle length (Robotarium 2.1.0, the testbed's; used to plan and to "
             "send the commands)", f"{{{key}.model.axle_length_m}}", "m"],
            ["", "the simulator's own axle length (its 2020 release; used only to count "
             "actuator errors)", f"{{{key}.model.simulator_axle_length_m}}", "m"],
            ["$\\Delta t$", "the simulator's step", f"{{{key}.model.time_step_s}}", "s"],
            ["$\\Omega_{max}$", "wheel-speed limit", f"{{{key}.model.wheel_limit_radps}}",
             "rad/s"],
            ["$\\Omega_{plan}$", "planning limit on the wheel speeds, "
             f"{{{key}.plan.wheel_margin:.0%}} of $\\Omega_{{max}}$",
             f"{{{key}.model.plan_limit_radps:.4g}}", "rad/s"],
            ["$\\rho_r$", "robot radius", f"{{{key}.model.robot_radius_m}}", "m"],
            ["$\\Delta_w$, $\\Delta_o$", "clearances kept from the walls and the obstacle, beyond "
             "$\\rho_r$", f"{{{key}.plan.wall_clearance_m}}, {{{key}.plan.obstacle_clearance_m}}",
             "m"],
            ["$N$", "steps of the plan", f"{{{key}.plan.N}}", "-"],
            ["$W_x$, $W_u$, $W_N$", "running, control and terminal weights (diagonal)",
             f"({{{key}.plan.Q}}), ({{{key}.plan.R}}), ({{{key}.plan.Qf}})",
             "1/m\u00b2, 1/m\u00b2, 1/rad\u00b2 (states); s\u00b2/rad\u00b2 (wheels)"],
            ["$\\alpha$", "weight of the barrier states", f"{{{key}.plan.alpha}}", "-"]]


def limits(disturbed: bool) -> list:
    """What the one-robot session does not show, for the Conclusion."""
    return ["The Robotarium runs here are in its Python simulator"
            + (", with wheel errors, noise and a pose offset added to it" if disturbed else "")
            + ". The testbed runs the same planner from the uploaded program, outside this "
            "report."]


def answers(M: int, runs, clean: bool = False) -> list:
    """The report's Conclusion row of one robot's session with both experiments (clean: as
    `discussion`)."""
    if M > 1 or not {"ff", "ffb"} <= set(runs):
        return []
    return [("4. (bonus) DDP on the Robotarium: a unicycle, feed-forward only and "
             "feed-forward plus feedback, the planned path drawn on the floor",
             "Feed-forward alone ends {robotarium.ff.final_position_error_m:.2cm} from the "
             "goal, and with feedback {robotarium.ffb.final_position_error_m:.2cm}. The "
             f"simulator counted {COUNTED[clean]}. The upload is written to draw the "
             "planned path on the testbed's floor, which these runs in the simulator do not "
             "show.")]


DRAWN = {True: "The planned path, the start, the goal and the obstacle are drawn on the "
               "simulator's figure, which the testbed [@wilson2020] projects on the floor.",
         False: "On the testbed [@wilson2020] the uploaded program draws the planned path, "
                "the start, the goal and the obstacle on the figure projected on the floor. "
                "The runs of this report are in the Robotarium's own Python simulator, without "
                "its figure. That simulator does not model the testbed's wheels or its "
                "camera-measured poses. The paths figure and the video draw the same path, "
                "start, goal and obstacle in their own axes."}


def text(M: int, planner: str | None = None, disturbed: bool = True, runs=(),
         obstacles: int = 1, figure: bool = False) -> list:
    """The section's text before its tables; figure: whether the simulator drew its figure
    (the plan on it) in these runs."""
    if M == 1:
        around = ("around a disc of radius {robotarium.plan.obstacles.0.2} m at "
                  "({robotarium.plan.obstacles.0.0}, {robotarium.plan.obstacles.0.1})"
                  if obstacles == 1 else "around the obstacles of the settings appendix"
                  if obstacles else "on an empty floor")
        return [t.replace("AROUND", around).replace("DRAWN", DRAWN[figure])
                for t in ONE_ROBOT] + (
            BETWEEN if "return" in runs else []) + (DISTURBED if disturbed else [])
    return FLEET + (CONSENSUS if planner == "consensus" else JOINT) + RUNS_TEXT


COUNTED = {True: "no errors in either experiment",
           False: "{robotarium.ff.simulator_errors:errors} in ff and "
                  "{robotarium.ffb.simulator_errors:errors} in ffb"}


CLIPPED = {False: ". So the clip of [#feedback] never acts, and each correction is the one "
                  "its gains ask for",
           True: ", at the limit. There the clip of [#feedback] cuts corrections short of "
                 "what the gains ask"}


def discussion(M: int, runs, disturbed: bool = True, clean: bool = False,
               clipped: bool = False) -> list:
    """The comparison, where its runs are there; clean: the simulator counted no error in
    ff nor ffb; clipped: ffb's wheel speeds reached their limit."""
    if not {"ff", "ffb"} <= set(runs):
        return []
    if M == 1:
        one = ONE_ROBOT_DISCUSSION if disturbed else UNDISTURBED + ONE_ROBOT_DISCUSSION[1:]
        return [t.replace("COUNTED", COUNTED[clean]).replace("CLIPPED", CLIPPED[clipped])
                for t in one]
    return FLEET_DISCUSSION + (RETURN_DISCUSSION if "return" in runs else []) + (
        SWAP_DISCUSSION if {"swap", "swap_certificates"} <= set(runs) else [])


def planners_discussion(key: str, rows) -> list:
    """The joint and consensus plans of `planner_table` against each other, where the
    consensus plan costs the robots less at every size and keeps them closer."""
    pairs = [(i, j) for i, r in enumerate(rows) for j, q in enumerate(rows)
             if r.planner == "joint" and q.planner == "consensus" and r.robots == q.robots]
    if not pairs or not all(rows[j].own_cost < rows[i].own_cost and rows[j].min_pair_distance_m
                            < rows[i].min_pair_distance_m for i, j in pairs):
        return []
    i, j = pairs[0]
    sizes = " and ".join(str(n) for n in sorted({rows[i].robots for i, _ in pairs}))
    less = " and ".join(f"{100 * (1 - rows[j].own_cost / rows[i].own_cost):.0f} %"
                        for i, j in pairs)
    times = [rows[i].plan_time_s / rows[j].plan_time_s for i, j in pairs]
    faster = ("" if min(times) <= 1 else
              " It is also the faster to plan, and its lead grows with the robots: the joint "
              "plan takes " + " and ".join(f"{r:.1f}" for r in times) + " times as long. "
              "The joint plan's state grows with the number of pairs, while the consensus "
              "solves one small problem per robot."
              if len(times) > 1 and all(b > a for a, b in zip(times, times[1:])) else
              " It is also the faster to plan.")
    return [f"[#tab:planners] plans the columns of this section with {sizes} robots both "
            "ways. The joint planner plans the robots as one system. It runs one DDP on their "
            "stacked poses, with a barrier state on every pair's distance. By the robots' own "
            f"costs, the consensus plan is the better one, by {less} for {sizes} robots."
            + faster + " The joint plan pays for its pair barrier states. They weigh "
            "every pair's distance along the whole path, so they push the robots apart "
            f"further than the margin asks: its closest pair keeps "
            f"{{{key}.planners.{i}.min_pair_distance_m:.3f}} m for "
            f"{{{key}.planners.{i}.robots}} robots. The consensus holds each pair only at the "
            f"margin, and its closest pair keeps {{{key}.planners.{j}.min_pair_distance_m:.3f}} "
            "m."]


def planner_table(key: str, rows) -> Table:
    """The joint and the consensus plans of the default layout side by side."""
    cells = []
    for i, r in enumerate(rows):
        e = f"{key}.planners.{i}"
        cells.append([f"{{{e}.robots}}", r.planner, f"{{{e}.plan_time_s:.2f}} s",
                      f"{{{e}.own_cost:.1f}}", f"{{{e}.min_pair_distance_m:.3f}} m",
                      f"{{{e}.iterations}}",
                      "-" if r.consensus_iterations is None else f"{{{e}.consensus_iterations}}"])
    return Table("The two planners on the columns of this section, planning only. The own "
                 "cost sums the robots' own costs, without the joint plan's pair barriers. The "
                 "table also gives the closest pair and the DDP and consensus iterations.",
                 ["robots", "planner", "plan time", "own cost", "closest pair", "iterations",
                  "consensus iterations"], cells,
                 label="planners")


def table(key: str, M: int, summaries: dict) -> Table:
    """One row per run: how close it came to the goal, the plan, the robots and the
    obstacles, the simulator's counts, compute."""
    rows = []
    for n, s in summaries.items():
        e = f"{key}.{n}"
        planned = s.plan_iterations is not None
        row = [label(n, M), f"{{{e}.final_position_error_m:.2cm}}",
               f"{{{e}.rms_tracking_error_m:.2cm}}" if planned else "-",
               "-" if s.min_obstacle_clearance_m is None else
               f"{{{e}.min_obstacle_clearance_m:.3f}} m"]
        if M > 1:
            row += ["not reached" if s.time_to_goals_s is None else
                    f"{{{e}.time_to_goals_s:.1f}} s", f"{{{e}.min_pair_distance_m:.3f}} m",
                    "-" if s.safety_layer is None else f"{{{e}.safety_layer.steps}}"]
        row += [f"{{{e}.simulator_errors.boundary}}, {{{e}.simulator_errors.collision}}, "
                f"{{{e}.simulator_errors.actuator}}",
                f"{{{e}.plan_time_s:.2f}} s, {{{e}.plan_iterations:#iteration}}" if planned
                else "-"]
        rows.append(row)
    header = ["run", "final error", "RMS error", "obstacle clearance"]
    if M > 1:
        header += ["time to goals", "closest pair", "safety layer steps"]
    header += ["simulator errors (boundary, collision, actuator)",
               "plan: time, DDP iterations of both stages"]
    caption = ("The experiments. The drive back is planned and tracked with feedback. The "
               "columns give the final distance to the goal, the RMS distance to the planned "
               "path and the closest approach of the robot's edge to the obstacle."
               if M == 1 else "The runs. Time to goals is the first time every robot is "
               f"within {GOAL_TOLERANCE * 100:.0f} cm of its goal. The columns give the "
               "largest final distance to a goal, the RMS distance to the planned path and "
               "the closest approach of a robot's edge to the obstacle.")
    return Table(caption, header, rows, label=f"{key}_runs")


def captions(key: str, M: int, cfg, dt: float, runs) -> dict:
    """{figure: caption} of the section's figures."""
    if M == 1:
        return {"paths": "Planned (black, dashed) and executed paths in the arena, ff and ffb; "
                         "dotted gray: the walls and the obstacle kept at the robot radius "
                         "plus the clearance.",
                "tracking_error": "Distance between the measured and the planned position "
                                  "along each experiment.",
                "states": "The measured pose (x, y and the heading) against time in each "
                          "experiment, over its own plan (black, dashed), made from the pose "
                          "measured at its start.",
                "commands": "Commanded $v$, $\\omega$ and wheel speeds (left solid, right "
                            "dash-dot), with the wheel-speed limit and the planning limit, "
                            "{robotarium.plan.wheel_margin:.0%} of it (dotted). The commands "
                            "stay within the wheel-speed limit (at most " + " and ".join(
                                f"{{robotarium.{n}.max_wheel_speed_radps:.2f}} rad/s in {n}"
                                for n in ("ff", "ffb") if n in runs) + ")."}
    return {"paths": "Planned (dashed) and executed (solid) paths. Each run has its color, and "
                     "its robots have shades of it. Circles mark the starts and stars the "
                     "goals. A red cross marks where two robots' centers came closer than the "
                     "simulator's robot diameter.",
            "tracking_error": "The largest distance of a robot from its planned position.",
            "swap_paths": "The swap across a circle with nothing on the floor, planned and "
                          "with the barrier certificates. The view is cut to the paths.",
            "pair_distance": f"The closest pair of robots over time in each run, against the "
                             f"margin of {cfg.fleet.margin} m the plans keep and the 0.15 m "
                             f"the safety layer keeps on the robots."}
