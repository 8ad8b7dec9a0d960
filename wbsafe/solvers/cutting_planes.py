"""Exact SOCP by cutting planes on a warm QP: the filter's fast path.

Each cone ``||A_i x + b_i|| <= c_i^T x + d_i`` is replaced by tangent planes of its
left side: at a point ``y0 = A_i x0 + b_i``, ``||y|| >= (y0/||y0||)^T y``, so

    (A_i^T y0/||y0|| - c_i)^T x <= d_i - y0^T b_i / ||y0||

holds for every feasible ``x`` (an outer approximation). The QP over the cuts is solved
(DAQP, ~10 µs), cuts are added where the QP's answer violates a cone, and the loop stops
when no cone is violated by more than ``tol``. Because the cut polytope contains the
cone's feasible set, the final QP answer is the SOCP's optimum (Kelley's method).

To make the answer safe by construction and not only to ``tol``, the cones are tightened
by ``tol`` (``d_i - tol``) during the loop: at exit every original cone holds exactly.
A cone that stays violated after ``max_iter`` rounds makes the solve report failure, and
the filter falls back to its relaxed problem (Clarabel).
"""

from __future__ import annotations

import time

import numpy as np

from wbsafe.solvers.base import ConicProblem, FloatArray, Solution, SolverBackend
from wbsafe.solvers.daqp_ import solve_qp_daqp


def _cuts(problem: ConicProblem, x: FloatArray, idx: np.ndarray, d: FloatArray) -> tuple[FloatArray, FloatArray]:
    A, b, c = problem.A[idx], problem.b[idx], problem.c[idx]
    y = np.einsum("kmn,n->km", A, x) + b
    norm = np.linalg.norm(y, axis=1)
    # at y = 0 the cone is not differentiable: any unit vector in the range of A gives a
    # valid cut; the direction of b (or of A's first column) is used
    fallback = np.where(np.linalg.norm(b, axis=1, keepdims=True) > 0, b, A[:, :, 0] + 1e-300)
    y = np.where(norm[:, None] > 1e-12, y, fallback)
    w = y / np.linalg.norm(y, axis=1, keepdims=True)
    g = np.einsum("km,kmn->kn", w, A) - c
    h = d[idx] - np.einsum("km,km->k", w, b)
    return g, h


class CuttingPlaneBackend(SolverBackend):
    """SOCPs by Kelley cutting planes over DAQP QPs (exact at convergence, tightened by ``tol``)."""

    name = "cuts"
    supports_cones = True

    def __init__(self, tol: float = 1e-7, max_iter: int = 30) -> None:
        self.tol = tol
        self.max_iter = max_iter

    def solve(self, problem: ConicProblem) -> Solution:
        t0 = time.perf_counter()
        P, q, lb, ub = problem.P, problem.q, problem.lb, problem.ub
        k, m = problem.A.shape[0], problem.A.shape[1]
        G, h = problem.G, problem.h
        if k and m == 0:
            G, h = np.vstack([G, -problem.c]), np.concatenate([h, problem.d])
            k = 0
        d_tight = problem.d - self.tol
        # the unconstrained answer, clipped to the box, seeds the first cuts
        x0 = np.clip(np.linalg.solve(P, -q), lb, ub)
        Gs, hs = [G], [h]
        if k:
            g0, h0 = _cuts(problem, x0, np.arange(k), d_tight)
            Gs.append(g0)
            hs.append(h0)
        for it in range(1, self.max_iter + 1):
            Gc = np.vstack(Gs)
            hc = np.concatenate(hs)
            found, x, status, _ = solve_qp_daqp(P, q, lb, ub, Gc, hc)
            if not found:
                return Solution(False, np.zeros(problem.n), status, self.name, it, time.perf_counter() - t0)
            if not k:
                return Solution(True, x, "solved", self.name, it, time.perf_counter() - t0)
            y = np.einsum("kmn,n->km", problem.A, x) + problem.b
            viol = np.linalg.norm(y, axis=1) - problem.c @ x - d_tight
            bad = np.nonzero(viol > self.tol)[0]
            if bad.size == 0:
                return Solution(True, x, "solved", self.name, it, time.perf_counter() - t0,
                                {"cuts": float(Gc.shape[0] - G.shape[0])})
            g1, h1 = _cuts(problem, x, bad, d_tight)
            Gs.append(g1)
            hs.append(h1)
        return Solution(False, np.zeros(problem.n), "iteration limit", self.name, self.max_iter,
                        time.perf_counter() - t0)
