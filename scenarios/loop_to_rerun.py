"""Your own control loop, logged to rerun: a ball thrown at the Panda's hand, a tracker, the filter.

    python scenarios/loop_to_rerun.py [--steps 200] [--rrd loop.rrd] [--spawn]

Open the recording with `rerun loop.rrd`: the robot, the belief's covariance, the safety
region, the active pairs, per-link distances, the status and u against u_nom per joint.
"""

import argparse

import numpy as np

import wbsafe
from wbsafe.viz import Recorder

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--steps", type=int, default=200, help="control steps at 100 Hz")
ap.add_argument("--rrd", default="loop.rrd", help="recording to write")
ap.add_argument("--spawn", action="store_true", help="also open a viewer")
args = ap.parse_args()

robot = wbsafe.Robot.load("panda")
safety = wbsafe.SafetyFilter(robot)
safety.warmup()
tracker = wbsafe.ObstacleTracker(dt=0.01, meas_std=0.02)
rec = Recorder(args.rrd, spawn=args.spawn, safety=safety)
rng = np.random.default_rng(0)
q = robot.home.copy()
hand = robot.frame_placement(q).translation
start, velocity = hand + np.array([0.6, 0.05, 0.0]), np.array([-0.3, 0.0, 0.0])
closest = np.inf
for k in range(args.steps):
    t = 0.01 * k
    belief = tracker.update(start + velocity * t + rng.normal(scale=0.02, size=3))
    ball = wbsafe.Obstacle.from_belief(belief, radius=0.05)
    u_nom = 0.2 * (robot.home - q)  # hold the home pose
    result = safety.solve(q, u_nom, [ball])
    rec.log(t, robot, q, result, [ball], u_nom=u_nom)
    closest = min(closest, min(result.link_distances.values()))
    q = robot.integrate(q, result.u, 0.01)
rec.close()
print(f"wrote {args.rrd}: {args.steps} steps, closest link-ball distance {closest:.3f} m (at the belief mean)")
