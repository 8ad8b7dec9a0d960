"""Clarabel (interior point, conic): the reference backend for second-order cones.

Clarabel's convention is ``s = b - A x`` in a product of cones. A cone of the filter,
``||A_i x + b_i|| <= c_i^T x + d_i``, becomes ``s = [d_i; b_i] - [-c_i^T; -A_i] x`` in
the second-order cone of dimension ``m + 1``.
"""

from __future__ import annotations

import time

import numpy as np

from wbsafe.solvers.base import ConicProblem, Solution, SolverBackend


class ClarabelBackend(SolverBackend):
    """QPs with second-order cones, solved by Clarabel.

    ``tol`` bounds the duality gap; with a quadratic cost the error in ``x`` grows like
    its square root, so 1e-10 (about 1e-5 in ``u``) is the default.
    """

    name = "clarabel"
    supports_cones = True

    def __init__(self, tol: float = 1e-10, max_iter: int = 200) -> None:
        self.tol = tol
        self.max_iter = max_iter

    def solve(self, problem: ConicProblem) -> Solution:
        import clarabel
        from scipy import sparse  # here, as clarabel: neither is needed until the first solve

        t0 = time.perf_counter()
        n = problem.n
        blocks_A = [np.eye(n), -np.eye(n), problem.G]
        blocks_b = [problem.ub, -problem.lb, problem.h]
        cones: list[object] = [clarabel.NonnegativeConeT(2 * n + problem.G.shape[0])]
        k, m = problem.A.shape[0], problem.A.shape[1]
        if k and m == 0:
            blocks_A.append(-problem.c)
            blocks_b.append(problem.d)
            cones.append(clarabel.NonnegativeConeT(k))
        for i in range(k if m else 0):
            blocks_A.append(np.vstack([-problem.c[i][None], -problem.A[i]]))
            blocks_b.append(np.concatenate([[problem.d[i]], problem.b[i]]))
            cones.append(clarabel.SecondOrderConeT(m + 1))
        A = sparse.csc_matrix(np.vstack(blocks_A))
        b = np.concatenate(blocks_b)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = self.tol
        settings.max_iter = self.max_iter
        P = sparse.csc_matrix(np.triu(problem.P))
        solver = clarabel.DefaultSolver(P, problem.q, A, b, cones, settings)
        sol = solver.solve()
        status = str(sol.status)
        found = status in ("Solved", "AlmostSolved")
        x = np.array(sol.x, dtype=float) if found else np.zeros(n)
        if found and not np.all(np.isfinite(x)):
            found, x, status = False, np.zeros(n), status + " (non-finite x)"
        return Solution(found, x, status, self.name, int(sol.iterations), time.perf_counter() - t0)
