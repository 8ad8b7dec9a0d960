"""A tracker bank with dropouts: two spheres, readings lost 40 % of the time, beliefs widen.

    python scenarios/tracker_bank_dropouts.py [--steps 300]
"""

import argparse

import numpy as np

import wbsafe

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--steps", type=int, default=300, help="control steps at 100 Hz")
args = ap.parse_args()

robot = wbsafe.Robot.load("ur3")
bank = wbsafe.ObstacleTrackerBank(2, dt=0.01, meas_std=0.02, accel_psd=0.5, gate_prob=0.999)
safety = wbsafe.SafetyFilter(robot, method="drcbf-tight", kappa=0.5)
rng = np.random.default_rng(1)
q = robot.home.copy()
ee = robot.frame_placement(q).translation
paths = [(ee + np.array([0.5, 0.1, 0.0]), np.array([-0.2, 0.0, 0.0])),
         (ee + np.array([0.0, 0.5, 0.1]), np.array([0.0, -0.15, 0.0]))]
widest, lost = 0.0, 0
for k in range(args.steps):
    t = 0.01 * k
    Y = np.array([p + v * t + rng.normal(scale=0.02, size=3) for p, v in paths])
    drop = rng.random(2) < 0.4
    Y[drop] = np.nan  # a lost reading: the tracker predicts
    lost += int(drop.sum())
    beliefs = bank.update(Y)
    widest = max(widest, max(float(np.sqrt(np.trace(b.cov[:3, :3]))) for b in beliefs))
    obstacles = [wbsafe.Obstacle.from_belief(b, 0.05) for b in beliefs]
    result = safety.solve(q, np.zeros(robot.nv), obstacles)
    q = robot.integrate(q, result.u, 0.01)
print(f"{lost} readings lost; widest position spread {widest:.3f} m; "
      f"statuses {[str(s) for s in bank.statuses]}; last step {result.status}")
