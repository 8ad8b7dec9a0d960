"""Every error wbsafe raises derives from :class:`WbsafeError`.

Messages say what was expected and what came, so a user can fix the input without
reading wbsafe's source.
"""

from __future__ import annotations


class WbsafeError(Exception):
    """Base class of every error raised by wbsafe."""


class RobotLoadError(WbsafeError):
    """A URDF, SRDF, mesh or robot spec could not be read or is unusable."""


class UnknownRobotError(RobotLoadError):
    """``Robot.load(name)`` was given a name with no spec in ``robots/``."""


class UnknownFrameError(WbsafeError):
    """A frame or link name that the robot model does not contain."""


class ShapeError(WbsafeError, ValueError):
    """An array argument has the wrong shape."""


class NonFiniteError(WbsafeError, ValueError):
    """An array argument contains NaN or inf."""


class CovarianceError(WbsafeError, ValueError):
    """A covariance matrix is not symmetric positive semi-definite."""


class ParameterError(WbsafeError, ValueError):
    """A scalar parameter is outside its valid range (e.g. ``eps`` not in (0, 1))."""


class ConfigError(WbsafeError):
    """A robot spec or scenario file is malformed: names the file, the key and the problem."""


class SolverError(WbsafeError):
    """A solver backend is unavailable or failed in a way the filter cannot recover from."""


class MissingExtraError(WbsafeError, ImportError):
    """An optional dependency is not installed; the message names the pip extra."""


class NotInitialisedError(WbsafeError, RuntimeError):
    """An :class:`~wbsafe.estimation.ObstacleTracker` has no belief yet: it was asked to
    predict or for its belief before its first finite measurement."""
