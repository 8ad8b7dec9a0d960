"""Your own URDF in a few lines: capsules fitted to its collision meshes, one filtered step.

    python scenarios/own_urdf.py [--urdf PATH] [--ee tool0]

Without --urdf it takes the UR5 URDF that example-robot-data installs (nothing is downloaded).
"""

import argparse
from pathlib import Path

import numpy as np

import wbsafe
from wbsafe.robot_spec import example_robot_data_share

share = example_robot_data_share()
default = share / "example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--urdf", type=Path, default=default, help="URDF file (package:// resolved from its folder)")
ap.add_argument("--ee", default="tool0", help="end-effector frame")
ap.add_argument("--home", type=float, nargs="*", default=[0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0],
                help="home configuration [rad] (default: the UR5's elbow-up pose)")
args = ap.parse_args()

robot = wbsafe.Robot.from_urdf(args.urdf, package_dirs=[share, args.urdf.parent], ee_frame=args.ee,
                               home=args.home or None)
for c in robot.capsules:
    print(f"{c.link:24s} radius {c.radius:.3f} m  length {c.length:.3f} m")
q = robot.home.copy()
ee = robot.frame_placement(q).translation
ball = wbsafe.Obstacle.known(ee + np.array([0.35, 0.0, 0.0]), radius=0.05, velocity=[-0.2, 0.0, 0.0])
safety = wbsafe.SafetyFilter(robot)
result = safety.solve(q, np.zeros(robot.nv), [ball])
speed = np.linalg.norm(result.u)
print(f"{robot.name}: {len(robot.capsules)} capsules, status {result.status}, |u| = {speed:.3f} rad/s")
