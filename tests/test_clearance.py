"""Goal clearance (``wbsafe clearance``): the largest safety radius at which a target can be reached."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbsafe.estimation import ObstacleTracker
from wbsafe.experiments.clearance import goal_clearance, obstacle_centres, steady_safety_radius
from wbsafe.scenario import load_scenario


@pytest.fixture(scope="module")
def released():
    return load_scenario("paper-ur3-released")


def test_clearance_is_attained_and_bounded_by_a_sphere_at_the_target(released):
    """A sphere 0.1 m from the target: the end-effector point cannot keep more than
    0.1 m + tolerance from its centre, so c* <= 0.1 + tol; the returned configuration reaches
    the target and attains the reported clearance."""
    centre = np.array(released.targets[0].position) + np.array([0.0, 0.0, 0.1])
    sc = released.with_overrides({"obstacles": [{"radius": 0.05, "motion": "static", "position": list(centre)}]})
    assert np.allclose(obstacle_centres(sc), [centre])
    tol = sc.success_tolerance
    for geometry in ("link-points", "capsules"):
        (res,) = goal_clearance(sc, geometry=geometry, starts=4, iters=60)
        assert res.ee_error <= tol
        robot = sc.load_robot()
        model = robot.with_link_points(sc.filter.points, at="com") if geometry == "link-points" else robot
        pairs = model.kinematics(res.q).obstacle_pairs(obstacle_centres(sc), np.zeros(1), include_fixed=False)
        assert float(pairs.distance.min()) == pytest.approx(res.clearance)
        assert 0.0 < res.clearance <= 0.1 + tol
    # the released layout: the points keep more clearance than the whole-body capsules
    points, capsules = (goal_clearance(released, geometry=g, starts=4, iters=60)[0]
                        for g in ("link-points", "capsules"))
    assert points.clearance > capsules.clearance + 0.02
    assert 0.17 < points.clearance < 0.22 and 0.12 < capsules.clearance < 0.17


def test_steady_safety_radius_equals_the_methods_formula(released):
    assert steady_safety_radius(released, "fixed-margin", 0.05) == pytest.approx(0.08 + 0.05)
    assert steady_safety_radius(released, "nominal", 0.1) == pytest.approx(0.08)
    tracker = ObstacleTracker(released.dt, 0.05, **released.tracker.tracker_kwargs())
    b = None
    for k in range(released.n_steps):  # one call per control step, a reading every fifth
        b = tracker.update(np.random.default_rng(k).normal(scale=0.05, size=3) if k % 5 == 0 else None)
    assert b is not None
    expected = 0.08 + 0.05 + 1.2 * math.sqrt(np.trace(b.cov_pos))  # dr-radius: the released "DR" radius
    assert steady_safety_radius(released, "dr-radius", 0.05) == pytest.approx(expected, rel=1e-9)
    assert steady_safety_radius(released, "drcbf-tight", 0.05) > expected


def test_wbsafe_clearance_prints_the_table(capsys):
    from wbsafe.cli import main

    assert main(["clearance", "paper-ur3-released", "--methods", "fixed-margin,dr-radius", "--sigmas", "0.01,0.1",
                 "--starts", "2"]) == 0
    out = capsys.readouterr().out
    assert "with capsules" in out and "with link-points" in out
    assert "| dr-radius | 0.1 | 0.212 | NO | NO |" in out and "| fixed-margin | 0.01 | 0.130 | yes | yes |" in out
