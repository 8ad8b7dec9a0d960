"""Sensor model: noisy, sometimes missing, late or stuck position measurements of obstacles.

:class:`PositionSensor` measures the centres of ``n`` obstacles at ``rate`` [Hz] while the
controller runs at ``1 / control_dt``. At each sensor tick ``n`` (the control steps ``k``
where ``floor(k control_dt rate)`` increases; ``k = 0`` is a tick), per obstacle:

1. ``y = x + noise_std z``, ``z ~ N(0, I3)``;
2. with probability ``outlier_prob``: ``y += outlier_magnitude noise_std e`` for a random
   unit vector ``e`` (the magnitude is in sigmas);
3. with probability ``dropout_prob`` the reading is lost;
4. the reading delivered at tick ``n`` is the one taken at tick ``n - latency`` (latency
   in sensor periods; nothing is delivered during the first ``latency`` ticks), and it
   is delivered as if it were fresh: the tracker is not told it is old;
5. while the sensor is frozen (ticks at times ``freeze_after <= t < freeze_after +
   freeze_duration``) it delivers its last delivered reading again, every tick.

Between ticks, and for lost readings, the row is NaN ("no measurement": the tracker
predicts only). The random numbers of a tick are drawn whatever the settings (always
``z``, a uniform for the outlier, a direction and a uniform for the dropout), so the same
seed gives the same noise sequence at every ``noise_std`` and probability.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wbsafe.exceptions import ParameterError, ShapeError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = ["PositionSensor", "SensorReading"]

#: rounding guard for the tick schedule (k dt rate is not exact in floating point)
_TICK_EPS = 1e-9


@dataclass(frozen=True, eq=False)
class SensorReading:
    """What the sensor delivered at one control step.

    Attributes:
        y: (n, 3) measured centres [m]; a NaN row means no measurement of that obstacle.
        tick: whether this control step is a sensor tick.
        outlier: (n,) the reading *taken* at this tick is an outlier.
        dropped: (n,) the reading *taken* at this tick was lost.
        frozen: the sensor is frozen at this tick (``y`` repeats the last delivery).
    """

    y: FloatArray
    tick: bool
    outlier: BoolArray
    dropped: BoolArray
    frozen: bool

    @property
    def delivered(self) -> BoolArray:
        """(n,) rows of ``y`` that hold a measurement."""
        return np.asarray(np.all(np.isfinite(self.y), axis=1))


def _prob(name: str, value: float) -> float:
    v = float(value)
    if not (0.0 <= v <= 1.0):
        raise ParameterError(f"{name} must be a probability in [0, 1], got {value!r}")
    return v


class PositionSensor:
    """Position measurements of ``n`` obstacles (see the module docstring).

    Args:
        n: number of obstacles, ``>= 1``.
        control_dt: control period [s], ``> 0``.
        rate: sensor rate [Hz], ``0 < rate <= 1 / control_dt``.
        noise_std: noise standard deviation sigma [m], ``>= 0``.
        dropout_prob: probability that a reading is lost, in [0, 1].
        outlier_prob: probability that a reading is an outlier, in [0, 1].
        outlier_magnitude: outlier displacement [sigmas], ``>= 0``.
        latency: delay of the delivered readings [sensor periods], an integer ``>= 0``.
        freeze_after: time [s] from which the sensor is frozen (None: never).
        freeze_duration: how long it stays frozen [s] (default: for ever).
    """

    def __init__(
        self,
        n: int,
        control_dt: float,
        rate: float,
        noise_std: float,
        *,
        dropout_prob: float = 0.0,
        outlier_prob: float = 0.0,
        outlier_magnitude: float = 5.0,
        latency: int = 0,
        freeze_after: float | None = None,
        freeze_duration: float = math.inf,
    ) -> None:
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ParameterError(f"n (number of obstacles) must be an integer >= 1, got {n!r}")
        self.n = int(n)
        self.control_dt = float(control_dt)
        if not (math.isfinite(self.control_dt) and self.control_dt > 0):
            raise ParameterError(f"control_dt must be a positive time [s], got {control_dt!r}")
        self.rate = float(rate)
        if not (math.isfinite(self.rate) and 0 < self.rate <= 1.0 / self.control_dt * (1 + 1e-9)):
            raise ParameterError(
                f"sensor rate must be in (0, {1.0 / self.control_dt:g}] Hz (at most the control rate), got {rate!r}"
            )
        self.noise_std = float(noise_std)
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ParameterError(f"noise_std must be a non-negative length [m], got {noise_std!r}")
        self.dropout_prob = _prob("dropout_prob", dropout_prob)
        self.outlier_prob = _prob("outlier_prob", outlier_prob)
        self.outlier_magnitude = float(outlier_magnitude)
        if not (math.isfinite(self.outlier_magnitude) and self.outlier_magnitude >= 0):
            raise ParameterError(f"outlier_magnitude must be >= 0 [sigmas], got {outlier_magnitude!r}")
        if isinstance(latency, bool) or int(latency) != latency or latency < 0:
            raise ParameterError(f"latency must be an integer >= 0 [sensor periods], got {latency!r}")
        self.latency = int(latency)
        if freeze_after is not None and not math.isfinite(float(freeze_after)):
            raise ParameterError(f"freeze_after must be a finite time [s] or None, got {freeze_after!r}")
        self.freeze_after = None if freeze_after is None else float(freeze_after)
        self.freeze_duration = float(freeze_duration)
        if not self.freeze_duration >= 0:
            raise ParameterError(f"freeze_duration must be >= 0 [s], got {freeze_duration!r}")
        self.reset()

    def reset(self) -> None:
        """Forget the queue of readings and the last delivery (start of a trial)."""
        self._queue: collections.deque[FloatArray] = collections.deque()
        self._last = np.full((self.n, 3), np.nan)
        self.ticks = 0

    def tick_index(self, k: int) -> int:
        """Index of the sensor period that control step ``k`` falls in."""
        return math.floor(k * self.control_dt * self.rate + _TICK_EPS)

    def is_tick(self, k: int) -> bool:
        """Whether control step ``k`` (>= 0) is a sensor tick."""
        return k == 0 or self.tick_index(k) > self.tick_index(k - 1)

    def frozen_at(self, t: float) -> bool:
        """Whether the sensor is frozen at time ``t`` [s]."""
        return self.freeze_after is not None and self.freeze_after <= t < self.freeze_after + self.freeze_duration

    def measure(self, k: int, positions: ArrayLike, rng: np.random.Generator) -> SensorReading:
        """The reading at control step ``k`` of the true centres ``positions`` (n, 3) [m].

        Call it at every control step, in order (the tick schedule and the latency queue
        depend on it); random numbers are drawn only at ticks.
        """
        X = np.asarray(positions, dtype=float)
        if X.shape != (self.n, 3):
            raise ShapeError(f"positions must have shape ({self.n}, 3), got {X.shape}")
        none = np.zeros(self.n, dtype=bool)
        if not self.is_tick(k):
            return SensorReading(np.full((self.n, 3), np.nan), False, none, none, False)
        self.ticks += 1
        z = rng.standard_normal((self.n, 3))
        u_out = rng.random(self.n)
        e = rng.standard_normal((self.n, 3))
        u_drop = rng.random(self.n)
        sigma = self.noise_std
        y = X + sigma * z
        outlier = u_out < self.outlier_prob
        if outlier.any():
            e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-12)
            y[outlier] += self.outlier_magnitude * sigma * e[outlier]
        dropped = u_drop < self.dropout_prob
        y[dropped] = np.nan
        self._queue.append(y)
        taken = self._queue.popleft() if len(self._queue) > self.latency else np.full((self.n, 3), np.nan)
        frozen = self.frozen_at(k * self.control_dt)
        if frozen:
            out = self._last.copy()
        else:
            out = taken
            got = np.all(np.isfinite(taken), axis=1)
            self._last[got] = taken[got]
        return SensorReading(out, True, outlier, dropped, frozen)
