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

__all__ = ["CameraReading", "CameraSensor", "PositionSensor", "SensorReading"]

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
        z, u_out, e, u_drop = self._tick_draws(rng)
        sigma = self.noise_std
        y = X + sigma * z
        outlier = u_out < self.outlier_prob
        if outlier.any():
            e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-12)
            y[outlier] += self.outlier_magnitude * sigma * e[outlier]
        dropped = u_drop < self.dropout_prob
        y[dropped] = np.nan
        out, frozen = self._deliver(k, y)
        return SensorReading(out, True, outlier, dropped, frozen)

    def _tick_draws(self, rng: np.random.Generator) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The draws of every tick, whatever the settings (module docstring): noise ``z``
        (n, 3), outlier uniforms (n,), outlier directions (n, 3), dropout uniforms (n,)."""
        return (rng.standard_normal((self.n, 3)), rng.random(self.n), rng.standard_normal((self.n, 3)),
                rng.random(self.n))

    def _deliver(self, k: int, taken_now: FloatArray) -> tuple[FloatArray, bool]:
        """Steps 4-5 of the module docstring for the rows taken at tick ``k`` (n, c): the
        rows delivered now (``latency`` ticks old, or the last delivery while frozen) and
        whether the sensor is frozen. A row with a NaN is "nothing delivered"."""
        self._queue.append(taken_now)
        taken = (self._queue.popleft() if len(self._queue) > self.latency
                 else np.full(taken_now.shape, np.nan))
        frozen = self.frozen_at(k * self.control_dt)
        if frozen:
            return self._last.copy(), True
        got = np.all(np.isfinite(taken), axis=1)
        self._last[got] = taken[got]
        return taken, False


@dataclass(frozen=True, eq=False)
class CameraReading(SensorReading):
    """A camera's reading: :class:`SensorReading` plus what the tracker is told and why
    readings were lost.

    Attributes:
        R: (n, 3, 3) the stated covariance of each delivered reading [m^2] (the range model
            only: the per-obstacle scale and the bursts are not known to the tracker); NaN
            rows where nothing was delivered.
        out_of_view: (n,) outside the field of view or the depth range at this tick.
        occluded: (n,) the line of sight to the centre crosses a robot capsule.
        noise_scale: (n,) the true noise scale at this tick (per-obstacle scale times burst).
    """

    R: FloatArray
    out_of_view: BoolArray
    occluded: BoolArray
    noise_scale: FloatArray


class CameraSensor(PositionSensor):
    """A depth camera (stereo or RGB-D) measuring obstacle centres.

    Noise model (``docs/maths.md``, "The camera"): at range ``rho = ||x - c||`` from the
    camera centre ``c``, along the viewing ray ``d = (x - c) / rho``,

        lateral std  sigma_lat(rho) = s_j b_j(t) noise_std (rho / ref_range),
        depth std    sigma_dep(rho) = s_j b_j(t) depth_ratio noise_std (rho / ref_range)^2,

    the usual growth for triangulating depth sensors: disparity is measured with a
    constant pixel error, so the depth error grows with the square of the range and the
    lateral (pixel) error linearly. ``noise_std`` [m] is the lateral std at ``ref_range``
    (default 1 m) and ``depth_ratio`` the depth/lateral ratio there (default 4).
    ``s_j`` is the obstacle's own noise scale (log-normal with log-std ``spread``, drawn at
    the first tick: texture, size and material differ between obstacles) and ``b_j(t)`` a
    burst factor, ``burst_factor`` while a burst lasts (motion blur, glare): a burst starts
    at a tick with probability ``burst_prob`` and ends with probability ``period /
    burst_duration``. The reading's stated covariance ``R = sigma_lat0^2 (I - d d^T) +
    sigma_dep0^2 d d^T`` uses the range model at the measured point, without ``s_j`` and
    ``b_j``, as a camera driver would report it.

    A reading is lost when the centre is outside the field of view ``fov`` (horizontal,
    vertical [deg]) of a camera at ``position`` looking at ``target`` (image up along +z
    of the world unless the view is vertical), outside ``[min_range, max_range]``, or when
    the segment from the camera to the centre crosses one of the robot's capsules
    (``capsules=(a, b, radius)`` given to :meth:`measure`; ``occlusion=False`` turns this
    off). Dropouts, outliers, latency and freezes work as in :class:`PositionSensor`.

    The random numbers of a tick are drawn whatever the settings, so a camera sweep over
    ``noise_std`` meets the same draws at every level.
    """

    def __init__(
        self,
        n: int,
        control_dt: float,
        rate: float,
        noise_std: float,
        *,
        position: ArrayLike,
        target: ArrayLike,
        fov: tuple[float, float] = (70.0, 55.0),
        depth_ratio: float = 4.0,
        ref_range: float = 1.0,
        min_range: float = 0.2,
        max_range: float = 5.0,
        spread: float = 0.0,
        burst_prob: float = 0.0,
        burst_duration: float = 0.5,
        burst_factor: float = 3.0,
        occlusion: bool = True,
        **position_sensor: object,
    ) -> None:
        super().__init__(n, control_dt, rate, noise_std, **position_sensor)  # type: ignore[arg-type]
        self.position = np.asarray(position, dtype=float).reshape(3)
        tgt = np.asarray(target, dtype=float).reshape(3)
        fwd = tgt - self.position
        if not (np.all(np.isfinite(fwd)) and np.linalg.norm(fwd) > 1e-9):
            raise ParameterError("camera target must differ from the camera position")
        fwd /= np.linalg.norm(fwd)
        up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        right = np.cross(fwd, up)
        right /= np.linalg.norm(right)
        self.axes = np.array([right, np.cross(right, fwd), fwd])  # rows: image x, image y, optical axis
        h, v = (float(x) for x in fov)
        if not (0 < h < 180 and 0 < v < 180):
            raise ParameterError(f"fov must be two angles in (0, 180) degrees; got {fov!r}")
        self.tan_half = np.tan(np.radians([h / 2.0, v / 2.0]))
        for name, val in (("depth_ratio", depth_ratio), ("ref_range", ref_range), ("burst_duration", burst_duration),
                          ("burst_factor", burst_factor)):
            if not (math.isfinite(float(val)) and float(val) > 0):
                raise ParameterError(f"{name} must be a positive number; got {val!r}")
        if not (0 <= float(min_range) < float(max_range)):
            raise ParameterError(f"need 0 <= min_range < max_range [m]; got {min_range!r}, {max_range!r}")
        if not (math.isfinite(float(spread)) and float(spread) >= 0):
            raise ParameterError(f"spread must be >= 0 (log-std of the per-obstacle noise scale); got {spread!r}")
        self.depth_ratio, self.ref_range = float(depth_ratio), float(ref_range)
        self.min_range, self.max_range = float(min_range), float(max_range)
        self.spread = float(spread)
        self.burst_prob = _prob("burst_prob", burst_prob)
        self.burst_exit = min(1.0, (1.0 / self.rate) / float(burst_duration))
        self.burst_factor = float(burst_factor)
        self.occlusion = bool(occlusion)

    def reset(self) -> None:
        """Forget the queue, the last delivery, the obstacles' noise scales and the bursts."""
        super().reset()
        self._last = np.full((self.n, 12), np.nan)  # a delivery is the reading and its R
        self._scale: FloatArray | None = None
        self._burst = np.zeros(self.n, dtype=bool)

    def stated_cov(self, x: FloatArray) -> FloatArray:
        """(n, 3, 3) covariance the camera reports for centres ``x`` (n, 3) [m^2]."""
        ray = x - self.position
        rho = np.linalg.norm(ray, axis=1)
        d = ray / np.maximum(rho, 1e-12)[:, None]
        lat = self.noise_std * rho / self.ref_range
        dep = self.depth_ratio * self.noise_std * (rho / self.ref_range) ** 2
        dd = np.einsum("ni,nj->nij", d, d)
        return np.asarray(lat[:, None, None] ** 2 * (np.eye(3) - dd) + dep[:, None, None] ** 2 * dd)

    def visible(self, x: FloatArray) -> BoolArray:
        """(n,) centres inside the field of view and the depth range."""
        local = (x - self.position) @ self.axes.T
        depth = local[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inside = ((np.abs(local[:, 0]) <= self.tan_half[0] * depth)
                      & (np.abs(local[:, 1]) <= self.tan_half[1] * depth))
        rho = np.linalg.norm(x - self.position, axis=1)
        return np.asarray(inside & (depth > 0) & (rho >= self.min_range) & (rho <= self.max_range))

    def blocked(self, x: FloatArray, capsules: tuple[FloatArray, FloatArray, FloatArray] | None) -> BoolArray:
        """(n,) lines of sight from the camera to ``x`` that cross a capsule ``(a, b, radius)``."""
        if capsules is None or not self.occlusion:
            return np.zeros(self.n, dtype=bool)
        from wbsafe.geometry import segment_pairs

        a, b, radius = capsules
        K = a.shape[0]
        A = np.vstack([a, np.repeat(self.position[None], self.n, axis=0)])
        B = np.vstack([b, x])
        rad = np.concatenate([radius, np.zeros(self.n)])
        reach = 0.5 * np.linalg.norm(B - A, axis=1) + rad
        pairs = np.array([(K + j, k) for j in range(self.n) for k in range(K)], dtype=np.int64).reshape(-1, 2)
        rows, _p1, _p2, dist, _nrm = segment_pairs(A, B, rad, pairs, reach, 0.0)
        out = np.zeros(self.n, dtype=bool)
        out[pairs[rows[dist <= 0.0], 0] - K] = True
        return out

    def measure(  # type: ignore[override]
        self, k: int, positions: ArrayLike, rng: np.random.Generator,
        capsules: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    ) -> CameraReading:
        """The reading at control step ``k`` of the true centres ``positions`` (n, 3) [m];
        ``capsules`` = the robot's capsule ends ``a``, ``b`` (K, 3) and radii (K,) now."""
        X = np.asarray(positions, dtype=float)
        if X.shape != (self.n, 3):
            raise ShapeError(f"positions must have shape ({self.n}, 3), got {X.shape}")
        none = np.zeros(self.n, dtype=bool)
        nan_R = np.full((self.n, 3, 3), np.nan)
        if not self.is_tick(k):
            return CameraReading(np.full((self.n, 3), np.nan), False, none, none, False, nan_R, none, none,
                                 np.full(self.n, np.nan))
        self.ticks += 1
        z, u_out, e, u_drop = self._tick_draws(rng)
        g_scale = rng.standard_normal(self.n)
        u_burst = rng.random(self.n)
        if self._scale is None:
            self._scale = np.exp(self.spread * g_scale)
        self._burst = np.where(self._burst, u_burst >= self.burst_exit, u_burst < self.burst_prob)
        scale = self._scale * np.where(self._burst, self.burst_factor, 1.0)
        ray = X - self.position
        rho = np.linalg.norm(ray, axis=1)
        d = ray / np.maximum(rho, 1e-12)[:, None]
        lat = scale * self.noise_std * rho / self.ref_range
        dep = scale * self.depth_ratio * self.noise_std * (rho / self.ref_range) ** 2
        # noise: the depth component along d, the lateral ones across it
        along = np.sum(z * d, axis=1)
        y = X + lat[:, None] * (z - along[:, None] * d) + dep[:, None] * along[:, None] * d
        outlier = u_out < self.outlier_prob
        if outlier.any():
            e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-12)
            y[outlier] += self.outlier_magnitude * (lat[outlier, None] + dep[outlier, None]) * e[outlier]
        out_of_view = ~self.visible(X)
        occluded = self.blocked(X, capsules) & ~out_of_view
        dropped = (u_drop < self.dropout_prob) | out_of_view | occluded
        R = self.stated_cov(y)  # from what the camera measured: it does not know the true range
        y[dropped] = np.nan
        R[dropped] = np.nan
        out, frozen = self._deliver(k, np.concatenate([y, R.reshape(self.n, 9)], axis=1))  # a reading and its R
        return CameraReading(out[:, :3].copy(), True, outlier, dropped, frozen, out[:, 3:].reshape(self.n, 3, 3).copy(),
                             out_of_view, occluded, scale)
