"""The compiled Goldfarb–Idnani QP solver: KKT conditions, agreement with DAQP, failures."""

from __future__ import annotations

import numpy as np
import pytest

from wbsafe.solvers.daqp_ import solve_qp_daqp
from wbsafe.solvers.dual_qp import INFEASIBLE, NOT_POSITIVE_DEFINITE, SOLVED, solve_qp_dual


def _random_qp(rng: np.random.Generator, n: int, m: int, spread: float):
    M = rng.standard_normal((n, n))
    H = M @ M.T + 0.1 * np.eye(n)
    f = 3.0 * rng.standard_normal(n)
    lb = -rng.uniform(0.1, 2.0, n)
    ub = rng.uniform(0.1, 2.0, n)
    G = rng.standard_normal((m, n))
    h = spread * rng.standard_normal(m)
    return H, f, lb, ub, G, h


def _kkt_residuals(H, f, lb, ub, G, h, x, lam):
    """Stationarity, primal feasibility and complementarity, from the data alone."""
    n = len(f)
    lo, up, rows = lam[:n], lam[n : 2 * n], lam[2 * n :]
    grad = H @ x + f - lo + up + G.T @ rows
    slack_lo, slack_up, slack_rows = x - lb, ub - x, h - G @ x
    feas = min(slack_lo.min(), slack_up.min(), slack_rows.min() if len(h) else np.inf)
    comp = max(
        np.max(np.abs(lo * slack_lo)),
        np.max(np.abs(up * slack_up)),
        np.max(np.abs(rows * slack_rows)) if len(h) else 0.0,
    )
    return np.max(np.abs(grad)), feas, comp


def test_kkt_conditions_hold_and_agree_with_daqp() -> None:
    rng = np.random.default_rng(7)
    solved = infeasible = 0
    for trial in range(1500):
        n = int(rng.integers(1, 9))
        m = int(rng.integers(0, 30))
        H, f, lb, ub, G, h = _random_qp(rng, n, m, 2.0 if trial % 2 else 0.7)
        x, lam, status, _ = solve_qp_dual(H, f, lb, ub, G, h, 0)
        found, x_ref, _, _ = solve_qp_daqp(H, f, lb, ub, G, h)
        assert (status == SOLVED) == found, trial
        if not found:
            assert status == INFEASIBLE
            infeasible += 1
            continue
        solved += 1
        stat, feas, comp = _kkt_residuals(H, f, lb, ub, G, h, x, lam)
        assert stat < 1e-8 and feas > -1e-9 and comp < 1e-8, (trial, stat, feas, comp)
        assert np.all(lam >= 0.0)
        np.testing.assert_allclose(x, x_ref, atol=1e-7)
    assert solved > 300 and infeasible > 100  # both branches are exercised


def test_unconstrained_minimum_and_absent_bounds() -> None:
    H = np.diag([2.0, 4.0])
    f = np.array([-2.0, 4.0])
    lb = np.array([-1e30, -1e30])
    ub = np.array([1e30, 1e30])
    x, lam, status, it = solve_qp_dual(H, f, lb, ub, np.zeros((0, 2)), np.zeros(0), 0)
    assert status == SOLVED and it == 0
    np.testing.assert_allclose(x, [1.0, -1.0], atol=1e-15)
    assert not lam.any()


def test_active_bound_and_row_multipliers() -> None:
    # min (x0 - 2)^2 + (x1 - 2)^2  s.t.  x0 <= 1,  x0 + x1 <= 2  ->  x = (1, 1)
    H = 2.0 * np.eye(2)
    f = np.array([-4.0, -4.0])
    lb = np.array([-5.0, -5.0])
    ub = np.array([1.0, 5.0])
    G = np.array([[1.0, 1.0]])
    h = np.array([2.0])
    x, lam, status, _ = solve_qp_dual(H, f, lb, ub, G, h, 0)
    assert status == SOLVED
    np.testing.assert_allclose(x, [1.0, 1.0], atol=1e-12)
    # stationarity: 2(x - 2) + lam_ub0 e0 + lam_row (1, 1) = 0 -> lam_row = 2, lam_ub0 = 0
    np.testing.assert_allclose(lam, [0.0, 0.0, 0.0, 0.0, 2.0], atol=1e-12)


def test_contradictory_rows_are_infeasible() -> None:
    H = np.eye(3)
    f = np.zeros(3)
    lb, ub = -np.ones(3), np.ones(3)
    G = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    h = np.array([-0.5, -0.5])  # x0 <= -0.5 and x0 >= 0.5
    assert solve_qp_dual(H, f, lb, ub, G, h, 0)[2] == INFEASIBLE
    # a row outside the box
    assert solve_qp_dual(H, f, lb, ub, np.array([[1.0, 1.0, 1.0]]), np.array([-4.0]), 0)[2] == INFEASIBLE


@pytest.mark.parametrize("H", [np.diag([1.0, -1.0]), np.zeros((2, 2)), np.array([[1.0, 2.0], [2.0, 1.0]])])
def test_indefinite_hessian_is_reported(H: np.ndarray) -> None:
    x, _, status, _ = solve_qp_dual(H, np.ones(2), -np.ones(2), np.ones(2), np.zeros((0, 2)), np.zeros(0), 0)
    assert status == NOT_POSITIVE_DEFINITE and not x.any()


def test_duplicate_and_parallel_rows() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        H, f, lb, ub, G, h = _random_qp(rng, 5, 6, 1.0)
        G[1], h[1] = 2.0 * G[0], 2.0 * h[0]  # the same half-space twice
        G[2], h[2] = G[3], h[3] + 1e-3  # a parallel, looser row
        x, lam, status, _ = solve_qp_dual(H, f, lb, ub, G, h, 0)
        found, x_ref, _, _ = solve_qp_daqp(H, f, lb, ub, G, h)
        assert (status == SOLVED) == found
        if found:
            np.testing.assert_allclose(x, x_ref, atol=1e-7)
            stat, feas, comp = _kkt_residuals(H, f, lb, ub, G, h, x, lam)
            assert stat < 1e-8 and feas > -1e-9 and comp < 1e-8
