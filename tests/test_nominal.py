"""Nominal IK controllers: convergence, limits, agreement between backends, input checks."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbsafe.exceptions import NonFiniteError, ParameterError, ShapeError, SolverError
from wbsafe.nominal import (
    NOMINAL_CONTROLLERS,
    MinkCollisionIK,
    MinkNominal,
    NominalController,
    PlacoNominal,
    collision_geom_groups,
    make_nominal,
    mink_collision_ik,
    parse_target,
)
from wbsafe.robot import Robot

DT = 0.01
POS_TOL = 2e-3  # [m]
ROT_TOL = 1e-2  # [rad]
MAX_STEPS = 300  # 3 s at gain 3 /s: exp(-9) of the initial error, plus margin for limits


@pytest.fixture(scope="module", params=["panda", "ur3"])
def arm(request: pytest.FixtureRequest) -> Robot:
    return Robot.load(request.param)


def run(ctrl: NominalController, q0: np.ndarray, steps: int) -> tuple[np.ndarray, int | None]:
    """Integrate q += u dt; return the final q and the first step within tolerance (or None)."""
    q, first = q0.copy(), None
    model = ctrl.robot.model
    for k in range(steps):
        u = ctrl.command(q)
        assert u.shape == (ctrl.robot.nv,) and np.all(np.isfinite(u))
        assert np.all(np.abs(u) <= ctrl.robot.velocity_limit + 1e-12)
        q = pin.integrate(model, q, u * ctrl.dt)
        if first is None and ctrl.target_error(q) < POS_TOL and ctrl.orientation_error(q) < ROT_TOL:
            first = k + 1
    return q, first


@pytest.mark.parametrize("name", ["mink", "placo"])
def test_reaches_position_target(arm: Robot, name: str) -> None:
    ctrl = make_nominal(name, arm, dt=DT, gain=3.0)
    target = arm.frame_placement(arm.home).translation + np.array([0.1, 0.1, -0.1])
    ctrl.set_target(target)
    assert ctrl.target_rotation is None
    assert ctrl.target_error(arm.home) == pytest.approx(np.sqrt(0.03))
    q, first = run(ctrl, arm.home, MAX_STEPS)
    assert first is not None and first <= MAX_STEPS
    assert ctrl.target_error(q) < POS_TOL


@pytest.mark.parametrize("name", ["mink", "placo"])
@pytest.mark.parametrize("seed", [0, 1])
def test_reaches_sampled_pose(arm: Robot, name: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    q_goal = np.clip(arm.home + rng.uniform(-0.4, 0.4, arm.nq), arm.lower, arm.upper)
    goal = arm.frame_placement(q_goal)
    ctrl = make_nominal(name, arm, dt=DT, gain=3.0)
    ctrl.set_target(goal.homogeneous if seed else goal)  # both target forms
    assert ctrl.orientation_error(arm.home) > 0.05
    q, first = run(ctrl, arm.home, MAX_STEPS)
    assert first is not None
    assert ctrl.target_error(q) < POS_TOL and ctrl.orientation_error(q) < ROT_TOL


def test_first_order_rate(panda: Robot) -> None:
    """Far from limits the error decays like exp(-gain t) (within 15 %)."""
    ctrl = MinkNominal(panda, dt=DT, gain=4.0, posture_cost=0.0)
    p0 = panda.frame_placement(panda.home).translation
    ctrl.set_target(p0 + np.array([0.02, 0.0, 0.0]))
    q, _ = run(ctrl, panda.home, 25)
    expected = 0.02 * np.exp(-4.0 * 25 * DT)
    assert ctrl.target_error(q) == pytest.approx(expected, rel=0.15)


def test_home_target_commands_nothing(arm: Robot) -> None:
    for name in NOMINAL_CONTROLLERS:
        u = make_nominal(name, arm).command(arm.home)
        assert np.max(np.abs(u)) < 1e-6


def test_mink_and_placo_agree_on_position_tasks(arm: Robot) -> None:
    """With the same costs both backends solve the same QP (placo weights = mink costs²)."""
    rng = np.random.default_rng(5)
    a, b = MinkNominal(arm), PlacoNominal(arm)
    target = arm.frame_placement(arm.home).translation + np.array([0.1, -0.05, 0.05])
    a.set_target(target)
    b.set_target(target)
    for _ in range(10):
        q = arm.home + rng.uniform(-0.3, 0.3, arm.nq)
        ua, ub = a.command(q), b.command(q)
        assert np.max(np.abs(ua - ub)) < 1e-3 * np.max(np.abs(ua))


@pytest.mark.parametrize("name", ["mink", "placo"])
def test_limits_hold_for_unreachable_target(arm: Robot, name: str) -> None:
    ctrl = make_nominal(name, arm, dt=DT, gain=5.0)
    ctrl.set_target(np.array([3.0, 3.0, 3.0]))
    q = arm.home.copy()
    saturated = False
    for _ in range(200):
        u = ctrl.command(q)
        assert np.all(np.abs(u) <= arm.velocity_limit + 1e-12)
        saturated |= bool(np.any(np.abs(u) > 0.99 * arm.velocity_limit))
        q = pin.integrate(arm.model, q, u * DT)
        assert np.all(q >= arm.lower - 1e-6) and np.all(q <= arm.upper + 1e-6)
    assert saturated
    assert ctrl.target_error(q) > 1.0


def test_box_limit_equals_mink_limits(panda: Robot) -> None:
    """JointBoxLimit gives the same command as mink's ConfigurationLimit + VelocityLimit, also when active."""
    rng = np.random.default_rng(2)
    box, ref = MinkNominal(panda, limits="box"), MinkNominal(panda, limits="mink")
    for c in (box, ref):
        c.set_target(np.array([0.8, 0.6, 0.2]))  # far: speed limits active
    for _ in range(10):
        q = np.clip(panda.random_configuration(rng), panda.lower + 1e-3, panda.upper - 1e-3)
        q[3] = panda.upper[3] - 1e-3  # close to a position limit
        u_box, u_ref = box.command(q), ref.command(q)
        assert np.max(np.abs(u_box - u_ref)) < 1e-6
    assert np.any(np.abs(u_box) > 0.99 * panda.velocity_limit)


def test_outside_a_limit_heads_back(panda: Robot) -> None:
    """Past a position limit by more than a step can undo, the box limit heads back at full speed
    while mink's own limit pair is infeasible."""
    q = panda.home.copy()
    q[3] = panda.upper[3] + 0.1
    u = MinkNominal(panda, limits="box").command(q)
    assert u[3] == pytest.approx(-panda.velocity_limit[3])
    with pytest.raises(SolverError, match="mink IK found no solution with solver 'daqp'"):
        MinkNominal(panda, limits="mink").command(q)


# ----------------------------------------------------------------------------- collision IK
def test_collision_pairs_are_every_moving_geom_against_every_obstacle(panda: Robot) -> None:
    ik = mink_collision_ik(panda, [0.05, 0.05])
    m = ik.scene.model
    ((robot_geoms, obstacle_geoms),) = collision_geom_groups(ik.scene)
    assert len(ik.geom_pairs) == len(robot_geoms) * 2 == 2 * int(ik.scene.robot_geom_moving.sum())
    assert sorted(set(obstacle_geoms)) == sorted(int(g) for g in ik.scene.obstacle_geom_ids)
    bodies = {m.body(m.geom_bodyid[g]).name for pair in ik.geom_pairs for g in pair}
    # the first moving link is kept (a mocap obstacle is its own weld); the base is left out
    assert {"panda_link1", "panda_hand", "panda_leftfinger", "obstacle_0", "obstacle_1"} <= bodies
    assert "panda_link0" not in bodies


def test_collision_ik_keeps_clear(arm: Robot) -> None:
    p0 = arm.frame_placement(arm.home).translation
    target = p0 + np.array([0.0, 0.3, -0.1])
    ik = MinkCollisionIK(arm, [0.05], dt=DT, gain=3.0, detection_distance=0.1, min_distance=0.0)
    ik.set_target(target)
    ik.set_obstacles(((p0 + target) / 2)[None])  # on the straight-line path
    assert ik.geom_distances(arm.home).min() > 0.03
    free = MinkNominal(arm, dt=DT, gain=3.0)
    free.set_target(target)
    d_ik, d_free = np.inf, np.inf
    q_ik, q_free = arm.home.copy(), arm.home.copy()
    for _ in range(250):
        q_ik = pin.integrate(arm.model, q_ik, ik.command(q_ik) * DT)
        q_free = pin.integrate(arm.model, q_free, free.command(q_free) * DT)
        d_ik = min(d_ik, ik.geom_distances(q_ik).min())
        d_free = min(d_free, ik.geom_distances(q_free).min())
    assert d_free < -0.03  # without the limit the arm runs through the sphere
    assert d_ik > -1e-3  # with it, under a millimetre of first-order overshoot
    assert ik.collision_limit.gain == pytest.approx(0.5 * DT)  # mink's bound is divided by dt


# ----------------------------------------------------------------------------- bad input
def test_parse_target_forms() -> None:
    M = pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.2, 0.3), np.array([0.1, 0.2, 0.3]))
    for t in (M, M.homogeneous):
        p, R = parse_target(t)
        assert np.allclose(p, M.translation) and R is not None and np.allclose(R, M.rotation)
    p, R = parse_target([1.0, 2.0, 3.0])
    assert np.allclose(p, [1, 2, 3]) and R is None


def test_bad_targets(ur3: Robot) -> None:
    ctrl = MinkNominal(ur3)
    with pytest.raises(
        ShapeError,
        match=r"target must be a pinocchio.SE3, a \(3,\) position or a \(4, 4\) homogeneous matrix, got shape \(2,\)",
    ):
        ctrl.set_target([0.1, 0.2])
    with pytest.raises(ShapeError, match=r"got shape \(3, 3\)"):
        ctrl.set_target(np.eye(3))
    with pytest.raises(NonFiniteError, match="target must be finite"):
        ctrl.set_target([0.1, np.nan, 0.2])
    bad = np.eye(4)
    bad[:3, :3] *= 2.0
    with pytest.raises(ParameterError, match="target rotation must be a rotation matrix"):
        ctrl.set_target(bad)
    bottom = np.eye(4)
    bottom[3, 0] = 1.0
    with pytest.raises(ParameterError, match=r"bottom row \[0, 0, 0, 1\]"):
        ctrl.set_target(bottom)
    # a failed set_target leaves the previous target in place
    assert ctrl.target_error(ur3.home) < 1e-9


@pytest.mark.parametrize("name", ["mink", "placo"])
def test_bad_configurations(ur3: Robot, name: str) -> None:
    ctrl = make_nominal(name, ur3)
    with pytest.raises(NonFiniteError, match=r"q \(joint configuration\) must be finite"):
        ctrl.command(np.full(6, np.nan))
    with pytest.raises(ShapeError, match=r"q \(joint configuration\) must have shape \(6,\), got \(7,\)"):
        ctrl.command(np.zeros(7))
    with pytest.raises(NonFiniteError):
        ctrl.target_error([0, 0, 0, 0, 0, np.inf])


def test_bad_parameters(ur3: Robot) -> None:
    with pytest.raises(
        ParameterError, match=r"unknown nominal controller 'ikfast'; expected one of \['mink', 'placo'\]"
    ):
        make_nominal("ikfast", ur3)
    with pytest.raises(ParameterError, match=r"gain \* dt must be at most 1"):
        MinkNominal(ur3, dt=0.5, gain=3.0)
    with pytest.raises(ParameterError, match=r"dt must be positive and finite \[s\], got -0.01"):
        PlacoNominal(ur3, dt=-0.01)
    with pytest.raises(ParameterError, match="unknown QP solver 'gurobi'"):
        MinkNominal(ur3, solver="gurobi")
    with pytest.raises(ParameterError, match="limits must be 'box' or 'mink'"):
        MinkNominal(ur3, limits="none")
    with pytest.raises(ParameterError, match="min_distance < detection_distance"):
        MinkCollisionIK(ur3, [0.1], min_distance=0.1, detection_distance=0.05)
    ik = MinkCollisionIK(ur3, [0.1, 0.1])
    with pytest.raises(ShapeError, match=r"obstacle centres must have shape \(2, 3\), got \(3,\)"):
        ik.set_obstacles([0.0, 0.0, 0.0])
