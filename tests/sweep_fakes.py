"""A cheap, deterministic stand-in for a trial, importable by sweep worker processes."""

from __future__ import annotations

import time
from typing import Any

import numpy as np


def fake_task(task: Any) -> dict[str, Any]:
    """Outcome drawn from the task's seed (method shifts the odds); sleeps a little."""
    time.sleep(0.02)
    rng = np.random.default_rng(task.seed)
    u = rng.uniform()
    bias = {"nominal": 0.3, "drcbf-tight": 0.05}.get(task.method, 0.1)
    outcome = "collision" if u < bias else ("stuck" if u > 0.95 else "success")
    return {
        "key": task.key, "trial": task.index, "method": task.method, "sigma": task.sigma, "seed": task.seed,
        "cell_params": "{}" if not task.params else __import__("json").dumps(dict(task.params), sort_keys=True),
        "outcome": outcome, "min_distance": float(u), "time_to_goal": 1.0 + u, "n_steps": 100,
        "cbf_violation_fraction": 0.01 * u, "wall_time": time.time(),
    }
