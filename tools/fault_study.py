"""Sensor-fault study: collision and stuck rates of every method under each sensor fault.

Runs one sweep per fault (``wbsafe sweep --set ...`` underneath, one sub-folder each) with
the same seeds as the fault-free sweep, so every fault meets the same obstacle speeds and
noise draws, then writes ``faults.md`` / ``faults.json`` and a bar chart ``faults.png``::

    python tools/fault_study.py --scenario panda-crossing --sigma 0.05 --trials 200 \\
        --workers 2 --out out/faults

Interrupted runs resume (each sub-folder is a resumable sweep). The ablation rows run
``drcbf-tight`` with the defence against a fault switched off (no chi-square gate for
outliers, no repeat rejection for a frozen sensor) to show what the defence buys.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from wbsafe.experiments.summary import CellSummary, summarize
from wbsafe.experiments.sweep import SweepSpec, read_rows, run_sweep

#: name -> (description, scenario overrides)
FAULTS: dict[str, tuple[str, dict[str, Any]]] = {
    "none": ("fault-free", {}),
    "dropout": ("50% of readings lost", {"sensor.dropout_prob": 0.5}),
    "outliers": ("3% of readings 10 sigma off", {"sensor.outlier_prob": 0.03, "sensor.outlier_magnitude": 10.0}),
    "latency": ("readings 3 sensor periods (60 ms) late", {"sensor.latency": 3}),
    "frozen": ("sensor frozen for 0.5 s from t = 0.3 s", {"sensor.freeze_after": 0.3, "sensor.freeze_duration": 0.5}),
}
#: ablations: drcbf-tight with a fault's defence switched off
ABLATIONS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "outliers-no-gate": ("outliers", "outliers, chi-square gate off", {"tracker.gate_prob": 1.0}),
    "frozen-no-repeat-check": ("frozen", "frozen, repeat rejection off", {"tracker.reject_repeats": False}),
}


def _pct(c: CellSummary, what: str) -> str:
    rate = getattr(c, what)
    lo, hi = getattr(c, f"{what}_ci")
    return f"{100 * rate:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def run(
    scenario: str, methods: tuple[str, ...], sigma: float, trials: int, workers: int, out: Path, ablation_trials: int
) -> dict[str, Any]:
    """Run every fault sweep (and the ablations) into ``out``; return the table as JSON."""
    results: dict[str, Any] = {}
    jobs: list[tuple[str, str, tuple[str, ...], int, Mapping[str, Any]]] = [
        (name, desc, methods, trials, ov) for name, (desc, ov) in FAULTS.items()
    ]
    for name, (base, desc, extra) in ABLATIONS.items():
        jobs.append((name, desc, ("drcbf-tight",), ablation_trials, {**FAULTS[base][1], **extra}))
    for name, desc, meths, n, ov in jobs:
        t0 = time.perf_counter()
        print(f"[faults] {name}: {desc}; overrides {dict(ov)}", flush=True)
        spec = SweepSpec(scenario, meths, (sigma,), n, overrides=dict(ov))
        rows = run_sweep(spec, out / name, workers=workers)
        cells = {c.method: c for c in summarize(rows)}
        results[name] = {
            "description": desc,
            "overrides": dict(ov),
            "wall_s": time.perf_counter() - t0,
            "cells": {
                m: {
                    "n": c.n,
                    "collision": c.collision,
                    "collision_ci": c.collision_ci,
                    "stuck": c.stuck,
                    "stuck_ci": c.stuck_ci,
                    "success": c.success,
                }
                for m, c in cells.items()
            },
            "_cells": cells,
        }
    return results


def to_markdown(results: Mapping[str, Any], methods: tuple[str, ...]) -> str:
    """The fault table: collision and stuck rate [%] with 95% Wilson intervals."""
    lines = [
        "| fault | " + " | ".join(f"{m} collision / stuck [%]" for m in methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for name, res in results.items():
        cells = res["_cells"]
        row = [f"{name}: {res['description']}"]
        for m in methods:
            c = cells.get(m)
            row.append("" if c is None else f"{_pct(c, 'collision')} / {_pct(c, 'stuck')} (n={c.n})")
        lines.append("| " + " | ".join(row) + " |")
    base = results["none"]["_cells"].get("drcbf-tight")
    if base is not None:
        lines.append("")
        lines.append(
            f"drcbf-tight fault-free collision rate: {100 * base.collision:.1f}% "
            f"({round(base.collision * base.n)}/{base.n}); allowed under a fault: at most twice that."
        )
        for name, res in results.items():
            c = res["_cells"].get("drcbf-tight")
            if name == "none" or c is None:
                continue
            k = round(c.collision * c.n)
            ok = c.collision <= 2 * base.collision
            lines.append(f"- {name}: {100 * c.collision:.1f}% ({k}/{c.n}) -> {'within' if ok else 'ABOVE'} 2x")
    return "\n".join(lines) + "\n"


def plot(results: Mapping[str, Any], methods: tuple[str, ...], path: Path, title: str) -> None:
    """Grouped bars: collision rate (solid) and stuck rate (hatched) per fault and method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [n for n in results if n in FAULTS]
    x = np.arange(len(names))
    w = 0.8 / len(methods)
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for i, m in enumerate(methods):
        coll = [results[n]["_cells"][m].collision * 100 if m in results[n]["_cells"] else np.nan for n in names]
        stuck = [results[n]["_cells"][m].stuck * 100 if m in results[n]["_cells"] else np.nan for n in names]
        pos = x - 0.4 + w * (i + 0.5)
        bars = ax.bar(pos, coll, w, label=m)
        ax.bar(pos, stuck, w, bottom=coll, color=bars[0].get_facecolor(), alpha=0.35, hatch="//")
        for xp, c_, s_ in zip(pos, coll, stuck, strict=True):  # small rates are invisible as bars
            if np.isfinite(c_):
                ax.annotate(
                    f"{c_:.1f}" + (f"+{s_:.1f}" if s_ else ""),
                    (xp, c_ + s_),
                    ha="center",
                    va="bottom",
                    fontsize=6,
                    rotation=90,
                    xytext=(0, 2),
                    textcoords="offset points",
                )
    ax.set_xticks(x, names)
    ax.set_ylim(0, 110)
    ax.set_ylabel("rate [%]: collision (solid) + stuck (hatched)")
    ax.set_title(title)
    ax.legend(fontsize=8, ncol=len(methods), loc="upper center", bbox_to_anchor=(0.5, -0.08))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="panda-crossing")
    ap.add_argument("--methods", default="nominal,fixed-margin,dr-radius,drcbf,drcbf-tight")
    ap.add_argument("--sigma", type=float, default=0.05, help="sensor noise std [m] (default 0.05)")
    ap.add_argument("--trials", type=int, default=200, help="trials per (fault, method) (default 200)")
    ap.add_argument("--ablation-trials", type=int, default=200, help="trials per ablation row (default 200)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="out/faults")
    ap.add_argument("--report-only", action="store_true", help="summarise the existing folders, run nothing")
    args = ap.parse_args()
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    out = Path(args.out)
    t0 = time.perf_counter()
    if args.report_only:
        results = {}
        for name in [*FAULTS, *ABLATIONS]:
            if (out / name / "rows.jsonl").exists():
                desc = FAULTS[name][0] if name in FAULTS else ABLATIONS[name][1]
                results[name] = {"description": desc, "_cells": {c.method: c for c in summarize(read_rows(out / name))}}
    else:
        results = run(args.scenario, methods, args.sigma, args.trials, args.workers, out, args.ablation_trials)
    md = f"## Sensor faults: {args.scenario}, sigma = {args.sigma:g} m\n\n" + to_markdown(results, methods)
    (out / "faults.md").write_text(md)
    (out / "faults.json").write_text(
        json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "_cells"} for k, v in results.items()}, indent=2)
    )
    plot(results, methods, out / "faults.png", f"{args.scenario}: sensor faults at sigma = {args.sigma:g} m")
    print(md)
    print(f"[faults] {time.perf_counter() - t0:.0f} s wall; {out / 'faults.md'}, {out / 'faults.png'}")


if __name__ == "__main__":
    main()
