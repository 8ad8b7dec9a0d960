"""Solver backends behind one small interface (:class:`SolverBackend`).

==========  =======  ==============================================================
name        cones    use
==========  =======  ==============================================================
cuts        yes      default for cone methods: SQP on exact tangent cuts, compiled QPs
clarabel    yes      reference interior-point SOCP solver; relaxed problems
dual        no       default for linear methods: compiled Goldfarb–Idnani dual QP
daqp        no       DAQP (dual active set in C); the relaxed problems' QP
proxqp      no       ProxSuite's ProxQP, dense
==========  =======  ==============================================================
"""

from __future__ import annotations

from wbsafe.exceptions import ParameterError
from wbsafe.solvers.base import ConicProblem, Solution, SolverBackend
from wbsafe.solvers.clarabel_ import ClarabelBackend
from wbsafe.solvers.cutting_planes import CuttingPlaneBackend
from wbsafe.solvers.daqp_ import DaqpBackend
from wbsafe.solvers.dual_qp import DualQpBackend
from wbsafe.solvers.proxqp_ import ProxqpBackend

SOLVERS: dict[str, type[SolverBackend]] = {
    "cuts": CuttingPlaneBackend,
    "clarabel": ClarabelBackend,
    "dual": DualQpBackend,
    "daqp": DaqpBackend,
    "proxqp": ProxqpBackend,
}

__all__ = ["SOLVERS", "ConicProblem", "Solution", "SolverBackend", "available_solvers", "make_solver"]


def available_solvers() -> list[str]:
    """Names accepted by :func:`make_solver`."""
    return list(SOLVERS)


def make_solver(name: str) -> SolverBackend:
    """A backend by name; ParameterError lists the valid names for an unknown one."""
    if name not in SOLVERS:
        raise ParameterError(f"unknown solver {name!r}; expected one of {available_solvers()}")
    return SOLVERS[name]()
