"""Vectorised capsule distances, witness points and point Jacobians.

All pairs of one control step are computed in one pass of numpy, because a per-pair call
into Coal costs about 2 µs of Python overhead each and a step may have a hundred pairs.
Coal remains the reference: the tests check these closed forms against
``coal.distance`` on capsules and spheres, and the robot's true collision geometry
(meshes) is queried through Coal (:meth:`wbsafe.Robot.true_distances`).

Conventions: world frame, metres; ``J`` maps joint velocities ``u`` (nv,) to the world
velocity of a point held fixed on the link (3 x nv, world-aligned).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_EPS = 1e-12


def closest_points_on_segments(points: FloatArray, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Closest point of each segment ``[a_i, b_i]`` to ``points_i``.

    Args:
        points: (P, 3) query points.
        a, b: (P, 3) segment end points.

    Returns:
        ``(p, t)``: closest points (P, 3) and their parameters ``t`` in [0, 1] (P,).
    """
    ab = b - a
    denom = np.einsum("ij,ij->i", ab, ab)
    t = np.einsum("ij,ij->i", points - a, ab) / np.maximum(denom, _EPS)
    t = np.where(denom > _EPS, np.clip(t, 0.0, 1.0), 0.0)
    return a + t[:, None] * ab, t


def closest_points_between_segments(
    a1: FloatArray, b1: FloatArray, a2: FloatArray, b2: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Closest points of segment pairs ``[a1_i, b1_i]`` and ``[a2_i, b2_i]`` (all (S, 3)).

    Minimises ``||a1 + s d1 - a2 - t d2||`` over ``s, t`` in [0, 1] (the clamped normal
    equations, with degenerate and parallel segments handled). Returns ``(p1, p2)``.
    """
    d1 = b1 - a1
    d2 = b2 - a2
    r = a1 - a2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    seg1 = a > _EPS
    seg2 = e > _EPS
    a_safe = np.where(seg1, a, 1.0)
    e_safe = np.where(seg2, e, 1.0)
    denom = a * e - b * b
    general = denom > _EPS * np.maximum(a * e, _EPS)
    # both proper segments: unconstrained s (0 when parallel), t from s, re-clamp
    s = np.where(general, np.clip((b * f - c * e) / np.where(general, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_safe
    s = np.where(t < 0.0, np.clip(-c / a_safe, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a_safe, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # degenerate segments (points)
    s = np.where(seg1 & ~seg2, np.clip(-c / a_safe, 0.0, 1.0), s)
    t = np.where(seg1 & ~seg2, 0.0, t)
    t = np.where(~seg1 & seg2, np.clip(f / e_safe, 0.0, 1.0), t)
    s = np.where(~seg1, 0.0, s)
    t = np.where(~seg1 & ~seg2, 0.0, t)
    return a1 + s[:, None] * d1, a2 + t[:, None] * d2


def point_jacobians(points: FloatArray, origins: FloatArray, J6: FloatArray) -> FloatArray:
    """Jacobians of points held fixed on their links.

    ``J_p = J_lin - skew(p - o) J_ang`` (note section 1): with the world-aligned joint
    Jacobian ``J6 = [J_lin; J_ang]`` (6 x nv) at the joint origin ``o``.

    Args:
        points: (P, 3) points, world [m].
        origins: (P, 3) joint origins, world [m].
        J6: (P, 6, nv) world-aligned joint Jacobians.

    Returns:
        (P, 3, nv) point Jacobians.
    """
    r = points - origins
    Jl = J6[:, :3, :]
    Ja = J6[:, 3:, :]
    # (omega x r) = -(r x omega): row-wise cross product with each column of J_ang
    cross = np.empty_like(Jl)
    cross[:, 0, :] = Ja[:, 1, :] * r[:, 2, None] - Ja[:, 2, :] * r[:, 1, None]
    cross[:, 1, :] = Ja[:, 2, :] * r[:, 0, None] - Ja[:, 0, :] * r[:, 2, None]
    cross[:, 2, :] = Ja[:, 0, :] * r[:, 1, None] - Ja[:, 1, :] * r[:, 0, None]
    return np.asarray(Jl + cross)


@dataclass(frozen=True)
class ObstaclePairs:
    """Capsule–sphere pairs of one configuration (P pairs).

    Attributes:
        capsule: (P,) capsule index (into ``Robot.capsules``).
        obstacle: (P,) obstacle index (into the centres given).
        distance: (P,) signed surface distance [m] (negative: penetration).
        p: (P, 3) closest point on the capsule's segment to the obstacle centre [m].
        normal: (P, 3) unit vector from the obstacle centre towards ``p``.
        point_link: (P, 3) witness point on the capsule surface [m].
        point_obstacle: (P, 3) witness point on the sphere surface [m].
        d_s: (P,) sum of the capsule and obstacle radii [m].
        J: (P, 3, nv) Jacobian of ``p`` held fixed on its link, world-aligned.
    """

    capsule: IntArray
    obstacle: IntArray
    distance: FloatArray
    p: FloatArray
    normal: FloatArray
    point_link: FloatArray
    point_obstacle: FloatArray
    d_s: FloatArray
    J: FloatArray

    def __len__(self) -> int:
        return len(self.distance)

    def select(self, mask: NDArray[np.bool_] | IntArray) -> ObstaclePairs:
        """A subset of the pairs (boolean mask or index array)."""
        return ObstaclePairs(*(getattr(self, f)[mask] for f in self.__dataclass_fields__))

    def distance_rate(self, u: FloatArray) -> FloatArray:
        """``d/dt distance = n^T J u`` for static obstacles, (P,) [m/s]."""
        return np.asarray(np.einsum("pi,pij,j->p", self.normal, self.J, u))


@dataclass(frozen=True)
class SelfPairs:
    """Capsule–capsule pairs of one configuration (S pairs).

    Attributes:
        pair: (S, 2) capsule indices.
        distance: (S,) signed surface distance [m].
        p1, p2: (S, 3) closest points on the two segments [m].
        normal: (S, 3) unit vector from ``p2`` towards ``p1``.
        J1, J2: (S, 3, nv) Jacobians of ``p1``, ``p2`` held on their links.
        gradient: (S, nv) ``d distance / dq = n^T (J1 - J2)``.
    """

    pair: IntArray
    distance: FloatArray
    p1: FloatArray
    p2: FloatArray
    normal: FloatArray
    J1: FloatArray
    J2: FloatArray
    gradient: FloatArray

    def __len__(self) -> int:
        return len(self.distance)

    def select(self, mask: NDArray[np.bool_] | IntArray) -> SelfPairs:
        """A subset of the pairs (boolean mask or index array)."""
        return SelfPairs(*(getattr(self, f)[mask] for f in self.__dataclass_fields__))


def unit(v: FloatArray, fallback: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Row-wise unit vectors of ``v`` (n, 3) and their norms; zero rows get ``fallback``."""
    norm = np.linalg.norm(v, axis=1)
    fb = np.array([0.0, 0.0, 1.0]) if fallback is None else fallback
    safe = norm > _EPS
    out = np.where(safe[:, None], v / np.where(safe, norm, 1.0)[:, None], fb)
    return out, norm
