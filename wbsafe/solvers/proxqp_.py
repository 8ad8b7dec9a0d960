"""ProxSuite's ProxQP (dense): a QP backend for the purely linear methods."""

from __future__ import annotations

import time

import numpy as np

from wbsafe.solvers.base import ConicProblem, Solution, SolverBackend


class ProxqpBackend(SolverBackend):
    """Pure QPs (no cones) with ProxQP, dense, box constraints handled natively."""

    name = "proxqp"
    supports_cones = False

    def __init__(self, eps_abs: float = 1e-9) -> None:
        self.eps_abs = eps_abs

    def solve(self, problem: ConicProblem) -> Solution:
        import proxsuite

        t0 = time.perf_counter()
        if problem.has_cones:
            return Solution(False, np.zeros(problem.n), "has cones (QP backend)", self.name, 0, 0.0)
        G, h = problem.as_linear()
        n, r = problem.n, G.shape[0]
        qp = proxsuite.proxqp.dense.QP(n, 0, r, True)
        qp.settings.eps_abs = self.eps_abs
        qp.settings.eps_rel = 0.0
        qp.settings.verbose = False
        qp.settings.check_duality_gap = True
        qp.settings.eps_duality_gap_abs = self.eps_abs
        qp.settings.eps_duality_gap_rel = 0.0
        qp.init(problem.P, problem.q, None, None, G if r else None, np.full(r, -1e20) if r else None,
                h if r else None, problem.lb, problem.ub)
        qp.solve()
        status = str(qp.results.info.status).split(".")[-1]
        found = status == "PROXQP_SOLVED"
        x = np.array(qp.results.x, dtype=float) if found else np.zeros(n)
        return Solution(found, x, status, self.name, int(qp.results.info.iter), time.perf_counter() - t0)
