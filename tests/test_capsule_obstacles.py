"""Capsule obstacles (``Obstacle(..., half_segment=s)``): the DR guarantee at the filter's
output, checked by sampling the ambiguity set as for spheres (tests/dro_sampling.py), with
the axis point closest to each link found here by brute force; a filter that treats the
capsule as the sphere at its centre fails the same check."""

from __future__ import annotations

import numpy as np
import pytest
from dro_sampling import empirical_cvar, psd_sqrt, set_members

from wbsafe import Obstacle, Robot, SafetyFilter
from wbsafe.barriers import PairGeometry
from wbsafe.filter import FilterStatus

MC = 16000


def _closest_offset(a: np.ndarray, b: np.ndarray, centre: np.ndarray, s: np.ndarray) -> np.ndarray:
    """t* s, t* in [-1, 1] minimising the distance from the segment [a, b] to centre + t s."""
    t = np.linspace(-1.0, 1.0, 4001)
    pts = centre + t[:, None] * s
    u = np.linspace(0.0, 1.0, 401)
    seg = a + u[:, None] * (b - a)
    d = np.linalg.norm(pts[:, None] - seg[None], axis=2).min(axis=1)
    return t[int(np.argmin(d))] * s


def _capsule_cvars(sf: SafetyFilter, robot: Robot, q: np.ndarray, u: np.ndarray, ob: Obstacle, links: list[int],
                   rng: np.random.Generator) -> list[tuple[float, float]]:
    """(empirical CVaR, standard error) of the true G at ``u`` for each link in ``links``
    against the capsule ``ob``, over the members of the per-block ambiguity set."""
    kin = robot.kinematics(q)
    barrier = sf.barrier
    gauss = rng.normal(size=(MC, 6))
    out = []
    for k in links:
        off = _closest_offset(kin.a[k], kin.b[k], ob.mean[:3], ob.half_segment)  # type: ignore[arg-type]
        centre = ob.mean[:3] + off
        seg = kin.a[k] + np.linspace(0, 1, 401)[:, None] * (kin.b[k] - kin.a[k])
        p = seg[int(np.argmin(np.linalg.norm(seg - centre, axis=1)))]  # the link's witness
        J = kin.point_jacobians(p[None], np.array([k]))[0]
        geom = PairGeometry.single(p, J, robot.capsule_radius[k] + ob.radius)
        mean = ob.mean + np.r_[off, 0.0, 0.0, 0.0]
        case = {"p": p, "J": J, "mean": mean, "cov": ob.cov, "u": u}
        for _label, dm, Sp in set_members(case, "per-block", barrier.kappa, barrier.alpha, rng):
            X = mean + dm + gauss @ psd_sqrt(Sp).T
            g = barrier.G(u, geom, X[:, None, :3], X[:, None, 3:])[:, 0]
            out.append(empirical_cvar(g, barrier.eps))
    return out


@pytest.mark.parametrize("robot_name", ["panda", "ur3"])
def test_capsule_obstacle_output_satisfies_the_cvar_over_its_ambiguity_set(robot_name: str) -> None:
    robot = Robot.load(robot_name)
    rng = np.random.default_rng(5)
    q = np.array(robot.home, dtype=float)
    kin = robot.kinematics(q)
    ee = kin.frame_position()
    s = np.array([0.3, 0.0, 0.0])  # a 0.6 m bar along x, its centre off to the side: one end is near
    cov = np.diag([9e-4, 1e-4, 4e-4, 4e-3, 1e-3, 1e-3])
    ob = Obstacle(np.r_[ee + np.array([0.3, 0.28, 0.0]), 0.0, 0.0, 0.0], cov, 0.04, half_segment=s)
    sphere = Obstacle(ob.mean, ob.cov, ob.radius)  # the mutant's view: the centre sphere only
    toward = np.linalg.pinv(kin.frame_jacobian()[:3]) @ np.array([0.0, 0.6, 0.0])
    toward = np.clip(toward, -robot.velocity_limit, robot.velocity_limit)
    sf = SafetyFilter(robot, "drcbf-tight", kappa=0.5)
    res = sf.solve(q, toward, [ob])
    assert res.status == FilterStatus.SOLVED and res.active.any()
    links = sorted(set(res.pairs.capsule[res.active].tolist()))
    checks = _capsule_cvars(sf, robot, q, res.u, ob, links, rng)
    assert len(checks) >= 4
    assert all(cvar <= 4 * se + 1e-12 for cvar, se in checks), checks
    # the mutant: the same filter told of the centre sphere moves closer and fails the check
    mut = sf.solve(q, toward, [sphere])
    assert np.linalg.norm(mut.u - toward) < np.linalg.norm(res.u - toward)  # the centre is far: less caution
    in_range = sorted(set(res.pairs.capsule.tolist()))
    bad = _capsule_cvars(sf, robot, q, mut.u, ob, in_range, rng)
    assert any(cvar > 4 * se for cvar, se in bad), bad
    # every stand-in belongs to the one input obstacle, one per link at most
    idx = res.problem.obstacle_index[res.pairs.obstacle]
    assert set(idx.tolist()) == {0} and len(set(res.pairs.capsule.tolist())) == len(res.pairs)


def test_capsule_obstacle_errors_and_parts_of_a_body() -> None:
    from wbsafe.estimation import Belief
    from wbsafe.exceptions import ParameterError

    with pytest.raises(ParameterError, match="half_segment"):
        Obstacle(np.zeros(6), np.eye(6) * 1e-4, 0.05, half_segment=np.array([np.nan, 0.0, 0.0]))
    b = Belief(np.r_[0.5, 0.0, 0.5, 0.1, 0.0, 0.0], np.eye(6) * 1e-4)
    hand = Obstacle.from_belief(b, 0.06)
    arm = Obstacle.from_belief(b, 0.04, half_segment=[0.0, 0.15, 0.0], offset=[0.0, 0.2, 0.0])
    np.testing.assert_allclose(arm.mean, b.mean + np.r_[0.0, 0.2, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(arm.cov, hand.cov)
    assert hand.half_segment is None and arm.half_segment is not None
