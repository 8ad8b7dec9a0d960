"""Simulation: MuJoCo scenes built from the robot's own URDF (and, later, obstacle and sensor models)."""
