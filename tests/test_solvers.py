"""Solver backends agree with each other on random QPs and SOCPs."""

from __future__ import annotations

import numpy as np
import pytest

from wbsafe.exceptions import ParameterError
from wbsafe.solvers import ConicProblem, available_solvers, make_solver


def random_problem(rng: np.random.Generator, n: int = 6, r: int = 8, k: int = 6, m: int = 3) -> ConicProblem:
    L = rng.normal(size=(n, n))
    P = L @ L.T + n * np.eye(n)
    x_nom = rng.normal(scale=2.0, size=n)
    G = rng.normal(size=(r, n))
    h = rng.uniform(0.1, 1.0, size=r)  # x = 0 is strictly feasible for the rows
    A = rng.normal(scale=0.5, size=(k, m, n))
    b = rng.normal(scale=0.1, size=(k, m))
    c = rng.normal(size=(k, n))
    d = np.linalg.norm(b, axis=1) + rng.uniform(0.1, 1.0, size=k)  # and for the cones
    return ConicProblem(P, -P @ x_nom, -np.ones(n), np.ones(n), G, h, A, b, c, d)


def linear_only(p: ConicProblem) -> ConicProblem:
    n = p.n
    return ConicProblem(p.P, p.q, p.lb, p.ub, p.G, p.h, np.zeros((0, 0, n)), np.zeros((0, 0)), np.zeros((0, n)),
                        np.zeros(0))


def test_registry():
    assert set(available_solvers()) == {"cuts", "clarabel", "dual", "daqp", "proxqp"}
    with pytest.raises(ParameterError, match=r"unknown solver 'gurobi'; expected one of \['cuts'"):
        make_solver("gurobi")


def test_qp_backends_agree():
    rng = np.random.default_rng(0)
    for _ in range(30):
        prob = linear_only(random_problem(rng))
        sols = {name: make_solver(name).solve(prob) for name in ("dual", "daqp", "proxqp", "clarabel", "cuts")}
        assert all(s.found for s in sols.values()), {k: s.status for k, s in sols.items()}
        ref = sols["clarabel"].x
        for name, s in sols.items():
            np.testing.assert_allclose(s.x, ref, atol=1e-6, err_msg=name)
            assert prob.max_violation(s.x) <= 1e-7


def test_cutting_planes_match_clarabel_on_socps_and_are_feasible():
    rng = np.random.default_rng(1)
    iters = []
    for _ in range(50):
        prob = random_problem(rng)
        ref = make_solver("clarabel").solve(prob)
        cut = make_solver("cuts").solve(prob)
        assert ref.found and cut.found, (ref.status, cut.status)
        np.testing.assert_allclose(cut.x, ref.x, atol=1e-5)
        # tightened by tol while iterating: every cone holds exactly at the answer
        assert np.max(prob.cone_residual(cut.x)) <= 1e-12
        assert abs(prob.objective(cut.x) - prob.objective(ref.x)) <= 1e-5 * max(1.0, abs(prob.objective(ref.x)))
        iters.append(cut.iterations)
    assert np.median(iters) <= 10


def test_infeasible_problems_are_reported_not_raised():
    rng = np.random.default_rng(2)
    prob = random_problem(rng)
    # contradictory rows: x_0 <= -2 with x_0 >= -1 from the box
    G = np.vstack([prob.G, np.eye(prob.n)[:1]])
    h = np.concatenate([prob.h, [-2.0]])
    bad = ConicProblem(prob.P, prob.q, prob.lb, prob.ub, G, h, prob.A, prob.b, prob.c, prob.d)
    for name in available_solvers():
        s = make_solver(name).solve(bad if name in ("cuts", "clarabel") else linear_only(bad))
        assert not s.found, name
        assert np.all(np.isfinite(s.x))


def test_cone_problem_whose_cones_all_hold_over_the_box_is_solved():
    """Every cone is pruned (it holds over the whole box) and a linear row binds: the SQP
    then has no cone left; it must still solve the QP (it crashed on an empty multiplier
    vector before)."""
    n = 2
    prob = ConicProblem(P=2.0 * np.eye(n), q=-2.0 * np.ones(n), lb=-np.ones(n), ub=np.ones(n),
                        G=np.array([[1.0, 1.0]]), h=np.array([0.5]), A=np.zeros((1, 1, n)),
                        b=np.array([[0.1]]), c=np.zeros((1, n)), d=np.array([10.0]))
    sol = make_solver("cuts").solve(prob)
    assert sol.found
    np.testing.assert_allclose(sol.x, [0.25, 0.25], atol=1e-9)
