"""Summaries of sweep rows: rates with Wilson intervals per cell, Markdown, JSON and plots."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

OUTCOMES = ("success", "collision", "stuck")


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial rate ``k/n`` (robust at rates near 0 or 1)."""
    if n <= 0:
        return (math.nan, math.nan)
    from scipy.stats import norm  # here: importing scipy.stats costs about a second

    z = float(norm.ppf(0.5 + confidence / 2.0))
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # exact at the ends (round-off leaves ~1e-17 otherwise, outside a rate of 0 or 1)
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return (lo, hi)


@dataclass(frozen=True)
class CellSummary:
    """Outcome rates of one (method, sigma, params) cell."""

    method: str
    sigma: float
    params: str  # JSON of the cell's parameter values
    n: int
    success: float
    collision: float
    stuck: float
    success_ci: tuple[float, float]
    collision_ci: tuple[float, float]
    stuck_ci: tuple[float, float]
    min_distance_median: float
    time_to_goal_median: float
    cbf_violation_fraction: float
    cbf_violation_active_fraction: float
    effective_radius_median: float
    filter_step_median_us: float


def _float(value: Any) -> float:
    """A row's number; ``None`` (NaN written as JSON null) and a missing field as NaN."""
    return math.nan if value is None else float(value)


def _nanmedian(values: Sequence[float]) -> float:
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else math.nan


def params_order(params: str) -> tuple[tuple[str, tuple[int, float, str]], ...]:
    """Sort key of a cell's JSON parameter string: numbers by value (``margin=0.1`` before
    ``margin=0.15``), other values by text."""
    out = []
    for k, v in sorted(json.loads(params).items()):
        num = isinstance(v, (int, float)) and not isinstance(v, bool)
        out.append((k, (0, float(v), "") if num else (1, 0.0, str(v))))
    return tuple(out)


def param_text(k: str, v: Any) -> str:
    """``k=v`` with a number in its shortest form (``kappa=0.5``, ``geometry=link-points``)."""
    num = isinstance(v, int | float) and not isinstance(v, bool)
    return f"{k}={v:g}" if num else f"{k}={str(v).lower() if isinstance(v, bool) else v}"


def summarize(rows: Iterable[Mapping[str, Any]]) -> list[CellSummary]:
    """One :class:`CellSummary` per cell, sorted by method, params and sigma."""
    cells: dict[tuple[str, float, str], list[Mapping[str, Any]]] = defaultdict(list)
    for r in rows:
        cells[(str(r["method"]), float(r["sigma"]), str(r.get("cell_params", "{}")))].append(r)
    out = []
    for (method, sigma, params), rs in sorted(cells.items(), key=lambda kv: (kv[0][0], params_order(kv[0][2]),
                                                                             kv[0][1])):
        n = len(rs)
        counts = {o: sum(1 for r in rs if r["outcome"] == o) for o in OUTCOMES}
        ttg = [float(r["time_to_goal"]) for r in rs if r["outcome"] == "success"]
        steps = np.array([float(r.get("n_steps", 0)) for r in rs])
        viol = np.array([float(r.get("cbf_violation_fraction", math.nan)) for r in rs])
        ok = np.isfinite(viol) & (steps > 0)
        act = np.array([float(r.get("active_steps", 0)) for r in rs])
        act_viol = np.array([_float(r.get("cbf_violation_active_fraction")) for r in rs])
        act_ok = np.isfinite(act_viol) & (act > 0)
        out.append(
            CellSummary(
                method=method,
                sigma=sigma,
                params=params,
                n=n,
                success=counts["success"] / n,
                collision=counts["collision"] / n,
                stuck=counts["stuck"] / n,
                success_ci=wilson_interval(counts["success"], n),
                collision_ci=wilson_interval(counts["collision"], n),
                stuck_ci=wilson_interval(counts["stuck"], n),
                min_distance_median=float(np.median([float(r["min_distance"]) for r in rs])),
                time_to_goal_median=float(np.median(ttg)) if ttg else math.nan,
                # steps-weighted: the per-step frequency over all steps of the cell
                cbf_violation_fraction=float(np.sum(viol[ok] * steps[ok]) / np.sum(steps[ok]))
                if ok.any()
                else math.nan,
                # over the steps where the filter changed the command, weighted the same way
                cbf_violation_active_fraction=float(np.sum(act_viol[act_ok] * act[act_ok]) / np.sum(act[act_ok]))
                if act_ok.any()
                else math.nan,
                effective_radius_median=_nanmedian([float(r.get("mean_effective_radius", math.nan)) for r in rs]),
                filter_step_median_us=1e6 * _nanmedian([float(r.get("median_filter_time", math.nan)) for r in rs]),
            )
        )
    return out


def _fmt_rate(p: float, ci: tuple[float, float]) -> str:
    return f"{p:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"


def to_markdown(cells: Sequence[CellSummary], title: str = "") -> str:
    """A Markdown table: rates with 95% Wilson intervals, distances, violation frequency."""
    lines = [f"## {title}", ""] if title else []
    lines += [
        "| method | params | sigma [m] | n | success [95% CI] | collision [95% CI] | stuck [95% CI] | "
        "min dist median [m] | time to goal [s] | CBF violated (true state), per step | "
        "per active step | filter step [µs] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        params = ", ".join(param_text(k, v) for k, v in json.loads(c.params).items()) or "-"
        lines.append(
            f"| {c.method} | {params} | {c.sigma:g} | {c.n} | {_fmt_rate(c.success, c.success_ci)} | "
            f"{_fmt_rate(c.collision, c.collision_ci)} | {_fmt_rate(c.stuck, c.stuck_ci)} | "
            f"{c.min_distance_median:.4f} | {c.time_to_goal_median:.2f} | {c.cbf_violation_fraction:.4f} | "
            f"{c.cbf_violation_active_fraction:.4f} | {c.filter_step_median_us:.0f} |"
        )
    return "\n".join(lines) + "\n"


def write_summary(rows: Sequence[Mapping[str, Any]], out_dir: str | Path, title: str = "") -> list[CellSummary]:
    """Write ``summary.md``, ``summary.json`` and the plots into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cells = summarize(rows)
    (out / "summary.md").write_text(to_markdown(cells, title))
    (out / "summary.json").write_text(json.dumps([asdict(c) for c in cells], indent=2, allow_nan=True))
    plot_rates(cells, out / "rates.png", title)
    if any(json.loads(c.params) for c in cells):
        plot_tradeoff(cells, out / "collision_vs_stuck.png", title)
    return cells


def plot_rates(cells: Sequence[CellSummary], path: Path, title: str = "") -> None:
    """Success / collision / stuck rate per sigma, one line per (method, params)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharey=True)
    groups: dict[tuple[str, str], list[CellSummary]] = defaultdict(list)
    for c in cells:
        groups[(c.method, c.params)].append(c)
    for (method, params), cs in sorted(groups.items()):
        cs = sorted(cs, key=lambda c: c.sigma)
        p = ", ".join(param_text(k, v) for k, v in json.loads(params).items())
        label = method + (f" ({p})" if p else "")
        s = [c.sigma for c in cs]
        for ax, name in zip(axes, OUTCOMES, strict=True):
            rate = np.array([getattr(c, name) for c in cs])
            ci = np.array([getattr(c, f"{name}_ci") for c in cs])
            # clip: at k = 0 or k = n the Wilson bound equals the rate up to round-off
            yerr = [np.maximum(rate - ci[:, 0], 0.0), np.maximum(ci[:, 1] - rate, 0.0)]
            ax.errorbar(s, rate, yerr=yerr, marker="o", capsize=3, label=label)
    for ax, name in zip(axes, OUTCOMES, strict=True):
        ax.set_title(name)
        ax.set_xlabel("sensor noise sigma [m]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("rate (95% Wilson CI)")
    axes[-1].legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def tradeoff_curves(cells: Sequence[CellSummary]) -> dict[tuple[str, float, str], list[CellSummary]]:
    """The curves of :func:`plot_tradeoff`: per (method, sigma), the parameter with the most
    values is the swept one; the other parameters (a missing one counts as a value) pick
    the curve, labelled ``"k=v, ..."`` (empty when there are none). Cells in sweep order."""
    by_ms: dict[tuple[str, float], list[CellSummary]] = defaultdict(list)
    for c in cells:
        by_ms[(c.method, c.sigma)].append(c)
    curves: dict[tuple[str, float, str], list[CellSummary]] = {}
    for (method, sigma), cs in by_ms.items():
        ps = [json.loads(c.params) for c in cs]
        keys = sorted({k for p in ps for k in p})
        swept = max(keys, key=lambda k: len({json.dumps(p.get(k)) for p in ps}), default=None)
        for c, p in zip(cs, ps, strict=True):
            fixed = ", ".join(param_text(k, p[k]) for k in keys if k != swept and k in p)
            curves.setdefault((method, sigma, fixed), []).append(c)
    return {k: sorted(v, key=lambda c: params_order(c.params)) for k, v in curves.items()}


def plot_tradeoff(cells: Sequence[CellSummary], path: Path, title: str = "") -> None:
    """Collision rate against stuck rate over the parameter sweep: one curve per (method, sigma).

    When no cell ever got stuck, the price of caution shows as time instead, and the x axis
    is the median time to goal of the successful trials (said on the axis).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_time = all(c.stuck == 0.0 for c in cells)
    fig, ax = plt.subplots(figsize=(7, 4.8))
    for (method, sigma, fixed), cs in sorted(tradeoff_curves(cells).items()):
        xs = [c.time_to_goal_median if by_time else c.stuck for c in cs]
        label = f"{method}, sigma={sigma:g}" + (f" ({fixed})" if fixed else "")
        ax.plot(xs, [c.collision for c in cs], marker="o", label=label, alpha=0.8)
        fixed_keys = {part.split("=", 1)[0] for part in fixed.split(", ") if part}
        for x, c in zip(xs, cs, strict=True):
            lab = ",".join(param_text(k, v) for k, v in json.loads(c.params).items() if k not in fixed_keys)
            ax.annotate(lab, (x, c.collision), fontsize=6, alpha=0.7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("median time to goal [s] (no trial got stuck)" if by_time else "stuck rate")
    ax.set_ylabel("collision rate")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title or "collision vs stuck over the parameter sweep (lower left is better)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_effective_radius(
    series: Mapping[str, tuple[Sequence[float], Sequence[float]]], path: Path, title: str = ""
) -> None:
    """Effective safety radius over time, one curve per label (e.g. per sigma), as in the paper's Fig. 4."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for label, (t, r) in series.items():
        ax.plot(t, r, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("effective safety radius [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@dataclass(frozen=True)
class PairedOutcomes:
    """Two cells compared trial by trial on the same seeds (one sigma).

    Attributes:
        sigma: sensor noise [m]; n: trials present in both cells (matched by seed).
        table: ``table[a][b]``: trials with outcome ``a`` under A and ``b`` under B.
        collision_a_only, collision_b_only: discordant collision pairs.
        collision_p: exact two-sided McNemar p-value of the collision difference.
        time_to_goal_ratio_median: median over trials both reached of ``t_A / t_B``.
    """

    sigma: float
    n: int
    table: dict[str, dict[str, int]]
    collision_a_only: int
    collision_b_only: int
    collision_p: float
    time_to_goal_ratio_median: float


def mcnemar_exact(b: int, c: int) -> float:
    """Exact two-sided McNemar p-value for ``b`` and ``c`` discordant pairs."""
    from scipy.stats import binom

    n = b + c
    return 1.0 if n == 0 else float(min(1.0, 2.0 * binom.cdf(min(b, c), n, 0.5)))


def paired_outcomes(rows_a: Iterable[Mapping[str, Any]], rows_b: Iterable[Mapping[str, Any]]) -> list[PairedOutcomes]:
    """Compare two cells' rows trial by trial: rows are matched by ``(sigma, seed)``, so the
    comparison is paired (the same obstacle and noise streams) whatever sweep each came from."""
    by_b = {(float(r["sigma"]), int(r["seed"])): r for r in rows_b}
    per_sigma: dict[float, list[tuple[Mapping[str, Any], Mapping[str, Any]]]] = defaultdict(list)
    for r in rows_a:
        key = (float(r["sigma"]), int(r["seed"]))
        if key in by_b:
            per_sigma[key[0]].append((r, by_b[key]))
    out = []
    for sigma, pairs in sorted(per_sigma.items()):
        table = {a: {b: 0 for b in OUTCOMES} for a in OUTCOMES}
        ratios = []
        for ra, rb in pairs:
            table[ra["outcome"]][rb["outcome"]] += 1
            if ra["outcome"] == rb["outcome"] == "success":
                ratios.append(float(ra["time_to_goal"]) / float(rb["time_to_goal"]))
        a_only = sum(table["collision"][o] for o in OUTCOMES if o != "collision")
        b_only = sum(table[o]["collision"] for o in OUTCOMES if o != "collision")
        out.append(PairedOutcomes(sigma, len(pairs), table, a_only, b_only, mcnemar_exact(a_only, b_only),
                                  float(np.median(ratios)) if ratios else math.nan))
    return out


def paired_markdown(results: Sequence[PairedOutcomes], label_a: str, label_b: str) -> str:
    """A Markdown table of :func:`paired_outcomes`."""
    lines = [
        f"A = {label_a}; B = {label_b}",
        "",
        "| sigma [m] | paired trials | A success / collision / stuck | B success / collision / stuck | "
        "A collides, B not | B collides, A not | McNemar p (collision) | median t_goal A/B |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        a = [sum(r.table[o].values()) for o in OUTCOMES]
        b = [sum(r.table[x][o] for x in OUTCOMES) for o in OUTCOMES]
        lines.append(
            f"| {r.sigma:g} | {r.n} | {' / '.join(map(str, a))} | {' / '.join(map(str, b))} | "
            f"{r.collision_a_only} | {r.collision_b_only} | {r.collision_p:.2g} | {r.time_to_goal_ratio_median:.3f} |"
        )
    return "\n".join(lines) + "\n"
