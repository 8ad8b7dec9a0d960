"""Tests of wbsafe.estimation: Belief, ObstacleTracker, ObstacleTrackerBank."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from scipy.stats import chi2

from wbsafe.estimation import (
    DEFAULT_ACCEL_PSD,
    Belief,
    ObstacleTracker,
    ObstacleTrackerBank,
    TrackStatus,
    continuous_white_noise_Q,
    white_noise_acceleration_Q,
)
from wbsafe.exceptions import (
    CovarianceError,
    NonFiniteError,
    NotInitialisedError,
    ParameterError,
    ShapeError,
)

# ---------------------------------------------------------------- Belief


def test_belief_properties_and_immutability() -> None:
    cov = np.diag([1.0, 2, 3, 4, 5, 6])
    mean = np.arange(6.0)
    b = Belief(mean, cov)  # the constructor copies: mutating `mean` later is harmless
    np.testing.assert_array_equal(b.position, [0, 1, 2])
    np.testing.assert_array_equal(b.velocity, [3, 4, 5])
    np.testing.assert_array_equal(b.cov_pos, np.diag([1.0, 2, 3]))
    np.testing.assert_array_equal(b.cov_vel, np.diag([4.0, 5, 6]))
    mean[0] = 99.0  # the belief keeps its own copy
    assert b.position[0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        b.mean[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.mean = np.zeros(6)  # type: ignore[misc]


def test_belief_validation() -> None:
    with pytest.raises(ShapeError, match=r"Belief mean must have shape \(6,\) = \(xi, v\); got \(3,\)"):
        Belief(np.zeros(3), np.eye(6))
    with pytest.raises(ShapeError, match=r"Belief cov must have shape \(6, 6\); got \(3, 3\)"):
        Belief(np.zeros(6), np.eye(3))
    with pytest.raises(NonFiniteError, match="Belief mean must be finite"):
        Belief(np.r_[np.nan, np.zeros(5)], np.eye(6))
    bad = np.eye(6)
    bad[2, 2] = -0.5
    with pytest.raises(
        CovarianceError, match=r"Belief cov must be symmetric positive semi-definite; smallest eigenvalue is -0\.5"
    ):
        Belief(np.zeros(6), bad)
    asym = np.eye(6)
    asym[0, 1] = 0.1
    with pytest.raises(CovarianceError, match="Belief cov must be symmetric"):
        Belief(np.zeros(6), asym)


# ---------------------------------------------------------------- construction


def test_white_noise_acceleration_Q_formula() -> None:
    dt, s = 0.1, 2.0
    Q = white_noise_acceleration_Q(dt, s)
    for axis in range(3):
        i, j = axis, axis + 3
        assert Q[i, i] == pytest.approx(dt**4 / 4 * s**2)
        assert Q[i, j] == Q[j, i] == pytest.approx(dt**3 / 2 * s**2)
        assert Q[j, j] == pytest.approx(dt**2 * s**2)
    off = Q.copy()
    for axis in range(3):
        for i in (axis, axis + 3):
            for j in (axis, axis + 3):
                off[i, j] = 0.0
    assert not np.any(off)  # axes independent
    t = ObstacleTracker(dt, 0.01, accel_std=s)
    np.testing.assert_array_equal(t.Q, Q)
    # without a process noise the continuous model with the default spectral density
    np.testing.assert_array_equal(ObstacleTracker(dt, 0.01).Q, continuous_white_noise_Q(dt, DEFAULT_ACCEL_PSD))


def test_continuous_white_noise_Q_formula_and_composition() -> None:
    tau, q = 0.1, 2.0
    Q = continuous_white_noise_Q(tau, q)
    for axis in range(3):
        i, j = axis, axis + 3
        assert Q[i, i] == pytest.approx(q * tau**3 / 3)
        assert Q[i, j] == Q[j, i] == pytest.approx(q * tau**2 / 2)
        assert Q[j, j] == pytest.approx(q * tau)
    # two predictions over tau/2 equal one over tau: F Q(tau/2) F^T + Q(tau/2) = Q(tau)
    F = np.block([[np.eye(3), tau / 2 * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    half = continuous_white_noise_Q(tau / 2, q)
    np.testing.assert_allclose(F @ half @ F.T + half, Q, rtol=1e-12, atol=0)
    # the discrete model does not compose (the reason it is not the default)
    Fd, hd = F, white_noise_acceleration_Q(tau / 2, 1.0)
    assert not np.allclose(Fd @ hd @ Fd.T + hd, white_noise_acceleration_Q(tau, 1.0), rtol=1e-3)


def _run_readings(readings: np.ndarray, dt: float, between: int, **kw: Any) -> np.ndarray:
    """Covariances right after each reading; ``between`` calls without a reading in between."""
    t = ObstacleTracker(dt, 0.05, **kw)
    out = []
    for y in readings:
        if t.initialised:
            for _ in range(between):
                t.update(None)
        out.append(np.array(t.update(y).cov))
    return np.array(out)


@pytest.mark.parametrize(
    ("model", "consistent"),
    [({"accel_psd": 0.3}, True), ({"accel_psd": 0.3, "predict": "on-reading"}, True), ({"accel_std": 0.5}, False)],
)
def test_belief_at_a_reading_does_not_depend_on_the_prediction_rate(model: dict, consistent: bool) -> None:
    """The same 48 Hz readings, predicted at 48 Hz and at 240 Hz: equal covariances at the
    reading instants with the continuous model; the discrete model (the mutant) differs."""
    readings = np.random.default_rng(4).normal(scale=0.05, size=(60, 3)) + np.array([0.5, 0.1, 0.3])
    at_48 = _run_readings(readings, 1 / 48, 0, **{k: v for k, v in model.items() if k != "predict"})
    at_240 = _run_readings(readings, 1 / 240, 4, **model)
    rel = np.max(np.abs(at_240 - at_48)) / np.max(np.abs(at_48))
    if consistent:
        assert rel <= 1e-9
    else:
        assert rel > 1e-4


def test_on_reading_prediction_holds_and_matches_the_released_filter() -> None:
    """predict='on-reading', Q per update, prior N(0, I6): the paper's released filter, step
    by step (predict then update at every reading, nothing in between)."""
    dt_kf, sigma = 5 / 240, 0.05
    readings = np.random.default_rng(5).normal(scale=sigma, size=(200, 3)) + np.array([0.53, 0.0, 0.26])
    t = ObstacleTracker(1 / 240, sigma, Q=0.015**2 * np.eye(6), predict="on-reading", init="prior",
                        init_pos_std=1.0, init_vel_std=1.0, reject_repeats=False)
    # the released filter, written out
    x, P = np.zeros(6), np.eye(6)
    F = np.eye(6)
    F[:3, 3:] = dt_kf * np.eye(3)
    H = np.hstack([np.eye(3), np.zeros((3, 3))])
    prev = None
    for n, y in enumerate(readings):
        if n:  # the released filter also predicts before its first reading; see the docstring of init
            x, P = F @ x, F @ P @ F.T + 0.015**2 * np.eye(6)
        S = H @ P @ H.T + sigma**2 * np.eye(3)
        K = P @ H.T @ np.linalg.inv(S)
        x, P = x + K @ (y - H @ x), P - K @ H @ P
        if n:
            for _ in range(4):
                held = t.update(None)
                assert t.last_status is TrackStatus.HELD
            assert prev is not None
            np.testing.assert_array_equal(held.mean, prev.mean)  # held, not predicted
        b = t.update(y)
        np.testing.assert_allclose(b.mean, x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(b.cov, P, rtol=1e-7, atol=1e-12)
        prev = b
    assert math.sqrt(np.trace(b.cov_vel)) == pytest.approx(0.19, abs=0.01)  # steady state at 48 Hz


def test_tracker_init_options() -> None:
    t = ObstacleTracker(0.1, 0.02, init_pos_std=0.3, init_vel_std=0.5)
    b = t.update([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(b.mean, [1, 2, 3, 0, 0, 0])
    np.testing.assert_allclose(np.diag(b.cov), [0.09] * 3 + [0.25] * 3)
    p = ObstacleTracker(0.1, 0.02, init="prior", init_pos_std=1.0)
    bp = p.update([1.0, 2.0, 3.0])
    gain = 1.0 / (1.0 + 0.02**2)  # prior N(0, 1) fused with the reading
    np.testing.assert_allclose(bp.position, gain * np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(np.diag(bp.cov_pos), [gain * 0.02**2] * 3)
    # without init_pos_std a prior at the origin gets 1 m (an R-sized prior would halve the reading)
    default_prior = ObstacleTracker(0.1, 0.02, init="prior").update([1.0, 2.0, 3.0])
    np.testing.assert_allclose(default_prior.position, gain * np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ParameterError, match=r"predict must be one of \['every-step', 'on-reading'\]"):
        ObstacleTracker(0.1, 0.02, predict="sometimes")
    with pytest.raises(ParameterError, match="init must be one of"):
        ObstacleTracker(0.1, 0.02, init="zero")
    with pytest.raises(ParameterError, match="give at most one of accel_std, Q and accel_psd"):
        ObstacleTracker(0.1, 0.02, accel_psd=1.0, Q=np.eye(6))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dt": 0.0, "meas_std": 0.01}, r"dt must be a finite number > 0 \[s\]; got 0.0"),
        ({"dt": -1, "meas_std": 0.01}, r"dt must be a finite number > 0 \[s\]; got -1"),
        ({"dt": 0.1, "meas_std": 0.0}, r"meas_std must be a finite number > 0 \[m\]; got 0.0"),
        ({"dt": 0.1, "meas_std": float("nan")}, r"meas_std must be .* got nan"),
        (
            {"dt": 0.1, "meas_std": 0.01, "accel_std": -0.5},
            r"accel_std must be a finite number >= 0 \[m/s\^2\]; got -0.5",
        ),
        ({"dt": 0.1, "meas_std": 0.01, "init_vel_std": 0}, r"init_vel_std must be .* > 0"),
        ({"dt": 0.1, "meas_std": 0.01, "gate_prob": 1.5}, r"gate_prob must be in \(0, 1\] \(1: no gate\); got 1.5"),
        ({"dt": 0.1, "meas_std": 0.01, "gate_prob": 0.0}, r"gate_prob must be in \(0, 1\]"),
        (
            {"dt": 0.1, "meas_std": 0.01, "accel_std": 1.0, "Q": np.eye(6)},
            "give at most one of accel_std, Q and accel_psd; got accel_std and Q",
        ),
    ],
)
def test_tracker_parameter_errors(kwargs: dict, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        ObstacleTracker(**kwargs)


def test_tracker_Q_validation() -> None:
    with pytest.raises(ShapeError, match=r"Q must have shape \(6, 6\); got \(3, 3\)"):
        ObstacleTracker(0.1, 0.01, Q=np.eye(3))
    with pytest.raises(CovarianceError, match="Q must be symmetric positive semi-definite"):
        ObstacleTracker(0.1, 0.01, Q=-np.eye(6))
    Q = 0.015**2 * np.eye(6)  # the paper's code
    np.testing.assert_array_equal(ObstacleTracker(0.1, 0.01, Q=Q).Q, Q)


# ---------------------------------------------------------------- update policy


def test_first_measurement_initialises() -> None:
    t = ObstacleTracker(0.05, 0.02, init_vel_std=0.7)
    assert not t.initialised
    b = t.update([1.0, 2.0, 3.0])
    assert t.last_status is TrackStatus.INITIALISED
    np.testing.assert_array_equal(b.mean, [1, 2, 3, 0, 0, 0])
    np.testing.assert_allclose(b.cov, np.diag([0.02**2] * 3 + [0.7**2] * 3), rtol=1e-15)
    assert t.belief is b


def test_no_belief_before_first_finite_measurement() -> None:
    t = ObstacleTracker(0.05, 0.02)
    with pytest.raises(
        NotInitialisedError,
        match=r"no belief yet: the first update needs a finite measurement of shape \(3,\); got None",
    ):
        t.update(None)
    with pytest.raises(NotInitialisedError, match="got a non-finite measurement"):
        t.update([np.nan, 0.0, 0.0])
    with pytest.raises(NotInitialisedError, match="no belief yet"):
        _ = t.belief
    with pytest.raises(NotInitialisedError):
        t.predict()
    assert not t.initialised
    t.update([0.0, 0.0, 0.0])
    assert t.initialised
    t.reset()
    assert not t.initialised and t.last_status is None


@pytest.mark.parametrize("y", [np.zeros(2), np.zeros((3, 1)), np.zeros((1, 3)), 0.0])
def test_wrong_measurement_shape(y: object) -> None:
    t = ObstacleTracker(0.05, 0.02)
    t.update([0.0, 0.0, 0.0])
    with pytest.raises(
        ShapeError, match=r"measurement y must have shape \(3,\) \(a position \[m\]\) or be None; got shape"
    ):
        t.update(y)  # type: ignore[arg-type]


def _twin_trackers(**kw: object) -> tuple[ObstacleTracker, ObstacleTracker]:
    a = ObstacleTracker(0.05, 0.02, **kw)  # type: ignore[arg-type]
    b = ObstacleTracker(0.05, 0.02, **kw)  # type: ignore[arg-type]
    rng = np.random.default_rng(5)
    for k in range(20):
        y = np.array([0.1 * k * 0.05, 0.0, 1.0]) + rng.normal(0, 0.02, 3)
        a.update(y)
        b.update(y)
    return a, b


@pytest.mark.parametrize("bad", [[np.nan, 0.0, 0.0], [np.inf, 0.0, 0.0], [0.0, -np.inf, np.nan], [np.nan] * 3])
def test_nonfinite_measurement_is_predict_only(bad: list[float]) -> None:
    a, b = _twin_trackers()
    ba = a.update(bad)
    bb = b.update(None)
    assert a.last_status is TrackStatus.REJECTED_NONFINITE
    assert b.last_status is TrackStatus.PREDICTED
    np.testing.assert_array_equal(ba.mean, bb.mean)
    np.testing.assert_array_equal(ba.cov, bb.cov)
    assert np.all(np.isfinite(ba.mean)) and np.all(np.isfinite(ba.cov))


def test_missing_measurements_grow_covariance() -> None:
    t, _ = _twin_trackers()
    traces = [np.trace(t.belief.cov)]
    for _ in range(15):
        b = t.update(None)
        assert t.last_status is TrackStatus.PREDICTED
        traces.append(np.trace(b.cov))
    assert np.all(np.diff(traces) > 0)
    # Position variance grows at least like the velocity variance times dt^2 per step.
    assert traces[-1] > 2 * traces[0]
    # ...and a measurement shrinks it again.
    t.update(t.belief.position)
    assert np.trace(t.belief.cov) < traces[-1]
    assert t.last_status is TrackStatus.UPDATED


def test_frozen_sensor_repeats_are_rejected_and_grow_covariance() -> None:
    rng = np.random.default_rng(3)
    t = ObstacleTracker(0.02, 0.05, accel_std=0.5)
    stuck_at = np.array([0.4, 0.1, 0.3])
    t.update(stuck_at + 0.05 * rng.standard_normal(3))
    t.update(stuck_at)
    assert t.last_status is TrackStatus.UPDATED
    traces = [np.trace(t.belief.cov)]
    for _ in range(10):  # the sensor delivers the same reading again and again
        t.update(stuck_at.copy())
        assert t.last_status is TrackStatus.REJECTED_REPEAT
        traces.append(np.trace(t.belief.cov))
    assert np.all(np.diff(traces) > 0)
    # a fresh reading is fused again
    t.update(stuck_at + 1e-3)
    assert t.last_status is TrackStatus.UPDATED and np.trace(t.belief.cov) < traces[-1]
    # with rejection off, the same stream is fused and the covariance shrinks instead
    u = ObstacleTracker(0.02, 0.05, accel_std=0.5, reject_repeats=False)
    u.update(stuck_at)
    first = np.trace(u.belief.cov)
    for _ in range(10):
        u.update(stuck_at.copy())
        assert u.last_status is TrackStatus.UPDATED
    assert np.trace(u.belief.cov) < first
    # reset forgets the last reading: the same value initialises again
    t.reset()
    t.update(stuck_at)
    assert t.last_status is TrackStatus.INITIALISED


def test_track_started_on_an_outlier_restarts_after_consecutive_rejections() -> None:
    rng = np.random.default_rng(5)
    truth = np.array([0.3, 0.2, 0.5])
    t = ObstacleTracker(0.02, 0.05, accel_std=0.5, gate_prob=0.999)
    t.update(truth + np.array([0.5, 0.0, 0.0]))  # the first reading is a 10-sigma outlier
    assert t.last_status is TrackStatus.INITIALISED
    statuses = []
    for _ in range(3):
        t.update(truth + 0.05 * rng.standard_normal(3))
        statuses.append(t.last_status)
    assert statuses == [TrackStatus.REJECTED_OUTLIER, TrackStatus.REJECTED_OUTLIER, TrackStatus.REINITIALISED]
    assert np.linalg.norm(t.belief.position - truth) < 0.2
    t.update(truth + 0.05 * rng.standard_normal(3))
    assert t.last_status is TrackStatus.UPDATED
    # without re-initialisation the track stays on the outlier longer (until its growing
    # covariance lets the gate pass a true reading)
    u = ObstacleTracker(0.02, 0.05, accel_std=0.5, gate_prob=0.999, reinit_after=None)
    u.update(truth + np.array([0.5, 0.0, 0.0]))
    for _ in range(3):
        u.update(truth + 0.05 * rng.standard_normal(3))
        assert u.last_status is TrackStatus.REJECTED_OUTLIER
    # a lone outlier between good readings is rejected and does not restart the track
    w = ObstacleTracker(0.02, 0.05, accel_std=0.5, gate_prob=0.999)
    for i in range(12):
        y = truth + (np.array([0.5, 0.0, 0.0]) if i in (4, 8) else 0.05 * rng.standard_normal(3))
        w.update(y)
        assert w.last_status is not TrackStatus.REINITIALISED
    with pytest.raises(ParameterError, match="reinit_after must be an integer >= 1 or None"):
        ObstacleTracker(0.02, 0.05, reinit_after=0)


def test_predict_is_update_none() -> None:
    a, b = _twin_trackers()
    np.testing.assert_array_equal(a.predict().cov, b.update(None).cov)
    assert a.last_status is TrackStatus.PREDICTED


def test_gate_rejects_ten_sigma_outlier() -> None:
    a, b = _twin_trackers(gate_prob=0.9999)
    assert a.gate_threshold == pytest.approx(chi2.ppf(0.9999, 3))
    # Innovation covariance S = H P_prior H^T + R of the next step.
    P = a.belief.cov
    F = np.block([[np.eye(3), 0.05 * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    P_prior = F @ P @ F.T + a.Q
    S = P_prior[:3, :3] + a.R
    x_prior = F @ a.belief.mean
    outlier = x_prior[:3] + np.r_[10.0 * np.sqrt(S[0, 0]), 0.0, 0.0]
    ba = a.update(outlier)
    bb = b.update(None)
    assert a.last_status is TrackStatus.REJECTED_OUTLIER
    assert a.last_nis is not None and a.last_nis >= 100.0 * (1 - 1e-9)
    np.testing.assert_allclose(ba.mean, bb.mean, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ba.cov, bb.cov, rtol=1e-14, atol=0)
    # A 1-sigma measurement passes the gate.
    a.update(a.belief.position + np.r_[0.02, 0.0, 0.0])
    assert a.last_status is TrackStatus.UPDATED
    # Without a gate the same outlier is fused and drags the estimate.
    c, _ = _twin_trackers()
    before = c.belief.position[0]
    c.update(outlier)
    assert c.last_status is TrackStatus.UPDATED
    assert c.belief.position[0] - before > 3 * np.sqrt(S[0, 0])
    # gate_prob = 1 is no gate
    assert ObstacleTracker(0.1, 0.01, gate_prob=1.0).gate_threshold == math.inf


def test_nis_of_accepted_update_matches_formula() -> None:
    a, _ = _twin_trackers()
    P = a.belief.cov
    F = np.block([[np.eye(3), 0.05 * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    P_prior = F @ P @ F.T + a.Q
    S = P_prior[:3, :3] + a.R
    y = np.array([0.3, -0.1, 1.05])
    nu = y - (F @ a.belief.mean)[:3]
    a.update(y)
    assert a.last_nis == pytest.approx(float(nu @ np.linalg.solve(S, nu)), rel=1e-9)


# ---------------------------------------------------------------- consistency


def _simulate_nees(
    *,
    n_runs: int,
    n_steps: int,
    dt: float,
    meas_std: float,
    accel_std: float,
    init_vel_std: float,
    filter_meas_std: float | None = None,
    dropout: float = 0.0,
    seed: int,
) -> np.ndarray:
    """NEES (6 dof) per run and step for truth drawn from the filter's own model.

    Truth: x0 velocity ~ N(0, init_vel_std^2 I) (what the first belief assumes), then
    x_{k+1} = F x_k + [a dt^2/2; a dt], a ~ N(0, accel_std^2 I); measurements
    y = position + N(0, meas_std^2 I), each missing with probability ``dropout``.
    """
    rng = np.random.default_rng(seed)
    nees = np.empty((n_runs, n_steps))
    for run in range(n_runs):
        t = ObstacleTracker(
            dt,
            filter_meas_std or meas_std,
            accel_std=accel_std,
            init_vel_std=init_vel_std,
        )
        pos = rng.uniform(-1, 1, 3)
        vel = rng.normal(0, init_vel_std, 3)
        for k in range(n_steps):
            if k > 0:
                acc = rng.normal(0, accel_std, 3)
                pos = pos + vel * dt + 0.5 * acc * dt**2
                vel = vel + acc * dt
            y = pos + rng.normal(0, meas_std, 3)
            missing = k > 0 and rng.uniform() < dropout
            b = t.update(None if missing else y)
            e = np.r_[pos, vel] - b.mean
            nees[run, k] = e @ np.linalg.solve(b.cov, e)
    return nees


def _fraction_in_band(nees: np.ndarray, burn_in: int) -> tuple[float, tuple[float, float]]:
    n_runs = nees.shape[0]
    lo, hi = chi2.ppf([0.025, 0.975], 6 * n_runs) / n_runs  # band of the run-average
    avg = nees[:, burn_in:].mean(axis=0)
    return float(np.mean((avg >= lo) & (avg <= hi))), (lo, hi)


def test_nees_random_acceleration_with_dropouts_is_consistent() -> None:
    """Average NEES over 40 runs stays in the 95 % chi-square band at >= 90 % of steps.

    Band for the average of N = 40 independent chi2_6 values:
    chi2.ppf([0.025, 0.975], 6 N) / N = [4.97, 7.12]; expected fraction 0.95.
    """
    nees = _simulate_nees(
        n_runs=40,
        n_steps=150,
        dt=0.05,
        meas_std=0.02,
        accel_std=0.8,
        init_vel_std=0.5,
        dropout=0.2,
        seed=1234,
    )
    frac, (lo, hi) = _fraction_in_band(nees, burn_in=1)
    assert (lo, hi) == pytest.approx((4.97, 7.12), abs=0.01)
    assert frac >= 0.9
    assert np.mean(nees[:, 1:]) == pytest.approx(6.0, abs=0.4)


def test_nees_constant_velocity_is_consistent() -> None:
    """Truth at constant velocity, filter with accel_std = 0: the model is exact."""
    nees = _simulate_nees(
        n_runs=40,
        n_steps=150,
        dt=1 / 30,
        meas_std=0.01,
        accel_std=0.0,
        init_vel_std=0.3,
        seed=99,
    )
    frac, _ = _fraction_in_band(nees, burn_in=1)
    assert frac >= 0.9


def test_nees_detects_an_overconfident_filter() -> None:
    """The same check fails when the filter believes R is 9 times smaller (teeth)."""
    nees = _simulate_nees(
        n_runs=40,
        n_steps=60,
        dt=0.05,
        meas_std=0.02,
        filter_meas_std=0.02 / 3,
        accel_std=0.8,
        init_vel_std=0.5,
        seed=1234,
    )
    frac, _ = _fraction_in_band(nees, burn_in=1)
    assert frac < 0.2


def test_velocity_converges_on_constant_velocity() -> None:
    rng = np.random.default_rng(8)
    v_true = np.array([0.3, -0.2, 0.1])
    dt = 1 / 30
    for accel_std, tol in ((0.0, 0.01), (1.0, 0.15)):
        t = ObstacleTracker(dt, 0.01, accel_std=accel_std)
        pos = np.array([0.5, 0.0, 1.0])
        for _ in range(300):
            t.update(pos + rng.normal(0, 0.01, 3))
            pos = pos + v_true * dt
        err = np.linalg.norm(t.belief.velocity - v_true)
        assert err < tol
        # The reported uncertainty covers the error (4 sigma of the worst axis).
        assert err < 4 * np.sqrt(np.max(np.linalg.eigvalsh(t.belief.cov_vel))) + 1e-12


def test_covariance_stays_symmetric_over_many_steps() -> None:
    t = ObstacleTracker(1 / 240, 0.05, accel_std=2.0)
    rng = np.random.default_rng(0)
    for k in range(3000):
        t.update(rng.normal(0, 0.05, 3) if k % 8 == 0 else None)
    P = t.belief.cov
    np.testing.assert_array_equal(P, P.T)
    assert np.linalg.eigvalsh(P)[0] > 0


# ---------------------------------------------------------------- bank


def test_bank_matches_individual_trackers() -> None:
    rng = np.random.default_rng(2)
    bank = ObstacleTrackerBank(3, 0.05, 0.02, accel_std=0.5)
    solo = [ObstacleTracker(0.05, 0.02, accel_std=0.5) for _ in range(3)]
    assert len(bank) == 3
    for k in range(30):
        Y = rng.normal(size=(3, 3))
        if k > 0:
            Y[1] = np.nan  # obstacle 1 unseen on every step after the first
        if k == 7:
            Y[2, 0] = np.inf
        beliefs = bank.update(Y)
        for j in range(3):
            row = None if (k > 0 and j == 1) else Y[j]
            expect = solo[j].update(row)
            np.testing.assert_array_equal(beliefs[j].mean, expect.mean)
            np.testing.assert_array_equal(beliefs[j].cov, expect.cov)
            assert bank[j].last_status is solo[j].last_status
    assert bank.statuses[1] is TrackStatus.PREDICTED
    assert [b.mean[0] for b in bank.beliefs] == [b.mean[0] for b in beliefs]


def test_bank_status_of_all_nan_and_partial_nan_rows() -> None:
    bank = ObstacleTrackerBank(2, 0.05, 0.02)
    bank.update(np.zeros((2, 3)))
    bank.update(np.array([[np.nan, np.nan, np.nan], [np.nan, 0.0, 0.0]]))
    assert bank.statuses == [TrackStatus.PREDICTED, TrackStatus.REJECTED_NONFINITE]


def test_bank_errors() -> None:
    with pytest.raises(ParameterError, match=r"n \(number of obstacles\) must be an integer >= 1; got 0"):
        ObstacleTrackerBank(0, 0.05, 0.02)
    with pytest.raises(ParameterError, match="dt must be"):
        ObstacleTrackerBank(2, -0.05, 0.02)
    bank = ObstacleTrackerBank(2, 0.05, 0.02)
    with pytest.raises(ShapeError, match=r"Y must have shape \(2, 3\); got \(3, 2\)"):
        bank.update(np.zeros((3, 2)))
    Y = np.zeros((2, 3))
    Y[1] = np.nan
    with pytest.raises(NotInitialisedError, match=r"obstacles \[1\] have no belief yet"):
        bank.update(Y)
    assert not bank[0].initialised  # the failed call changed nothing
