"""Fit one capsule per link to the link's own collision geometry.

Containment rule (tested): the capsule contains the convex hull of the link's collision
geometry. For meshes and boxes that hull is spanned by the mesh vertices and the box
corners, which are therefore all inside (to 1e-9 m). Curved primitives (spheres,
cylinders, capsules) are fitted exactly when a link has only one of them; in a union of
several geometries they are represented by circumscribed polytopes, whose hulls contain
them, so containment still holds and the capsule is at most a few per cent larger.

The fit searches the capsule axis over the principal axes of the point set and the link
frame's axes, refines the best by Nelder-Mead, and for each axis chooses the radius and
segment that minimise the capsule volume (minimal enclosing circle of the projection,
then the shortest segment that keeps every point inside).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Containment tolerance [m]: a point counts as inside a capsule if its distance to the
#: segment is at most ``radius + CONTAINMENT_TOL``.
CONTAINMENT_TOL = 1e-9


@dataclass(frozen=True)
class Capsule:
    """A capsule attached to a link: the points within ``radius`` of segment ``[a, b]``.

    Attributes:
        link: name of the URDF link (a Pinocchio frame) the capsule is fixed to.
        a: (3,) first segment end point in the link frame [m].
        b: (3,) second segment end point in the link frame [m].
        radius: capsule radius [m], > 0.
    """

    link: str
    a: FloatArray
    b: FloatArray
    radius: float

    @property
    def length(self) -> float:
        """Segment length ``||b - a||`` [m]."""
        return float(np.linalg.norm(self.b - self.a))

    @property
    def volume(self) -> float:
        """Capsule volume [m^3]: cylinder plus one sphere."""
        r = self.radius
        return math.pi * r * r * self.length + 4.0 / 3.0 * math.pi * r**3

    def distance_to_segment(self, points: FloatArray) -> FloatArray:
        """Distance of each of ``points`` (n, 3), link frame, to the segment [m]."""
        return _point_segment_distance(np.atleast_2d(points), self.a, self.b)

    def contains(self, points: FloatArray, tol: float = CONTAINMENT_TOL) -> bool:
        """True if every point (n, 3), link frame, lies inside the capsule."""
        return bool(np.all(self.distance_to_segment(points) <= self.radius + tol))


def _point_segment_distance(points: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    ab = b - a
    denom = float(ab @ ab)
    if denom <= 0.0:
        return np.asarray(np.linalg.norm(points - a, axis=1))
    t = np.clip((points - a) @ ab / denom, 0.0, 1.0)
    return np.asarray(np.linalg.norm(points - (a + t[:, None] * ab), axis=1))


# ---------------------------------------------------------------------------- primitives
@functools.lru_cache(maxsize=1)
def _unit_circumscribed_sphere_points() -> FloatArray:
    """Vertices of a polytope whose hull contains the unit sphere (a scaled icosphere)."""
    from scipy.spatial import ConvexHull  # here: scipy takes 0.3 s to import

    t = (1.0 + 5.0**0.5) / 2.0
    verts = [
        (-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0),
        (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
        (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1),
    ]  # fmt: skip
    v = np.array(verts, dtype=float)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    hull = ConvexHull(v)
    # subdivide once: add normalised edge midpoints, then recompute the hull
    mids = []
    for simplex in hull.simplices:
        for i in range(3):
            m = v[simplex[i]] + v[simplex[(i + 1) % 3]]
            mids.append(m / np.linalg.norm(m))
    v = np.unique(np.round(np.vstack([v, mids]), 12), axis=0)
    hull = ConvexHull(v)
    # inradius = smallest distance from the centre to a facet plane; scale it to 1
    inradius = float(np.min(-hull.equations[:, 3]))
    return np.asarray(v / inradius)


def sphere_points(center: FloatArray, radius: float) -> FloatArray:
    """Points whose convex hull contains the sphere (``center`` (3,), ``radius`` [m])."""
    return np.asarray(center + radius * _unit_circumscribed_sphere_points())


def cylinder_points(radius: float, length: float, n: int = 32) -> FloatArray:
    """Points (2n, 3) whose hull contains a z-axis cylinder centred at the origin."""
    ang = 2.0 * math.pi * np.arange(n) / n
    rr = radius / math.cos(math.pi / n)  # circumscribed polygon
    ring = np.stack([rr * np.cos(ang), rr * np.sin(ang)], axis=1)
    h = 0.5 * length
    return np.vstack([np.c_[ring, np.full(n, -h)], np.c_[ring, np.full(n, h)]])


def box_points(half_sides: FloatArray) -> FloatArray:
    """The 8 corners (8, 3) of a box centred at the origin with ``half_sides`` (3,) [m]."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return np.asarray(signs * np.asarray(half_sides, dtype=float))


def capsule_points(radius: float, half_length: float) -> FloatArray:
    """Points whose hull contains a z-axis capsule centred at the origin."""
    top = sphere_points(np.array([0.0, 0.0, half_length]), radius)
    bottom = sphere_points(np.array([0.0, 0.0, -half_length]), radius)
    return np.vstack([top, bottom])


def fit_cylinder_exact(radius: float, length: float) -> tuple[FloatArray, FloatArray, float]:
    """Smallest z-axis capsule containing a z-axis cylinder centred at the origin.

    A capsule of radius ``rho >= radius`` contains the cylinder iff its half segment
    ``h >= length/2 - sqrt(rho^2 - radius^2)``; the volume is minimised over ``rho``.
    Returns ``(a, b, rho)`` in the cylinder frame.
    """
    half = 0.5 * length

    def seg_half(rho: float) -> float:
        return max(0.0, half - math.sqrt(max(rho * rho - radius * radius, 0.0)))

    def vol(rho: float) -> float:
        return math.pi * rho * rho * 2.0 * seg_half(rho) + 4.0 / 3.0 * math.pi * rho**3

    grid = np.linspace(radius, math.hypot(radius, half), 401)
    rho = float(min(grid, key=vol))
    h = seg_half(rho)
    return np.array([0.0, 0.0, -h]), np.array([0.0, 0.0, h]), rho


# ---------------------------------------------------------------------------- the fit
def _circumcircle(p: FloatArray, q: FloatArray, r: FloatArray) -> tuple[FloatArray, float] | None:
    ax, ay = p
    bx, by = q
    cx, cy = r
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    if abs(d) < 1e-18:
        return None
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    centre = np.array([ux, uy])
    return centre, float(np.linalg.norm(p - centre))


def min_enclosing_circle(points: FloatArray) -> tuple[FloatArray, float]:
    """Smallest circle containing 2-D ``points`` (n, 2): Welzl's incremental algorithm.

    The point order is shuffled with a fixed seed, so the result is deterministic.
    Returns ``(centre (2,), radius)``; the radius is padded by 1e-12 relative.
    """
    from scipy.spatial import ConvexHull, QhullError  # here: scipy takes 0.3 s to import

    pts = np.asarray(points, dtype=float)
    if len(pts) >= 4:
        try:
            pts = pts[ConvexHull(pts).vertices]
        except QhullError:  # collinear or repeated points: keep them all
            pass
    pts = pts[np.random.default_rng(0).permutation(len(pts))]

    def inside(c: FloatArray, r: float, x: FloatArray) -> bool:
        return float(np.linalg.norm(x - c)) <= r * (1.0 + 1e-12) + 1e-15

    c, r = pts[0].copy(), 0.0
    for i in range(1, len(pts)):
        if inside(c, r, pts[i]):
            continue
        c, r = pts[i].copy(), 0.0
        for j in range(i):
            if inside(c, r, pts[j]):
                continue
            c, r = 0.5 * (pts[i] + pts[j]), 0.5 * float(np.linalg.norm(pts[i] - pts[j]))
            for k in range(j):
                if inside(c, r, pts[k]):
                    continue
                cc = _circumcircle(pts[i], pts[j], pts[k])
                if cc is None:  # collinear: the farthest pair spans the circle
                    trio = [pts[i], pts[j], pts[k]]
                    best = max(
                        ((u, v) for u in trio for v in trio),
                        key=lambda uv: float(np.linalg.norm(uv[0] - uv[1])),
                    )
                    c = 0.5 * (best[0] + best[1])
                    r = 0.5 * float(np.linalg.norm(best[0] - best[1]))
                else:
                    c, r = cc
    return c, r * (1.0 + 1e-12)


def _basis(axis: FloatArray) -> tuple[FloatArray, FloatArray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return np.asarray(e1, dtype=float), np.asarray(np.cross(axis, e1), dtype=float)


_RADIUS_FACTORS = np.linspace(1.0, 1.6, 61)


def _fit_along_axis(points: FloatArray, axis: FloatArray) -> tuple[float, FloatArray, FloatArray, float]:
    """Best capsule with the given axis direction: ``(volume, a, b, radius)``."""
    axis = axis / np.linalg.norm(axis)
    e1, e2 = _basis(axis)
    planar = np.stack([points @ e1, points @ e2], axis=1)
    t = points @ axis
    centre, r0 = min_enclosing_circle(planar)
    s = np.linalg.norm(planar - centre, axis=1)
    radii = np.maximum(r0 * _RADIUS_FACTORS, 1e-9)  # (R,)
    w = np.sqrt(np.maximum(radii[:, None] ** 2 - s[None, :] ** 2, 0.0))  # (R, n)
    t_lo = np.min(t[None, :] + w, axis=1)  # segment start: every point's window reached
    t_hi = np.max(t[None, :] - w, axis=1)
    length = np.maximum(t_hi - t_lo, 0.0)
    vol = math.pi * radii**2 * length + 4.0 / 3.0 * math.pi * radii**3
    i = int(np.argmin(vol))
    lo, hi = float(t_lo[i]), float(t_hi[i])
    if hi < lo:  # the windows overlap: a sphere, centred anywhere in the overlap
        lo = hi = 0.5 * (lo + hi)
    base = centre[0] * e1 + centre[1] * e2
    return float(vol[i]), base + lo * axis, base + hi * axis, float(radii[i])


def fit_capsule_to_points(points: FloatArray, link: str = "") -> Capsule:
    """Smallest-volume capsule (found by search) containing all ``points`` (n, 3) [m].

    Every input point is inside the result (``Capsule.contains``): the segment is chosen
    per axis so that each point is within the radius, and the radius is padded by
    ``CONTAINMENT_TOL``.
    """
    from scipy.optimize import minimize  # here: scipy takes 0.3 s to import
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"points must have shape (n, 3) with n >= 1, got {pts.shape}")
    if len(pts) >= 5:
        try:
            pts = pts[ConvexHull(pts).vertices]
        except QhullError:  # flat or degenerate geometry: keep every point
            pass
    centred = pts - pts.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    candidates = [*vt, *np.eye(3)]
    volumes = [_fit_along_axis(pts, ax)[0] for ax in candidates]
    best_axis = candidates[int(np.argmin(volumes))]
    e1, e2 = _basis(best_axis / np.linalg.norm(best_axis))

    def cost(angles: FloatArray) -> float:
        return _fit_along_axis(pts, best_axis + angles[0] * e1 + angles[1] * e2)[0]

    res = minimize(
        cost,
        np.zeros(2),
        method="Nelder-Mead",
        options={
            "xatol": 1e-4,
            "fatol": 1e-12,
            "maxfev": 80,
            "initial_simplex": [[0.0, 0.0], [0.05, 0.0], [0.0, 0.05]],
        },
    )
    axis = best_axis + res.x[0] * e1 + res.x[1] * e2 if res.fun < min(volumes) else best_axis
    _, a, b, radius = _fit_along_axis(pts, axis)
    capsule = Capsule(link, a, b, radius + CONTAINMENT_TOL)
    # guard against round-off in the window arithmetic: grow until every point is inside
    excess = float(np.max(capsule.distance_to_segment(points) - capsule.radius))
    if excess > 0.0:
        capsule = Capsule(link, a, b, capsule.radius + excess + CONTAINMENT_TOL)
    return capsule


@dataclass(frozen=True)
class LinkGeometry:
    """A link's collision geometry in its own frame, as fitted input.

    Attributes:
        points: (n, 3) points whose convex hull contains the geometry [m], link frame.
        exact: a capsule that is an exact fit (a single sphere, capsule or cylinder), or None.
        mesh_vertices: (k, 3) the true mesh vertices and box corners only (for reports and
            containment tests: curved primitives are not included).
    """

    points: FloatArray
    exact: Capsule | None
    mesh_vertices: FloatArray


def fit_link_capsule(link: str, geometry: LinkGeometry) -> Capsule:
    """The capsule of one link: the exact fit if there is one, else the search above."""
    if geometry.exact is not None:
        return Capsule(link, geometry.exact.a, geometry.exact.b, geometry.exact.radius)
    return fit_capsule_to_points(geometry.points, link)


def convex_hull_volume(points: FloatArray) -> float:
    """Volume of the convex hull of ``points`` (n, 3) [m^3]; 0 for degenerate sets."""
    from scipy.spatial import ConvexHull, QhullError  # here: scipy takes 0.3 s to import

    try:
        return float(ConvexHull(points).volume)
    except (QhullError, ValueError):
        return 0.0
