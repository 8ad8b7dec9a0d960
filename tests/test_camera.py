"""The camera sensor and what the tracker makes of it: anisotropic, range-dependent noise,
lost readings, per-reading covariances, calibration from the innovations, kappa='auto'."""

from __future__ import annotations

import numpy as np
import pytest

from wbsafe.estimation import ObstacleTracker, TrackStatus
from wbsafe.exceptions import CovarianceError, ParameterError, ShapeError
from wbsafe.filter import AUTO_KAPPA, Obstacle, SafetyFilter
from wbsafe.sim.sensors import CameraSensor

CAM = {"position": [0.0, 0.0, 0.0], "target": [1.0, 0.0, 0.0]}  # looking along +x


def _readings(cam: CameraSensor, X: np.ndarray, n: int, seed: int = 0, capsules=None):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        r = cam.measure(k, X, rng, capsules)
        if r.tick:
            out.append(r)
    return out


def test_noise_is_anisotropic_and_grows_with_range():
    for rng_m in (1.0, 2.0):
        cam = CameraSensor(1, 0.01, 100.0, 0.01, **CAM, depth_ratio=4.0)
        X = np.array([[rng_m, 0.0, 0.0]])
        ys = np.array([r.y[0] for r in _readings(cam, X, 8000)])
        std = ys.std(axis=0)
        # depth (x) std = 4 * 0.01 * range^2, lateral (y, z) = 0.01 * range
        assert std[0] == pytest.approx(0.04 * rng_m**2, rel=0.06)
        assert std[1] == pytest.approx(0.01 * rng_m, rel=0.06) and std[2] == pytest.approx(0.01 * rng_m, rel=0.06)
        r0 = _readings(cam, X, 1)[0]
        R = r0.R[0]
        np.testing.assert_allclose(R, cam.stated_cov(r0.y)[0], rtol=1e-12)  # stated at the measured point
        # ... which is the model at the true point up to the reading's own error
        np.testing.assert_allclose(np.sqrt(np.diag(R)), [0.04 * rng_m**2, 0.01 * rng_m, 0.01 * rng_m], rtol=0.3)
        np.testing.assert_allclose(cam.stated_cov(X)[0], np.diag([(0.04 * rng_m**2) ** 2, (0.01 * rng_m) ** 2,
                                                                 (0.01 * rng_m) ** 2]), rtol=1e-12, atol=1e-15)
        assert np.all(np.abs(ys.mean(axis=0) - X[0]) <= 5 * std / np.sqrt(len(ys)))  # unbiased


def test_readings_are_lost_outside_the_view_and_behind_the_arm():
    cam = CameraSensor(3, 0.01, 100.0, 0.01, **CAM, fov=(60.0, 40.0))
    X = np.array([[1.0, 0.5, 0.0], [1.0, 0.7, 0.0], [-1.0, 0.0, 0.0]])  # 26.6 deg in, 35 deg out, behind
    r = _readings(cam, X, 1)[0]
    assert list(r.out_of_view) == [False, True, True]
    assert np.all(np.isfinite(r.y[0])) and np.all(np.isnan(r.y[1:])) and np.all(np.isnan(r.R[1:]))
    # a capsule across the first line of sight hides it; a thin one beside it does not
    blocking = (np.array([[0.5, 0.25, -0.1]]), np.array([[0.5, 0.25, 0.1]]), np.array([0.02]))
    beside = (np.array([[0.5, 0.40, -0.1]]), np.array([[0.5, 0.40, 0.1]]), np.array([0.02]))
    cam.reset()
    assert _readings(cam, X, 1, capsules=blocking)[0].occluded[0]
    cam.reset()
    assert not _readings(cam, X, 1, capsules=beside)[0].occluded[0]
    off = CameraSensor(3, 0.01, 100.0, 0.01, **CAM, fov=(60.0, 40.0), occlusion=False)
    assert not _readings(off, X, 1, capsules=blocking)[0].occluded[0]


def test_obstacle_scales_and_bursts_are_not_in_the_stated_covariance():
    cam = CameraSensor(2, 0.01, 50.0, 0.01, **CAM, spread=0.5, burst_prob=0.1, burst_duration=0.2,
                       burst_factor=3.0)
    X = np.array([[1.0, 0.1, 0.0], [1.0, -0.1, 0.0]])
    rs = _readings(cam, X, 10000)
    scales = np.array([r.noise_scale for r in rs])
    base = scales.min(axis=0)  # the per-obstacle scale (outside bursts)
    assert base[0] != pytest.approx(base[1])  # drawn per obstacle
    burst = scales > 1.5 * base
    assert 0.15 < burst.mean() < 0.5  # in a burst about p / (p + exit) of the ticks
    assert np.allclose(scales[burst], 3.0 * np.broadcast_to(base, scales.shape)[burst])
    R = np.array([r.R[0] for r in rs])
    stated = np.array([cam.stated_cov(r.y)[0] for r in rs])
    np.testing.assert_allclose(R, stated, rtol=1e-12)  # the range model at the reading, without scale or burst


def test_camera_parameter_errors():
    with pytest.raises(ParameterError, match="target must differ"):
        CameraSensor(1, 0.01, 30.0, 0.01, position=[0, 0, 0], target=[0, 0, 0])
    with pytest.raises(ParameterError, match="fov"):
        CameraSensor(1, 0.01, 30.0, 0.01, **CAM, fov=(200.0, 40.0))
    with pytest.raises(ParameterError, match="burst_prob"):
        CameraSensor(1, 0.01, 30.0, 0.01, **CAM, burst_prob=1.5)


def test_tracker_fuses_a_per_reading_covariance():
    R = np.diag([0.04**2, 0.005**2, 0.005**2])  # depth noise along x
    t = ObstacleTracker(0.02, 0.01, accel_psd=0.1)
    rng = np.random.default_rng(1)
    for _ in range(100):
        b = t.update(np.array([1.0, 0.0, 0.0]) + rng.multivariate_normal(np.zeros(3), R), R)
    sx, sy, sz = np.sqrt(np.diag(b.cov_pos))
    assert sx > 3 * sy and sy == pytest.approx(sz, rel=1e-9)  # the belief keeps the reading's shape
    with pytest.raises(ShapeError, match=r"R must have shape \(3, 3\)"):
        t.update(np.zeros(3), np.eye(2))
    with pytest.raises(CovarianceError, match="positive definite"):
        t.update(np.zeros(3), np.diag([1.0, 1.0, 0.0]))


@pytest.mark.parametrize(("true_factor", "low", "high"), [(1.0, 0.7, 1.8), (4.0, 2.5, 8.0)])
def test_calibration_tracks_an_understated_noise(true_factor: float, low: float, high: float):
    """Readings whose noise variance is ``true_factor`` times the stated R: after 200
    readings the belief's calibration (upper 95 % bound of the innovation scale) is near the
    factor; a well-specified tracker stays near 1."""
    t = ObstacleTracker(0.02, 0.01, accel_psd=0.01)
    rng = np.random.default_rng(2)
    cal = []
    for _ in range(200):
        b = t.update(np.array([0.5, 0.2, 0.3]) + rng.normal(scale=0.01 * np.sqrt(true_factor), size=3))
        cal.append(b.calibration)
    assert low < float(np.median(cal[50:])) < high
    assert ObstacleTracker(0.02, 0.01).update(np.zeros(3)).calibration == 1.0  # no innovation yet


def test_calibration_is_the_window_formula_after_every_update():
    """The tracker keeps its calibration between changes of its NIS window: after every
    reading, gated reading, prediction and restart it equals the formula on the window."""
    from wbsafe.estimation import _CALIBRATION_MIN_SHRINK, _chi2_lower

    def formula(t: ObstacleTracker) -> float:
        w = list(t._nis_window)
        if not w:
            return 1.0
        c = sum(w) / _chi2_lower(3 * len(w))
        return float(min(max(c, 0.25 if len(w) >= _CALIBRATION_MIN_SHRINK else 1.0), 100.0))

    t = ObstacleTracker(0.02, 0.01, accel_psd=0.01, gate_prob=0.99, calibration_window=30)
    rng = np.random.default_rng(5)
    seen, statuses = [], set()
    for i in range(150):
        if i == 90:
            t.reset()  # the window belongs to the sensor: a restart clears it here too
            assert t.update(np.zeros(3)).calibration == 1.0
        y = None if i % 5 == 4 else rng.normal(scale=0.01 * (8.0 if i % 13 == 0 else 1.0), size=3)
        b = t.update(y)
        assert b.calibration == t.calibration == formula(t), i
        seen.append(b.calibration)
        statuses.add(t.last_status)
    assert len(set(seen)) > 40  # it moves with the window
    assert {TrackStatus.UPDATED, TrackStatus.REJECTED_OUTLIER, TrackStatus.PREDICTED} <= statuses


def test_kappa_auto_scales_each_covariance_by_its_calibration(ur3):
    q = ur3.home
    kin = ur3.kinematics(q)
    centre = kin.b[-2] + np.array([0.0, 0.0, 0.2])
    cov = np.diag([1e-4] * 3 + [1e-3] * 3)
    from wbsafe.estimation import Belief

    u_nom = np.zeros(ur3.nv)
    auto = SafetyFilter(ur3, "drcbf-dir", kappa="auto")
    fixed = SafetyFilter(ur3, "drcbf-dir", kappa=AUTO_KAPPA)
    for c in (1.0, 4.0):
        ob = Obstacle.from_belief(Belief(np.r_[centre, 0, 0, -0.3], cov, calibration=c), 0.05)
        scaled = Obstacle.from_belief(Belief(np.r_[centre, 0, 0, -0.3], c * cov), 0.05)
        ra, rf = auto.solve(q, u_nom, [ob]), fixed.solve(q, u_nom, [scaled])
        np.testing.assert_allclose(ra.u, rf.u, atol=1e-10)
    assert auto.params["kappa"] == "auto" and auto.barrier.kappa == AUTO_KAPPA
    rr = SafetyFilter(ur3, "dr-radius", kappa="auto")  # no eps: ignored, like any unused parameter
    assert not rr.kappa_auto and rr.barrier.kappa == 1.2
    with pytest.raises(ParameterError, match="kappa must be a number >= 0 or 'auto'"):
        SafetyFilter(ur3, "drcbf-dir", kappa="big")


def test_gated_readings_count_as_evidence_of_over_confidence():
    """A gate rejects the true readings of an over-confident tracker; their (capped) NIS still
    raises the calibration, so it does not stay near 1 exactly when it should not."""
    t = ObstacleTracker(0.02, 0.01, accel_psd=0.01, gate_prob=0.99, reinit_after=None)
    rng = np.random.default_rng(3)
    for _ in range(100):
        b = t.update(np.array([0.5, 0.2, 0.3]) + rng.normal(scale=0.05, size=3))  # 5x the stated std
    assert b.calibration > 3.0
