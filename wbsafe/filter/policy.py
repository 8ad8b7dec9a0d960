"""What the safety filter does when a step is not solved as posed: an explicit fallback chain.

A step's first try (the passthrough test, then the default backend, one compiled call) ends
as *passed*, *solved*, *infeasible* (proved by an infeasible QP over implied cuts) or
*failed* (numerical trouble, a round limit, or a solver named by the user). Otherwise the
policy walks its chain, in order, until one step answers:

- ``"retry"``: the backend's own solve (only after *failed*): status ``solved``;
- ``"clarabel"``: Clarabel on the problem as posed (only after *failed*): ``solved``;
- ``"blend"``: for a cone method, the largest share ``s`` of its robustness that is
  feasible, each cone blended with its softened row (bisection, ``blend_steps``):
  ``relaxed``, ``FilterResult.blend = s``;
- ``"slack"``: every obstacle row (softened), self-collision and constraint row gets a
  slack with the penalty ``relax_weight``; the box bounds and the static solids' rows stay
  hard (the solids are known exactly: softening them would trade a certain collision for an
  uncertain one); if that is infeasible, the solids' rows are softened too. The compiled
  slack QP, then Clarabel: ``relaxed``;
- ``"brake"``: ``u = clip(0, lb, ub)``: ``fallback``.

The default chain is all five; a chain must end with ``"brake"`` (the step always returns
a finite command). The softened rows of a cone method are the ``dr-radius`` rows with
``relax_margin`` (:meth:`InfeasibilityPolicy.relaxation_rows`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from wbsafe.barriers import Barrier, ConstraintBatch, DrRadiusBarrier, PairGeometry
from wbsafe.barriers.base import check_param
from wbsafe.exceptions import ParameterError
from wbsafe.filter._kernels import _INFEASIBLE, _relaxed_linear_qp
from wbsafe.filter.results import FilterProblem, FilterStatus
from wbsafe.solvers import ConicProblem, Solution, SolverBackend, make_solver
from wbsafe.solvers.dual_qp import INFEASIBLE, SOLVED

if TYPE_CHECKING:
    from wbsafe.barriers.base import Barrier as _Barrier

FloatArray = NDArray[np.float64]

__all__ = ["BLEND_STEPS", "CHAIN", "RELAX_MARGIN", "InfeasibilityPolicy", "PolicyAnswer"]

#: Safety distance [m] of the softened rows of an infeasible cone method (the dr-radius margin).
RELAX_MARGIN = 0.05
#: Default bisection steps of the blend: share resolution 1/64.
BLEND_STEPS = 6
#: The default chain (module docstring).
CHAIN = ("retry", "clarabel", "blend", "slack", "brake")
#: ``kappa`` of the softened rows of a barrier without one.
_DEFAULT_KAPPA = 1.2

#: ``(u, status, solver, iterations, slack, blend)`` of one step.
PolicyAnswer = tuple[FloatArray, FilterStatus, str, int, FloatArray, float]


class InfeasibilityPolicy:
    """The fallback chain of a step not solved as posed (module docstring).

    Args:
        chain: the steps in order, from :data:`CHAIN`, ending with ``"brake"``.
        blend_steps: bisection steps of ``"blend"`` (resolution ``2^-steps``; 0 skips it).
        relax_weight: penalty of the slacks of ``"slack"``.
        relax_margin: safety distance [m] of the rows a cone method softens.
    """

    def __init__(self, chain: Sequence[str] = CHAIN, *, blend_steps: int = BLEND_STEPS, relax_weight: float = 1e4,
                 relax_margin: float = RELAX_MARGIN) -> None:
        chain = tuple(chain)
        unknown = [c for c in chain if c not in CHAIN]
        if unknown or not chain or chain[-1] != "brake" or len(set(chain)) != len(chain):
            raise ParameterError(f"InfeasibilityPolicy: chain must be distinct steps of {list(CHAIN)} ending with "
                                 f"'brake'; got {list(chain)}")
        self.chain = chain
        self.blend_steps = blend_steps
        self.relax_weight = check_param("InfeasibilityPolicy", "relax_weight", relax_weight, low=0.0, low_open=True)
        self.relax_margin = check_param("InfeasibilityPolicy", "relax_margin", relax_margin, low=0.0, unit="m")
        self._dual = make_solver("dual")  # the slack QP's first Python solver (DAQP inside if it fails)
        self._clarabel = make_solver("clarabel")
        self._relax_barrier: Barrier | None = None
        self._relax_key: tuple[float, float, float] | None = None

    @property
    def blend_steps(self) -> int:
        """Bisection steps of the blend (0: no blend)."""
        return self._blend_steps

    @blend_steps.setter
    def blend_steps(self, value: int) -> None:
        steps = check_param("InfeasibilityPolicy", "blend_steps", value, low=0.0)
        if steps != int(steps) or steps > 30:
            raise ParameterError(f"SafetyFilter: blend_steps must be a whole number in [0, 30]; got {value!r}")
        self._blend_steps = int(steps)

    # ----------------------------------------------------------------- the chain
    def run(self, barrier: _Barrier, fp: FilterProblem, backend: SolverBackend, first_outcome: int) -> PolicyAnswer:
        """Walk the chain after a first try that ended with ``first_outcome``."""
        prob = fp.problem
        zero_slack = np.zeros(len(fp.pairs) + len(fp.linear_h))
        failed = first_outcome != _INFEASIBLE
        soft: ConstraintBatch | None = None
        slack_qp: tuple[FloatArray, int, int] | None = None
        for step in self.chain:
            if step in ("retry", "clarabel"):
                if not failed:
                    continue
                sol = (backend if step == "retry" else self._clarabel).solve(prob)
                if sol.found and np.all(np.isfinite(sol.x)):
                    return _clip(sol.x, fp), FilterStatus.SOLVED, sol.solver, sol.iterations, zero_slack, 1.0
                continue
            if step == "brake":
                return np.clip(np.zeros(fp.nv), fp.lb, fp.ub), FilterStatus.FALLBACK, "brake", 0, zero_slack, math.nan
            if soft is None:
                soft = self.relaxation_rows(barrier, fp)
                slack_qp = self._slack_qp(fp, soft)
            if step == "blend":
                if self.blend_steps and prob.has_cones:
                    blended = self._solve_blend(barrier, fp, backend, soft, slack_qp)
                    if blended is not None:
                        x, share, name, iters = blended
                        return x, FilterStatus.RELAXED, name, iters, zero_slack, share
                continue
            rel = self._solve_relaxed(barrier, fp, slack_qp)  # "slack"
            if rel is not None:
                x, slack, name, iters = rel
                return x, FilterStatus.RELAXED, name, iters, slack, math.nan
        raise AssertionError("the chain ends with 'brake'")  # pragma: no cover - checked at construction

    # ----------------------------------------------------------------- the problems
    def relaxation_rows(self, barrier: _Barrier, fp: FilterProblem) -> ConstraintBatch:
        """The obstacle constraints that the relaxed problem softens.

        A linear method softens its own rows. A cone method softens the point-estimate CBF
        with the safety distance grown by ``kappa sqrt(tr Sigma_xixi)`` and ``relax_margin``
        (the ``dr-radius`` rows) instead of its cones: minimising the violation of a DR cone is
        a poor command, since its robustness term ``C ||J u - mu_v + alpha delta||`` shrinks
        when the link moves *toward* the obstacle at ``alpha ||delta||``; the linear rows'
        violation only shrinks by moving away from every estimated obstacle.
        """
        cons = fp.obstacle_constraints
        if not barrier.has_cones or not len(cons):
            return cons
        key = self.relaxation_params(barrier)
        if self._relax_key != key:  # a policy may serve several filters, or change its margin
            self._relax_barrier = DrRadiusBarrier(alpha=key[0], margin=key[1], kappa=key[2])
            self._relax_key = key
        p = fp.pairs
        geom = PairGeometry.trusted(p.p, p.J, p.d_s, p.obstacle)
        assert self._relax_barrier is not None
        return self._relax_barrier.constraints_from_arrays(geom, fp.means, fp.covs)

    def relaxation_params(self, barrier: _Barrier) -> tuple[float, float, float]:
        """``(alpha [1/s], margin [m], kappa)`` of the ``dr-radius`` rows a cone method softens
        (:meth:`relaxation_rows`): the barrier's alpha, the larger of its margin and
        ``relax_margin``, its kappa (1.2 for a barrier without one)."""
        kappa = float(getattr(barrier, "kappa", _DEFAULT_KAPPA))
        return float(barrier.alpha), max(float(barrier.margin), self.relax_margin), kappa

    def blended_problem(self, barrier: _Barrier, fp: FilterProblem, share: float,
                        soft: ConstraintBatch | None = None) -> ConicProblem:
        """The problem of ``fp`` with each obstacle cone blended with its softened row at
        ``share`` in [0, 1]: row ``i`` is ``s ||A_i u + b_i|| <= (c0_i + s (c_i - c0_i)) u + d0_i
        + s (d_i - d0_i)``. Each blended row is a second-order cone, so the problem stays
        convex; ``share = 1`` is ``fp.problem``, ``share = 0`` the softened rows as hard
        constraints. ``soft``: :meth:`relaxation_rows` of ``fp`` if computed already."""
        cons = fp.obstacle_constraints
        soft = self.relaxation_rows(barrier, fp) if soft is None else soft
        s = float(share)
        prob = fp.problem
        return ConicProblem(prob.P, prob.q, prob.lb, prob.ub, fp.linear_G, fp.linear_h, s * cons.A, s * cons.b,
                            soft.c + s * (cons.c - soft.c), soft.d + s * (cons.d - soft.d))

    def relaxed_problem(self, barrier: _Barrier, fp: FilterProblem, soften_all: bool = False) -> ConicProblem:
        """The relaxed problem of ``fp``: every softened obstacle row and every soft linear row
        gets a slack ``t >= 0``; the static solids' rows stay hard (``soften_all``: they too
        get slacks).

        Decision vector ``[u (nv); t]``; cost ``(u - u_nom)^T W (u - u_nom) + relax_weight
        (||t||^2 + sum t)``; the box bounds on ``u`` stay hard and the slack is bounded only far
        away. Slack order: obstacle pairs (as in ``fp.pairs``), then the soft linear rows
        (self-collision, constraints; with ``soften_all`` also the environment's, in the order
        of :attr:`FilterProblem.linear_G`). Every softened row is linear
        (:meth:`relaxation_rows`), so this is a QP; the compiled slack QP of a step is its
        second assembly (a test holds them equal).
        """
        prob = fp.problem
        nv = fp.nv
        cons = self.relaxation_rows(barrier, fp)
        hard = np.zeros(len(fp.linear_h), dtype=bool) if soften_all else fp.hard_mask
        soft_G, soft_h = fp.linear_G[~hard], fp.linear_h[~hard]
        n_obs, n_lin = len(cons), len(soft_h)
        ns = n_obs + n_lin
        n = nv + ns
        rho = self.relax_weight
        P = np.zeros((n, n))
        P[:nv, :nv] = prob.P
        P[nv:, nv:] = 2.0 * rho * np.eye(ns)
        qv = np.concatenate([prob.q, np.full(ns, rho)])
        big = 1e3 + 10.0 * float(np.max(np.abs(np.concatenate([soft_h, cons.d, [0.0]]))))
        lb = np.concatenate([prob.lb, np.zeros(ns)])
        ub = np.concatenate([prob.ub, np.full(ns, big)])
        G = np.zeros((ns + int(hard.sum()), n))
        G[:n_obs, :nv] = -cons.c  # -c u - t <= d
        G[n_obs:ns, :nv] = soft_G
        G[np.arange(ns), nv + np.arange(ns)] = -1.0
        G[ns:, :nv] = fp.linear_G[hard]
        h = np.concatenate([cons.d, soft_h, fp.linear_h[hard]])
        return ConicProblem(P, qv, lb, ub, G, h, np.zeros((0, 0, n)), np.zeros((0, 0)), np.zeros((0, n)), np.zeros(0))

    # ----------------------------------------------------------------- the solves
    def _slack_qp(self, fp: FilterProblem, soft: ConstraintBatch, soften_all: bool = False
                  ) -> tuple[FloatArray, int, int]:
        """:meth:`relaxed_problem` built and solved in one compiled call: ``(x = [u; t], status,
        iterations)``, slacks in its order."""
        hard = np.zeros(len(fp.linear_h), dtype=bool) if soften_all else fp.hard_mask
        lin_G, lin_h = fp.linear_G[~hard], fp.linear_h[~hard]
        rows = np.vstack((-soft.c, lin_G)) if len(soft) else lin_G
        h = np.concatenate((soft.d, lin_h)) if len(soft) else lin_h
        return _relaxed_linear_qp(fp.problem.P, fp.problem.q, fp.lb, fp.ub, np.ascontiguousarray(rows),
                                  np.ascontiguousarray(h), np.ascontiguousarray(fp.linear_G[hard]),
                                  np.ascontiguousarray(fp.linear_h[hard]), self.relax_weight)

    def _solve_blend(self, barrier: _Barrier, fp: FilterProblem, backend: SolverBackend, soft: ConstraintBatch,
                     slack_qp: tuple[FloatArray, int, int] | None) -> tuple[FloatArray, float, str, int] | None:
        """Largest feasible blend share by bisection; None when even share 0 is infeasible.

        Share 0 is the linear problem on the softened rows: the slack QP decides it, feasible
        when every slack is zero (the penalty's linear term makes the slack exactly zero
        whenever the rows can hold).
        """
        if slack_qp is None:
            return None
        x0, status, it = slack_qp
        nv = fp.nv
        if status != SOLVED or not np.all(np.isfinite(x0)) or float(np.max(x0[nv:], initial=0.0)) > 1e-9:
            return None
        best, lo, hi, iters = x0[:nv], 0.0, 1.0, it
        for _ in range(self.blend_steps):
            mid = 0.5 * (lo + hi)
            sol = backend.solve(self.blended_problem(barrier, fp, mid, soft))
            iters += sol.iterations
            if sol.found and np.all(np.isfinite(sol.x)):
                best, lo = sol.x, mid
            else:
                hi = mid
        return _clip(best, fp), lo, f"{backend.name}+blend", iters

    def _solve_relaxed(self, barrier: _Barrier, fp: FilterProblem, slack_qp: tuple[FloatArray, int, int] | None
                       ) -> tuple[FloatArray, FloatArray, str, int] | None:
        """The relaxed problem: the compiled slack QP's answer, else the dual QP (DAQP inside
        if it fails numerically), then Clarabel, on :meth:`relaxed_problem`; with the solids'
        rows hard, then (if none of that answers) softened too. None if all fail. The slack
        returned lists the obstacle pairs, then every linear row (zero for hard rows)."""
        nv = fp.nv
        has_hard = bool(fp.hard_mask.any())
        for soften_all in ((False, True) if has_hard else (True,)):
            hard = np.zeros(len(fp.linear_h), dtype=bool) if soften_all else fp.hard_mask
            if slack_qp is None or soften_all != (not has_hard):
                slack_qp = self._slack_qp(fp, self.relaxation_rows(barrier, fp), soften_all)
            x, status, it = slack_qp
            if status == SOLVED and np.all(np.isfinite(x)):
                return _clip(x[:nv], fp), self._slack_vector(fp, x[nv:], hard), "dual", it
            if status == INFEASIBLE and not soften_all:
                continue  # the hard rows cannot hold: soften them (no other solver can do better)
            relaxed = self.relaxed_problem(barrier, fp, soften_all)
            for solver in (self._dual, self._clarabel):
                try:
                    sol: Solution = solver.solve(relaxed)
                except Exception:  # a backend's own failure: the next one
                    continue
                if sol.found and np.all(np.isfinite(sol.x)):
                    return _clip(sol.x[:nv], fp), self._slack_vector(fp, sol.x[nv:], hard), sol.solver, sol.iterations
        return None

    @staticmethod
    def _slack_vector(fp: FilterProblem, t: FloatArray, hard: NDArray[np.bool_]) -> FloatArray:
        """(P + s + e,) the slacks of the obstacle pairs, then of every linear row (0 for hard)."""
        n_obs = len(t) - int((~hard).sum())
        out = np.zeros(n_obs + len(hard))
        out[:n_obs] = np.maximum(t[:n_obs], 0.0)
        out[n_obs:][~hard] = np.maximum(t[n_obs:], 0.0)
        return out


def _clip(x: FloatArray, fp: FilterProblem) -> FloatArray:
    # solvers meet bounds to their tolerance; the command must be within them exactly
    return np.minimum(np.maximum(x, fp.lb), fp.ub)
