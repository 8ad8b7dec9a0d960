"""Tests of wbsafe.ambiguity: validation, eq. 10-14, Proposition 1, tau, chi tails, W2."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from dro_sampling import draw_in_ball, psd_sqrt
from scipy import integrate
from scipy.stats import chi, norm

from wbsafe.ambiguity import (
    SurrogateSet,
    chi3_tail_moments,
    gaussian_w2,
    spectral_bounds,
    surrogate_set,
    tau,
    validate_covariance,
    wasserstein_radius,
)
from wbsafe.exceptions import CovarianceError, NonFiniteError, ParameterError, ShapeError

# ---------------------------------------------------------------- helpers (test-local)


def random_belief_cov(rng: np.random.Generator) -> np.ndarray:
    """6x6 covariance like a Kalman filter's: pos std 3-30 mm, vel std 0.03-0.15 m/s."""
    std = np.r_[rng.uniform(0.003, 0.03, 3), rng.uniform(0.03, 0.15, 3)]
    a = rng.normal(size=(6, 6))
    c = a @ a.T + 2.0 * np.eye(6)
    d = 1.0 / np.sqrt(np.diag(c))
    corr = c * d[:, None] * d[None, :]
    return corr * std[:, None] * std[None, :]


def random_wishart_cov(rng: np.random.Generator, n: int = 6) -> np.ndarray:
    """Random SPD matrix with a wide eigenvalue spread (some nearly singular)."""
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    lam = 10.0 ** rng.uniform(-6, 0, n)
    return (q * lam) @ q.T


# ---------------------------------------------------------------- validate_covariance


def test_validate_covariance_accepts_psd_and_returns_float_array() -> None:
    cov = [[2, 1], [1, 2]]
    out = validate_covariance(cov)
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, np.array(cov, dtype=float))
    # Singular PSD is fine; so is a tiny covariance (tolerances are relative).
    validate_covariance(np.zeros((3, 3)))
    validate_covariance(1e-14 * np.array([[1.0, 1.0], [1.0, 1.0]]))


def test_validate_covariance_shape_errors() -> None:
    with pytest.raises(ShapeError, match=r"cov must be a square 2-D array \(n, n\); got shape \(3, 4\)"):
        validate_covariance(np.zeros((3, 4)))
    with pytest.raises(ShapeError, match=r"Q must be a square .* got shape \(6,\)"):
        validate_covariance(np.zeros(6), name="Q")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_validate_covariance_nonfinite(bad: float) -> None:
    cov = np.eye(3)
    cov[1, 1] = bad
    with pytest.raises(NonFiniteError, match="cov must be finite"):
        validate_covariance(cov)


def test_validate_covariance_non_symmetric() -> None:
    cov = np.array([[1.0, 0.5], [0.2, 1.0]])
    with pytest.raises(CovarianceError, match=r"cov must be symmetric; largest .* is 0\.3"):
        validate_covariance(cov)
    # Asymmetry at the rounding level is accepted.
    cov = np.array([[1.0, 0.5], [0.5 + 1e-13, 1.0]])
    validate_covariance(cov)


def test_validate_covariance_not_psd_reports_eigenvalue() -> None:
    cov = np.diag([1.0, -0.3, 2.0])
    with pytest.raises(
        CovarianceError,
        match=r"cov must be symmetric positive semi-definite; smallest eigenvalue is -0\.3",
    ):
        validate_covariance(cov)
    # Relative: a -1e-9 eigenvalue on a matrix of scale 1e-6 is rejected (1e-3 relative).
    with pytest.raises(CovarianceError, match="smallest eigenvalue is -1e-09"):
        validate_covariance(np.diag([1e-6, -1e-9]))


# ---------------------------------------------------------------- eq. 10, 13-14


def test_wasserstein_radius_eq10() -> None:
    cov = np.diag([1.0, 4.0, 4.0])
    assert wasserstein_radius(cov, 0.5) == pytest.approx(0.5 * 3.0, rel=1e-15)
    assert wasserstein_radius(cov, 0.0) == 0.0
    with pytest.raises(ParameterError, match=r"kappa must be a finite number >= 0; got -0\.1"):
        wasserstein_radius(cov, -0.1)
    with pytest.raises(ParameterError, match=r"kappa .* got nan"):
        wasserstein_radius(cov, float("nan"))


def test_spectral_bounds_eq13_14() -> None:
    cov = np.diag([0.04, 0.25, 1.0])  # sqrt eigenvalues 0.2, 0.5, 1.0
    lo, hi = spectral_bounds(cov, 0.1)
    assert lo == pytest.approx(0.1**2, rel=1e-12)
    assert hi == pytest.approx(1.1**2, rel=1e-12)
    lo, hi = spectral_bounds(cov, 0.5)  # sqrt(lam_min) - r < 0 -> clipped to 0
    assert lo == 0.0
    assert hi == pytest.approx(1.5**2, rel=1e-12)
    with pytest.raises(ParameterError, match=r"r must be a finite number >= 0; got -1"):
        spectral_bounds(cov, -1)


# ---------------------------------------------------------------- Proposition 1


def test_proposition_1_random_gaussians_in_w2_ball() -> None:
    """>= 200 beliefs; Gaussians on/inside the W2 ball obey lam_lo I <= S' <= lam_hi I."""
    rng = np.random.default_rng(20240601)
    n_beliefs = 240
    checked = 0
    top_ratio = []
    low_ratio = []
    for i in range(n_beliefs):
        S = random_belief_cov(rng) if i % 2 == 0 else random_wishart_cov(rng)
        mu = rng.normal(size=6)
        kappa = rng.uniform(0.05, 2.0)
        r = wasserstein_radius(S, kappa)
        lam_lo, lam_hi = spectral_bounds(S, r)
        lam = np.linalg.eigvalsh(S)
        # Random Gaussians on spheres inside the ball (frac = 1: on the boundary).
        for frac in (1.0, rng.uniform(0.2, 1.0)):
            mp, Sp = draw_in_ball(rng, mu, S, r, frac)
            w2 = gaussian_w2(mu, S, mp, Sp)
            assert w2 <= r * (1 + 1e-9)
            assert w2 >= frac * r * (1 - 1e-6)  # the root search reached the sphere
            ev = np.linalg.eigvalsh(Sp)
            assert ev[-1] <= lam_hi * (1 + 1e-9)
            assert ev[0] >= lam_lo * (1 - 1e-9) - 1e-15
            assert np.linalg.norm(mp - mu) <= r * (1 + 1e-9)
            checked += 1
        # Extremal members: the bounds are attained, so they cannot be made smaller.
        w, V = np.linalg.eigh(S)
        vmax, vmin = V[:, -1], V[:, 0]
        B = psd_sqrt(S) + r * np.outer(vmax, vmax)
        Sp = B @ B.T
        assert gaussian_w2(mu, S, mu, Sp) == pytest.approx(r, rel=1e-6, abs=1e-12)
        top_ratio.append(np.linalg.eigvalsh(Sp)[-1] / lam_hi)
        shrink = min(r, math.sqrt(max(w[0], 0.0)))
        B = psd_sqrt(S) - shrink * np.outer(vmin, vmin)
        Sp = B @ B.T
        low_ratio.append(np.linalg.eigvalsh(Sp)[0] - lam_lo)
        assert lam_lo <= lam[0] + 1e-15
    assert checked >= 400
    np.testing.assert_allclose(top_ratio, 1.0, rtol=1e-9)
    np.testing.assert_allclose(low_ratio, 0.0, atol=1e-12)


def test_marginal_w2_is_at_most_joint_w2() -> None:
    """Projection is 1-Lipschitz (docs/maths.md, "Belief and ambiguity sets"), so marginals stay in the joint ball."""
    rng = np.random.default_rng(7)
    for _ in range(100):
        S = random_belief_cov(rng)
        mu = rng.normal(size=6)
        r = wasserstein_radius(S, rng.uniform(0.1, 2.0))
        mp, Sp = draw_in_ball(rng, mu, S, r, 1.0)
        joint = gaussian_w2(mu, S, mp, Sp)
        for blk in (slice(0, 3), slice(3, 6)):
            marg = gaussian_w2(mu[blk], S[blk, blk], mp[blk], Sp[blk, blk])
            assert marg <= joint * (1 + 1e-9)


# ---------------------------------------------------------------- surrogate sets


def test_surrogate_set_joint_matches_eq10_14() -> None:
    rng = np.random.default_rng(3)
    S = random_belief_cov(rng)
    s = surrogate_set(S, 1.2, "joint")
    r = 1.2 * math.sqrt(np.trace(S))
    lam = np.linalg.eigvalsh(S)
    assert s.mode == "joint"
    assert s.r_xi == s.r_v == pytest.approx(r, rel=1e-14)
    assert s.lam_xi == s.lam_v == pytest.approx((math.sqrt(lam[-1]) + r) ** 2, rel=1e-12)
    assert s.lam_xi_lo == s.lam_v_lo == pytest.approx(max(0, math.sqrt(lam[0]) - r) ** 2)


def test_surrogate_set_per_block() -> None:
    S = np.zeros((6, 6))
    S[:3, :3] = np.diag([1e-4, 4e-4, 9e-4])
    S[3:, 3:] = np.diag([0.01, 0.01, 0.04])
    S[0, 3] = S[3, 0] = 1e-4  # cross terms do not enter the per-block set
    s = surrogate_set(S, 0.5, "per-block")
    r_xi = 0.5 * math.sqrt(14e-4)
    r_v = 0.5 * math.sqrt(0.06)
    assert s.r_xi == pytest.approx(r_xi, rel=1e-14)
    assert s.r_v == pytest.approx(r_v, rel=1e-14)
    assert s.lam_xi == pytest.approx((0.03 + r_xi) ** 2, rel=1e-12)
    assert s.lam_v == pytest.approx((0.2 + r_v) ** 2, rel=1e-12)
    assert s.lam_xi_lo == pytest.approx(max(0.0, 0.01 - r_xi) ** 2)
    assert s.lam_v_lo == pytest.approx(max(0.0, 0.1 - r_v) ** 2)
    # Per-block radii are smaller than the joint one (docs/maths.md, "Belief and ambiguity sets").
    j = surrogate_set(S, 0.5, "joint")
    assert s.r_xi < j.r_xi and s.lam_xi < j.lam_xi


def test_surrogate_set_contains() -> None:
    S = np.eye(6) * 0.01
    s = surrogate_set(S, 1.0, "joint")  # r = sqrt(0.06)
    shift = np.zeros(6)
    shift[0] = s.r_xi
    assert s.contains(shift, S)
    assert not s.contains(1.01 * shift, S)
    assert s.contains(np.zeros(6), s.lam_xi * np.eye(6))
    assert not s.contains(np.zeros(6), 1.01 * s.lam_xi * np.eye(6))
    pb = surrogate_set(S, 1.0, "per-block")
    shift = np.r_[pb.r_xi, 0, 0, pb.r_v, 0, 0]
    assert pb.contains(shift, S)
    assert not pb.contains(shift * np.r_[1, 1, 1, 1.01, 1, 1], S)
    assert isinstance(pb, SurrogateSet)


def test_surrogate_set_errors() -> None:
    with pytest.raises(ParameterError, match=r"ambiguity mode must be one of 'joint', 'per-block'; got 'both'"):
        surrogate_set(np.eye(6), 1.0, "both")  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match=r"shape \(6, 6\) over \(xi, v\); got \(3, 3\)"):
        surrogate_set(np.eye(3), 1.0)
    with pytest.raises(ParameterError, match="kappa"):
        surrogate_set(np.eye(6), -2.0)


# ---------------------------------------------------------------- tau and chi tails


@pytest.mark.parametrize("eps", [0.01, 0.05, 0.1, 0.3, 0.9])
def test_tau_is_gaussian_cvar(eps: float) -> None:
    q = norm.ppf(1 - eps)
    cvar = integrate.quad(lambda x: x * norm.pdf(x), q, np.inf)[0] / eps
    assert tau(eps) == pytest.approx(cvar, rel=1e-9)


def test_tau_known_value() -> None:
    assert tau(0.05) == pytest.approx(2.062712807, rel=1e-8)


@pytest.mark.parametrize("eps", [0.01, 0.05, 0.2, 0.5])
def test_chi3_tail_moments_by_quadrature(eps: float) -> None:
    c = chi.ppf(1 - eps, 3)
    m1 = integrate.quad(lambda x: x * chi.pdf(x, 3), c, np.inf)[0] / eps
    m2 = integrate.quad(lambda x: x * x * chi.pdf(x, 3), c, np.inf)[0] / eps
    got = chi3_tail_moments(eps)
    assert got[0] == pytest.approx(m1, rel=1e-8)
    assert got[1] == pytest.approx(m2, rel=1e-8)


def test_chi_tail_is_about_six_times_below_markov_at_eps_005() -> None:
    """Note 4b.2: for eps = 0.05, m2 is about 6 times below the Markov factor 3/eps."""
    _, m2 = chi3_tail_moments(0.05)
    assert 5.5 < (3 / 0.05) / m2 < 6.5


@pytest.mark.parametrize("eps", [0.0, 1.0, -0.1, 1.5, float("nan")])
def test_eps_outside_unit_interval(eps: float) -> None:
    with pytest.raises(ParameterError, match=r"eps must be in the open interval \(0, 1\); got"):
        tau(eps)
    with pytest.raises(ParameterError, match=f"got {eps!r}"):
        chi3_tail_moments(eps)


# ---------------------------------------------------------------- gaussian_w2


def test_gaussian_w2_closed_forms() -> None:
    assert gaussian_w2([1.0], [[4.0]], [-2.0], [[1.0]]) == pytest.approx(math.sqrt(9 + 1))
    d1, d2 = np.array([1.0, 4.0, 9.0]), np.array([4.0, 1.0, 0.0])
    expect = math.sqrt(1.0 + np.sum((np.sqrt(d1) - np.sqrt(d2)) ** 2))
    got = gaussian_w2(np.zeros(3), np.diag(d1), np.r_[1.0, 0, 0], np.diag(d2))
    assert got == pytest.approx(expect, rel=1e-12)
    S = random_belief_cov(np.random.default_rng(0))
    # W2^2 is a difference of traces: rounding leaves about 1e-16 tr S, so W2 ~ 1e-8 here.
    assert gaussian_w2(np.ones(6), S, np.ones(6), S) <= math.sqrt(1e-13 * np.trace(S))


def test_gaussian_w2_matches_sqrtm_formula_and_is_a_metric() -> None:
    rng = np.random.default_rng(11)
    for _ in range(30):
        S1, S2, S3 = (random_wishart_cov(rng, 4) for _ in range(3))
        m1, m2, m3 = rng.normal(size=(3, 4))
        # tr (S1^1/2 S2 S1^1/2)^1/2 = tr (S1 S2)^1/2 (same eigenvalues), via scipy's sqrtm.
        ref2 = np.sum((m1 - m2) ** 2) + np.trace(S1 + S2 - 2 * scipy.linalg.sqrtm(S1 @ S2).real)
        w12 = gaussian_w2(m1, S1, m2, S2)
        assert w12 == pytest.approx(math.sqrt(ref2), rel=1e-6)
        assert w12 == pytest.approx(gaussian_w2(m2, S2, m1, S1), rel=1e-9)
        assert w12 <= gaussian_w2(m1, S1, m3, S3) + gaussian_w2(m3, S3, m2, S2) + 1e-12


def test_gaussian_w2_shape_mismatch() -> None:
    with pytest.raises(ShapeError, match=r"mu1, mu2 must have shape \(3,\)"):
        gaussian_w2(np.zeros(2), np.eye(3), np.zeros(3), np.eye(3))
