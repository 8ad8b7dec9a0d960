"""The two ways a trial moves the robot, behind one small interface (:class:`Simulator`).

* :class:`KinematicSimulator` (mode ``"kinematic"``): the commanded joint velocity is the
  joint velocity, ``q <- integrate(q, u dt)`` (``pin.integrate``), ``u`` clipped to the
  speed limits and ``q`` to the position limits. Exact for the filter's model, fast:
  for sweeps.
* :class:`MujocoSimulator` (mode ``"mujoco"``): the MuJoCo scene of
  :mod:`wbsafe.sim.mujoco_scene` (velocity servos, gravity compensated, obstacles as
  mocap spheres that do not push the robot), ``n_substeps`` physics steps per control step.

Neither draws random numbers: the obstacle and sensor streams of a trial do not depend on
the mode.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from wbsafe.exceptions import ParameterError
from wbsafe.robot import Robot, as_vector

FloatArray = NDArray[np.float64]

SimMode = Literal["kinematic", "mujoco"]
SIM_MODES: tuple[str, ...] = ("kinematic", "mujoco")

__all__ = ["SIM_MODES", "KinematicSimulator", "MujocoSimulator", "SimMode", "Simulator", "make_simulator"]


@runtime_checkable
class Simulator(Protocol):
    """What a trial needs from a simulator."""

    robot: Robot
    dt: float

    def reset(self, q: ArrayLike) -> None:
        """Set the configuration ``q`` (nq,) at rest, time 0."""

    def get_q(self) -> FloatArray:
        """The configuration (nq,)."""

    def step(self, u: ArrayLike) -> None:
        """Apply the joint velocity command ``u`` (nv,) [rad/s] for one control period."""

    def set_obstacles(self, centres: ArrayLike) -> None:
        """Place the obstacle spheres (m, 3) [m] (for scenes that show them)."""


class KinematicSimulator:
    """``q <- pin.integrate(model, q, clip(u) dt)``, then ``q`` clipped to the joint limits.

    Args:
        robot: the robot.
        dt: control period [s].
    """

    def __init__(self, robot: Robot, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ParameterError(f"dt must be a positive time [s], got {dt!r}")
        self.robot = robot
        self.dt = float(dt)
        self.time = 0.0
        # 1-dof joints with finite position limits (continuous joints have none)
        iq = [robot.model.joints[j].idx_q for j in range(1, robot.model.njoints) if robot.model.joints[j].nq == 1]
        self._iq = np.array(iq, dtype=np.int64)
        lo, hi = robot.lower[self._iq], robot.upper[self._iq]
        self._lo = np.where(np.isfinite(lo), lo, -np.inf)
        self._hi = np.where(np.isfinite(hi), hi, np.inf)
        self._q = np.array(robot.home, dtype=float)

    def reset(self, q: ArrayLike) -> None:
        self._q = np.array(self.robot.check_q(q), dtype=float)
        self.time = 0.0

    def get_q(self) -> FloatArray:
        return self._q.copy()

    def step(self, u: ArrayLike) -> None:
        vl = self.robot.velocity_limit
        uv = np.clip(as_vector(u, self.robot.nv, "u (joint velocity command)"), -vl, vl)
        q = pin.integrate(self.robot.model, self._q, uv * self.dt)
        q[self._iq] = np.clip(q[self._iq], self._lo, self._hi)
        self._q = np.asarray(q, dtype=float)
        self.time += self.dt

    def set_obstacles(self, centres: ArrayLike) -> None:
        """Nothing to show in this mode."""

    def __repr__(self) -> str:
        return f"KinematicSimulator({self.robot.name!r}, dt={self.dt})"


class MujocoSimulator:
    """The MuJoCo scene with velocity servos, stepped ``n_substeps`` times per control period.

    Args:
        robot: the robot.
        dt: control period [s].
        obstacle_radii: (m,) radii of the mocap spheres [m].
        timestep: largest physics step [s]; the actual one is ``dt / n_substeps`` with
            ``n_substeps = ceil(dt / timestep)``, so control periods line up with physics.
        kv: servo gain [N m s/rad] (see :func:`~wbsafe.sim.mujoco_scene.build_scene`).
    """

    def __init__(
        self,
        robot: Robot,
        dt: float,
        obstacle_radii: Sequence[float] | FloatArray = (),
        *,
        timestep: float = 0.002,
        kv: float = 200.0,
    ) -> None:
        from wbsafe.sim.mujoco_scene import build_scene

        if not (math.isfinite(dt) and dt > 0):
            raise ParameterError(f"dt must be a positive time [s], got {dt!r}")
        if not (math.isfinite(timestep) and timestep > 0):
            raise ParameterError(f"timestep must be a positive time [s], got {timestep!r}")
        self.robot = robot
        self.dt = float(dt)
        self.n_substeps = max(1, math.ceil(self.dt / timestep - 1e-9))
        self.scene = build_scene(robot, obstacle_radii, timestep=self.dt / self.n_substeps, actuation="velocity", kv=kv)

    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return self.scene.time

    def reset(self, q: ArrayLike) -> None:
        self.scene.reset(q)

    def get_q(self) -> FloatArray:
        return self.scene.get_q()

    def get_v(self) -> FloatArray:
        """Joint velocities (nv,) [rad/s]."""
        return self.scene.get_v()

    def step(self, u: ArrayLike) -> None:
        self.scene.step(u, self.n_substeps)

    def set_obstacles(self, centres: ArrayLike) -> None:
        if self.scene.n_obstacles:
            self.scene.set_obstacles(centres)

    def __repr__(self) -> str:
        return f"MujocoSimulator({self.robot.name!r}, dt={self.dt}, n_substeps={self.n_substeps})"


def make_simulator(mode: str, robot: Robot, dt: float, obstacle_radii: Any = (), **kwargs: Any) -> Simulator:
    """The simulator of ``mode`` (``"kinematic"`` or ``"mujoco"``); ``kwargs`` go to :class:`MujocoSimulator`."""
    if mode == "kinematic":
        return KinematicSimulator(robot, dt)
    if mode == "mujoco":
        return MujocoSimulator(robot, dt, obstacle_radii, **kwargs)
    raise ParameterError(f"unknown simulation mode {mode!r}; expected one of {list(SIM_MODES)}")
