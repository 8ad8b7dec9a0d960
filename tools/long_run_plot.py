"""Plot a long run of ``wbsafe bench --memory N --json F``: peak RSS and median step time
per 2000-step window against the step count, so growth or slowdown shows as a slope::

    wbsafe bench --robots ur3 --obstacles 7 --methods drcbf-tight --steps 500 --no-mink \\
        --memory 1000000 --json out/memory.json
    python tools/long_run_plot.py out/memory.json --out docs/figures/long-run.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("report", help="JSON written by wbsafe bench --memory ... --json")
    ap.add_argument("--out", default="long-run.png")
    args = ap.parse_args()
    mem = json.loads(Path(args.report).read_text())["memory"]
    cps = mem["checkpoints"]
    steps = np.array([c["step"] for c in cps], dtype=float)
    rss = np.array([c["max_rss_mb"] for c in cps])
    med = np.array([c["median_us"] for c in cps])

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax1.plot(steps, rss, lw=1.2)
    ax1.set_ylabel("peak RSS [MB]")
    lo, hi = rss.min(), rss.max()
    ax1.set_ylim(lo - max(1.0, 0.02 * lo), hi + max(1.0, 0.02 * hi))
    ax1.set_title(
        f"{mem['robot']}, {mem['method']}, {int(mem['steps']):,} steps: "
        f"RSS {rss[0]:.1f} -> {rss[-1]:.1f} MB, median step {med[0]:.0f} -> {med[-1]:.0f} µs"
    )
    ax1.title.set_fontsize(9)
    ax2.plot(steps, med, lw=0.8)
    ax2.set_ylabel("median step [µs]\n(per 2000 steps)")
    ax2.set_xlabel("filter steps")
    ax2.set_ylim(0, 1.2 * float(np.percentile(med, 99)))
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(
        f"wrote {args.out}: {len(cps)} windows; RSS {rss[0]:.2f} -> {rss[-1]:.2f} MB; "
        f"median step {med[0]:.0f} -> {med[-1]:.0f} µs (first/last window)"
    )


if __name__ == "__main__":
    main()
