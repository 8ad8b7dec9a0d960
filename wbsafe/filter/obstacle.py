"""``Obstacle``: what the safety filter is told about one obstacle."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wbsafe._frozen import assemble
from wbsafe.estimation import Belief
from wbsafe.exceptions import ParameterError

FloatArray = NDArray[np.float64]

__all__ = ["Obstacle"]

@dataclass(frozen=True, eq=False)
class Obstacle:
    """A spherical obstacle with a Gaussian belief over its position and velocity.

    Attributes:
        mean: (6,) mean of (position [m], velocity [m/s]), world frame.
        cov: (6, 6) covariance, symmetric positive semi-definite.
        radius: sphere radius [m], > 0.
    """

    mean: FloatArray
    cov: FloatArray
    radius: float

    def __post_init__(self) -> None:
        belief = Belief(np.asarray(self.mean, dtype=float), np.asarray(self.cov, dtype=float))  # validates
        r = float(self.radius)
        if not (math.isfinite(r) and r > 0):
            raise ParameterError(f"Obstacle radius must be a positive length [m]; got {self.radius!r}")
        object.__setattr__(self, "mean", belief.mean)
        object.__setattr__(self, "cov", belief.cov)
        object.__setattr__(self, "radius", r)
        object.__setattr__(self, "_belief", belief)

    @classmethod
    def from_belief(cls, belief: Belief, radius: float) -> Obstacle:
        """An obstacle of ``radius`` [m] whose state belief is ``belief``.

        The belief was validated when it was made, so only the radius is checked here
        (this runs once per obstacle per control step).
        """
        r = float(radius)
        if not (math.isfinite(r) and r > 0):
            raise ParameterError(f"Obstacle radius must be a positive length [m]; got {radius!r}")
        return assemble(cls, mean=belief.mean, cov=belief.cov, radius=r, _belief=belief)

    @classmethod
    def known(cls, position: ArrayLike, radius: float, velocity: ArrayLike | None = None) -> Obstacle:
        """An obstacle whose state is known exactly (zero covariance)."""
        v = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=float)
        return cls(np.concatenate([np.asarray(position, dtype=float), v]), np.zeros((6, 6)), radius)

    @property
    def belief(self) -> Belief:
        """The belief as a :class:`wbsafe.estimation.Belief`."""
        return self._belief  # type: ignore[attr-defined, no-any-return]

    @property
    def position(self) -> FloatArray:
        """Mean position (3,) [m]."""
        return self.mean[:3]

