"""A new user's first minutes, timed: cold and warm ``wbsafe run``, ``import wbsafe``,
``wbsafe --help``, a second ``Robot.load`` in a new process, and the slowest of 1000 filter
steps after ``warmup()`` that visit every status.

    python tools/first_hour.py [--json out.json]

"Cold" runs with empty compile and capsule-fit caches (``NUMBA_CACHE_DIR`` and
``WBSAFE_CACHE_DIR`` pointed at fresh folders); every other line reuses them. Each command
runs in its own process with the interpreter running this script (so: the venv it is in).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

STEPS_CODE = r"""
import time, numpy as np, wbsafe
from wbsafe.filter import InfeasibilityPolicy
robot = wbsafe.Robot.load("panda")
sf = wbsafe.SafetyFilter(robot)
brake_only = wbsafe.SafetyFilter(robot, policy=InfeasibilityPolicy(("brake",)))  # the fallback status
sf.warmup()
brake_only.warmup()
q = robot.home.copy()
hand = robot.frame_placement(q).translation
cov = np.diag([1e-4] * 3 + [1e-3] * 3)
worst, seen = 0.0, {}
for k in range(1000):
    phase = k % 5  # far (passthrough), near (solved), on the hand (relaxed; then braked), NaN nominal
    gap = [0.6, 0.25, 0.0, 0.0, 0.25][phase]
    ob = wbsafe.Obstacle(np.r_[hand + np.array([gap, 0.0, 0.0]), -0.3, 0.0, 0.0], cov, 0.05)
    u_nom = np.full(robot.nv, np.nan) if phase == 4 else 0.3 * np.sin(0.01 * k + np.arange(robot.nv))
    f = brake_only if phase == 3 else sf
    t = time.perf_counter()
    res = f.solve(q, u_nom, [ob])
    worst = max(worst, time.perf_counter() - t)
    key = res.solver if res.solver == "passthrough" else str(res.status)
    key += "" if res.nominal_valid else " (nominal NaN)"
    seen[key] = seen.get(key, 0) + 1
print(worst * 1e3, seen)
"""

def timed(cmd: list[str], env: dict[str, str]) -> tuple[float, str]:
    t = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    return time.perf_counter() - t, out.stdout


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the timings here")
    args = ap.parse_args()
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": f"{tmp}/numba", "WBSAFE_CACHE_DIR": f"{tmp}/fits"}
        rows: dict[str, float] = {}
        rows["wbsafe run, empty caches [s]"], _ = timed([py, "-m", "wbsafe.cli", "run", "--quiet"], env)
        rows["wbsafe run, warm [s]"], _ = timed([py, "-m", "wbsafe.cli", "run", "--quiet"], env)
        rows["import wbsafe [s]"], _ = timed([py, "-c", "import wbsafe"], env)
        rows["wbsafe --help [s]"], _ = timed([py, "-m", "wbsafe.cli", "--help"], env)
        load = ("import time; t0 = time.perf_counter(); import wbsafe.robot; t = time.perf_counter(); "
                "wbsafe.robot.Robot.load('panda'); print(t - t0, time.perf_counter() - t)")
        _, out = timed([py, "-c", load], env)
        imports, loading = map(float, out.strip().splitlines()[-1].split())
        rows["import wbsafe.robot (Pinocchio, Coal, numba) in a new process [s]"] = imports
        rows["then Robot.load('panda'), fits cached [s]"] = loading
        _, out = timed([py, "-c", STEPS_CODE], env)
        worst, seen = out.strip().splitlines()[-1].split(" ", 1)
        rows["slowest of 1000 steps after warmup() [ms]"] = float(worst)
    for k, v in rows.items():
        print(f"| {k} | {v:.3f} |")
    print(f"statuses of the 1000 steps: {seen}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"timings": rows, "statuses": seen, "python": py}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
