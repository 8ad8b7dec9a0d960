"""placo as the nominal controller: a Panda reaches to a target while a sphere crosses its path.

    python scenarios/placo_nominal.py [--steps 300]
"""

import argparse

import numpy as np

import wbsafe
from wbsafe.nominal import PlacoNominal

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--steps", type=int, default=300, help="control steps at 100 Hz")
args = ap.parse_args()

robot = wbsafe.Robot.load("panda")
nominal = PlacoNominal(robot, dt=0.01, gain=2.0)
target = np.array([0.45, 0.25, 0.35])
nominal.set_target(target)
safety = wbsafe.SafetyFilter(robot, method="drcbf-tight")
q = robot.home.copy()
statuses: dict[str, int] = {}
closest = np.inf
for k in range(args.steps):
    centre = np.array([0.45, 0.6 - 0.004 * k, 0.4])  # 0.4 m/s across the reach
    ball = wbsafe.Obstacle(np.r_[centre, 0.0, -0.4, 0.0], np.diag([1e-4] * 3 + [1e-3] * 3), 0.05)
    result = safety.solve(q, nominal.command(q), [ball])
    statuses[str(result.status)] = statuses.get(str(result.status), 0) + 1
    closest = min(closest, min(result.link_distances.values()))
    q = robot.integrate(q, result.u, 0.01)
error = np.linalg.norm(robot.frame_placement(q).translation - target)
print(f"placo + {safety.method}: statuses {statuses}, closest {closest:.3f} m, target error {error:.3f} m")
