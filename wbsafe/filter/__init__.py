"""The whole-body safety filter: :class:`SafetyFilter` and what it takes and returns.

Modules, one concept each: :mod:`~wbsafe.filter.safety_filter` (the filter and its step,
readable top to bottom), :mod:`~wbsafe.filter.obstacle` (an uncertain obstacle),
:mod:`~wbsafe.filter.constraints` (what it composes beside its obstacle pairs),
:mod:`~wbsafe.filter.policy` (what it does when a step is infeasible),
:mod:`~wbsafe.filter.results` (status, assembled problem, result) and the private compiled
kernels of the step.
"""

from wbsafe.filter.constraints import Constraint, EnvironmentConstraint
from wbsafe.filter.obstacle import Obstacle
from wbsafe.filter.policy import CHAIN, InfeasibilityPolicy
from wbsafe.filter.results import FilterProblem, FilterResult, FilterStatus
from wbsafe.filter.safety_filter import (
    AUTO_KAPPA,
    AUTO_KAPPA_METHODS,
    BLEND_STEPS,
    DEFAULTS,
    GEOMETRIES,
    RELAX_MARGIN,
    SafetyFilter,
)

__all__ = [
    "AUTO_KAPPA",
    "AUTO_KAPPA_METHODS",
    "BLEND_STEPS",
    "CHAIN",
    "DEFAULTS",
    "GEOMETRIES",
    "RELAX_MARGIN",
    "Constraint",
    "EnvironmentConstraint",
    "FilterProblem",
    "FilterResult",
    "FilterStatus",
    "InfeasibilityPolicy",
    "Obstacle",
    "SafetyFilter",
]
