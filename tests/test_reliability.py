"""Reliability of SafetyFilter.solve under hostile input (hypothesis) and determinism.

CI runs a bounded number of examples (25 per method); a longer profile:
    HYPOTHESIS_PROFILE=long python -m pytest -q -s tests/test_reliability.py   (1000 examples per method)
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wbsafe import FilterStatus, Obstacle, Robot, SafetyFilter
from wbsafe.barriers import BARRIERS

settings.register_profile("ci", max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

ROBOTS = ["panda", "ur3", "ur5"]
METHODS = sorted(BARRIERS)
COUNTS: dict[str, int] = {}


@st.composite
def scenes(draw):
    name = draw(st.sampled_from(ROBOTS))
    robot = Robot.load(name)
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    where = draw(st.sampled_from(["inside", "at_lower", "at_upper", "outside"]))
    lo, hi = np.maximum(robot.lower, -np.pi), np.minimum(robot.upper, np.pi)
    q = rng.uniform(lo, hi)
    if where == "at_lower":
        q = lo.copy()
    elif where == "at_upper":
        q = hi.copy()
    elif where == "outside":
        q = hi + rng.uniform(0.0, 0.2, size=robot.nq)
    st_ = robot.kinematics(q)
    n_obs = draw(st.integers(0, 12))
    obstacles = []
    for _ in range(n_obs):
        kind = draw(st.sampled_from(["near", "inside_link", "far", "on_ee"]))
        k = int(rng.integers(len(robot.capsules)))
        base = st_.a[k] + rng.uniform() * (st_.b[k] - st_.a[k])
        if kind == "near":
            pos = base + rng.normal(scale=0.15, size=3)
        elif kind == "inside_link":
            pos = base
        elif kind == "far":
            pos = base + rng.normal(scale=5.0, size=3)
        else:
            pos = st_.ee_placement().translation
        cov_kind = draw(st.sampled_from(["zero", "tiny", "typical", "huge", "singular"]))
        if cov_kind == "zero":
            cov = np.zeros((6, 6))
        elif cov_kind == "tiny":
            cov = 1e-12 * np.eye(6)
        elif cov_kind == "typical":
            L = rng.normal(scale=0.03, size=(6, 6))
            cov = L @ L.T
        elif cov_kind == "huge":
            cov = 10.0 * np.eye(6)
        else:
            v = rng.normal(size=6)
            cov = 0.01 * np.outer(v, v)  # rank one: nearly singular
        vel = rng.normal(scale=draw(st.sampled_from([0.0, 0.3, 3.0])), size=3)
        radius = draw(st.sampled_from([0.005, 0.05, 0.3]))
        obstacles.append(Obstacle(np.concatenate([pos, vel]), cov, radius))
    u_kind = draw(st.sampled_from(["zero", "small", "huge", "nan", "inf"]))
    u_nom = {"zero": np.zeros(robot.nv), "small": rng.normal(scale=0.5, size=robot.nv),
             "huge": rng.normal(scale=1e6, size=robot.nv), "nan": np.full(robot.nv, np.nan),
             "inf": np.r_[np.inf, np.zeros(robot.nv - 1)]}[u_kind]
    return robot, q, u_nom, obstacles


@pytest.mark.parametrize("method", METHODS)  # each method its own examples (a drawn method was skewed)
@given(scene=scenes())
def test_solve_is_always_finite_bounded_and_truthful(method, scene):
    robot, q, u_nom, obstacles = scene
    f = SafetyFilter(robot, method=method)
    res = f.solve(q, u_nom, obstacles)
    COUNTS[method] = COUNTS.get(method, 0) + 1
    assert res.u.shape == (robot.nv,)
    assert np.all(np.isfinite(res.u))
    assert np.all(np.abs(res.u) <= robot.velocity_limit + 1e-12)
    fp = res.problem
    assert np.all(res.u >= fp.lb - 1e-12) and np.all(res.u <= fp.ub + 1e-12)
    assert res.nominal_valid == bool(np.all(np.isfinite(u_nom)))
    viol = fp.max_violation(res.u)
    if res.status == FilterStatus.SOLVED:
        assert viol <= 1e-6, viol  # "solved" means every stacked constraint holds
    elif res.status == FilterStatus.RELAXED:
        # relaxed: the hard problem was infeasible, so no command satisfies every stacked
        # constraint strictly, and the violated pairs are the ones whose constraint fails
        assert viol > -1e-9
        np.testing.assert_array_equal(res.violated, np.nonzero(res.pair_margin < -1e-9)[0])
    else:
        assert res.status == FilterStatus.FALLBACK
        np.testing.assert_array_equal(res.u, np.clip(np.zeros(robot.nv), fp.lb, fp.ub))


def _u_sequence(method: str) -> bytes:
    robot = Robot.load("ur3")
    rng = np.random.default_rng(3)
    f = SafetyFilter(robot, method=method)
    q = robot.home.copy()
    out = []
    for _ in range(40):
        ee = robot.frame_placement(q).translation
        obs = [Obstacle(np.r_[ee + rng.normal(scale=0.2, size=3), rng.normal(scale=0.2, size=3)],
                        np.diag([1e-4] * 3 + [1e-3] * 3), 0.05) for _ in range(3)]
        res = f.solve(q, rng.normal(size=robot.nv), obs)
        out.append(res.u)
        q = q + 0.01 * res.u
    return np.array(out).tobytes()


@pytest.mark.parametrize("method", ["nominal", "drcbf-tight"])
def test_bit_identical_commands_across_runs_and_processes(method):
    here = _u_sequence(method)
    assert here == _u_sequence(method)
    code = (f"import sys; sys.path.insert(0, {os.path.dirname(__file__)!r}); import test_reliability as t; "
            f"sys.stdout.write(t._u_sequence({method!r}).hex())")
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert bytes.fromhex(other.stdout) == here


def test_every_method_met_hostile_scenes():
    """Runs after the property test (file order): every method got examples; the counts
    are printed for the record (``-s``)."""
    if not COUNTS:
        pytest.skip("the property test did not run in this pytest run (selected out)")
    print(f"\nhypothesis examples per method: {dict(sorted(COUNTS.items()))}, total {sum(COUNTS.values())}")
    assert set(COUNTS) == set(METHODS)
