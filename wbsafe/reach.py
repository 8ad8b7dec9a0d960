"""Where a robot's end effector can go: the chain's reach bound and a position IK.

Used to check a scenario's targets when it is loaded (``wbsafe.scenario``, module
docstring "Reachability") and by ``wbsafe clearance``.

(1) Reach bound: for a serial chain the end effector is at most ``R = sum_i |o_{i+1} - o_i|
+ |p_ee - o_n|`` from the first joint origin ``o_1`` (``o_i`` the joint origins along the
chain to the end-effector frame, each segment fixed in one link; prismatic joints add
their travel). (2) Position IK: damped least squares within the joint limits, from a start
configuration, home and seeded random configurations.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pinocchio as pin

from wbsafe.robot import Robot

__all__ = ["chain_reach", "position_ik"]


def chain_reach(robot: Robot) -> tuple[np.ndarray, float, str]:
    """The reach bound of the joint chain to the end-effector frame (module docstring).

    Returns:
        (origin (3,) of the first joint of the chain [m, world], reach [m], its name).
    """
    model, data = robot.model, robot.model.createData()
    q = robot.home
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    chain = []
    j = int(model.frames[robot.ee_frame_id].parentJoint)
    while j > 0:
        chain.append(j)
        j = int(model.parents[j])
    chain.reverse()
    if not chain:
        p = data.oMf[robot.ee_frame_id].translation
        return np.array(p), 0.0, "universe"
    pts = [np.array(data.oMi[j].translation) for j in chain] + [np.array(data.oMf[robot.ee_frame_id].translation)]
    reach = float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(pts)))
    for j in chain:
        jm = model.joints[j]
        if "Prismatic" in jm.shortname() or "P" == jm.shortname()[-1:]:
            lo, hi = robot.lower[jm.idx_q], robot.upper[jm.idx_q]
            reach += float(hi - lo) if np.isfinite(hi - lo) else math.inf
    return pts[0], reach, str(model.names[chain[0]])


def position_ik(
    robot: Robot, target: np.ndarray, q0: np.ndarray, *, tol: float, iters: int = 200, restarts: int = 8
) -> tuple[np.ndarray, float]:
    """Damped least-squares position IK within the joint limits, with seeded restarts.

    Returns:
        (best configuration, its distance to the target [m]).
    """
    model, data = robot.model, robot.model.createData()
    fid = robot.ee_frame_id
    rng = np.random.default_rng(0)
    starts = [np.array(q0, dtype=float), np.array(robot.home, dtype=float)]
    starts += [robot.random_configuration(rng) for _ in range(restarts)]
    lo = np.where(np.isfinite(robot.lower), robot.lower, -1e9)
    hi = np.where(np.isfinite(robot.upper), robot.upper, 1e9)
    one_dof = np.array([model.joints[j].nq == 1 for j in range(1, model.njoints)])
    iq = np.array([model.joints[j].idx_q for j in range(1, model.njoints)])[one_dof]
    best_q, best_e = starts[0], math.inf
    lam2 = 1e-4
    for q in starts:
        q = q.copy()
        for _ in range(iters):
            pin.forwardKinematics(model, data, q)
            p = pin.updateFramePlacement(model, data, fid).translation
            e = target - p
            err = float(np.linalg.norm(e))
            if err < best_e:
                best_q, best_e = q.copy(), err
            if err < 0.25 * tol:
                return best_q, best_e
            J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(3), e)
            n = float(np.linalg.norm(dq))
            if n > 0.3:
                dq *= 0.3 / n
            q = pin.integrate(model, q, dq)
            q[iq] = np.clip(q[iq], lo[iq], hi[iq])
    return best_q, best_e
