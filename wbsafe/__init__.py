"""wbsafe: a distributionally robust whole-body safety filter for URDF robot arms.

The public API::

    Robot                       robot model + capsules (Robot.load, Robot.from_urdf)
    ObstacleTracker, Belief     Kalman filter per obstacle and its Gaussian belief
    Obstacle, SafetyFilter      the per-step SOCP filter and its inputs
    FilterResult, FilterStatus  its output
    Scenario, load_scenario     experiment setups (TOML); wbsafe.experiments.run_trial runs one
"""

from wbsafe.capsules import Capsule
from wbsafe.estimation import Belief, ObstacleTracker, ObstacleTrackerBank, TrackStatus
from wbsafe.exceptions import WbsafeError
from wbsafe.filter import FilterProblem, FilterResult, FilterStatus, Obstacle, SafetyFilter
from wbsafe.robot import KinematicState, Robot
from wbsafe.scenario import Scenario, load_scenario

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
    "Scenario",
    "TrackStatus",
    "WbsafeError",
    "__version__",
    "load_scenario",
]
