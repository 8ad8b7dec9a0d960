"""SOCP by sequential quadratic programming on tangent cuts: the filter's fast path.

Each cone ``f_i(x) = ||A_i x + b_i|| - c_i^T x - d_i <= 0`` is convex, so its tangent
plane at any point ``x_k``,

    f_i(x_k) + grad f_i(x_k)^T (x - x_k) <= 0,    grad f_i = A_i^T w_i - c_i,  w_i = y_i/||y_i||,

holds for every feasible ``x`` (a cut, an outer approximation). Each round solves one
small QP (DAQP, ~10 µs) over the box, the linear rows and the cones' cuts at ``x_k``,
with the cost's Hessian augmented by the cones' curvature
``lambda_i A_i^T (I - w_i w_i^T) A_i / ||y_i||`` (``lambda_i`` the QP multiplier of cut i):
Newton's method on the KKT conditions, so it converges in a few rounds where plain
cutting planes (Kelley's method) crawl. A backtracking line search on the exact penalty
``cost + mu sum_i max(0, f_i)`` makes it converge from any start. The loop stops when no
cone is violated by more than ``tol`` and the step is below ``step_tol`` (relative).

Safe by construction: the cones are tightened by ``tol`` (``d_i - tol``) while iterating,
so at exit every original cone holds exactly. Every cut is implied by its cone, so an
infeasible QP proves the SOCP infeasible. When the round limit is reached the solve
reports failure and the filter solves its relaxed problem with Clarabel.

The dense algebra of a round runs in compiled loops: numpy calls cost a few µs each here.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from wbsafe.solvers.base import ConicProblem, FloatArray, Solution, SolverBackend, cone_values
from wbsafe.solvers.daqp_ import solve_qp_daqp


@njit(cache=True)
def _linearise(
    A: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, x: FloatArray, lam: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """At ``x``: cone values f (k,), cut rows ``g x <= h`` (k, n), (k,), and the curvature
    ``sum_i lam_i A_i^T (I - w_i w_i^T) A_i / ||y_i||`` (n, n)."""
    k, m, n = A.shape
    f = np.empty(k)
    g = np.empty((k, n))
    h = np.empty(k)
    H = np.zeros((n, n))
    y = np.empty(m)
    w = np.empty(m)
    Aw = np.empty(n)
    for i in range(k):
        s = 0.0
        for r in range(m):
            v = b[i, r]
            for j in range(n):
                v += A[i, r, j] * x[j]
            y[r] = v
            s += v * v
        norm = np.sqrt(s)
        if norm > 1e-12:
            for r in range(m):
                w[r] = y[r] / norm
        else:  # at the apex any unit vector gives a valid cut
            w[:] = 0.0
            w[0] = 1.0
        lin = d[i]
        gx = 0.0
        for j in range(n):
            lin += c[i, j] * x[j]
            acc = 0.0
            for r in range(m):
                acc += w[r] * A[i, r, j]
            Aw[j] = acc
            g[i, j] = acc - c[i, j]
            gx += g[i, j] * x[j]
        f[i] = norm - lin
        h[i] = gx - f[i]
        if lam[i] > 0.0 and norm > 1e-9:
            s_ = lam[i] / norm
            for p in range(n):
                for q in range(p, n):
                    acc = 0.0
                    for r in range(m):
                        acc += A[i, r, p] * A[i, r, q]
                    val = s_ * (acc - Aw[p] * Aw[q])
                    H[p, q] += val
                    if q != p:
                        H[q, p] += val
    return f, g, h, H


@njit(cache=True)
def _merit(P: FloatArray, q: FloatArray, A: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray,
           x: FloatArray, mu: float) -> float:
    f = cone_values(A, b, c, d, x)
    val = 0.5 * (x @ (P @ x)) + q @ x
    for i in range(f.shape[0]):
        if f[i] > 0.0:
            val += mu * f[i]
    return val


@njit(cache=True)
def _line_search(P: FloatArray, q: FloatArray, A: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray,
                 x: FloatArray, step: FloatArray, lam: FloatArray) -> float:
    """Backtracking on the exact penalty ``cost + mu sum max(0, f_i)``, ``mu > max lambda``."""
    mu = 2.0 * np.max(lam) + 1.0
    m0 = _merit(P, q, A, b, c, d, x, mu)
    t = 1.0
    for _ in range(8):
        if _merit(P, q, A, b, c, d, x + t * step, mu) <= m0 - 1e-12:
            return t
        t *= 0.5
    return 1.0  # no decrease found (at the optimum to round-off): take the full step


class CuttingPlaneBackend(SolverBackend):
    """SOCPs by SQP on tangent cuts over DAQP QPs (exact, tightened by ``tol``)."""

    name = "cuts"
    supports_cones = True

    def __init__(self, tol: float = 1e-9, step_tol: float = 1e-8, max_iter: int = 30) -> None:
        self.tol = tol
        self.step_tol = step_tol
        self.max_iter = max_iter

    def solve(self, problem: ConicProblem) -> Solution:
        t0 = time.perf_counter()
        P, q, lb, ub = problem.P, problem.q, problem.lb, problem.ub
        A, b, c = problem.A, problem.b, problem.c
        k, m = A.shape[0], A.shape[1]
        G, h = problem.G, problem.h
        if k and m == 0:
            G, h = np.vstack([G, -c]), np.concatenate([h, problem.d])
            k = 0
        if not k:
            found, x, status, it = solve_qp_daqp(P, q, lb, ub, G, h)
            return Solution(found, x, status, self.name, it, time.perf_counter() - t0)
        A = np.ascontiguousarray(A)
        b = np.ascontiguousarray(b)
        c = np.ascontiguousarray(c)
        d = problem.d - self.tol
        n, r0 = problem.n, G.shape[0]
        x = np.clip(np.linalg.solve(P, -q), lb, ub)
        lam = np.zeros(k)
        step_norm = np.inf
        for it in range(1, self.max_iter + 1):
            f, g_cut, h_cut, curv = _linearise(A, b, c, d, x, lam)
            if f.max() <= self.tol and step_norm <= self.step_tol * (1.0 + np.linalg.norm(x)):
                return Solution(True, x, "solved", self.name, it - 1, time.perf_counter() - t0)
            H = P + curv
            # Newton model of the Lagrangian in x: 1/2 x'Hx + (q - curv x_k)'x
            found, x_new, status, _, duals = solve_qp_daqp(
                H, q - curv @ x, lb, ub, np.vstack((G, g_cut)), np.concatenate((h, h_cut)), with_duals=True
            )
            if not found:
                return Solution(False, np.zeros(n), status, self.name, it, time.perf_counter() - t0)
            lam = np.maximum(duals[n + r0 :], 0.0)
            step = x_new - x
            t = _line_search(P, q, A, b, c, d, x, step, lam)
            x = x + t * step
            step_norm = t * float(np.linalg.norm(step))
        if np.max(cone_values(A, b, c, d, x)) <= self.tol:
            return Solution(True, x, "solved (round limit)", self.name, self.max_iter, time.perf_counter() - t0)
        return Solution(False, np.zeros(n), "round limit", self.name, self.max_iter, time.perf_counter() - t0)
