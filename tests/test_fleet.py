"""Several robots planned jointly: the stacked model and the pair barrier against central
differences and the one-robot model, the fleet settings' checks, and sessions in the real
simulator, whose own collision, boundary and actuator counts are the oracle."""


import numpy as np
import pytest

from appkit.fields import apply
from core_ddp import (
    BarrierDynamics,
    Separation,
    Stacked,
    assert_derivatives,
    check_dynamics,
)
from robotarium_app.local import config
from robotarium_app.local import run as local_run
from robotarium_app.local.independent import plan_alone
from robotarium_app.onboard import planner
from robotarium_app.onboard.adapter import open_robotarium
from robotarium_app.onboard.fleet import fleet, layout
from robotarium_app.onboard.model import ROBOT_RADIUS, WheelUnicycle

CFG = config.AppConfig()
rng = np.random.default_rng(11)


def fleet_cfg(**kw):
    return apply(CFG, {"fleet": kw})


# ---- the model ----------------------------------------------------------------------------
def test_stacked_is_the_base_model_robot_by_robot():
    base, M = WheelUnicycle(), 3
    dyn = Stacked(base, M)
    X, U = rng.standard_normal((5, 9)), rng.uniform(-8, 8, (5, 6))
    F = dyn.f(X, U)
    for r in range(M):
        np.testing.assert_allclose(F[:, 3 * r: 3 * r + 3],
                                   base.f(X[:, 3 * r: 3 * r + 3], U[:, 2 * r: 2 * r + 2]),
                                   rtol=0, atol=0)
    assert_derivatives(check_dynamics(dyn, X, U), tol=1e-7)


def test_separation_derivatives_and_value():
    s = Separation((0, 1), (3, 4), 0.2, 6)
    X = rng.standard_normal((7, 6))
    d2 = (X[:, 0] - X[:, 3]) ** 2 + (X[:, 1] - X[:, 4]) ** 2
    np.testing.assert_allclose(s.h(X), d2 - 0.04, rtol=1e-12)
    for j in range(6):
        e = np.zeros(6)
        e[j] = 1e-6
        np.testing.assert_allclose(s.gradient(X)[:, j], (s.h(X + e) - s.h(X - e)) / 2e-6,
                                   atol=1e-6)
        np.testing.assert_allclose(s.hessian(X)[:, :, j],
                                   (s.gradient(X + e) - s.gradient(X - e)) / 2e-6, atol=1e-6)


@pytest.mark.parametrize("barrier", ["inverse", "log"])
def test_grouped_barrier_states_have_exact_derivatives(barrier):
    M = 3
    safety = planner.safety_functions(CFG.plan, planner.Arena(), M, 0.2)
    groups = planner.barrier_groups(M, len(CFG.plan.obstacles), len(safety))
    starts, goals = layout(M)
    g = BarrierDynamics(Stacked(WheelUnicycle(), M), safety, goals.reshape(-1), barrier, groups)
    assert g.q == M + M * (M - 1) // 2           # a product per robot, one state per pair
    X = starts.reshape(-1) + 0.05 * rng.standard_normal((6, 9))
    Z = np.hstack([X, rng.standard_normal((6, g.q))])
    assert_derivatives(check_dynamics(g, Z, rng.uniform(-5, 5, (6, 6)), h=1e-6), tol=1e-6)


def test_separation_refuses_overlapping_points():
    with pytest.raises(ValueError, match="disjoint"):
        Separation((0, 1), (1, 2), 0.2, 6)
    with pytest.raises(ValueError, match="distance must be positive"):
        Separation((0, 1), (3, 4), 0.0, 6)


# ---- the settings ---------------------------------------------------------------------------
@pytest.mark.parametrize("kw, message", [
    (dict(robots=2, starts=[[-1.0, -0.5, 0.0], [-0.9, -0.5, 0.0]],
          goals=[[1.0, 0.5, 0.0], [1.0, -0.5, 0.0]]),
     r"fleet.starts\[0\] and fleet.starts\[1\] are 0.100 m apart, not more than fleet.margin"),
    (dict(robots=2, starts=[[-1.0, -0.5, 0.0], [1.0, -0.5, 0.0]],
          goals=[[0.5, 0.5, 0.0], [0.5, 0.5, 1.0]]),
     r"fleet.goals\[0\] and fleet.goals\[1\] are the same position"),
    (dict(robots=3, starts=[[-1.0, -0.5, 0.0]], goals=[[1.0, 0.5, 0.0]]),
     "fleet.starts has 1 poses for fleet.robots = 3"),
    (dict(robots=2, starts=[[-1.0, -0.5, 0.0], [1.0, -0.5, 0.0]]),
     "fleet.starts and fleet.goals are given together"),
    (dict(robots=2, starts=[[-1.0, -0.5, 0.0], [1.55, -0.5, 0.0]],
          goals=[[1.0, 0.5, 0.0], [-1.0, 0.5, 0.0]]),
     r"fleet.starts\[1\] \(1.550, -0.500\) is not safe: robot 2: right wall|"
     r"fleet.starts\[1\] \(1.550, -0.500\) is not safe: right wall"),
    (dict(robots=20, margin=0.5), "do not fit the default layout"),
])
def test_bad_fleets_are_refused_before_a_robot_exists(kw, message):
    with pytest.raises(ValueError, match=message):
        planner.check_settings(fleet_cfg(**kw))


@pytest.mark.parametrize("kw, message", [
    (dict(robots=0), "fleet.robots must be positive, got 0"),
    (dict(robots=21), "fleet.robots must be at most 20, got 21"),
    (dict(margin=-0.1), "fleet.margin must be positive, got -0.1"),
    (dict(starts=[[0.0, 0.0]]), "fleet.starts must be a list of"),
])
def test_bad_fleet_values_are_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        fleet_cfg(**kw)


@pytest.mark.parametrize("M", range(2, 21))
def test_the_default_layout_swaps_each_column_across_the_centre_line(M):
    starts, goals = layout(M)
    np.testing.assert_array_equal(goals[:, [0, 2]], starts[:, [0, 2]])
    np.testing.assert_array_equal(goals[:, 1], -starts[:, 1])
    # each robot faces its goal, and every setting of the layout passes its checks
    np.testing.assert_allclose(np.sin(starts[:, 2]), np.sign(goals[:, 1] - starts[:, 1]))
    f = planner.check_settings(fleet_cfg(robots=M))
    assert f.M == M and f.warning is None


@pytest.mark.parametrize("starts, message", [
    # facing each other 0.3 m apart: the points 0.05 m ahead are 0.2 m apart
    ([[0.0, 0.5, 0.0], [0.3, 0.5, np.pi]], r"fleet.starts\[0\] and fleet.starts\[1\]: the "
     r"points 0.05 m ahead of the two robots are 0.200 m apart, closer than the 0.25 m"),
    ([[0.0, 0.5, 0.0], [1.7, 0.5, np.pi]], r"fleet.starts\[1\] \(1.700, 0.500\) is not "
     r"safe: right wall"),        # outside the arena
])
def test_starts_the_testbeds_initializer_cannot_reach_are_refused(starts, message):
    goals = [[x, -y, th] for x, y, th in starts]
    with pytest.raises(ValueError, match=message):
        planner.check_settings(fleet_cfg(robots=2, starts=starts, goals=goals))


def test_a_layout_tighter_than_the_measured_ones_is_warned_about():
    starts = [[0.0, 0.5, -np.pi / 2], [0.4, 0.5, -np.pi / 2]]     # 0.4 m apart, side by side
    f = planner.check_settings(fleet_cfg(robots=2, starts=starts,
                                         goals=[[0.0, -0.5, 0.0], [0.4, -0.5, 0.0]]))
    assert f.warning.startswith("fleet.starts[0] and fleet.starts[1] are 0.400 m apart, closer "
                                "than the 0.48 m")


# ---- sessions in the real simulator (the 2020 registry release) ----------------------------
@pytest.fixture(scope="module")
def session():
    cfg = fleet_cfg(robots=4)
    part = local_run.run(cfg, say=lambda s: None)
    return cfg, part


def test_joint_plan_keeps_the_margin_and_reaches_every_goal(session):
    cfg, part = session
    s = part.summaries["fleet"].experiments
    for name in ("ff", "return", "ffb"):
        assert s[name].simulator_errors == {"boundary": 0, "collision": 0, "actuator": 0}, name
        assert s[name].min_pair_distance_m >= 0.15, name          # the user guide's
        assert s[name].min_obstacle_clearance_m > 0, name         # the robot's edge off it
    X_plan = part.arrays["fleet_ffb.npz"]["X_plan"]
    assert X_plan.shape == (cfg.plan.N + 1, 12)
    assert planner.min_pair_distance(X_plan) > cfg.fleet.margin
    # every robot within 5 cm of its goal with feedback, under the default disturbances
    X = part.arrays["fleet_ffb.npz"]["X"].reshape(-1, 4, 3)
    goals = fleet(cfg).goals
    assert np.hypot(*(X[-1, :, :2] - goals[:, :2]).T).max() < 0.05


def test_robots_planned_alone_collide_in_the_simulator(session):
    _, part = session
    s = part.summaries["fleet"].experiments["independent"]
    assert s.simulator_errors["collision"] > 0
    assert s.min_pair_distance_m < 2 * ROBOT_RADIUS


def test_barrier_certificates_keep_the_robots_apart(session):
    cfg, part = session
    s = part.summaries["fleet"].experiments["certificates"]
    assert s.simulator_errors["collision"] == 0
    assert s.min_pair_distance_m > 2 * ROBOT_RADIUS
    assert s.final_position_error_m < 0.02


def test_the_fleet_data_files_carry_every_robot(session):
    cfg, part = session
    for name in ("ff", "return", "ffb", "independent"):
        z = part.arrays[f"fleet_{name}.npz"]
        gains = (4, 2, 3) if name == "independent" else (8, 12)   # each robot's own; joint
        assert z["X"].shape[1] == 12 and z["wheels"].shape[1] == 8 and z["K"].shape[1:] == gains


def test_a_robot_aimed_at_the_obstacle_centre_plans_from_the_roundabout_guess():
    # From standing still, (-1.2, 0) facing the disc at the origin is a saddle: DDP stalls.
    p = planner.plan((-1.2, 0.0, 0.0), (1.2, 0.0, 0.0), CFG.plan)
    assert p.guess == "roundabout"
    x, y, r = CFG.plan.obstacles[0]
    assert np.hypot(p.X[:, 0] - x, p.X[:, 1] - y).min() > r + ROBOT_RADIUS
    assert np.hypot(*(p.X[-1, :2] - (1.2, 0.0))) < 0.02


def test_robots_planned_alone_are_the_one_robot_plans_side_by_side():
    starts, goals = layout(3)
    alone = plan_alone(starts, goals, CFG.plan)
    for r in range(3):
        one = planner.plan(starts[r], goals[r], CFG.plan)
        np.testing.assert_array_equal(alone.X[:, 3 * r: 3 * r + 3], one.X)
        np.testing.assert_array_equal(alone.K[:, r], one.K)       # no robot reacts to another


def test_block_gains_act_as_the_block_diagonal_matrix_they_stand_for():
    """A plan of robots that do not react to each other carries their own gains [N, M, 2,
    3]: its policy's actions, and its rollout, are those of the dense [N, 2 M, 3 M] gains
    that scipy's block_diag builds of them."""
    from scipy.linalg import block_diag

    from core_ddp import Policy
    from core_ddp.rollout import rollout
    from robotarium_app.onboard.model import pose_difference
    M, N = 3, 6
    X = rng.standard_normal((N + 1, 3 * M))
    U = rng.uniform(-4, 4, (N, 2 * M))
    K = rng.standard_normal((N, M, 2, 3))
    dense = np.stack([block_diag(*K[t]) for t in range(N)])               # [N, 6, 9]
    block, full = (Policy(X, U, G, difference=pose_difference) for G in (K, dense))
    x = X[2] + 0.1 * rng.standard_normal(3 * M)
    np.testing.assert_allclose(block.action(2, x), full.action(2, x), rtol=1e-14, atol=1e-14)
    dyn = Stacked(WheelUnicycle(), M)
    for compiled in (True, False):      # the dense gains compiled where numba is, the blocks not
        a, b = (rollout(dyn, X[0] + 0.05, Policy(X, U, G), compiled=compiled) for G in (K, dense))
        np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-12)


def test_every_planner_is_called_as_the_planner_protocol_says():
    import inspect

    from robotarium_app.onboard.session import PLANNERS
    protocol = list(inspect.signature(planner.Planner.__call__).parameters)[1:]
    for name, fn in {**PLANNERS, "independent": plan_alone}.items():
        assert list(inspect.signature(fn).parameters)[:len(protocol)] == protocol, name


def test_one_robot_is_a_fleet_of_one_down_to_the_pose_shape():
    start, goal = np.array(CFG.plan.start), np.array(CFG.plan.goal)
    one = planner.plan(start, goal, CFG.plan)
    fleet_of_one = planner.plan(start[None], goal[None], CFG.plan)
    np.testing.assert_array_equal(one.X, fleet_of_one.X)
    np.testing.assert_array_equal(one.K, fleet_of_one.K)
    assert one.X.shape == (CFG.plan.N + 1, 3) and one.K.shape == (CFG.plan.N, 2, 3)


# ---- the fleet of the testbed, planned by consensus ----------------------------------------
def test_twenty_robots_planned_by_consensus_keep_15_cm_and_the_obstacle_in_every_run():
    from robotarium_app.local.disturbance import disturbed
    from robotarium_app.onboard.session import run_session
    cfg = fleet_cfg(robots=20)
    robot = local_run._open(cfg)
    try:
        logs = run_session(disturbed(robot, cfg.disturbance), cfg, "both", say=lambda s: None)
    finally:
        robot.finish()
    assert logs["ffb"].plan.planner == "consensus"
    (cx, cy, radius), = cfg.plan.obstacles
    for name, log in logs.items():       # ff drifts under the noise: the safety layer acts
        assert log.errors == {"boundary": 0, "collision": 0, "actuator": 0}, name
        assert planner.min_pair_distance(log.X) >= 0.15, name      # the user guide's
        P = log.X.reshape(len(log.X), 20, 3)[:, :, :2]
        assert (np.hypot(P[..., 0] - cx, P[..., 1] - cy) - radius - ROBOT_RADIUS).min() > 0
    assert logs["ff"].safety["steps"] > 0 and logs["ffb"].safety["steps"] == 0
    assert planner.min_pair_distance(logs["ffb"].plan.X) >= cfg.fleet.margin
    X = logs["ffb"].X.reshape(-1, 20, 3)
    assert np.hypot(*(X[-1, :, :2] - fleet(cfg).goals[:, :2]).T).max() < 0.05


# ---- the safety layer, in the real simulator --------------------------------------------
def _driven(commands, starts, steps, layer=None):
    """Drive robots from starts [M, 3] with wheel speeds `commands` [2 M] (through the
    layer); returns (poses [T, 3 M], the simulator's error counts)."""
    from robotarium_app.onboard.model import body_velocities
    robot = open_robotarium(np.array(starts, float), show_figure=False)
    X = []
    for _ in range(steps):
        x = robot.pose()
        X.append(x)
        w = commands if layer is None else layer.filter(x, commands)
        robot.command(body_velocities(w))
        robot.step()
    counts = robot.error_counts()
    robot.finish()
    return np.array(X), counts


def test_the_safety_layer_keeps_robots_driven_at_each_other_and_a_wall_apart():
    from robotarium_app.onboard.safety import SafetyLayer
    # two robots head-on at full speed, a third straight at the right wall, a fourth at
    # the obstacle: without the layer the simulator counts it all
    starts = [[-0.4, 0.6, 0.0], [0.4, 0.6, np.pi], [1.2, -0.6, 0.0], [-0.8, 0.0, 0.0]]
    full = np.full(8, 11.0)
    X, counts = _driven(full, starts, 150)
    assert counts["collision"] > 0 and counts["boundary"] > 0
    layer = SafetyLayer(4, planner.Arena(), CFG.plan.obstacles)
    X, counts = _driven(full, starts, 150, layer)
    assert counts == {"boundary": 0, "collision": 0, "actuator": 0}
    P = X.reshape(len(X), 4, 3)[:, :, :2]
    assert np.hypot(*(P[:, 0] - P[:, 1]).T).min() >= 0.15
    assert (1.6 - P[:, 2, 0]).min() >= ROBOT_RADIUS             # its edge inside the arena
    assert (np.hypot(*P[:, 3].T) - 0.25 - ROBOT_RADIUS).min() >= 0    # off the disc
    assert layer.steps > 0 and layer.summary()["robots"] == [1, 2, 3, 4]


def test_the_safety_layer_sends_the_plan_unchanged_where_no_limit_is_near():
    from robotarium_app.onboard.safety import SafetyLayer
    layer = SafetyLayer(2, planner.Arena(), CFG.plan.obstacles)
    w = np.array([5.0, 6.0, -4.0, 3.0])
    x = np.array([-1.0, 0.6, 0.0, 1.0, -0.6, np.pi])
    assert layer.filter(x, w) is not None and np.array_equal(layer.filter(x, w), w)
    assert layer.summary() == {"steps": 0, "robots": []}


def test_the_consensus_of_four_robots_costs_what_the_joint_plan_costs():
    from robotarium_app.local.planners import compare
    cfg = fleet_cfg(robots=4)
    joint, consensus = compare(cfg, 4, planner.Arena(), 0.033, say=lambda s: None)
    assert (joint.planner, consensus.planner) == ("joint", "consensus")
    # The joint plan's pair barrier states push the robots apart well beyond the margin
    # (its closest pair 0.53 m on this layout), so the consensus, which only keeps the
    # margin, may cost less; it must not cost more than the joint plan, the reference.
    assert consensus.own_cost <= 1.05 * joint.own_cost
    assert min(joint.min_pair_distance_m, consensus.min_pair_distance_m) >= cfg.fleet.margin
    # The report's sentence on the two: written where these rows show what it says
    from robotarium_app.local.report import planners_discussion
    said = planners_discussion("fleet", [joint, consensus])
    assert bool(said) == (consensus.own_cost < joint.own_cost
                          and consensus.min_pair_distance_m < joint.min_pair_distance_m)
    assert planners_discussion("fleet", [joint]) == []
    if said:
        less = 100 * (1 - consensus.own_cost / joint.own_cost)
        assert f"the consensus plan is the better one, by {less:.0f} % for 4 robots." in said[0]
        times = joint.plan_time_s / consensus.plan_time_s
        assert ("It is also the faster to plan." in said[0]) == (times > 1)


def test_a_pair_already_too_close_is_not_closed_further_and_the_others_drive_on():
    from robotarium_app.onboard.model import body_velocities
    from robotarium_app.onboard.safety import PROJECTION, SafetyLayer
    # robots 1 and 2 head-on 0.1 m apart (inside every limit), robot 3 far away
    x = np.array([0.0, 0.0, 0.0, 0.1, 0.0, np.pi, -1.0, -0.6, 0.0])
    w = np.full(6, 10.0)
    layer = SafetyLayer(3, planner.Arena(), ())
    safe = layer.filter(x, w)
    np.testing.assert_array_equal(safe[4:], w[4:])          # robot 3 as planned

    def points(x):
        P = x.reshape(3, 3)
        return P[:, :2] + PROJECTION * np.stack([np.cos(P[:, 2]), np.sin(P[:, 2])], axis=1)
    V = body_velocities(safe).reshape(3, 2)
    P = x.reshape(3, 3)
    step = 1e-4                                              # the unicycle, a short step
    after = P + step * np.stack([V[:, 0] * np.cos(P[:, 2]), V[:, 0] * np.sin(P[:, 2]),
                                 V[:, 1]], axis=1)
    before_gap = np.hypot(*(points(x)[0] - points(x)[1]))
    after_gap = np.hypot(*(points(after.reshape(-1))[0] - points(after.reshape(-1))[1]))
    assert after_gap >= before_gap - 1e-9
    assert layer.summary()["robots"] == [1, 2]
