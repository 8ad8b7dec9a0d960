"""DAQP (dual active-set, dense): the fast QP backend for small problems.

A dual active-set method suits the filter: a handful of variables, a few active rows,
and a solve in about 10 µs (measured here, 6 variables and 20 rows).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from wbsafe.solvers.base import ConicProblem, FloatArray, Solution, SolverBackend

_INF = 1e30


_STATUS = {
    1: "solved",
    2: "solved (soft constraints violated)",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "non-convex",
    -6: "initial set infeasible",
}


def _writable(a: FloatArray) -> FloatArray:
    return a if a.flags.writeable else a.copy()


def solve_qp_daqp(
    P: FloatArray,
    q: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    G: FloatArray,
    h: FloatArray,
    with_duals: bool = False,
) -> Any:
    """``min 1/2 x'Px + q'x  s.t. lb <= x <= ub, G x <= h`` with DAQP.

    Returns ``(found, x, status, iterations)``, and the duals (n + r,) (bounds first)
    when ``with_duals``.
    """
    import daqp

    n = q.shape[0]
    r = G.shape[0]
    bupper = np.concatenate((ub, h))
    blower = np.concatenate((lb, np.full(r, -_INF)))
    sense = np.zeros(n + r, dtype=np.intc)  # DAQP's C int flags (np.intc is ctypes.c_int)
    # DAQP's typed memoryviews need writable buffers (a caller's arrays may be read-only)
    x, _, exitflag, info = daqp.solve(_writable(P), _writable(q), _writable(G), bupper, blower, sense)
    found = exitflag >= 1
    status = _STATUS.get(int(exitflag), f"exitflag {exitflag}")
    if not found:
        x = np.zeros(n)
    if with_duals:
        return found, x, status, info["iterations"], info["lam"]
    return found, x, status, info["iterations"]


class DaqpBackend(SolverBackend):
    """Pure QPs (no cones) with DAQP."""

    name = "daqp"
    supports_cones = False

    def solve(self, problem: ConicProblem) -> Solution:
        t0 = time.perf_counter()
        if problem.has_cones:
            return Solution(False, np.zeros(problem.n), "has cones (QP backend)", self.name, 0, 0.0)
        G, h = problem.as_linear()
        found, x, status, it = solve_qp_daqp(problem.P, problem.q, problem.lb, problem.ub, G, h)
        return Solution(found, x, status, self.name, it, time.perf_counter() - t0)
