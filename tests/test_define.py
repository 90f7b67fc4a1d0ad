"""Models written once: generated code against the definition evaluated in floats, central
differences, physics and a cvxpy QP; clear errors for definitions that cannot work."""

import os
import subprocess
import sys

import cvxpy as cp
import numpy as np
import pytest

from core_ddp import QuadraticCost, assert_derivatives, check_dynamics, codegen, solve
from core_ddp.define import ModelError, continuous, discrete, sym

rng = np.random.default_rng(11)


@continuous(states=("theta", "omega"), controls=("tau",),
            params={"g": 9.81, "l": 0.5, "m": 1.0, "b": 0.1})
def pendulum(x, u, p):
    """m l^2 theta'' = tau - b theta' - m g l sin theta (Tedrake, Underactuated Robotics, ch. 2)."""
    return [x.omega,
            (u.tau - p.b * x.omega - p.m * p.g * p.l * sym.sin(x.theta)) / (p.m * p.l ** 2)]


@continuous(states=("a", "b", "c"), controls=("v", "w"), params={"k": (0.5, -1.0)},
            domain=lambda x, u, p: [1.0 - x.c ** 2])
def timed(x, u, p, t):
    """A model that depends on t, on a vector parameter and is defined only for |c| < 1."""
    return [u.v * sym.cos(x.c) + p.k[0] * sym.sin(t), x.a * u.w + sym.exp(-x.b ** 2),
            p.k[1] * x.c * u.v * u.w + sym.tanh(x.a) * sym.atan2(x.b, 2.0 + x.a ** 2)]


@pytest.mark.parametrize("definition, scheme", [(pendulum, "euler"), (pendulum, "rk4"),
                                                (pendulum, "semi-implicit"), (timed, "euler"),
                                                (timed, "rk4")])
def test_generated_derivatives_match_central_differences(definition, scheme):
    velocities = ("omega",) if scheme == "semi-implicit" else ()
    dyn = definition.discretize(scheme, 0.05, velocities=velocities)
    X = rng.uniform(-0.6, 0.6, (7, definition.n))
    U = rng.uniform(-1.0, 1.0, (7, definition.m))
    assert_derivatives(check_dynamics(dyn, X, U), tol=1e-7)


def test_the_generated_step_is_the_definition_under_explicit_euler_and_rk4():
    X, U = rng.uniform(-0.6, 0.6, (5, 3)), rng.uniform(-1, 1, (5, 2))
    h = 0.05
    euler = timed.discretize("euler", h, params={"k": (0.2, 0.3)})
    rk4 = timed.discretize("rk4", h, params={"k": (0.2, 0.3)})
    p = {"k": (0.2, 0.3)}
    for b, (x, u) in enumerate(zip(X, U)):
        t = b * h                                  # row b is step b: t = b dt
        F = lambda y, s: timed.value(y, u, p, s)   # noqa: E731
        np.testing.assert_allclose(euler.f(X, U)[b], x + h * F(x, t), rtol=1e-13, atol=1e-13)
        k1 = F(x, t)
        k2 = F(x + h / 2 * k1, t + h / 2)
        k3 = F(x + h / 2 * k2, t + h / 2)
        k4 = F(x + h * k3, t + h)
        np.testing.assert_allclose(rk4.step(x, u, b), x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4),
                                   rtol=1e-13, atol=1e-13)


def test_outside_the_domain_the_step_is_nan():
    dyn = timed.discretize("euler", 0.05)
    assert np.all(np.isnan(dyn.step(np.array([0.0, 0.0, 1.2]), np.zeros(2))))
    assert np.all(np.isnan(dyn.f(np.array([[0.0, 0.0, -1.5]]), np.zeros((1, 2)))))
    assert np.all(np.isfinite(dyn.step(np.array([0.0, 0.0, 0.9]), np.zeros(2))))


def test_semi_implicit_euler_keeps_the_energy_that_explicit_euler_gains():
    # An undamped pendulum conserves E = 0.5 m l^2 w^2 - m g l cos(theta). Explicit Euler
    # gains energy step after step; symplectic Euler keeps it within a bounded band.
    p = {"b": 0.0}
    energy = lambda x: 0.5 * 0.25 * x[1] ** 2 - 9.81 * 0.5 * np.cos(x[0])   # noqa: E731
    x0 = np.array([1.0, 0.0])
    error = {}
    for scheme in ("euler", "semi-implicit"):
        dyn = pendulum.discretize(scheme, 0.02, velocities=("omega",), params=p)
        x, E = x0.copy(), []
        for _ in range(6000):
            x = dyn.step(x, np.zeros(1))
            E.append(abs(energy(x) - energy(x0)) / abs(energy(x0)))
        error[scheme] = (max(E[:3000]), max(E[3000:]))     # first and second half
    first, second = error["semi-implicit"]
    assert second < 0.05 and second < 1.1 * first          # a band, no drift
    assert error["euler"][1] > max(0.5, error["euler"][0])     # it gains, and keeps gaining


def test_a_time_varying_model_is_solved_to_the_qp_optimum():
    # x+ = x + dt (u + 0.5 sin t): the optimal controls of the LQ problem, from cvxpy.
    @discrete(states=("x",), controls=("u",), params={"dt": 0.1})
    def drift(x, u, p, t):
        return [x.x + p.dt * (u.u + 0.5 * sym.sin(p.dt * t))]

    N, x0 = 40, np.array([1.0])
    cost = QuadraticCost([[1.0]], [[0.1]], [[10.0]])
    res = solve(drift.dynamics(), cost, x0, np.zeros((N, 1)))
    x, u = cp.Variable(N + 1), cp.Variable(N)
    c = 0.05 * np.sin(0.1 * np.arange(N))
    prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(x[:N]) + 0.05 * cp.sum_squares(u)
                                  + 5.0 * cp.square(x[N])),
                      [x[0] == 1.0, x[1:] == x[:N] + 0.1 * u + c])
    prob.solve(solver=cp.CLARABEL)
    assert res.converged
    np.testing.assert_allclose(res.U[:, 0], u.value, atol=1e-6)
    assert res.cost == pytest.approx(prob.value, rel=1e-7)


def test_parameters_change_without_new_code():
    a = pendulum.discretize("euler", 0.01)
    b = a.with_params(m=2.0, l=1.0)
    assert b.code is a.code
    x, u = np.array([0.3, 0.1]), np.array([0.5])
    np.testing.assert_allclose(b.step(x, u), x + 0.01 * pendulum.value(x, u, {"m": 2.0, "l": 1.0}),
                               rtol=1e-14)
    with pytest.raises(ValueError, match="has no parameter"):
        a.with_params(mass=2.0)
    with pytest.raises(ValueError, match=r"parameter k .* must have shape \(2,\)"):
        timed.discretize("euler", 0.1, params={"k": (1.0, 2.0, 3.0)})


def test_definitions_that_cannot_work_are_refused_with_the_model_named():
    import math

    @continuous(states=2, controls=1, name="uses_math")
    def uses_math(x, u, p):
        return [math.sin(x[0]), u[0]]

    @continuous(states=2, controls=1, name="too_few")
    def too_few(x, u, p):
        return [x[1]]

    @continuous(states=("q", "v"), controls=1, name="text")
    def text(x, u, p):
        return [x.v, "u"]

    for d, match in ((uses_math, r"uses_math: the definition failed on symbols \(at .*test_define"
                                 r".py:\d+\): TypeError.*core_ddp.define.sym"),
                     (too_few, r"too_few: the output must return 2 values \(x0, x1\), got 1"),
                     (text, r"text: output v \(output 1\) is not an expression")):
        with pytest.raises(ModelError, match=match):
            d.discretize("euler", 0.1)
    with pytest.raises(ValueError, match="scheme must be one of"):
        pendulum.discretize("leapfrog", 0.1)
    with pytest.raises(ValueError, match="needs velocities among the states"):
        pendulum.discretize("semi-implicit", 0.1, velocities=("speed",))


def test_a_model_not_differentiable_where_it_is_evaluated_is_named_before_the_solve():
    @continuous(states=("x", "y"), controls=("u",), name="root")
    def root(x, u, p):
        return [sym.sqrt(x.x) + u.u, -x.y]          # d sqrt(x) / dx is infinite at x = 0

    @continuous(states=("x", "y"), controls=("u",), name="kink")
    def kink(x, u, p):
        return [x.y, sym.abs(x.y) + u.u]              # |y| has no second derivative at 0

    cost = QuadraticCost(np.eye(2), [[1.0]], np.eye(2))
    with pytest.raises(ValueError, match=r"f_x of root \(euler\): not finite at step 0, "
                                         r"output 0 \(x\)"):
        solve(root.discretize("euler", 0.1), cost, np.zeros(2), np.zeros((5, 1)))
    with pytest.raises(ValueError, match=r"second derivatives of kink \(euler\): not finite at "
                                         r"step 0, output 1 \(y\)"):
        solve(kink.discretize("euler", 0.1), cost, np.zeros(2), np.zeros((5, 1)))
    with pytest.raises(ValueError, match=r"kink uses sym.abs, whose second derivative is "
                                         r"undefined at 0: sym.smooth_abs"):
        solve(kink.discretize("euler", 0.1), cost, np.zeros(2), np.zeros((5, 1)))
    # Gauss-Newton needs no second derivatives: it solves the kinked model.
    assert solve(kink.discretize("euler", 0.1), cost, np.zeros(2), np.zeros((5, 1)),
                 method="ilqr").converged

    @continuous(states=("x", "y"), controls=("u",), name="smooth_kink")
    def smooth(x, u, p):
        return [x.y, sym.smooth_abs(x.y) + u.u]       # the suggested stand-in

    assert solve(smooth.discretize("euler", 0.1), cost, np.zeros(2), np.zeros((5, 1))).converged
    assert sym.smooth_abs(-3.0) == pytest.approx(3.0, abs=1e-9)


def test_the_committed_generated_code_is_fresh():
    assert codegen.stale("robotarium_app.onboard.definition") == [], \
        "regenerate: python -m core_ddp.codegen write robotarium_app.onboard.definition"


def test_generated_code_is_cached_on_disk_once(tmp_path):
    script = ("from core_ddp.define import continuous, sym\n"
              "@continuous(states=2, controls=1)\n"
              "def cached(x, u, p):\n    return [x[1], sym.sin(x[0]) + u[0]]\n"
              "cached.discretize('rk4', 0.1)\n")
    env = {**os.environ, "CORE_DDP_CACHE": str(tmp_path / "cache")}
    subprocess.run([sys.executable, "-c", script], check=True, env=env)
    files = list((tmp_path / "cache").glob("cached_rk4_*.py"))
    assert len(files) == 1
    stamp = files[0].stat().st_mtime_ns
    subprocess.run([sys.executable, "-c", script], check=True, env=env)
    assert files[0].stat().st_mtime_ns == stamp            # read, not written again
    key = codegen.key_of(continuous(states=2, controls=1)(
        lambda x, u, p: [x[1], sym.sin(x[0]) + u[0]]), "rk4")
    assert key[:16] in files[0].name


def test_a_second_process_finds_its_model_by_source_and_an_edited_helper_is_new(tmp_path):
    """Without tracing (sympy is never imported) a second process finds the cached model and
    writes nothing to the cache; editing a helper function the model calls makes a new
    model."""
    (tmp_path / "drag_model.py").write_text(
        "from core_ddp.define import continuous, sym\n"
        "def drag(v):\n    return 0.1 * v\n"
        "@continuous(states=('x', 'v'), controls=('f',), params={'m': 2.0})\n"
        "def cart(x, u, p):\n    return [x.v, (u.f - drag(x.v)) / p.m + 0 * sym.sin(x.x)]\n")
    script = ("import sys, json\nimport numpy as np\nimport drag_model\n"
              "dyn = drag_model.cart.discretize('euler', 0.5)\n"
              "x = dyn.step(np.array([0.0, 1.0]), np.array([0.0]))\n"
              "print(json.dumps({'sympy': 'sympy' in sys.modules, 'v': x[1]}))\n")
    cache = tmp_path / "cache"
    env = {**os.environ, "CORE_DDP_CACHE": str(cache), "PYTHONPATH": str(tmp_path),
           "PYTHONDONTWRITEBYTECODE": "1"}     # an edit within the second is not missed

    def run():
        out = subprocess.run([sys.executable, "-c", script], check=True, env=env,
                             capture_output=True, text=True, cwd=tmp_path).stdout
        return __import__("json").loads(out.splitlines()[-1])

    def files():                       # every file of the cache, with its content's stamp
        return {str(p.relative_to(cache)): p.stat().st_mtime_ns
                for p in cache.rglob("*") if p.is_file()}

    first = run()
    written = files()
    second = run()
    assert first["sympy"] and not second["sympy"]
    assert written and files() == written          # found by source: read, nothing written
    assert first["v"] == second["v"] == pytest.approx(1.0 - 0.5 * 0.1 * 1.0 / 2.0)
    path = tmp_path / "drag_model.py"
    path.write_text(path.read_text().replace("0.1 * v", "0.3 * v"))
    edited = run()
    assert edited["sympy"] and edited["v"] == pytest.approx(1.0 - 0.5 * 0.3 * 1.0 / 2.0)


def test_a_model_reading_a_module_of_ones_own_is_traced_so_its_edits_count(tmp_path):
    # `consts.K` is read through a module the key cannot see into: traced every time.
    (tmp_path / "consts.py").write_text("K = 0.1\n")
    (tmp_path / "k_model.py").write_text(
        "import consts\nfrom core_ddp.define import continuous\n"
        "@continuous(states=('x', 'v'), controls=('f',))\n"
        "def cart(x, u, p):\n    return [x.v, u.f - consts.K * x.v]\n")
    script = ("import sys, json\nimport numpy as np\nimport k_model\n"
              "dyn = k_model.cart.discretize('euler', 0.5)\n"
              "print(json.dumps(dyn.step(np.array([0.0, 1.0]), np.array([0.0]))[1]))\n")
    env = {**os.environ, "CORE_DDP_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(tmp_path),
           "PYTHONDONTWRITEBYTECODE": "1"}

    def run():
        out = subprocess.run([sys.executable, "-c", script], check=True, env=env,
                             capture_output=True, text=True, cwd=tmp_path).stdout
        return float(out.splitlines()[-1])

    assert run() == pytest.approx(1.0 - 0.5 * 0.1)
    (tmp_path / "consts.py").write_text("K = 0.3\n")
    assert run() == pytest.approx(1.0 - 0.5 * 0.3)


def test_an_unwritable_cache_is_one_clear_error(tmp_path):
    script = ("from core_ddp.define import continuous\n"
              "@continuous(states=1, controls=1)\n"
              "def nowhere(x, u, p):\n    return [u[0] - x[0]]\n"
              "nowhere.discretize('euler', 0.1)\n")
    env = {**os.environ, "CORE_DDP_CACHE": "/proc/core_ddp_cache"}
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True)
    assert proc.returncode != 0
    assert "set CORE_DDP_CACHE to a writable folder" in proc.stderr


# In the child: every compilation of generated code (`core_ddp._compiled._jit`, with the
# seconds it took), every numba compilation or cache load (`Dispatcher.compile`) and the
# start of the solver's clock (`core_ddp.solver._start`), in the order they happen.
RECORD_COMPILES = """\
import json, time
import numba.core.dispatcher as dispatcher
import core_ddp._compiled as compiled
import core_ddp.solver as solver
events = []
jit, start, compile_ = compiled._jit, solver._start, dispatcher.Dispatcher.compile

def timed_jit(func, *a, **k):
    t0 = time.perf_counter()
    try:
        return jit(func, *a, **k)
    finally:
        events.append(("jit", func.__name__, time.perf_counter() - t0))

def noted_compile(self, sig):
    events.append(("numba", self.py_func.__name__, 0.0))
    return compile_(self, sig)

def noted_start(*a, **k):
    events.append(("start", "", 0.0))
    return start(*a, **k)

compiled._jit, solver._start = timed_jit, noted_start
dispatcher.Dispatcher.compile = noted_compile
"""


def test_a_defined_costs_first_compile_is_reported_as_compile_time(tmp_path):
    """In a process with an empty model cache, the cost's kernels are compiled before the
    solver's clock starts: timings['compile'] holds that, not 'derivatives' or 'total'.
    Checked on the events themselves (no speed asserted): nothing compiles after the clock
    starts, and 'compile' spans at least the seconds the compilations took."""
    pytest.importorskip("numba", reason="without numba nothing is compiled")
    script = (RECORD_COMPILES +
              "from core_ddp import solve, LinearDynamics\n"
              "from core_ddp.costs import DefinedCost\n"
              "from core_ddp.define import function, sym\n"
              "import numpy as np\n"
              "@function(inputs=('x', 'v'), controls=('u',), name='fresh_cost')\n"
              "def l(x, u, p):\n    return [x.x**2 + 0.1 * sym.sin(x.v) ** 2 + u.u**2]\n"
              "f = LinearDynamics(np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]]))\n"
              "r = solve(f, DefinedCost(l), np.array([1.0, 0.0]), np.zeros((20, 1)))\n"
              "print(json.dumps({'timings': r.timings, 'events': events}))\n")
    env = {**os.environ, "CORE_DDP_CACHE": str(tmp_path / "cache")}
    out = subprocess.run([sys.executable, "-c", script], check=True, env=env,
                         capture_output=True, text=True).stdout
    r = __import__("json").loads(out.splitlines()[-1])
    t, events = r["timings"], r["events"]
    kinds = [kind for kind, _, _ in events]
    assert kinds.count("start") == 1 and kinds[-1] == "start", events   # none after the clock
    cost = [s for kind, name, s in events if kind == "jit" and name.startswith("fresh_cost")]
    assert cost, events                                  # the cost compiled in this process
    assert t["compile"] >= sum(cost) > 0, (t, events)    # inside the interval 'compile' spans
