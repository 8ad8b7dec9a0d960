"""The safety filter's compiled kernels: the step's geometry and fixed rows in one call,
the passthrough test and first solve, the box bounds, the slack QP of a relaxed step.

Private: :class:`~wbsafe.filter.SafetyFilter` is their one caller; each has a numpy
reference in the filter's public methods (``FilterProblem``, ``relaxed_problem``) that the
tests compare it with.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from wbsafe._loops import copy_1d, copy_rows
from wbsafe.geometry import ObstaclePairs, SelfPairs, pairs_from_fields, step_pair_arrays
from wbsafe.solvers.base import max_violation_arrays
from wbsafe.solvers.cutting_planes import SQP_CONVERGED, sqp_socp
from wbsafe.solvers.dual_qp import INFEASIBLE, SOLVED, solve_qp_dual

FloatArray = NDArray[np.float64]


@njit(cache=True)
def _relaxed_linear_qp(
    P_u: FloatArray, q_u: FloatArray, lb_u: FloatArray, ub_u: FloatArray, G_rows: FloatArray, h_rows: FloatArray,
    G_hard: FloatArray, h_hard: FloatArray, rho: float,
) -> tuple[FloatArray, int, int]:
    """:meth:`InfeasibilityPolicy.relaxed_problem` for linear rows ``G_rows u <= h_rows`` (every
    softened row of every method is linear) and hard rows ``G_hard u <= h_hard``, built and
    solved in one compiled call.

    Variables ``[u; t]``, one slack per soft row: ``G_i u - t_i <= h_i``, ``0 <= t <= big``;
    cost ``1/2 u^T P_u u + q_u^T u + rho (||t||^2 + sum t)``. Returns ``(x, status, iterations)``.
    """
    nv = q_u.shape[0]
    ns = G_rows.shape[0]
    n = nv + ns
    P = np.zeros((n, n))
    copy_rows(P, 0, P_u)
    q = np.empty(n)
    copy_1d(q, 0, q_u)
    lb = np.empty(n)
    ub = np.empty(n)
    copy_1d(lb, 0, lb_u)
    copy_1d(ub, 0, ub_u)
    big = 0.0
    for i in range(ns):
        big = max(big, abs(h_rows[i]))
    big = 1e3 + 10.0 * big
    nh = G_hard.shape[0]
    G = np.zeros((ns + nh, n))
    h = np.empty(ns + nh)
    for i in range(ns):
        P[nv + i, nv + i] = 2.0 * rho
        q[nv + i] = rho
        lb[nv + i] = 0.0
        ub[nv + i] = big
        for j in range(nv):
            G[i, j] = G_rows[i, j]
        G[i, nv + i] = -1.0
        h[i] = h_rows[i]
    for i in range(nh):
        for j in range(nv):
            G[ns + i, j] = G_hard[i, j]
        h[ns + i] = h_hard[i]
    x, _, status, it = solve_qp_dual(P, q, lb, ub, G, h, 0)
    return x, status, it


@njit(cache=True)
def _passthrough_point(
    u_nom: FloatArray, diagonal: bool, lb: FloatArray, ub: FloatArray, G: FloatArray, h: FloatArray, A: FloatArray,
    b: FloatArray, c: FloatArray, d: FloatArray,
) -> tuple[FloatArray, bool]:
    """``u_nom`` clipped to the box, and whether it is the answer: it satisfies every
    constraint and clipping is the box optimum (a diagonal weight, or nothing clipped)."""
    n = u_nom.shape[0]
    x = np.empty(n)
    unclipped = True
    for j in range(n):
        x[j] = min(max(u_nom[j], lb[j]), ub[j])
        unclipped = unclipped and x[j] == u_nom[j]
    return x, (diagonal or unclipped) and max_violation_arrays(lb, ub, G, h, A, b, c, d, x) <= 0.0


#: outcomes of :func:`_first_solve`
_PASSED, _SOLVED, _INFEASIBLE, _FAILED = 0, 1, 2, 3


@njit(cache=True)
def _first_solve(
    u_nom: FloatArray, diagonal: bool, P: FloatArray, q: FloatArray, lb: FloatArray, ub: FloatArray, G: FloatArray,
    h: FloatArray, A: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, cones: bool, tol: float,
    step_tol: float, max_iter: int, smooth: float,
) -> tuple[int, FloatArray, int]:
    """The first try of every step in one compiled call: the passthrough test, then the
    default backend's solve (``cuts``: :func:`~wbsafe.solvers.cutting_planes.sqp_socp` for
    cones, ``dual``: :func:`~wbsafe.solvers.dual_qp.solve_qp_dual` for linear rows).

    Passthrough: :func:`_passthrough_point`. Returns ``(outcome, x, iterations)``:
    ``_PASSED`` or ``_SOLVED`` (``x`` within the box), ``_INFEASIBLE`` (proved by an
    infeasible QP over implied cuts), ``_FAILED`` (numerical trouble or round limit: the
    caller retries with the backend).
    """
    x, passed = _passthrough_point(u_nom, diagonal, lb, ub, G, h, A, b, c, d)
    if passed:
        return _PASSED, x, 0
    n = u_nom.shape[0]
    if cones:
        outcome, x, it, status = sqp_socp(P, q, lb, ub, G, h, A, b, c, d, tol, step_tol, max_iter, smooth)
        if status == INFEASIBLE:
            return _INFEASIBLE, x, it
        code = _SOLVED if outcome == SQP_CONVERGED else _FAILED
    else:
        x, _, status, it = solve_qp_dual(P, q, lb, ub, G, h, 0)
        if status == INFEASIBLE:
            return _INFEASIBLE, x, it
        code = _SOLVED if status == SOLVED else _FAILED
    for j in range(n):
        if not np.isfinite(x[j]):
            return _FAILED, x, it
        x[j] = min(max(x[j], lb[j]), ub[j])  # solvers meet bounds to their tolerance
    return code, x, it


@njit(cache=True)
def _box_bounds(vmax: FloatArray, iq: NDArray[np.int64], iv: NDArray[np.int64], lo: FloatArray, hi: FloatArray,
                q: FloatArray, alpha: float) -> tuple[FloatArray, FloatArray]:
    """``max(-vmax, alpha (lo - q)) <= u <= min(vmax, alpha (hi - q))``, kept ordered.

    Outside a limit both bounds point back inside (clipped to the speed limit); if the
    two still cross (contradictory limits), both become their midpoint.
    """
    ub = vmax.copy()
    lb = -vmax
    for k in range(iq.shape[0]):
        j = iv[k]
        ub[j] = min(ub[j], alpha * (hi[k] - q[iq[k]]))
        lb[j] = max(lb[j], alpha * (lo[k] - q[iq[k]]))
    for j in range(vmax.shape[0]):
        ub[j] = min(max(ub[j], -vmax[j]), vmax[j])
        lb[j] = min(max(lb[j], -vmax[j]), vmax[j])
        if lb[j] > ub[j]:
            mid = 0.5 * (lb[j] + ub[j])
            lb[j] = mid
            ub[j] = mid
    return lb, ub


@njit(cache=True)
def _nonfinite_flags(q: FloatArray, u: FloatArray) -> int:
    """Bit 1: ``q`` has a non-finite entry; bit 2: ``u`` has one."""
    flags = 0
    for j in range(q.shape[0]):
        if not np.isfinite(q[j]):
            flags |= 1
            break
    for j in range(u.shape[0]):
        if not np.isfinite(u[j]):
            flags |= 2
            break
    return flags


@njit(cache=True)
def _diag_offsets(P: int, S: int, nv: int) -> tuple[int, int, int, int, int, int, int, int, int]:
    """Where each diagnostic field of P obstacle pairs and S self pairs lies in the float
    buffer of :func:`_pairs_rows_bounds` (the one definition of its layout): the starts of
    distance (P), normal (P, 3), radius_link (P), self distance (S), p1, p2, normal (S, 3
    each), gradient (S, nv), and the total length."""
    o_n = P
    o_r = 4 * P
    o_sd = 5 * P
    o_p1 = o_sd + S
    o_p2 = o_p1 + 3 * S
    o_sn = o_p2 + 3 * S
    o_g = o_sn + 3 * S
    return 0, o_n, o_r, o_sd, o_p1, o_p2, o_sn, o_g, o_g + nv * S


@njit(cache=True)
def _pairs_rows_bounds(
    oMi: FloatArray, J_world: FloatArray, centres: FloatArray, radii: FloatArray, q: FloatArray,
    cap_joint: NDArray[np.int64], cap_ends: FloatArray, cap_radius: FloatArray, cap_movable: NDArray[np.bool_],
    max_distance: float, self_pairs: NDArray[np.int64], cap_reach: FloatArray, self_max_distance: float,
    cap_support: FloatArray, self_alpha: float, self_margin: float, vmax: FloatArray, lim_iq: NDArray[np.int64],
    lim_iv: NDArray[np.int64], lim_lo: FloatArray, lim_hi: FloatArray, limit_alpha: float, owner: NDArray[np.int64],
) -> tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray,
           NDArray[np.int64], FloatArray]:
    """The step's geometry and its fixed rows in one compiled call: the obstacle and self
    pairs (:func:`wbsafe.geometry.step_pair_arrays`), the self-collision rows
    ``-grad . u <= alpha_s (d - margin)`` (``d_dot = grad . u >= -alpha_s (d - margin)``)
    and the box bounds (:func:`_box_bounds`).

    Returns ``(obstacle, p, d_s, J, self_G (s, nv), self_h (s,), lb, ub, int_diag,
    float_diag)``: the arrays the step uses, then the pairs' other fields packed in two
    buffers (each returned array costs a fraction of a microsecond; these are read only
    when the pairs are asked for, see :func:`_unpack_pairs`): ``int_diag`` = capsule (P),
    then the self pairs (S, 2) flattened; ``float_diag`` laid out by :func:`_diag_offsets`.
    """
    obs, slf = step_pair_arrays(oMi, cap_joint, cap_ends, cap_radius, cap_movable, centres, radii, max_distance,
                                self_pairs, cap_reach, self_max_distance, J_world, cap_support, owner)
    kk, jj, dist, p, n, d_s, r_link, J = obs
    pairs, s_dist, p1, p2, s_n, grad = slf
    P = jj.shape[0]
    S = s_dist.shape[0]
    nv = J.shape[2]
    o_d, o_n, o_r, o_sd, o_p1, o_p2, o_sn, o_g, total = _diag_offsets(P, S, nv)
    int_diag = np.empty(P + 2 * S, dtype=np.int64)
    copy_1d(int_diag, 0, kk)
    copy_1d(int_diag, P, pairs.ravel())
    f = np.empty(total)
    copy_1d(f, o_d, dist)
    copy_1d(f, o_n, n.ravel())
    copy_1d(f, o_r, r_link)
    copy_1d(f, o_sd, s_dist)
    copy_1d(f, o_p1, p1.ravel())
    copy_1d(f, o_p2, p2.ravel())
    copy_1d(f, o_sn, s_n.ravel())
    copy_1d(f, o_g, grad.ravel())
    self_G = -grad
    self_h = self_alpha * (s_dist - self_margin)
    lb, ub = _box_bounds(vmax, lim_iq, lim_iv, lim_lo, lim_hi, q, limit_alpha)
    return jj, p, d_s, J, self_G, self_h, lb, ub, int_diag, f


def _unpack_pairs(obstacle: NDArray[np.int64], p: FloatArray, d_s: FloatArray, J: FloatArray,
                  int_diag: NDArray[np.int64], float_diag: FloatArray) -> tuple[ObstaclePairs, SelfPairs]:
    """The :class:`ObstaclePairs` and :class:`SelfPairs` of :func:`_pairs_rows_bounds`'
    output (the packed fields as views of its buffers)."""
    P, nv = J.shape[0], J.shape[2]
    S = (int_diag.shape[0] - P) // 2
    o_d, o_n, o_r, o_sd, o_p1, o_p2, o_sn, o_g, total = _diag_offsets(P, S, nv)
    f = float_diag
    obs = (int_diag[:P], obstacle, f[o_d:o_n], p, f[o_n:o_r].reshape(P, 3), d_s, f[o_r:o_sd], J)
    slf = (int_diag[P:].reshape(S, 2), f[o_sd:o_p1], f[o_p1:o_p2].reshape(S, 3), f[o_p2:o_sn].reshape(S, 3),
           f[o_sn:o_g].reshape(S, 3), f[o_g:total].reshape(S, nv))
    return pairs_from_fields(obs, slf)
