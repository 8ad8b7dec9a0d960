"""Metrics of trials: path length, distances, rates, and the one-screen summary of a trial."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from wbsafe.experiments.trial import TrialResult

__all__ = [
    "OUTCOMES",
    "count",
    "format_summary",
    "outcome_rates",
    "path_length",
    "percentile",
]

#: The outcomes of a trial.
OUTCOMES = ("success", "collision", "stuck")


def path_length(points: ArrayLike) -> float:
    """Length [m] of the polyline through ``points`` (T, 3) (0 for fewer than two points)."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(P) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1)))


def percentile(values: ArrayLike, q: float) -> float:
    """The ``q``-th percentile of the finite ``values`` (nan when there are none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.percentile(v, q)) if v.size else math.nan


def count(labels: Iterable[Any], keys: Sequence[str] = ()) -> dict[str, int]:
    """How often each label occurs, with every one of ``keys`` present (0 if absent)."""
    c = Counter(str(x) for x in labels)
    out = {k: 0 for k in keys}
    out.update(c)
    return out


def outcome_rates(rows: Iterable[Mapping[str, Any]]) -> dict[str, float]:
    """Success, collision and stuck rates of trial rows (``TrialResult.to_row()``), and ``n``."""
    outcomes = [str(r["outcome"]) for r in rows]
    n = len(outcomes)
    rates: dict[str, float] = {f"{o}_rate": (outcomes.count(o) / n if n else math.nan) for o in OUTCOMES}
    rates["n"] = float(n)
    return rates


def format_summary(result: TrialResult) -> str:
    """A few lines that say how a trial went (the ``wbsafe run`` summary)."""
    r = result
    ttg = f"{r.time_to_goal:.3f} s" if math.isfinite(r.time_to_goal) else "-"
    statuses = ", ".join(f"{k} {v}" for k, v in r.status_counts.items() if v) or "-"
    tracks = ", ".join(f"{k} {v}" for k, v in r.track_counts.items() if v) or "-"
    med = r.median_filter_time
    med_s = f"{1e6 * med:.0f} µs" if math.isfinite(med) else "-"
    sigma = "oracle" if r.oracle else f"{r.sigma:g} m"
    return "\n".join(
        [
            f"scenario {r.scenario}  method {r.method}  sigma {sigma}  seed {r.seed}  mode {r.mode}  "
            f"nominal {r.nominal}",
            f"outcome        {r.outcome.upper()} after {r.duration:.3f} s ({r.n_steps} control steps)",
            f"min distance   {r.min_distance:.4f} m (link {r.min_distance_link}; collision below "
            f"{r.collision_threshold:g} m)",
            f"time to goal   {ttg}   targets reached {r.targets_reached}/{r.n_targets}   ee path {r.path_length:.3f} m",
            f"filter status  {statuses}",
            f"tracks         {tracks}",
            f"CBF violation  {100 * r.cbf_violation_fraction:.1f} % of steps under the true obstacle state",
            f"filter step    median {med_s}   trial wall time {r.wall_time:.2f} s",
        ]
    )
