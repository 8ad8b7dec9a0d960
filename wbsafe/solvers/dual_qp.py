"""A compiled dual active-set QP solver (Goldfarb–Idnani) for the filter's small QPs.

Problem (``H`` symmetric positive definite, ``n`` small, a few dozen rows)::

    minimise    1/2 x^T H x + f^T x
    subject to  lb <= x <= ub,   G x <= h

Method: the dual method of Goldfarb and Idnani (Math. Programming 27, 1983). It starts at
the unconstrained minimum ``-H^{-1} f`` and adds the most violated constraint at a time,
dropping constraints whose multiplier would turn negative, so every iterate is optimal for
the constraints in its active set and the objective rises monotonically; a constraint that
cannot be satisfied by any step proves the problem infeasible. The factorisation is kept
as ``J = L^{-T} Q`` (``H = L L^T``) and an upper-triangular ``R`` with
``J^T N_active = [R; 0]``, updated by Givens rotations when a constraint enters or leaves.

Why a solver of our own: the filter solves a QP of 6–7 variables several times per
control step. DAQP takes ~10 µs inside its C code, but each call through its Python
wrapper costs several times that here; this kernel runs inside the compiled SQP loop of
:mod:`wbsafe.solvers.cutting_planes` with no Python in between. It is checked against
DAQP, ProxQP and Clarabel in the tests.

Multipliers are returned for every row in the order (lower bounds, upper bounds, rows of
``G``), all ``>= 0``, as for the ``<=`` form above.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from wbsafe.solvers.base import ConicProblem, FloatArray, Solution, SolverBackend

#: status codes of :func:`solve_qp_dual`
SOLVED = 0
INFEASIBLE = 1
ITERATION_LIMIT = 2
NOT_POSITIVE_DEFINITE = 3
STATUS_NAMES = {
    SOLVED: "solved",
    INFEASIBLE: "infeasible",
    ITERATION_LIMIT: "iteration limit",
    NOT_POSITIVE_DEFINITE: "H not positive definite",
}

#: bounds beyond this magnitude are absent
_NO_BOUND = 1e20


@njit(cache=True, inline="always")
def _givens(a: float, b: float) -> tuple[float, float, float]:
    """``(c, s, r)`` with ``[c s; -s c] [a; b] = [r; 0]``, ``r >= 0``."""
    r = np.sqrt(a * a + b * b)
    if r == 0.0:
        return 1.0, 0.0, 0.0
    return a / r, b / r, r


@njit(cache=True, inline="always")
def cholesky_lower(H: FloatArray) -> tuple[FloatArray, bool]:
    """``L`` (n, n) lower triangular with ``H = L L^T``, and whether ``H`` was positive
    definite (loops: LAPACK's call overhead dominates at these sizes)."""
    n = H.shape[0]
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return L, False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return L, True


@njit(cache=True)
def solve_qp_dual(
    H: FloatArray,
    f: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    G: FloatArray,
    h: FloatArray,
    max_iter: int = 0,
) -> tuple[FloatArray, FloatArray, int, int]:
    """Solve the QP of the module docstring.

    Args:
        H: (n, n) symmetric positive definite.
        f: (n,).
        lb, ub: (n,) bounds; entries beyond ``1e20`` in magnitude are absent.
        G: (m, n), h: (m,).
        max_iter: cap on active-set changes (0: ``10 (2n + m) + 20``).

    Returns:
        ``(x, lam, status, iterations)``: ``lam`` (2n + m,) multipliers of (lower bounds,
        upper bounds, rows); ``status`` one of :data:`STATUS_NAMES`; on failure ``x`` is
        the last iterate (not feasible).
    """
    n = f.shape[0]
    m = G.shape[0]
    nc = 2 * n + m
    if max_iter <= 0:
        max_iter = 10 * nc + 20
    lam = np.zeros(nc)
    # every present constraint as a dense row N_j^T x >= b_j (box rows too: the loops stay
    # branch-free and the extra flops are nothing at these sizes); orig[j]: index in lam
    N = np.empty((nc, n))
    bvec = np.empty(nc)
    scale = np.empty(nc)
    orig = np.empty(nc, dtype=np.int64)
    nrow = 0
    for j in range(n):
        if lb[j] > -_NO_BOUND:
            N[nrow, :] = 0.0
            N[nrow, j] = 1.0
            bvec[nrow] = lb[j]
            orig[nrow] = j
            nrow += 1
    for j in range(n):
        if ub[j] < _NO_BOUND:
            N[nrow, :] = 0.0
            N[nrow, j] = -1.0
            bvec[nrow] = -ub[j]
            orig[nrow] = n + j
            nrow += 1
    for j in range(m):
        for i in range(n):
            N[nrow, i] = -G[j, i]
        bvec[nrow] = -h[j]
        orig[nrow] = 2 * n + j
        nrow += 1
    for j in range(nrow):
        scale[j] = 1e-12 * (1.0 + abs(bvec[j]))
    # Cholesky H = L L^T, then J = L^{-T} (upper triangular)
    L, positive_definite = cholesky_lower(H)
    if not positive_definite:
        return np.zeros(n), lam, NOT_POSITIVE_DEFINITE, 0
    Linv = np.zeros((n, n))
    for i in range(n):
        Linv[i, i] = 1.0 / L[i, i]
        for j in range(i):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Linv[k, j]
            Linv[i, j] = s / L[i, i]
    J = Linv.T.copy()
    # unconstrained minimum x = -J J^T f
    tmp = np.empty(n)
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += J[k, i] * f[k]
        tmp[i] = acc
    x = np.empty(n)
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += J[i, k] * tmp[k]
        x[i] = -acc
    R = np.zeros((n, n))
    act = np.zeros(n, dtype=np.int64)
    u = np.zeros(n + 1)
    q = 0
    npv = np.empty(n)
    d = np.empty(n)
    z = np.empty(n)
    r = np.empty(n)
    it = 0
    while True:
        # step 1: the most violated constraint (scaled by its bound's magnitude)
        p = -1
        worst = 0.0
        for j in range(nrow):
            sj = -bvec[j]
            for i in range(n):
                sj += N[j, i] * x[i]
            if sj < -scale[j] and (p < 0 or sj < worst):
                worst = sj
                p = j
        if p < 0:
            for i in range(q):
                lam[orig[act[i]]] = u[i]
            return x, lam, SOLVED, it
        for i in range(n):
            npv[i] = N[p, i]
        u_new = 0.0
        # step 2: move until p is satisfied, dropping blocking constraints on the way
        while True:
            it += 1
            if it > max_iter:
                return x, lam, ITERATION_LIMIT, it
            for i in range(n):
                acc = 0.0
                for k in range(n):
                    acc += J[k, i] * npv[k]
                d[i] = acc
            zn = 0.0
            dn = 0.0
            for i in range(n):
                acc = 0.0
                for k in range(q, n):
                    acc += J[i, k] * d[k]
                z[i] = acc
                dn += d[i] * d[i]
            for k in range(q, n):
                zn += d[k] * d[k]
            # r = R^{-1} d[:q]
            for i in range(q - 1, -1, -1):
                acc = d[i]
                for k in range(i + 1, q):
                    acc -= R[i, k] * r[k]
                r[i] = acc / R[i, i]
            t1 = np.inf
            kdrop = -1
            for i in range(q):
                if r[i] > 1e-14:
                    ratio = u[i] / r[i]
                    if ratio < t1:
                        t1 = ratio
                        kdrop = i
            s_p = -bvec[p]
            for i in range(n):
                s_p += N[p, i] * x[i]
            t2 = np.inf
            if zn > 1e-24 * (1.0 + dn):
                t2 = -s_p / zn
            t = min(t1, t2)
            if t1 == np.inf and t2 == np.inf:
                return x, lam, INFEASIBLE, it
            if t2 < np.inf:
                for i in range(n):
                    x[i] += t * z[i]
            for i in range(q):
                u[i] -= t * r[i]
            u_new += t
            if t2 <= t1:
                # full step: p joins the active set; rotate d[q:] onto d[q]
                for k in range(n - 1, q, -1):
                    c, s, rr = _givens(d[k - 1], d[k])
                    d[k - 1] = rr
                    d[k] = 0.0
                    for i in range(n):
                        a = J[i, k - 1]
                        b = J[i, k]
                        J[i, k - 1] = c * a + s * b
                        J[i, k] = -s * a + c * b
                if d[q] < 0.0:
                    d[q] = -d[q]
                    for i in range(n):
                        J[i, q] = -J[i, q]
                for i in range(n):
                    R[i, q] = d[i] if i <= q else 0.0
                act[q] = p
                u[q] = u_new
                q += 1
                break
            # partial step: drop constraint kdrop and restore R to triangular form
            u[kdrop] = 0.0
            for j in range(kdrop, q - 1):
                act[j] = act[j + 1]
                u[j] = u[j + 1]
                for i in range(n):
                    R[i, j] = R[i, j + 1]
            for i in range(n):
                R[i, q - 1] = 0.0
            q -= 1
            for j in range(kdrop, q):
                c, s, rr = _givens(R[j, j], R[j + 1, j])
                R[j, j] = rr
                R[j + 1, j] = 0.0
                for k in range(j + 1, q):
                    a = R[j, k]
                    b = R[j + 1, k]
                    R[j, k] = c * a + s * b
                    R[j + 1, k] = -s * a + c * b
                for i in range(n):
                    a = J[i, j]
                    b = J[i, j + 1]
                    J[i, j] = c * a + s * b
                    J[i, j + 1] = -s * a + c * b


class DualQpBackend(SolverBackend):
    """Pure QPs (no cones) with :func:`solve_qp_dual`; DAQP when it fails numerically."""

    name = "dual"
    supports_cones = False

    def solve(self, problem: ConicProblem) -> Solution:
        t0 = time.perf_counter()
        if problem.has_cones:
            return Solution(False, np.zeros(problem.n), "has cones (QP backend)", self.name, 0, 0.0)
        G, h = problem.as_linear()
        x, _, status, it = solve_qp_dual(
            problem.P, problem.q, problem.lb, problem.ub, np.ascontiguousarray(G), np.ascontiguousarray(h), 0
        )
        if status in (SOLVED, INFEASIBLE):
            found = status == SOLVED
            return Solution(
                found,
                x if found else np.zeros(problem.n),
                STATUS_NAMES[status],
                self.name,
                it,
                time.perf_counter() - t0,
            )
        from wbsafe.solvers.daqp_ import solve_qp_daqp

        found, x, st, it = solve_qp_daqp(problem.P, problem.q, problem.lb, problem.ub, G, h)
        return Solution(found, x, f"{st} (DAQP after: {STATUS_NAMES[status]})", self.name, it, time.perf_counter() - t0)
