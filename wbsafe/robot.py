"""``Robot``: a URDF arm as a Pinocchio model plus one capsule per link.

One source of truth: the URDF. The Pinocchio model, the capsules (fitted to the URDF's
own collision geometry) and the true collision geometry used for ground-truth distances
are all built from it here.

One module, longer than most: the robot and its per-configuration kinematics share the
capsule tables, the compiled forward-kinematics tables and the fitted model they are made
from; the capsule fitting itself is :mod:`wbsafe.capsules`, the spec format
:mod:`wbsafe.robot_spec`, reachability :mod:`wbsafe.reach`.
"""

from __future__ import annotations

import functools
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from wbsafe.capsules import (
    Capsule,
    LinkGeometry,
    box_points,
    capsule_points,
    cylinder_points,
    fit_cylinder_exact,
    fit_link_capsule,
    sphere_points,
)
from wbsafe.exceptions import NonFiniteError, RobotLoadError, ShapeError, UnknownFrameError
from wbsafe.geometry import (
    JOINT_PRISMATIC,
    JOINT_REVOLUTE,
    JOINT_REVOLUTE_UNBOUNDED,
    ObstaclePairs,
    SelfPairs,
    capsule_endpoints,
    joint_kinematics,
    joint_placements,
    obstacle_pair_arrays,
    point_jacobians,
    segment_pairs,
    self_pair_arrays,
)
from wbsafe.robot_spec import (
    CapsuleOverride,
    RobotSpec,
    example_robot_data_share,
    read_robot_spec,
    resolve_package_path,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def as_vector(x: Any, n: int, name: str) -> FloatArray:
    """``x`` as a finite float vector of length ``n``, or a clear ShapeError/NonFiniteError."""
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise ShapeError(f"{name} must have shape ({n},), got {arr.shape}")
    # a finite sum implies finite entries (NaN and inf propagate); only an overflowing
    # sum needs the element-wise check (this runs on every control step)
    if not math.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} must be finite, got {arr}")
    return arr


# ------------------------------------------------------------------------------ URDF checks
def _check_urdf(path: Path, package_dirs: list[Path]) -> ET.Element:
    if not path.exists():
        raise RobotLoadError(f"URDF file {path} does not exist")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise RobotLoadError(f"URDF file {path} is not well-formed XML: {e}") from e
    except OSError as e:
        raise RobotLoadError(f"URDF file {path} cannot be read: {e}") from e
    if root.tag != "robot":
        raise RobotLoadError(f"URDF file {path}: expected a <robot> root element, got <{root.tag}>")
    collisions = root.findall("./link/collision")
    if not collisions:
        raise RobotLoadError(
            f"URDF file {path} has no <collision> geometry on any link; wbsafe fits its capsules "
            "to the collision geometry, so the URDF must have some"
        )
    for mesh in root.findall("./link/collision/geometry/mesh"):
        fn = mesh.get("filename", "")
        resolved = resolve_package_path(fn, package_dirs)
        if not resolved.is_absolute():
            resolved = path.parent / resolved
        if not resolved.exists():
            raise RobotLoadError(
                f"URDF file {path}: collision mesh {fn!r} not found (resolved to {resolved}); "
                f"package_dirs were {[str(d) for d in package_dirs]}"
            )
    return root


def _read_srdf_disabled(path: Path) -> set[frozenset[str]]:
    if not path.exists():
        raise RobotLoadError(f"SRDF file {path} does not exist")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise RobotLoadError(f"SRDF file {path} is not well-formed XML: {e}") from e
    return {frozenset((el.get("link1", ""), el.get("link2", ""))) for el in root.iter("disable_collisions")}


# ----------------------------------------------------------------------- link geometry
def _geometry_points(go: Any) -> tuple[FloatArray, FloatArray, Capsule | None]:
    """Hull points, true vertices and an exact capsule (in the geometry's own frame)."""
    g = go.geometry
    if isinstance(g, coal.Sphere):
        c = np.zeros(3)
        return sphere_points(c, g.radius), np.zeros((0, 3)), Capsule("", c, c, float(g.radius))
    if isinstance(g, coal.Capsule):
        h = float(g.halfLength)
        cap = Capsule("", np.array([0.0, 0.0, -h]), np.array([0.0, 0.0, h]), float(g.radius))
        return capsule_points(g.radius, h), np.zeros((0, 3)), cap
    if isinstance(g, coal.Cylinder):
        a, b, rho = fit_cylinder_exact(float(g.radius), 2.0 * float(g.halfLength))
        return cylinder_points(g.radius, 2.0 * g.halfLength), np.zeros((0, 3)), Capsule("", a, b, rho)
    if isinstance(g, coal.Box):
        pts = box_points(np.asarray(g.halfSide))
        return pts, pts, None
    if isinstance(g, coal.BVHModelBase):
        v = np.asarray(g.vertices(), dtype=float)
        return v, v, None
    if isinstance(g, coal.ConvexBase):
        v = np.asarray(g.points(), dtype=float)
        return v, v, None
    raise RobotLoadError(f"collision geometry {go.name!r} has unsupported type {type(g).__name__}")


def _transform_points(M: pin.SE3, pts: FloatArray) -> FloatArray:
    return np.asarray(pts @ M.rotation.T + M.translation)


@functools.lru_cache(maxsize=16)
def _urdf_link_coms(path: Path) -> dict[str, tuple[float, float, float]]:
    """Each link's centre of mass in its own frame, from the URDF's ``<inertial><origin>``."""
    out: dict[str, tuple[float, float, float]] = {}
    for link in ET.parse(path).getroot().findall("./link"):
        origin = link.find("./inertial/origin")
        if origin is not None:
            xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
            out[link.get("name", "")] = (xyz[0], xyz[1], xyz[2])
    return out


@functools.lru_cache(maxsize=64)
def _fit_cached(link: str, points_bytes: bytes, shape: tuple[int, int]) -> Capsule:
    """The capsule fitted to the points, from memory, the disk cache (:mod:`wbsafe.fit_cache`)
    or a fresh fit (then stored)."""
    from wbsafe.fit_cache import cached_fit_key, load_capsule, store_capsule

    pts = np.frombuffer(points_bytes, dtype=float).reshape(shape)
    key = cached_fit_key(link, pts)
    cap = load_capsule(key, link)
    if cap is None:
        cap = fit_link_capsule(link, LinkGeometry(pts, None, pts))
        store_capsule(key, cap)
    return cap


@dataclass(frozen=True)
class CapsuleFit:
    """How a link's capsule was obtained (for reports): ``source`` is 'exact', 'fit' or 'override'."""

    capsule: Capsule
    source: str
    hull_points: FloatArray
    mesh_vertices: FloatArray


# ------------------------------------------------------------------------------ Robot
class Robot:
    """A robot arm: Pinocchio model, capsules and self-collision pairs.

    Build one with :meth:`from_urdf` (any URDF with collision geometry) or :meth:`load`
    (a spec in ``robots/``). Per step, call :meth:`kinematics` once and read
    distances and Jacobians from the returned :class:`KinematicState`.

    Attributes:
        name: robot name.
        model, data: the Pinocchio model and data (joints listed in ``locked_joints`` removed).
        collision_model: Pinocchio geometry model of the URDF's true collision geometry.
        capsules: one :class:`Capsule` per link with collision geometry.
        capsule_fits: per capsule, how it was fitted (for reports and tests).
        self_collision_pairs: (S, 2) capsule index pairs checked for self-collision.
        ee_frame: end-effector frame name.
        home: (nq,) home configuration.
        velocity_limit: (nv,) joint speed limits [rad/s or m/s].
        lower, upper: (nq,) joint position limits.
    """

    def __init__(
        self,
        model: pin.Model,
        collision_model: pin.GeometryModel,
        *,
        name: str,
        urdf_path: Path,
        package_dirs: list[Path],
        ee_frame: str | None,
        home: Sequence[float] | None,
        velocity_limits: Sequence[float] | None,
        srdf_disabled: set[frozenset[str]],
        capsule_overrides: Mapping[str, CapsuleOverride],
        self_collision_disable: Sequence[tuple[str, str]] = (),
        self_collision_enable: Sequence[tuple[str, str]] = (),
    ) -> None:
        self.name = name
        self.model = model
        self._nq, self._nv = int(model.nq), int(model.nv)  # read on every step: no Pinocchio call
        self.data = model.createData()
        self.collision_model = collision_model
        self.collision_data = pin.GeometryData(collision_model)
        self.urdf_path = urdf_path
        self.package_dirs = package_dirs
        self._frame_names = [f.name for f in model.frames]
        self.ee_frame = self._pick_ee_frame(ee_frame)
        self.ee_frame_id = self.frame_id(self.ee_frame)
        self.lower = np.array(model.lowerPositionLimit, dtype=float)
        self.upper = np.array(model.upperPositionLimit, dtype=float)
        q0 = pin.neutral(model) if home is None else as_vector(home, model.nq, "home configuration")
        self.home = np.asarray(q0, dtype=float)
        vl = np.array(model.velocityLimit, dtype=float)
        if velocity_limits is not None:
            vl = as_vector(velocity_limits, model.nv, "velocity_limits")
        if np.any(vl <= 0) or not np.all(np.isfinite(vl)):
            raise RobotLoadError(
                f"{name}: joint speed limits must be positive and finite, got {vl}; "
                "set velocity_limits in the robot spec"
            )
        self.velocity_limit = vl
        self.capsule_fits = self._fit_capsules(capsule_overrides)
        self.capsules = [f.capsule for f in self.capsule_fits]
        self._prepare_capsule_arrays()
        self.self_collision_pairs = self._self_pairs(srdf_disabled, self_collision_disable, self_collision_enable)

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike[str],
        package_dirs: Sequence[str | os.PathLike[str]] | None = None,
        srdf: str | os.PathLike[str] | None = None,
        ee_frame: str | None = None,
        *,
        locked_joints: Mapping[str, float] | None = None,
        home: Sequence[float] | None = None,
        velocity_limits: Sequence[float] | None = None,
        capsule_overrides: Mapping[str, CapsuleOverride] | None = None,
        self_collision_disable: Sequence[tuple[str, str]] = (),
        self_collision_enable: Sequence[tuple[str, str]] = (),
        name: str | None = None,
    ) -> Robot:
        """Build a robot from a URDF file; no hand-written spec needed.

        Args:
            path: URDF file.
            package_dirs: folders that resolve ``package://`` URIs (default: the
                example-robot-data share folder and the URDF's folder).
            srdf: optional SRDF whose ``disable_collisions`` pairs are not checked.
            ee_frame: end-effector frame (default: the last frame of the model).
            locked_joints: joints to remove from the model, at the given values.
            home: home configuration (default: the neutral configuration).
            velocity_limits: (nv,) joint speed limits (default: the URDF's).
            capsule_overrides: per-link capsule replacements.
        """
        path = Path(path)
        dirs = [Path(d) for d in package_dirs] if package_dirs else []
        if not dirs:
            try:
                dirs.append(example_robot_data_share())
            except RobotLoadError:
                pass
            dirs.append(path.parent)
        _check_urdf(path, dirs)
        try:
            model = pin.buildModelFromUrdf(str(path))
            geom = pin.buildGeomFromUrdf(model, str(path), pin.COLLISION, package_dirs=[str(d) for d in dirs])
        except (RuntimeError, ValueError) as e:
            raise RobotLoadError(f"Pinocchio could not build a model from URDF {path}: {e}") from e
        if locked_joints:
            model, geom = cls._lock(model, geom, dict(locked_joints), path)
        disabled = _read_srdf_disabled(Path(srdf)) if srdf is not None else set()
        return cls(
            model,
            geom,
            name=name or model.name or path.stem,
            urdf_path=path,
            package_dirs=dirs,
            ee_frame=ee_frame,
            home=home,
            velocity_limits=velocity_limits,
            srdf_disabled=disabled,
            capsule_overrides=capsule_overrides or {},
            self_collision_disable=self_collision_disable,
            self_collision_enable=self_collision_enable,
        )

    @classmethod
    def from_spec(cls, spec: RobotSpec) -> Robot:
        """Build a robot from a validated :class:`RobotSpec`."""
        dirs = [example_robot_data_share()]
        if spec.source is not None:
            dirs.append(spec.source.parent)
        srdf = spec.srdf_path(dirs)
        return cls.from_urdf(
            spec.urdf_path(dirs),
            package_dirs=dirs,
            srdf=srdf,
            ee_frame=spec.ee_frame,
            locked_joints=spec.locked_joints,
            home=spec.home,
            velocity_limits=spec.velocity_limits,
            capsule_overrides=spec.capsules,
            self_collision_disable=spec.self_collision_disable,
            self_collision_enable=spec.self_collision_enable,
            name=spec.name,
        )

    @classmethod
    def load(cls, name: str) -> Robot:
        """Load a shipped robot by name (``panda``, ``ur3``, ...) or a spec file by path.

        Results are cached per process: the capsule fit runs once per robot.
        """
        return _load_cached(str(name))

    @staticmethod
    def _lock(
        model: pin.Model, geom: pin.GeometryModel, locked: dict[str, float], path: Path
    ) -> tuple[pin.Model, pin.GeometryModel]:
        q_ref = pin.neutral(model)
        ids = []
        for jname, value in locked.items():
            if not model.existJointName(jname):
                names = [model.names[i] for i in range(1, model.njoints)]
                raise UnknownFrameError(
                    f"{path}: locked joint {jname!r} is not a joint of the model; joints are {names}"
                )
            jid = model.getJointId(jname)
            q_ref[model.joints[jid].idx_q] = value
            ids.append(jid)
        reduced, geoms = pin.buildReducedModel(model, [geom], ids, q_ref)
        return reduced, geoms[0]

    # ----------------------------------------------------------------- properties
    @property
    def nq(self) -> int:
        """Size of the configuration vector."""
        return self._nq

    @property
    def nv(self) -> int:
        """Size of the velocity vector (= number of controls ``u``)."""
        return self._nv

    @property
    def frame_names(self) -> list[str]:
        """Names of every Pinocchio frame (links, joints, fixed frames)."""
        return list(self._frame_names)

    def frame_id(self, frame: str) -> int:
        """Pinocchio id of ``frame``; :class:`UnknownFrameError` listing the frames if absent.

        A name shared by several frames (a link and a joint, say) resolves to the link
        (BODY), then to an operational frame, then to the first match.
        """
        matches = [i for i, n in enumerate(self._frame_names) if n == frame]
        if not matches:
            raise UnknownFrameError(f"unknown frame {frame!r} for robot {self.name}; frames are {self._frame_names}")
        for ftype in (pin.FrameType.BODY, pin.FrameType.OP_FRAME):
            for i in matches:
                if self.model.frames[i].type == ftype:
                    return i
        return matches[0]

    def _pick_ee_frame(self, ee_frame: str | None) -> str:
        if ee_frame is None:
            return self._frame_names[-1]
        self.frame_id(ee_frame)
        return ee_frame

    # ----------------------------------------------------------------- capsules
    def _link_geometry(self) -> dict[str, tuple[list[FloatArray], list[FloatArray], list[Capsule | None], int]]:
        per_link: dict[str, tuple[list[FloatArray], list[FloatArray], list[Capsule | None], int]] = {}
        for go in self.collision_model.geometryObjects:
            frame = self.model.frames[go.parentFrame]
            link = frame.name
            # geometry placement is relative to the parent joint; capsules live in the link frame
            geom_to_link = frame.placement.inverse() * go.placement
            pts, verts, exact = _geometry_points(go)
            entry = per_link.setdefault(link, ([], [], [], int(go.parentFrame)))
            entry[0].append(_transform_points(geom_to_link, pts))
            entry[1].append(_transform_points(geom_to_link, verts) if len(verts) else verts)
            if exact is not None:
                exact = Capsule(
                    link,
                    _transform_points(geom_to_link, exact.a[None])[0],
                    _transform_points(geom_to_link, exact.b[None])[0],
                    exact.radius,
                )
            entry[2].append(exact)
        return per_link

    def _fit_capsules(self, overrides: Mapping[str, CapsuleOverride]) -> list[CapsuleFit]:
        unknown = set(overrides) - set(self._frame_names)
        if unknown:
            raise UnknownFrameError(
                f"capsule override for unknown link {sorted(unknown)[0]!r}; frames are {self._frame_names}"
            )
        fits = []
        self._capsule_frame_ids: list[int] = []
        for link, (pts_list, vert_list, exacts, fid) in self._link_geometry().items():
            ov = overrides.get(link, CapsuleOverride())
            if ov.skip:
                continue
            pts = np.vstack(pts_list)
            verts = np.vstack(vert_list) if vert_list else np.zeros((0, 3))
            if ov.a is not None and ov.b is not None and ov.radius is not None:
                cap, source = Capsule(link, np.array(ov.a), np.array(ov.b), ov.radius), "override"
            elif len(exacts) == 1 and exacts[0] is not None:
                cap, source = exacts[0], "exact"
            else:
                cap, source = _fit_cached(link, np.ascontiguousarray(pts).tobytes(), pts.shape), "fit"
            if ov.inflate:
                cap = Capsule(link, cap.a, cap.b, cap.radius + ov.inflate)
            fits.append(CapsuleFit(cap, source, pts, verts))
            self._capsule_frame_ids.append(fid)
        return fits

    def _prepare_capsule_arrays(self) -> None:
        """Per-capsule constants for the per-step kinematics (see :class:`KinematicState`)."""
        self._fk_tables = _fk_tables(self.model)
        # velocity index of each joint, for the compiled Jacobian (geometry.joint_kinematics)
        self._fk_idx_v = np.array([self.model.joints[j].idx_v if j else 0 for j in range(self.model.njoints)],
                                  dtype=np.int64)
        K = len(self.capsules)
        model = self.model
        self._cap_joint = np.zeros(K, dtype=np.int64)
        self._cap_ends_joint = np.zeros((K, 2, 3))  # segment ends in the parent joint frame
        self._cap_frame = np.zeros(K, dtype=int)
        for k, cap in enumerate(self.capsules):
            fid = self._capsule_frame_ids[k]
            frame = model.frames[fid]
            self._cap_frame[k] = fid
            self._cap_joint[k] = frame.parentJoint
            self._cap_ends_joint[k, 0] = frame.placement.act(cap.a)
            self._cap_ends_joint[k, 1] = frame.placement.act(cap.b)
        self.capsule_radius = np.array([c.radius for c in self.capsules])
        #: True for capsules on the fixed base (their Jacobian is zero: no control acts on them)
        self.capsule_fixed = self._cap_joint == 0
        self._cap_movable = ~self.capsule_fixed
        self._cap_use_all = np.ones(K, dtype=bool)
        # support mask: which velocity coordinates move each capsule's joint
        support = np.zeros((K, self.nv))
        for k, j in enumerate(self._cap_joint):
            jj = int(j)
            while jj > 0:
                jm = model.joints[jj]
                support[k, jm.idx_v : jm.idx_v + jm.nv] = 1.0
                jj = int(model.parents[jj])
        self._cap_support = support
        #: half length plus radius: a bound on any capsule point's distance from the midpoint
        self._cap_reach = np.array([0.5 * c.length + c.radius for c in self.capsules])
        for arr in (self._cap_joint, self._cap_ends_joint, self.capsule_radius, self.capsule_fixed, self._cap_movable,
                    self._cap_use_all, self._cap_support, self._cap_reach):
            arr.flags.writeable = False  # shared by every step's kernels (CapsuleTables)
        self.capsule_tables = CapsuleTables(self._cap_joint, self._cap_ends_joint, self.capsule_radius,
                                            self._cap_movable, self._cap_support, self._cap_reach)

    def _self_pairs(
        self,
        srdf_disabled: set[frozenset[str]],
        extra_disable: Sequence[tuple[str, str]],
        extra_enable: Sequence[tuple[str, str]],
    ) -> IntArray:
        """All capsule pairs except adjacent links, SRDF-disabled pairs and pairs that overlap at home."""
        parents = [int(p) for p in self.model.parents]
        disabled = set(srdf_disabled) | {frozenset(p) for p in extra_disable}
        enabled = {frozenset(p) for p in extra_enable}
        pairs = []
        K = len(self.capsules)
        for i in range(K):
            for j in range(i + 1, K):
                ji, jj = int(self._cap_joint[i]), int(self._cap_joint[j])
                key = frozenset((self.capsules[i].link, self.capsules[j].link))
                adjacent = ji == jj or parents[ji] == jj or parents[jj] == ji
                if key in enabled or not (adjacent or key in disabled):
                    pairs.append((i, j))
        arr = np.array(pairs, dtype=int).reshape(-1, 2)
        if len(arr):
            # fitted capsules are fatter than the meshes: pairs already overlapping at the
            # home configuration would make the filter infeasible from the start
            d = self._home_self_distances(arr)
            keep = (d > 0.0) | np.array(
                [frozenset((self.capsules[i].link, self.capsules[j].link)) in enabled for i, j in arr]
            )
            dropped = [f"{self.capsules[i].link} / {self.capsules[j].link}" for i, j in arr[~keep]]
            if dropped:
                import warnings

                warnings.warn(
                    f"{self.name}: self-collision pairs whose capsules overlap at the home configuration are not "
                    f"checked: {', '.join(dropped)} (name them in the spec's self_collision.enable to keep them)",
                    stacklevel=3,
                )
            arr = arr[keep]
        return arr

    def _home_self_distances(self, pairs: IntArray) -> FloatArray:
        """(S,) capsule-capsule surface distances of ``pairs`` at the home configuration, in
        numpy (loading a robot compiles and loads no kernel; the compiled twin,
        :func:`wbsafe.geometry.segment_pairs`, is held equal to it in the tests)."""
        data = self.model.createData()
        pin.forwardKinematics(self.model, data, self.home)
        R = np.array([data.oMi[int(j)].rotation for j in self._cap_joint])
        t = np.array([data.oMi[int(j)].translation for j in self._cap_joint])
        a = np.einsum("kij,kj->ki", R, self._cap_ends_joint[:, 0]) + t
        b = np.einsum("kij,kj->ki", R, self._cap_ends_joint[:, 1]) + t
        i, j = pairs[:, 0], pairs[:, 1]
        return segment_distances(a[i], b[i], a[j], b[j]) - self.capsule_radius[i] - self.capsule_radius[j]

    # ----------------------------------------------------------------- link points
    def with_link_points(self, links: Sequence[str], at: str = "origin") -> Robot:
        """A copy whose collision model for the filter is one point per chosen link.

        Each point is a capsule of length 0 and radius 0, so a filter built on the copy
        constrains only those points (the paper's released code constrains the centres of
        mass of four links); the model, the joint limits and the true collision geometry
        (:meth:`true_distances`, the ground truth of a trial) are those of this robot. The
        copy has no self-collision pairs: points have no volume.

        Args:
            links: link (frame) names, each at most once.
            at: ``"origin"``: the link frame's origin; ``"com"``: the link's centre of mass,
                the ``<inertial><origin>`` of the URDF (the origin where it has none).

        Raises:
            UnknownFrameError: a name is not a frame of the model (the message lists them).
            ParameterError: no link, a repeated link, or ``at`` is not one of the two.
        """
        from wbsafe.exceptions import ParameterError

        names = list(links)
        if not names:
            raise ParameterError("with_link_points: give at least one link")
        if len(set(names)) != len(names):
            raise ParameterError(f"with_link_points: each link at most once; got {names}")
        if at not in ("origin", "com"):
            raise ParameterError(f"with_link_points: at must be 'origin' or 'com'; got {at!r}")
        com = _urdf_link_coms(self.urdf_path) if at == "com" else {}
        fits, fids = [], []
        for link in names:
            fid = self.frame_id(link)
            c = np.array(com.get(link, np.zeros(3)), dtype=float)
            cap = Capsule(link, c, c.copy(), 0.0)
            fits.append(CapsuleFit(cap, f"point-{at}", c[None], np.zeros((0, 3))))
            fids.append(fid)
        twin = object.__new__(Robot)
        twin.__dict__.update(self.__dict__)
        twin.data = self.model.createData()
        twin.collision_data = pin.GeometryData(self.collision_model)
        twin.capsule_fits = fits
        twin.capsules = [f.capsule for f in fits]
        twin._capsule_frame_ids = fids
        twin._prepare_capsule_arrays()
        twin.self_collision_pairs = np.zeros((0, 2), dtype=np.int64)
        return twin

    # ----------------------------------------------------------------- kinematics
    def check_q(self, q: Any) -> FloatArray:
        """``q`` as a validated (nq,) float array."""
        return as_vector(q, self.nq, "q (joint configuration)")

    def kinematics(self, q: Any) -> KinematicState:
        """Forward kinematics and joint Jacobians at ``q`` (nq,), computed once."""
        return KinematicState(self, self.check_q(q))

    def frame_placement(self, q: Any, frame: str | None = None) -> pin.SE3:
        """World placement of ``frame`` (default: the end effector) at ``q``."""
        fid = self.ee_frame_id if frame is None else self.frame_id(frame)
        qv = self.check_q(q)
        pin.forwardKinematics(self.model, self.data, qv)
        return pin.updateFramePlacement(self.model, self.data, fid).copy()

    def integrate(self, q: Any, u: Any, dt: float) -> FloatArray:
        """The configuration reached from ``q`` (nq,) by the joint velocities ``u`` (nv,) [rad/s
        or m/s] held for ``dt`` [s]: ``q + u dt`` on the configuration manifold (Pinocchio's
        ``integrate``, right for continuous joints too, where nq != nv)."""
        qv = self.check_q(q)
        uv = as_vector(u, self.nv, "u (joint velocities)")
        return np.asarray(pin.integrate(self.model, qv, uv * float(dt)), dtype=float)

    def random_configuration(self, rng: np.random.Generator) -> FloatArray:
        """A uniformly random configuration within the joint limits (angles clipped to ±pi).

        Continuous joints (Pinocchio's cos/sin parametrisation, nq = 2) get a uniform angle.
        """
        q = np.array(pin.neutral(self.model), dtype=float)
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            iq = jm.idx_q
            if jm.nq == 1:
                lo = max(self.lower[iq], -np.pi)
                hi = min(self.upper[iq], np.pi)
                q[iq] = rng.uniform(lo, hi)
            elif jm.nq == 2 and jm.nv == 1:
                th = rng.uniform(-np.pi, np.pi)
                q[iq : iq + 2] = (np.cos(th), np.sin(th))
        return q

    def true_distances(self, q: Any, centres: FloatArray, radii: FloatArray) -> FloatArray:
        """Distances (L, m) between each link's true collision geometry and each sphere [m].

        Uses Coal on the URDF's own collision geometry (meshes where it has them); a link
        made of several geometries takes the minimum. Penetrating pairs report a value
        <= 0 (Coal's distance for meshes is not signed inside). Rows follow ``capsules``.
        """
        qv = self.check_q(q)
        C = np.atleast_2d(np.asarray(centres, dtype=float))
        R = np.atleast_1d(np.asarray(radii, dtype=float))
        pin.updateGeometryPlacements(self.model, self.data, self.collision_model, self.collision_data, qv)
        link_row = {c.link: k for k, c in enumerate(self.capsules)}
        out = np.full((len(self.capsules), len(C)), np.inf)
        req = coal.DistanceRequest()
        res = coal.DistanceResult()
        spheres = [coal.Sphere(float(r)) for r in R]
        for gi, go in enumerate(self.collision_model.geometryObjects):
            link = self.model.frames[go.parentFrame].name
            if link not in link_row:
                continue
            M = self.collision_data.oMg[gi]
            T1 = coal.Transform3s(M.rotation, M.translation)
            for j in range(len(C)):
                res.clear()
                coal.distance(go.geometry, T1, spheres[j], coal.Transform3s(np.eye(3), C[j]), req, res)
                out[link_row[link], j] = min(out[link_row[link], j], res.min_distance)
        return out

    def describe(self) -> str:
        """A capsule table: link, source, radius, length, volume ratio to the hull."""
        from wbsafe.capsules import convex_hull_volume

        lines = [
            f"{self.name}: nq={self.nq} nv={self.nv} ee_frame={self.ee_frame} urdf={self.urdf_path}",
            f"{'link':24s} {'fit':8s} {'radius [m]':>10s} {'length [m]':>10s} {'vol/hull':>8s}",
        ]
        for f in self.capsule_fits:
            hv = convex_hull_volume(f.hull_points)
            ratio = f"{f.capsule.volume / hv:8.2f}" if hv > 0 else "     n/a"
            lines.append(
                f"{f.capsule.link:24s} {f.source:8s} {f.capsule.radius:10.4f} {f.capsule.length:10.4f} {ratio}"
            )
        lines.append(f"self-collision pairs: {len(self.self_collision_pairs)}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nq={self.nq}, capsules={len(self.capsules)})"


def segment_distances(a1: FloatArray, b1: FloatArray, a2: FloatArray, b2: FloatArray) -> FloatArray:
    """(S,) distances between segments ``[a1, b1]`` and ``[a2, b2]`` (each (S, 3)) [m]: the
    clamped normal equations of :func:`wbsafe.geometry.closest_segment_segment`, vectorised."""
    d1, d2, r = b1 - a1, b2 - a2, a1 - a2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    bb = np.einsum("ij,ij->i", d1, d2)
    tiny = 1e-24
    denom = a * e - bb * bb
    s = np.where(denom > 1e-12 * a * e, np.clip((bb * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0, 1.0), 0.0)
    s = np.where(a <= tiny, 0.0, s)
    t = np.where(e > tiny, (bb * s + f) / np.where(e > tiny, e, 1.0), 0.0)
    low, high = t < 0.0, t > 1.0
    safe_a = np.where(a > tiny, a, 1.0)
    s = np.where(low & (a > tiny), np.clip(-c / safe_a, 0.0, 1.0), s)
    s = np.where(high & (a > tiny), np.clip((bb - c) / safe_a, 0.0, 1.0), s)
    t = np.clip(t, 0.0, 1.0)
    only2 = (a <= tiny) & (e > tiny)  # the first segment is a point
    t = np.where(only2, np.clip(f / np.where(e > tiny, e, 1.0), 0.0, 1.0), t)
    only1 = (e <= tiny) & (a > tiny)  # the second is a point
    s = np.where(only1, np.clip(-c / safe_a, 0.0, 1.0), s)
    t = np.where(e <= tiny, 0.0, t)
    gap = (a1 + s[:, None] * d1) - (a2 + t[:, None] * d2)
    return np.sqrt(np.einsum("ij,ij->i", gap, gap))


@functools.lru_cache(maxsize=16)
def _load_cached(name: str) -> Robot:
    return Robot.from_spec(read_robot_spec(name))


_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
_UNBOUNDED = {"JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned"}
_PRISMATIC = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}


def _fk_tables(model: pin.Model) -> tuple[IntArray, FloatArray, IntArray, FloatArray, IntArray] | None:
    """Tables of :func:`wbsafe.geometry.joint_placements` for ``model``, or None when a
    joint is not a 1-dof revolute/prismatic one (Pinocchio's placements are used then).

    Each joint's axis is read off Pinocchio itself (the local motion at a test value),
    so aligned and unaligned joints need no special cases.
    """
    nj = model.njoints
    parent = np.zeros(nj, dtype=np.int64)
    placement = np.zeros((nj, 4, 4))
    placement[0] = np.eye(4)
    kind = np.zeros(nj, dtype=np.int64)
    axis = np.zeros((nj, 3))
    idx_q = np.zeros(nj, dtype=np.int64)
    data = model.createData()
    for j in range(1, nj):
        jm = model.joints[j]
        name = jm.shortname()
        parent[j] = model.parents[j]
        L = model.jointPlacements[j]
        placement[j] = L.homogeneous
        idx_q[j] = jm.idx_q
        q = pin.neutral(model)
        if name in _REVOLUTE:
            kind[j] = JOINT_REVOLUTE
            q[jm.idx_q] = 0.5
        elif name in _UNBOUNDED:
            kind[j] = JOINT_REVOLUTE_UNBOUNDED
            q[jm.idx_q], q[jm.idx_q + 1] = np.cos(0.5), np.sin(0.5)
        elif name in _PRISMATIC:
            kind[j] = JOINT_PRISMATIC
            q[jm.idx_q] = 0.5
        else:
            return None
        pin.forwardKinematics(model, data, q)
        X = L.inverse() * data.liMi[j]  # the joint's own motion at the test value
        if kind[j] == JOINT_PRISMATIC:
            axis[j] = X.translation / 0.5
        else:
            axis[j] = pin.log3(X.rotation) / 0.5
    return parent, placement, kind, axis, idx_q


@dataclass(frozen=True, eq=False)
class CapsuleTables:
    """The robot's capsules as the per-step kernels read them (read-only arrays; ``K``
    capsules, rows of ``Robot.capsules``).

    Attributes:
        joint: (K,) parent joint of each capsule (0: the fixed base).
        ends: (K, 2, 3) segment ends in the parent joint's frame [m].
        radius: (K,) radii [m].
        movable: (K,) not on the fixed base.
        support: (K, nv) 1 where a velocity coordinate moves the capsule's joint.
        reach: (K,) half length plus radius [m] (a bound from the midpoint).
    """

    joint: IntArray
    ends: FloatArray
    radius: FloatArray
    movable: NDArray[np.bool_]
    support: FloatArray
    reach: FloatArray


class KinematicState:
    """Kinematics of one configuration: capsule end points and the world Jacobian.

    Everything per step is derived from this object, so FK and Jacobians run once: one
    Pinocchio call computes FK and the world-frame Jacobian ``data.J`` of all joints (the
    safety filter's step uses the compiled equivalent, :meth:`joints_compiled`); a point ``p`` on the link of joint
    ``j`` then has ``J_p = S_j * (J_lin - skew(p) J_ang)`` (``S_j`` masks the joints that
    do not move it), which equals ``J_lin - skew(p - o_j) J_ang`` of the joint's own
    world-aligned Jacobian (docs/maths.md, "One link-obstacle pair").

    Attributes:
        q: (nq,) configuration.
        a, b: (K, 3) capsule segment end points, world [m].
        J_world: (6, nv) world-frame (spatial) Jacobian ``[J_lin; J_ang]`` of all joints.
    """

    def __init__(self, robot: Robot, q: FloatArray) -> None:
        self.robot = robot
        self.q = q
        self.J_world, oMi = self.joints(robot, q)
        self.a, self.b = capsule_endpoints(oMi, robot._cap_joint, robot._cap_ends_joint)

    @classmethod
    def from_joints(cls, robot: Robot, q: FloatArray, J_world: FloatArray, oMi: FloatArray) -> KinematicState:
        """The state at ``q`` from its joint Jacobian ``J_world`` (6, nv) and placements
        ``oMi`` (nj, 4, 4) computed already (the safety filter's step: no second pass)."""
        kin = cls.__new__(cls)
        kin.robot, kin.q, kin.J_world = robot, q, J_world
        kin.a, kin.b = capsule_endpoints(oMi, robot._cap_joint, robot._cap_ends_joint)
        return kin

    def frame_position(self, frame: str | None = None) -> FloatArray:
        """(3,) world position [m] of a frame's origin (default: the end effector)."""
        return np.asarray(self.robot.frame_placement(self.q, frame).translation, dtype=float)

    def frame_jacobian(self, frame: str | None = None) -> FloatArray:
        """(6, nv) Jacobian ``[v; omega]`` of a frame's origin (default: the end effector)
        in world-aligned axes, so ``J[:3] @ u`` is the frame origin's velocity [m/s]."""
        robot = self.robot
        fid = robot.ee_frame_id if frame is None else robot.frame_id(frame)
        return np.asarray(pin.computeFrameJacobian(robot.model, robot.data, self.q, fid,
                                                   pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))

    @staticmethod
    def joints(robot: Robot, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """World Jacobian ``J_world`` (6, nv) of all joints and the joint placements ``oMi``
        (nj, 4, 4) at ``q`` (one Pinocchio call, then compiled forward kinematics); it
        leaves ``robot.data`` updated at ``q``."""
        model, data = robot.model, robot.data
        pin.computeJointJacobians(model, data, q)
        fk = robot._fk_tables
        oMi = joint_placements(q, *fk) if fk is not None else np.array(data.oMi)
        # reshape: eigenpy returns a 6x1 Jacobian (a one-joint robot) as a vector
        # C order and writable, as the compiled kinematics' (one compiled variant of each kernel)
        return np.ascontiguousarray(data.J).reshape(6, model.nv), oMi

    @staticmethod
    def joints_compiled(robot: Robot, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """:meth:`joints` in one compiled call (:func:`wbsafe.geometry.joint_kinematics`,
        tested equal to Pinocchio's), as fresh arrays: the safety filter's per-step path.
        ``robot.data`` is not updated, except for robots whose joints the compiled
        kinematics do not cover (``robot._fk_tables is None``), where :meth:`joints` runs."""
        fk = robot._fk_tables
        if fk is None:
            return KinematicState.joints(robot, q)
        oMi, J = joint_kinematics(q, *fk, robot._fk_idx_v, robot.nv)
        return J, oMi

    def ee_placement(self) -> pin.SE3:
        """World placement of the end-effector frame."""
        return pin.updateFramePlacement(self.robot.model, self.robot.data, self.robot.ee_frame_id).copy()

    def point_jacobians(self, points: FloatArray, capsule: IntArray) -> FloatArray:
        """Jacobians (P, 3, nv) of ``points`` (P, 3) held fixed on the links of ``capsule`` (P,)."""
        return point_jacobians(points, capsule, self.J_world, self.robot._cap_support)

    def obstacle_pairs(
        self,
        centres: Any,
        radii: Any,
        max_distance: float = np.inf,
        include_fixed: bool = True,
        owner: Any = None,
    ) -> ObstaclePairs:
        """Every capsule–sphere pair at once.

        Args:
            centres: (m, 3) obstacle centres, world [m].
            radii: (m,) obstacle radii [m].
            max_distance: keep only pairs with surface distance below this [m].
            include_fixed: keep capsules on the fixed base (zero Jacobian).
            owner: (m,) per sphere the one capsule it is paired with (-1: every capsule;
                default: all -1), as for the stand-ins of capsule obstacles.

        Returns:
            :class:`ObstaclePairs`, ordered capsule-major.
        """
        # C order and writable: one compiled variant of the kernel
        C = np.require(np.asarray(centres, dtype=float).reshape(-1, 3), requirements=["C", "W"])
        Rr = np.require(np.asarray(radii, dtype=float).reshape(-1), requirements=["C", "W"])
        if Rr.shape[0] != C.shape[0]:
            raise ShapeError(f"radii must have shape ({C.shape[0]},) to match centres, got {Rr.shape}")
        if not np.isfinite(C.sum() + Rr.sum()):
            raise NonFiniteError("obstacle centres and radii must be finite")
        robot = self.robot
        use = robot._cap_use_all if include_fixed else robot._cap_movable
        return ObstaclePairs(
            *obstacle_pair_arrays(
                self.a, self.b, robot.capsule_radius, use, C, Rr, float(max_distance), self.J_world,
                robot._cap_support,
                np.full(Rr.shape[0], -1, dtype=np.int64) if owner is None else np.asarray(owner, dtype=np.int64),
            )
        )

    def _self_distances(self, pairs: IntArray) -> FloatArray:
        r = self.robot
        return segment_pairs(self.a, self.b, r.capsule_radius, pairs, r._cap_reach, np.inf)[3]

    def self_pairs(self, max_distance: float = np.inf) -> SelfPairs:
        """The robot's self-collision pairs (capsule–capsule), within ``max_distance`` [m]."""
        robot = self.robot
        pairs, dist, p1, p2, n, grad = self_pair_arrays(
            self.a, self.b, robot.capsule_radius, robot.self_collision_pairs, robot._cap_reach, float(max_distance),
            self.J_world, robot._cap_support,
        )
        return SelfPairs(pair=pairs, distance=dist, p1=p1, p2=p2, normal=n, gradient=grad)
