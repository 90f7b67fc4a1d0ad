"""The method as the report states it once, at the head of part 1: the model as
implemented (the sheet's eqs. 4-10, the rotation reading, the parameters), the cost, DDP's
backward pass with both kinds of regularization (the sheet's eqs. 20-22) and their
schedule, the expected reductions and the line search (eq. 19, Algorithm 2). Paragraphs
are report templates: maths between dollar signs, "$$...$$" displayed and numbered,
"[#label]" an equation and "[@key]" a work of REFERENCES cited."""

from __future__ import annotations

import math

from core_ddp import Options

from .config import Config

MODEL = [
    "The quadrotor of the course sheet has twelve states, the position "
    "$(x, y, z)$, its velocity, the Euler angles $(\\phi, \\theta, \\psi)$ and "
    "the body rates $(p, q, r)$, and four rotor thrusts $u_1, \\ldots, u_4$. As implemented "
    "(the sheet's eqs. 6 to 10):",
    "$$m\\,(\\ddot x, \\ddot y, \\ddot z)^T = R(\\phi,\\theta,\\psi)\\,e_3\\,\\sum_{i=1}^{4} u_i "
    "- m g\\,e_3 + f_e, \\qquad (\\dot\\phi, \\dot\\theta, \\dot\\psi) = E(\\phi, \\theta)\\,"
    "(p, q, r)$$ #translation",
    "$$I_{xx}\\dot p = \\frac{\\sqrt{2}}{2} l\\,(u_1 + u_3 - u_2 - u_4) - (I_{zz} - I_{yy})\\,"
    "q r$$ #roll",
    "$$I_{yy}\\dot q = \\frac{\\sqrt{2}}{2} l\\,(u_3 + u_4 - u_1 - u_2) "
    "+ (I_{zz} - I_{xx})\\,p r$$ #pitch",
    "$$I_{zz}\\dot r = k_\\tau\\,(u_1 + u_4 - u_2 - u_3)$$ #yaw",
    "where $e_3 = (0, 0, 1)$ and $E$ is the Euler-rate matrix of the sheet's eq. 10. The "
    "force $f_e$ is a constant external force. It is zero in the plan, and it is the wind of "
    "part 2's plant. The parameters are the sheet's: "
    "mass $m$ = {part1.problem.params.m} kg, arm $l$ = {part1.problem.params.l} m, inertias "
    "$I_{xx}$ = {part1.problem.params.Ixx}, $I_{yy}$ = {part1.problem.params.Iyy} and "
    "$I_{zz}$ = {part1.problem.params.Izz} kg m$^2$, rotor torque constant $k_\\tau$ = "
    "{part1.problem.params.kt} m (the sheet's $k_t$, renamed here: $k_t$ is also the "
    "feed-forward gain below) and $g$ = {part1.problem.params.g} m/s$^2$.",
]
ROTATION = {
    "transposed":
        "The sheet prints the inertial-to-body matrix $C = R_1(\\phi) R_2(\\theta) "
        "R_3(\\psi)$ and calls it $R$. Its entry in row 3, column 2 has a typo: $\\sin\\phi "
        "\\sin\\psi$ where $\\sin\\phi \\cos\\psi$ belongs. The body-to-inertial $R$ used "
        "here is $C^T$ with the typo fixed. This is the only reading that is orthonormal and "
        "agrees with the sheet's Euler-rate equation. The thrust then points along "
        "$R e_3 = (\\cos\\phi "
        "\\sin\\theta \\cos\\psi + \\sin\\phi \\sin\\psi,\\ \\cos\\phi \\sin\\theta "
        "\\sin\\psi - \\sin\\phi \\cos\\psi,\\ \\cos\\phi \\cos\\theta)$.",
    "printed":
        "The rotation is the sheet's matrix $C = R_1(\\phi) R_2(\\theta) R_3(\\psi)$ exactly "
        "as printed, untransposed and with its typo in row 3, column 2 (a reading that is "
        "not orthonormal: its thrust direction $C e_3$ does not depend on $\\psi$), chosen "
        "for comparison with solutions that used it.",
}
INTEGRATION = {
    "euler": "$$x_{t+1} = x_t + \\Delta t\\,F(x_t, u_t)$$ #step",
    "semi-implicit": "$$x^v_{t+1} = x^v_t + \\Delta t\\,F^v(x_t, u_t), \\qquad "
                     "x^s_{t+1} = x^s_t + \\Delta t\\,F^s(x^s_t, x^v_{t+1})$$ #step",
    "rk4": "$$x_{t+1} = x_t + \\frac{\\Delta t}{6}\\,(F_1 + 2 F_2 + 2 F_3 + F_4)$$ #step",
}
INTEGRATION_WORDS = {
    "euler": "explicit Euler steps",
    "semi-implicit": "semi-implicit Euler steps (velocities first, then the positions "
                     "and angles from the new velocities)",
    "rk4": "the classical fourth-order Runge-Kutta method",
}
SEMI_WORDS = ("; $x^v$ are the velocity and body rates, $x^s$ the position and Euler angles, "
              "and $F^v$, $F^s$ their parts of $F$")
COST_AND_DDP = [
    "The flight is discretized by {integration} of $\\Delta t$ = "
    "{part1.problem.dt} s over N = {part1.problem.N} steps ($t_f$ = "
    "{part1.problem.tf_s} s). An $x$ with an index, as $x_t$, $x_N$ or $x_g$, is the whole "
    "state. The letters $x$, $y$ and $z$ alone are the position's coordinates, as in the "
    "sheet. With $F$ the state's time derivative by [#translation] to [#yaw], a step is "
    "written $x_{t+1} = f(x_t, u_t)$ for $t = 0, \\ldots, N-1$SEMI:",
    None,                                 # the integration scheme's equation
    "The plan minimizes, from the start ({part1.problem.x0}) m at rest to the goal "
    "$x_g$ at ({part1.problem.goal}) m at rest,",
    "$$J = \\sum_{t=0}^{N-1} \\left[\\frac{1}{2}\\|u_t - u_h \\mathbf{1}\\|^2_{W_u} + \\frac{1}{2}"
    "\\|x_t - x_g\\|^2_{W_x}\\right] + \\frac{1}{2}\\|x_N - x_g\\|^2_{W_N}$$ #cost",
    "Here $W_u$, $W_x$ and $W_N$ are diagonal weights, and $\\|\\cdot\\|^2_M$ is the "
    "quadratic form of $M$. The control reference is the hover thrust $u_h = m g / 4$ = "
    "{part1.problem.hover_thrust_N:.4f} N on every rotor, with $\\mathbf{1}$ = (1, 1, 1, 1) "
    "the ones vector. The first guess is hover thrust at every "
    "step.",
    "Each DDP iteration [@jacobson1970] expands the cost-to-go to second order along the "
    "current trajectory $(\\bar x_t, \\bar u_t)$. The backward pass starts from "
    "$V_x = W_N (\\bar x_N - x_g)$ and $V_{xx} = W_N$ at $t = N$. In it, $\\ell$ is the "
    "running cost, every derivative is taken at step t, and a prime marks step t+1. The "
    "blocks $Q^\\mu$ in [#gains] are the regularized ones of [#regularization]:",
    "$$Q_x = \\ell_x + f_x^T V'_x, \\qquad Q_u = \\ell_u + f_u^T V'_x$$ #gradients",
    "$$Q_{xx} = \\ell_{xx} + f_x^T V'_{xx} f_x + V'_x \\cdot f_{xx}$$ #qxx",
    "$$Q_{ux} = \\ell_{ux} + f_u^T V'_{xx} f_x + V'_x \\cdot f_{ux}, \\qquad "
    "Q_{uu} = \\ell_{uu} + f_u^T V'_{xx} f_u + V'_x \\cdot f_{uu}$$ #quu",
    "$$k_t = -(Q^\\mu_{uu})^{-1} Q_u, \\qquad K_t = -(Q^\\mu_{uu})^{-1} Q^\\mu_{ux}$$ "
    "#gains",
    "$$V_x = Q_x + K_t^T Q_{uu} k_t + K_t^T Q_u + Q_{ux}^T k_t, \\qquad "
    "V_{xx} = Q_{xx} + K_t^T Q_{uu} K_t + K_t^T Q_{ux} + Q_{ux}^T K_t$$ #value",
    "where $V'_x \\cdot f_{xx}$ is $\\Sigma_i\\, V'_{x,i}\\,\\partial^2 f_i / \\partial x^2$, and "
    "the value update [#value] uses the blocks before regularization [@tassa2012]. The "
    "regularized blocks are, for the control regularization of the sheet's eq. 20 and the "
    "state regularization of its eqs. 21 and 22,",
    "$$Q^\\mu_{uu} = Q_{uu} + \\mu I,\\ Q^\\mu_{ux} = Q_{ux} \\qquad \\mathrm{or} \\qquad "
    "Q^\\mu_{uu} = Q_{uu} + \\mu f_u^T f_u,\\ Q^\\mu_{ux} = Q_{ux} + \\mu f_u^T f_x$$ "
    "#regularization",
    "A pass is accepted when $\\lambda_{min}(Q^\\mu_{uu}) > \\underline{\\lambda}$ = XI "
    "at every step. The test is a Cholesky factorization of "
    "$Q^\\mu_{uu} - \\underline{\\lambda} I$, which succeeds exactly when this holds. The "
    "schedule of "
    "$\\mu$ is Tassa, Erez and Todorov's [@tassa2012]. It starts "
    "at $\\mu$ = MU_INIT and $\\delta$ = 1, with $\\delta_0$ = MU_FACTOR and $\\mu_{min}$ "
    "= MU_MIN:",
    "$$\\mathrm{fail:}\\ \\delta \\leftarrow \\max(\\delta_0, \\delta\\delta_0),\\ "
    "\\mu \\leftarrow \\max(\\mu_{min}, \\mu\\delta) \\qquad \\mathrm{accept:}\\ \\delta "
    "\\leftarrow \\min(\\delta_0^{-1}, \\delta/\\delta_0),\\ \\mu \\leftarrow \\mu\\delta\\ "
    "\\mathrm{or}\\ 0$$ #schedule",
    "where an accepted step sets $\\mu$ to 0 once $\\mu\\delta$ falls below $\\mu_{min}$. A "
    "failed pass is repeated at the new $\\mu$. The solve stops when $\\mu$ passes "
    "$\\mu_{max}$ = MU_MAX.",
    "METHOD_SENTENCE",
    "The backward pass also gives the reductions that its quadratic model expects:",
    "$$\\Delta V_1 = \\sum_{t=0}^{N-1} k_t^T Q_u, \\qquad \\Delta V_2 = \\frac{1}{2} "
    "\\sum_{t=0}^{N-1} k_t^T Q_{uu} k_t$$ #expected",
    "The forward pass is the line search of the sheet's eq. 19 and Algorithm 2. For "
    "$\\epsilon = 1, \\frac{1}{2}, \\frac{1}{4}, \\ldots, 2^{-EPS_LAST}$ in turn, it rolls "
    "out",
    "$$\\tilde u_t = \\bar u_t + \\epsilon\\,k_t + K_t\\,(\\tilde x_t - \\bar x_t), \\qquad "
    "\\tilde x_{t+1} = f(\\tilde x_t, \\tilde u_t), \\qquad \\tilde x_0 = x_0$$ #linesearch",
    "It accepts the first step whose actual reduction $J(\\bar u) - J(\\tilde u)$ is more "
    "than ACCEPT of the expected one, $-(\\epsilon \\Delta V_1 + \\epsilon^2 \\Delta V_2)$ "
    "from [#expected]. When it accepts none, $\\mu$ rises as after a failed pass.",
    "The iterations stop in one of two ways. Either $\\mu$ is zero and the feed-forward "
    "step is below TOL_STEP, the step being the mean over $t$ of "
    "$\\mathrm{max}_i\\, |k_{t,i}| / (|\\bar u_{t,i}| + 1)$. Or an accepted step changes "
    "$J$ by less than TOL_COST of itself.",
]

METHODS = {       # how the method named by part1.method treats a pass that fails
    "hybrid": "The method used here is hybrid DDP. It runs full DDP passes, and a "
              "Gauss-Newton pass in place of a full one that fails. A Gauss-Newton pass, the "
              "pass of iLQR, drops the second-order dynamics terms $V'_x \\cdot f_{xx}$, "
              "$V'_x \\cdot f_{ux}$ and "
              "$V'_x \\cdot f_{uu}$. Each iteration tries the full pass first. When it finds "
              "some $Q_{uu}$ that is not positive definite at the current $\\mu$, the pass is "
              "redone as a Gauss-Newton pass at that $\\mu$, instead of raising $\\mu$. This "
              "fallback stays allowed while every Gauss-Newton step is accepted and lowers the "
              "cost by at least HYBRID_PROGRESS of its value. After the first that does not, a "
              "failed full pass raises $\\mu$, as in full DDP.",
    "ddp": "Every pass keeps the second-order dynamics terms (full DDP).",
    "ilqr": "Every pass drops the second-order dynamics terms $V'_x \\cdot f_{xx}$, "
            "$V'_x \\cdot f_{ux}$ and $V'_x \\cdot f_{uu}$ (iLQR, a "
            "Gauss-Newton method).",
}

REFERENCES = {
    "jacobson1970": "D. H. Jacobson and D. Q. Mayne. Differential Dynamic Programming. "
                    "American Elsevier, New York, 1970.",
    "liao1991": "L.-Z. Liao and C. A. Shoemaker. Convergence in unconstrained discrete-time "
                "differential dynamic programming. IEEE Transactions on Automatic Control, "
                "36(6):692-706, 1991.",
    "tassa2012": "Y. Tassa, T. Erez and E. Todorov. Synthesis and stabilization of complex "
                 "behaviors through online trajectory optimization. IEEE/RSJ International "
                 "Conference on Intelligent Robots and Systems (IROS), 2012.",
    "tassa2014": "Y. Tassa, N. Mansard and E. Todorov. Control-limited differential dynamic "
                 "programming. IEEE International Conference on Robotics and Automation "
                 "(ICRA), 2014.",
}


def tex(x: float) -> str:
    """A setting for the maths: 1e-09 as 10^{-9}, 1.6 as it is."""
    if x != 0 and abs(math.log10(abs(x))) >= 3 and float(x) == 10.0 ** round(math.log10(x)):
        return f"$10^{{{round(math.log10(x))}}}$"
    return f"{x:g}"


def text(config: Config) -> list:
    """Part 1's method paragraphs for `config` (its rotation, integration scheme and
    method); the solver's thresholds are the defaults of `core_ddp.Options`."""
    o = Options()
    values = {"XI": tex(o.xi), "MU_INIT": tex(o.mu_init), "MU_FACTOR": tex(o.mu_factor),
              "MU_MIN": tex(o.mu_min), "MU_MAX": tex(o.mu_max),
              "EPS_LAST": str(round(-math.log2(o.eps[-1]))), "ACCEPT": tex(o.accept_ratio),
              "TOL_STEP": tex(o.tol_step), "TOL_COST": tex(o.tol_cost),
              "METHOD_SENTENCE": METHODS[config.part1.method],
              "HYBRID_PROGRESS": tex(o.hybrid_progress),        # inside METHOD_SENTENCE
              "SEMI": SEMI_WORDS if config.model.integrator == "semi-implicit" else ""}
    m = config.model
    out = MODEL + [ROTATION[m.rotation]]
    for p in COST_AND_DDP:
        p = INTEGRATION[m.integrator] if p is None else p
        for key, value in values.items():
            p = p.replace(key, value)
        out.append(p.replace("{integration}", INTEGRATION_WORDS[m.integrator]))
    return out
