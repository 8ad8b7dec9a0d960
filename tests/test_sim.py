"""Motion models, the sensor model and the simulators (kinematic integrator, MuJoCo wrapper)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from wbsafe.exceptions import ParameterError, ShapeError
from wbsafe.robot import Robot
from wbsafe.sim import motion
from wbsafe.sim.kinematic import KinematicSimulator, MujocoSimulator, make_simulator
from wbsafe.sim.motion import (
    ConstantVelocityMotion,
    MotionParamError,
    RandomAccelerationMotion,
    RandomWalkMotion,
    SinusoidMotion,
    StaticMotion,
    check_motion_params,
    make_motion,
)
from wbsafe.sim.sensors import PositionSensor

DT = 0.01


def trajectory(m: motion.MotionModel, seed: int, n: int, dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    m.reset(rng)
    P, V = [m.position], [m.velocity]
    for _ in range(n):
        m.step(dt, rng)
        P.append(m.position)
        V.append(m.velocity)
    return np.array(P), np.array(V)


# ------------------------------------------------------------------------ motion
def test_static_stays() -> None:
    P, V = trajectory(StaticMotion([0.1, 0.2, 0.3]), 0, 50)
    np.testing.assert_array_equal(P, np.tile([0.1, 0.2, 0.3], (51, 1)))
    assert not V.any()


def test_constant_velocity_crosses_its_point_on_time_whatever_the_speed() -> None:
    m = ConstantVelocityMotion([0.3, 0.2, 0.4], [0.0, 0.0, -2.0], speed=(0.2, 0.6), t_cross=0.5)
    speeds = []
    for seed in range(10):
        P, V = trajectory(m, seed, 100)
        assert 0.2 <= m.speed <= 0.6
        speeds.append(m.speed)
        np.testing.assert_allclose(P[50], [0.3, 0.2, 0.4], atol=1e-12)  # t = 0.5 s
        np.testing.assert_allclose(V, np.tile([0.0, 0.0, -m.speed], (101, 1)))
        np.testing.assert_allclose(np.diff(P, axis=0) / DT, V[1:], atol=1e-9)
    assert np.ptp(speeds) > 0.1  # drawn, not fixed
    assert make_motion("constant-velocity", through=[0, 0, 0], direction=[1, 0, 0], speed=0.4).speed == 0.4


def test_random_walk_is_the_papers() -> None:
    m = RandomWalkMotion([0.1, 0.0, 0.5], step=0.005, bound=0.01)
    P, V = trajectory(m, 3, 2000, dt=1 / 240)
    assert np.all(np.abs(P - [0.1, 0.0, 0.5]) <= 0.01 + 1e-15)
    assert np.all(np.abs(np.diff(P, axis=0)) <= 0.005 + 1e-15)
    assert np.abs(P - [0.1, 0.0, 0.5]).max() > 0.009  # it does reach the bound
    np.testing.assert_allclose(V[1:], np.diff(P, axis=0) * 240)
    m.bound = 0.0  # read again at the next reset: a walk of bound 0 stays at its centre
    m.centre = np.array([0.3, 0.1, 0.2])
    P, _ = trajectory(m, 4, 50, dt=1 / 240)
    np.testing.assert_array_equal(P, np.tile([0.3, 0.1, 0.2], (51, 1)))


def test_sinusoid_velocity_is_the_derivative() -> None:
    m = SinusoidMotion([0.4, 0.0, 0.3], [0.0, 0.15, 0.05], frequency=[0.2, 0.2, 0.5], phase=0.3)
    P, V = trajectory(m, 0, 400, dt=1e-3)
    np.testing.assert_allclose((P[2:] - P[:-2]) / 2e-3, V[1:-1], atol=1e-5)
    assert np.ptp(P[:, 0]) == 0.0
    t = 0.4
    np.testing.assert_allclose(
        P[400],
        [0.4, 0.15 * math.sin(2 * math.pi * 0.2 * t + 0.3), 0.3 + 0.05 * math.sin(2 * math.pi * 0.5 * t + 0.3)],
        atol=1e-12,
    )


def test_random_acceleration_stays_in_its_box_and_speed_cap() -> None:
    m = RandomAccelerationMotion([0.5, 0.2, 0.5], accel_std=5.0, half_extent=[0.05, 0.08, 0.02], max_speed=0.3)
    P, V = trajectory(m, 1, 3000)
    assert np.all(np.abs(P - [0.5, 0.2, 0.5]) <= np.array([0.05, 0.08, 0.02]) + 1e-12)
    assert np.linalg.norm(V, axis=1).max() <= 0.3 + 1e-12
    assert np.ptp(P[:, 1]) > 0.1  # it moves around the box


@pytest.mark.parametrize(
    "model",
    [
        lambda: RandomWalkMotion([0, 0, 0], 0.005, 0.01),
        lambda: RandomAccelerationMotion([0, 0, 0], 1.0, [0.1, 0.1, 0.1]),
        lambda: ConstantVelocityMotion([0, 0, 0], [1, 1, 0], (0.1, 0.5)),
    ],
)
def test_motion_is_deterministic_given_the_generator(model) -> None:  # type: ignore[no-untyped-def]
    a = trajectory(model(), 7, 200)
    b = trajectory(model(), 7, 200)
    c = trajectory(model(), 8, 200)
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.array_equal(a[0], c[0])


def test_motion_parameter_errors_name_the_parameter() -> None:
    with pytest.raises(MotionParamError) as info:
        check_motion_params("random-walk", {"centre": [0, 0, 0], "step": -0.1, "bound": 0.01})
    assert info.value.key == "step" and "expected values >= 0" in info.value.problem
    with pytest.raises(MotionParamError) as info:
        check_motion_params("constant-velocity", {"through": [0, 0, 0], "direction": [0, 0, 0], "speed": 1})
    assert info.value.key == "direction" and "non-zero" in info.value.problem
    with pytest.raises(MotionParamError) as info:
        check_motion_params("constant-velocity", {"through": [0, 0, 0], "direction": [1, 0, 0], "speed": [0.6, 0.2]})
    assert info.value.key == "speed" and "lo <= hi" in info.value.problem
    with pytest.raises(MotionParamError) as info:
        check_motion_params("sinusoid", {"centre": [0, 0, 0], "amplitude": [0, 0, 0]})
    assert info.value.key == "frequency" and "missing" in info.value.problem
    with pytest.raises(MotionParamError) as info:
        check_motion_params("orbit", {})
    assert info.value.key == "motion"
    assert check_motion_params("static", {"position": [1, 2, 3]}) == {"position": (1.0, 2.0, 3.0)}
    with pytest.raises(ParameterError, match="dt"):
        StaticMotion([0, 0, 0]).step(0.0, np.random.default_rng())


# ------------------------------------------------------------------------ sensor
def run_sensor(sensor: PositionSensor, X: np.ndarray, seed: int = 0) -> list:  # type: ignore[type-arg]
    rng = np.random.default_rng(seed)
    sensor.reset()
    return [sensor.measure(k, X[k], rng) for k in range(len(X))]


def test_paper_tick_schedule_every_five_steps() -> None:
    s = PositionSensor(2, 1 / 240, 48.0, 0.05)
    ticks = [k for k in range(100) if s.is_tick(k)]
    assert ticks == list(range(0, 100, 5))
    out = run_sensor(s, np.zeros((100, 2, 3)))
    assert [r.tick for r in out] == [k % 5 == 0 for k in range(100)]
    assert all(np.isnan(r.y).all() for r in out if not r.tick)
    # a rate that does not divide the control rate still gives rate * T ticks
    s = PositionSensor(1, 0.01, 30.0, 0.05)
    assert sum(s.is_tick(k) for k in range(1000)) == 300


def test_noise_statistics_and_common_random_numbers() -> None:
    X = np.tile([[0.5, 0.0, 0.3]], (4000, 1, 1))
    a = run_sensor(PositionSensor(1, DT, 100.0, 0.05), X, seed=4)
    b = run_sensor(PositionSensor(1, DT, 100.0, 0.10), X, seed=4)
    Ya = np.array([r.y[0] for r in a]) - X[:, 0]
    Yb = np.array([r.y[0] for r in b]) - X[:, 0]
    assert np.std(Ya) == pytest.approx(0.05, rel=0.03)
    assert np.abs(np.mean(Ya, axis=0)).max() < 0.003
    np.testing.assert_allclose(Yb, 2.0 * Ya, atol=1e-12)  # same draws at every sigma


def test_dropouts_and_outliers() -> None:
    X = np.zeros((5000, 3, 3))
    out = run_sensor(PositionSensor(3, DT, 100.0, 0.01, dropout_prob=0.2, outlier_prob=0.1, outlier_magnitude=8.0), X)
    dropped = np.array([r.dropped for r in out])
    assert dropped.mean() == pytest.approx(0.2, abs=0.015)
    Y = np.array([r.y for r in out])
    assert np.all(np.isnan(Y[dropped])) and np.all(np.isfinite(Y[~dropped]))
    outl = np.array([r.outlier for r in out]) & ~dropped
    assert outl.sum() / (~dropped).sum() == pytest.approx(0.1, abs=0.015)
    err = np.linalg.norm(Y, axis=2)
    # an outlier is displaced by 8 sigma plus the noise (3 sigma at most, in practice)
    assert np.all(err[outl] > 0.08 - 0.035) and np.median(err[~outl & ~dropped]) < 0.03


def test_latency_delivers_old_readings() -> None:
    X = np.arange(40, dtype=float)[:, None, None] * np.ones((1, 1, 3))  # position = step index
    out = run_sensor(PositionSensor(1, DT, 50.0, 0.0, latency=2), X)  # ticks every 2 steps
    delivered = [(k, r.y[0, 0]) for k, r in enumerate(out) if r.delivered[0]]
    assert delivered[0] == (4, 0.0)  # tick 2 delivers tick 0
    assert all(y == k - 4 for k, y in delivered)


def test_frozen_sensor_repeats_its_last_delivery() -> None:
    X = np.arange(100, dtype=float)[:, None, None] * np.ones((1, 1, 3))
    out = run_sensor(PositionSensor(1, DT, 100.0, 0.0, freeze_after=0.3, freeze_duration=0.2), X)
    y = np.array([r.y[0, 0] for r in out])
    np.testing.assert_array_equal(y[:30], np.arange(30))
    np.testing.assert_array_equal(y[30:50], np.full(20, 29.0))
    assert all(out[k].frozen for k in range(30, 50))
    np.testing.assert_array_equal(y[50:], np.arange(50, 100))


def test_sensor_argument_checks() -> None:
    with pytest.raises(ParameterError, match="at most the control rate"):
        PositionSensor(1, DT, 200.0, 0.05)
    with pytest.raises(ParameterError, match="probability"):
        PositionSensor(1, DT, 50.0, 0.05, dropout_prob=2.0)
    with pytest.raises(ParameterError, match="latency"):
        PositionSensor(1, DT, 50.0, 0.05, latency=-1)
    with pytest.raises(ShapeError):
        PositionSensor(2, DT, 50.0, 0.05).measure(0, np.zeros((3, 3)), np.random.default_rng())


# ------------------------------------------------------------------------ simulators
def test_kinematic_simulator_integrates_and_clips(panda: Robot) -> None:
    sim = KinematicSimulator(panda, DT)
    sim.reset(panda.home)
    u = np.array([0.5, -0.2, 0.1, 0.3, 0.0, -0.4, 10.0])  # the last one above its limit
    sim.step(u)
    expected = pin.integrate(panda.model, panda.home, np.clip(u, -panda.velocity_limit, panda.velocity_limit) * DT)
    np.testing.assert_allclose(sim.get_q(), expected)
    sim.reset(panda.upper - 1e-3)
    sim.step(np.full(7, 2.0))
    assert np.all(sim.get_q() <= panda.upper)
    assert sim.time == pytest.approx(DT)


def test_mujoco_simulator_follows_the_kinematic_one(panda: Robot) -> None:
    """Same commands, same start: the servo tracks (ee within 3 mm over 0.5 s of motion)."""
    kin = make_simulator("kinematic", panda, DT)
    mj = make_simulator("mujoco", panda, DT, [0.05], timestep=0.002)
    assert isinstance(mj, MujocoSimulator) and mj.n_substeps == 5
    q0 = panda.home
    kin.reset(q0)
    mj.reset(q0)
    t = np.arange(50) * DT
    worst = 0.0
    for k in range(50):
        u = 0.4 * np.sin(2 * math.pi * 0.8 * t[k] + np.arange(7))
        kin.step(u)
        mj.step(u)
        mj.set_obstacles([[1.0, 0.0, 0.0]])
        pk = panda.frame_placement(kin.get_q()).translation
        pm = panda.frame_placement(mj.get_q()).translation
        worst = max(worst, float(np.linalg.norm(pk - pm)))
    assert worst < 3e-3, worst
    np.testing.assert_allclose(mj.scene.obstacle_centres(), [[1.0, 0.0, 0.0]])
    with pytest.raises(ParameterError, match="unknown simulation mode"):
        make_simulator("bullet", panda, DT)
