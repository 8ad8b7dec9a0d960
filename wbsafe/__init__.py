"""wbsafe: a distributionally robust whole-body safety filter for URDF robot arms.

The public API::

    Robot                       robot model + capsules (Robot.load, Robot.from_urdf)
    ObstacleTracker, Belief     Kalman filter per obstacle and its Gaussian belief
    Obstacle, SafetyFilter      the per-step SOCP filter and its inputs
    FilterResult, FilterStatus  its output
"""

from wbsafe.capsules import Capsule
from wbsafe.estimation import Belief, ObstacleTracker, ObstacleTrackerBank, TrackStatus
from wbsafe.exceptions import WbsafeError
from wbsafe.filter import FilterProblem, FilterResult, FilterStatus, Obstacle, SafetyFilter
from wbsafe.robot import KinematicState, Robot

__version__ = "0.1.0"

__all__ = [
    "Belief",
    "Capsule",
    "FilterProblem",
    "FilterResult",
    "FilterStatus",
    "KinematicState",
    "Obstacle",
    "ObstacleTracker",
    "ObstacleTrackerBank",
    "Robot",
    "SafetyFilter",
    "TrackStatus",
    "WbsafeError",
    "__version__",
]
