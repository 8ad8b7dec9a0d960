"""``wbsafe bench``: per-step latency of the safety filter, and mink's collision IK beside it.

For each robot and obstacle count, one scene is recorded once and replayed for every
method, so every method sees the same inputs: the arm sweeps a smooth joint-space path
through its workspace; spheres move on bounded random-acceleration paths around the
links (some pass within a few centimetres); each sphere is tracked by an
:class:`~wbsafe.estimation.ObstacleTracker` from noisy position measurements, whose
belief is what the filter sees. The nominal command is the path's velocity plus a pull
toward the closest obstacle, so constraints are active in a good share of the steps.

Reported per (robot, obstacles, method): median and p99 of the full ``solve`` and of its
parts (kinematics, geometry, constraint assembly, solve), the share of steps with an
active constraint, and the statuses. On the same robot, path and true obstacle
positions, mink's ``solve_ik`` with its ``CollisionAvoidanceLimit`` runs its own closed
loop *interleaved* with each method's (one mink step after each filter step), and the
ratio ``mink median / filter median`` of that run is printed.

``--cells none,cell`` times every method also in a cell: the scene with a table under the
sweep and two walls beside it (:func:`cell_environment`), static solids the filter keeps
every link from (``SafetyFilter(environment=...)``), each within a few centimetres of the
sweep so that their rows are present in most steps.

Machines are noisy: a burst of load that hits the filter's loop but not mink's (or the
reverse) would skew a ratio of two loops run one after the other; interleaved, both see
the same noise. Compare ratios, not absolute numbers across machines.
"""

from __future__ import annotations

import argparse
import gc
import json
import platform
import resource
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # imported where used: registering the CLI command must stay cheap
    from wbsafe.filter import Obstacle
    from wbsafe.robot import Robot

FloatArray = NDArray[np.float64]

METHODS = ["nominal", "fixed-margin", "dr-radius", "drcbf", "drcbf-tight", "drcbf-dir"]
PARTS = ["kinematics", "geometry", "assembly", "solve", "total"]


@dataclass(frozen=True)
class BenchScene:
    """A recorded scene: the reference path, the true obstacles and the beliefs of every step."""

    robot: Robot
    q_ref: FloatArray  # (T, nq) joint-space reference path
    qdot_ref: FloatArray  # (T, nv) its velocity
    obstacles: list[list[Obstacle]]  # T lists of m obstacles (tracker beliefs)
    true_centres: FloatArray  # (T, m, 3)
    radius: float
    dt: float


def record_scene(robot: Robot, n_obstacles: int, steps: int, seed: int = 0, dt: float = 0.004,
                 sigma: float = 0.01, radius: float = 0.05) -> BenchScene:
    """Record a benchmark scene (see the module docstring); deterministic in ``seed``.

    The reference is a smooth joint-space sweep around the home configuration; each
    sphere is anchored 8-30 cm off a random link along that sweep and moves on a damped
    random-acceleration path around its anchor (speeds up to 0.5 m/s); its tracker sees
    the position with noise ``sigma`` [m] every step.
    """
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    nv = robot.nv
    lo = np.maximum(robot.lower, -np.pi)
    hi = np.minimum(robot.upper, np.pi)
    span = 0.35 * (hi - lo)
    centre = np.clip(robot.home, lo + span, hi - span)
    freq = rng.uniform(0.05, 0.15, size=nv)
    phase = rng.uniform(0, 2 * np.pi, size=nv)
    amp = 0.4 * span[:nv]
    t = np.arange(steps) * dt
    q_ref = np.array([pin.integrate(robot.model, centre, amp * np.sin(2 * np.pi * freq * ti + phase)) for ti in t])
    qdot_ref = amp * 2 * np.pi * freq * np.cos(2 * np.pi * freq * t[:, None] + phase)
    movable = np.nonzero(~robot.capsule_fixed)[0]
    anchors = np.empty((n_obstacles, 3))
    for j in range(n_obstacles):
        st = robot.kinematics(q_ref[rng.integers(steps)])
        k = int(rng.choice(movable))
        base = st.a[k] + rng.uniform() * (st.b[k] - st.a[k])
        d = rng.normal(size=3)
        anchors[j] = base + d / np.linalg.norm(d) * (robot.capsules[k].radius + radius + rng.uniform(0.08, 0.3))
    pos = anchors.copy()
    vel = np.zeros((n_obstacles, 3))
    from wbsafe.estimation import ObstacleTracker
    from wbsafe.filter import Obstacle

    trackers = [ObstacleTracker(dt, sigma, accel_std=1.0) for _ in range(n_obstacles)]
    centres = np.empty((steps, n_obstacles, 3))
    beliefs: list[list[Obstacle]] = []
    for i in range(steps):
        acc = rng.normal(scale=1.0, size=(n_obstacles, 3)) - 2.0 * (pos - anchors) - 1.0 * vel
        vel = np.clip(vel + acc * dt, -0.5, 0.5)
        pos = pos + vel * dt
        centres[i] = pos
        beliefs.append([Obstacle.from_belief(tr.update(pos[j] + rng.normal(scale=sigma, size=3)), radius)
                        for j, tr in enumerate(trackers)])
    return BenchScene(robot, q_ref, qdot_ref, beliefs, centres, radius, dt)


#: ``--cells`` choices: the scene alone, or in a cell of three static solids.
CELLS = ("none", "cell")


def cell_environment(scene: BenchScene, gap: float = 0.03) -> list[Any]:
    """A table and two walls around the scene's sweep: a half-space ``gap`` [m] below the
    lowest point of any movable capsule along the reference path, and two vertical
    half-spaces ``gap`` beyond its largest x and its smallest y."""
    from wbsafe.environment import HalfSpace

    robot = scene.robot
    use = ~robot.capsule_fixed
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for q in scene.q_ref[:: max(1, len(scene.q_ref) // 200)]:
        kin = robot.kinematics(q)
        ends = np.concatenate([kin.a[use], kin.b[use]])
        r = np.concatenate([robot.capsule_radius[use]] * 2)[:, None]
        lo = np.minimum(lo, (ends - r).min(axis=0))
        hi = np.maximum(hi, (ends + r).max(axis=0))
    return [HalfSpace([0.0, 0.0, 1.0], lo[2] - gap), HalfSpace([-1.0, 0.0, 0.0], -(hi[0] + gap)),
            HalfSpace([0.0, 1.0, 0.0], lo[1] - gap)]


#: ``--scene`` choices: the sweep with tracked spheres (:func:`record_scene`), or a crowded
#: scene where every step is infeasible (:func:`crowded_scene`).
SCENES = ("sweep", "crowded")


def crowded_scene(robot: Robot, n_obstacles: int, steps: int, seed: int = 0, dt: float = 0.004,
                  radius: float = 0.08, pos_std: float = 0.03, vel_std: float = 0.1) -> BenchScene:
    """A crowded scene: the arm holds its home configuration while ``n_obstacles`` spheres of
    ``radius`` [m] hover 1-3 cm off random movable links (each jittering by 2 mm per step),
    each seen with a belief of position std ``pos_std`` [m] and velocity std ``vel_std``
    [m/s]: a DR method's constraints are infeasible at every step, so every step is relaxed.
    Deterministic in ``seed``."""
    from wbsafe.filter import Obstacle

    rng = np.random.default_rng(seed)
    q0 = np.array(robot.home, dtype=float)
    kin = robot.kinematics(q0)
    movable = np.nonzero(~robot.capsule_fixed)[0]
    anchors = np.empty((n_obstacles, 3))
    for j in range(n_obstacles):
        for _ in range(1000):  # near one link, clear of every link by at least 1 cm
            k = int(rng.choice(movable))
            base = kin.a[k] + rng.uniform() * (kin.b[k] - kin.a[k])
            d = rng.normal(size=3)
            c = base + d / np.linalg.norm(d) * (robot.capsules[k].radius + radius + rng.uniform(0.01, 0.03))
            if float(kin.obstacle_pairs(c[None], np.array([radius])).distance.min()) >= 0.01:
                break
        anchors[j] = c
    cov = np.diag([pos_std**2] * 3 + [vel_std**2] * 3)
    centres = anchors[None] + rng.normal(scale=0.002, size=(steps, n_obstacles, 3))
    beliefs = [[Obstacle(np.r_[c, 0.0, 0.0, 0.0], cov, radius) for c in cs] for cs in centres]
    q_ref = np.repeat(q0[None], steps, axis=0)
    return BenchScene(robot, q_ref, np.zeros((steps, robot.nv)), beliefs, centres, radius, dt)


def _stats(x: Sequence[float]) -> dict[str, float]:
    a = np.asarray(x) * 1e6
    return {"median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)), "mean_us": float(np.mean(a)),
            "max_us": float(np.max(a))}


class MinkPeer:
    """mink's ``solve_ik`` with ``CollisionAvoidanceLimit`` in closed loop on a scene, one
    timed step at a time, so that it can run interleaved with the filter (both then see the
    same machine noise).

    mink tracks the end-effector position of the reference path and avoids the true
    spheres (it has no notion of uncertainty); its command is integrated like the filter's.
    """

    def __init__(self, scene: BenchScene, warmup: int = 50) -> None:
        from wbsafe.nominal import MinkCollisionIK

        robot = scene.robot
        self.scene = scene
        m = scene.true_centres.shape[1]
        self.ik = MinkCollisionIK(robot, np.full(m, scene.radius), dt=scene.dt, gain=2.0)
        T = len(scene.q_ref)
        self.ee_ref = [robot.frame_placement(scene.q_ref[i]).translation for i in range(T)]
        for i in range(min(warmup, T)):
            self.ik.set_obstacles(scene.true_centres[i])
            self.ik.set_target(self.ee_ref[i])
            self.ik.command(scene.q_ref[i])
        self.q = scene.q_ref[0].copy()

    def reset(self) -> None:
        """Back to the start of the scene."""
        self.q = self.scene.q_ref[0].copy()

    def step(self, i: int) -> float:
        """Step ``i`` of the loop; returns its wall time [s]."""
        import pinocchio as pin

        t0 = time.perf_counter()
        self.ik.set_obstacles(self.scene.true_centres[i])
        self.ik.set_target(self.ee_ref[i])
        u = self.ik.command(self.q)
        elapsed = time.perf_counter() - t0
        self.q = pin.integrate(self.scene.robot.model, self.q, u * self.scene.dt)
        return elapsed


def time_filter(scene: BenchScene, method: str, warmup: int = 50, peer: MinkPeer | None = None,
                environment: Sequence[Any] = ()) -> dict[str, Any]:
    """Run ``SafetyFilter.solve`` in closed loop on ``scene`` and time every step.

    The nominal command tracks the reference (``qdot_ref + 2 (q_ref - q)``); the filtered
    command is integrated (``q += u dt``). ``warmup`` untimed steps run first (JIT, caches).
    With ``peer``, mink's loop runs interleaved, one step after each filter step, from the
    start of the scene; its step times are returned as ``mink`` and the ratio of medians as
    ``mink_ratio``. ``environment``: static solids given to the filter.
    """
    import pinocchio as pin

    robot = scene.robot
    from wbsafe.filter import SafetyFilter

    f = SafetyFilter(robot, method=method, environment=environment)
    T = len(scene.q_ref)
    for i in range(min(warmup, T)):
        f.solve(scene.q_ref[i], scene.qdot_ref[i], scene.obstacles[i])
    parts: dict[str, list[float]] = {p: [] for p in PARTS}
    wall: list[float] = []
    peer_wall: list[float] = []
    statuses: dict[str, int] = {}
    solvers: dict[str, int] = {}
    active = 0
    q = scene.q_ref[0].copy()
    if peer is not None:
        peer.reset()
    gc_was = gc.isenabled()
    gc.disable()  # a collection inside one step is noise, not the filter's cost
    try:
        for i in range(T):
            u_nom = scene.qdot_ref[i] + 2.0 * pin.difference(robot.model, q, scene.q_ref[i])
            t0 = time.perf_counter()
            res = f.solve(q, u_nom, scene.obstacles[i])
            wall.append(time.perf_counter() - t0)
            q = pin.integrate(robot.model, q, res.u * scene.dt)
            for p in PARTS:
                parts[p].append(res.timings[p])
            statuses[str(res.status)] = statuses.get(str(res.status), 0) + 1
            solvers[res.solver] = solvers.get(res.solver, 0) + 1
            active += bool(res.active.any())
            if peer is not None:
                peer_wall.append(peer.step(i))
            if i % 500 == 499:
                gc.collect()
    finally:
        if gc_was:
            gc.enable()
    out: dict[str, Any] = {
        "method": method,
        "steps": T,
        "step": _stats(wall),
        **{p: _stats(v) for p, v in parts.items()},
        "active_share": active / T,
        "statuses": statuses,
        "solvers": solvers,
    }
    if peer is not None:
        out["mink"] = _stats(peer_wall)
        out["mink_ratio"] = out["mink"]["median_us"] / out["step"]["median_us"]
    return out


def time_mink_collision(scene: BenchScene, warmup: int = 50) -> dict[str, Any]:
    """Time mink's collision IK alone in closed loop on the scene (see :class:`MinkPeer`)."""
    peer = MinkPeer(scene, warmup)
    wall = [peer.step(i) for i in range(len(scene.q_ref))]
    return {"method": "mink solve_ik + CollisionAvoidanceLimit", "steps": len(wall), "step": _stats(wall)}


def memory_check(robot: Robot, steps: int, method: str = "drcbf-tight", n_obstacles: int = 7) -> dict[str, Any]:
    """Run ``steps`` filter steps on a looped scene; RSS and step time at the start and the end."""
    scene = record_scene(robot, n_obstacles, 2000, seed=1)
    from wbsafe.filter import SafetyFilter

    f = SafetyFilter(robot, method=method)
    T = len(scene.q_ref)
    checkpoints = []
    window: list[float] = []
    for i in range(steps):
        j = i % T
        t0 = time.perf_counter()
        f.solve(scene.q_ref[j], scene.qdot_ref[j], scene.obstacles[j])
        window.append(time.perf_counter() - t0)
        if len(window) == 2000 or i == steps - 1:
            rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
            checkpoints.append({"step": i + 1, "max_rss_mb": rss_mb, "median_us": float(np.median(window) * 1e6)})
            window = []
    return {"robot": robot.name, "method": method, "steps": steps, "checkpoints": checkpoints,
            "rss_growth_mb": checkpoints[-1]["max_rss_mb"] - checkpoints[0]["max_rss_mb"]}


def run_bench(robots: Sequence[str], counts: Sequence[int], methods: Sequence[str], steps: int,
              mink: bool = True, progress: bool = True, interleave: bool = True,
              cells: Sequence[str] = ("none",), scenes: Sequence[str] = ("sweep",)) -> dict[str, Any]:
    """The whole benchmark; returns the JSON-able report.

    ``interleave``: mink's loop runs step by step beside each method's (the default: both
    see the same machine noise, and each runs with the caches the other left, as in a
    control loop that does other work between steps); False times mink's loop once per
    scene, alone, after the methods (each loop then runs with warm caches).
    """
    out: dict[str, Any] = {
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "python": sys.version.split()[0]},
        "steps": steps,
        "mink_timing": ("interleaved" if interleave else "separate") if mink else "none",
        "results": [],
    }
    for name in robots:
        from wbsafe.robot import Robot

        robot = Robot.load(name)
        for m, kind in [(m, kind) for m in counts for kind in scenes]:
            if progress:
                print(f"[bench] {name}, {m} sphere(s), {kind} scene: recording {steps} steps ...", flush=True)
            scene = record_scene(robot, m, steps) if kind == "sweep" else crowded_scene(robot, m, steps)
            peer = MinkPeer(scene) if mink and interleave else None
            rows = []
            env = cell_environment(scene) if "cell" in cells else []
            runs = [(method, cell) for method in methods for cell in cells]
            for method, cell in runs:
                r = time_filter(scene, method, peer=peer, environment=env if cell == "cell" else ())
                r["cell"] = cell
                rows.append(r)
                if progress:
                    label = method if cell == "none" else f"{method}+cell"
                    line = (f"[bench]   {label:18s} median {r['step']['median_us']:7.1f} us  "
                            f"p99 {r['step']['p99_us']:7.1f} us  active {r['active_share']:.0%}")
                    if peer is not None:
                        line += (f"  | mink (interleaved) median {r['mink']['median_us']:7.1f} us  "
                                 f"p99 {r['mink']['p99_us']:7.1f} us  ratio {r['mink_ratio']:.2f}")
                    print(line, flush=True)
            if mink and not interleave:
                alone = time_mink_collision(scene)["step"]
                for r in rows:
                    r["mink"] = alone
                    r["mink_ratio"] = alone["median_us"] / r["step"]["median_us"]
                if progress:
                    print(f"[bench]   {'mink alone':13s} median {alone['median_us']:7.1f} us  "
                          f"p99 {alone['p99_us']:7.1f} us", flush=True)
            out["results"].append({"robot": name, "obstacles": m, "scene": kind, "methods": rows})
    return out


def format_table(report: dict[str, Any]) -> str:
    """A Markdown table of a :func:`run_bench` report."""
    lines = [
        "| robot | spheres | scene | cell | method | step median [µs] | p99 [µs] | max [µs] | kin [µs] | geom [µs] | "
        "assembly [µs] | solve [µs] | active [% of steps] | mink median [µs] | mink / filter |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in report["results"]:
        for r in e["methods"]:
            # per-method peer (interleaved or separate); reports before that kept one per scene
            peer = r.get("mink") or e.get("mink", {}).get("step", {})
            mk = peer.get("median_us", float("nan"))
            lines.append(
                f"| {e['robot']} | {e['obstacles']} | {e.get('scene', 'sweep')} | {r.get('cell', 'none')} | "
                f"{r['method']} | {r['step']['median_us']:.0f} | "
                f"{r['step']['p99_us']:.0f} | {r['step'].get('max_us', float('nan')):.0f} | "
                f"{r['kinematics']['median_us']:.0f} | {r['geometry']['median_us']:.0f} | "
                f"{r['assembly']['median_us']:.0f} | {r['solve']['median_us']:.0f} | {r['active_share']:.0%} | "
                f"{mk:.0f} | {r.get('mink_ratio', float('nan')):.2f} |"
            )
    return "\n".join(lines)


def _cmd_bench(args: argparse.Namespace) -> int:
    from wbsafe.jit import start_child

    start_child()
    robots = [s for s in args.robots.split(",") if s]
    counts = [int(s) for s in args.obstacles.split(",") if s]
    methods = [s for s in args.methods.split(",") if s]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        print(f"wbsafe bench: unknown method(s) {unknown}; expected some of {METHODS}", file=sys.stderr)
        return 2
    scenes = [s for s in args.scene.split(",") if s]
    if not scenes or set(scenes) - set(SCENES):
        print(f"wbsafe bench: --scene takes some of {list(SCENES)}; got {args.scene!r}", file=sys.stderr)
        return 2
    cells = [s for s in args.cells.split(",") if s]
    if not cells or set(cells) - set(CELLS):
        print(f"wbsafe bench: --cells takes some of {list(CELLS)}; got {args.cells!r}", file=sys.stderr)
        return 2
    from wbsafe.jit import precompile

    precompile(robots[0], methods, progress=lambda line: print(f"[bench] {line}", flush=True))
    report = run_bench(robots, counts, methods, args.steps, mink=not args.no_mink,
                       interleave=args.mink_timing == "interleaved", cells=cells, scenes=scenes)
    if args.memory:
        print(f"[bench] memory: {args.memory} steps of drcbf-tight on {robots[-1]} with 7 spheres ...", flush=True)
        from wbsafe.robot import Robot

        report["memory"] = memory_check(Robot.load(robots[-1]), args.memory)
        cps = report["memory"]["checkpoints"]
        print(f"[bench]   max RSS {cps[0]['max_rss_mb']:.1f} -> {cps[-1]['max_rss_mb']:.1f} MB, "
              f"median step {cps[0]['median_us']:.0f} -> {cps[-1]['median_us']:.0f} us", flush=True)
    print(format_table(report))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2))
        print(f"wrote {args.json}")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``wbsafe bench`` to the CLI."""
    p = sub.add_parser(
        "bench",
        help="per-step latency of every method, with mink's collision IK beside it",
        description="Time SafetyFilter.solve on seeded scenes (robot x sphere count x method): median and p99 "
        "of the whole step [µs] and of its parts (kinematics, geometry, assembly, solve), the share of steps with "
        "an active constraint, and mink's solve_ik with its CollisionAvoidanceLimit on the same scene, "
        "interleaved step by step so that both meet the same machine noise.",
    )
    p.add_argument("--robots", default="panda,ur3", help="comma-separated robot names (default: panda,ur3)")
    p.add_argument("--obstacles", default="1,4,7", help="comma-separated sphere counts (default: 1,4,7)")
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated methods (default: all)")
    p.add_argument("--steps", type=int, default=2000, help="timed steps per configuration (default: 2000)")
    p.add_argument("--no-mink", action="store_true", help="skip the mink comparison")
    p.add_argument("--scene", default="sweep", help="comma-separated: sweep (tracked spheres around a moving "
                   "arm), crowded (beliefs of 3 cm / 0.1 m/s on spheres 1-3 cm off the links: every step "
                   "infeasible) (default: sweep)")
    p.add_argument("--cells", default="none", help="comma-separated: none (the scene alone), cell (with a table "
                   "and two walls, see cell_environment); each method runs in each (default: none)")
    p.add_argument("--mink-timing", choices=["interleaved", "separate"], default="interleaved",
                   help="mink's loop step by step beside each method's (default), or alone after them")
    p.add_argument("--memory", type=int, default=0, metavar="STEPS",
                   help="also run STEPS drcbf-tight steps and report RSS and step time at start and end")
    p.add_argument("--json", default=None, metavar="PATH", help="write the report as JSON")
    p.set_defaults(func=_cmd_bench)
