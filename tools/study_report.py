"""Summarise a sweep folder for docs/results.md: rates with Wilson intervals, the share of
steps each method spent relaxed (its own constraints infeasible), and the per-step CBF
violation frequency under the true obstacle state against eps.

    python tools/study_report.py out/study/panda-crossing [--eps 0.05]

Several folders (e.g. a kappa sweep of the DR methods and a margin sweep of
fixed-margin) are summarised together into ``--out``, so that one collision-vs-stuck
plot holds every method's curve::

    python tools/study_report.py out/tradeoff-kappa out/tradeoff-margin --out out/tradeoff
"""

from __future__ import annotations

import argparse
from collections import defaultdict

from wbsafe.experiments.summary import summarize, to_markdown, write_summary
from wbsafe.experiments.sweep import read_rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--eps", type=float, default=0.05)
    ap.add_argument("--out", default=None, help="where the summary goes (default: the only folder)")
    ap.add_argument("--title", default=None)
    args = ap.parse_args()
    if len(args.folders) > 1 and args.out is None:
        ap.error("give --out when summarising several folders")
    out = args.out or args.folders[0]
    rows = [r for f in args.folders for r in read_rows(f)]
    write_summary(rows, out, title=args.title or out)
    print(to_markdown(summarize(rows)))
    agg: dict[tuple[str, float], list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0, 0.0])
    for r in rows:
        a = agg[(r["method"], float(r["sigma"]))]
        a[0] += r.get("status_relaxed", 0)
        a[1] += r["n_steps"]
        a[2] += r.get("cbf_violation_fraction", 0.0) * r["n_steps"]
        a[3] += r.get("status_fallback", 0)
    print("| method | sigma [m] | steps | relaxed share | fallback steps | CBF violated per step (true state) "
          f"| vs eps = {args.eps} |")
    print("|---|---|---|---|---|---|---|")
    for (m, s), (rel, n, viol, fb) in sorted(agg.items()):
        v = viol / n if n else float("nan")
        cmp = "n/a (no eps)" if m not in ("drcbf", "drcbf-tight") else ("below" if v <= args.eps else "ABOVE")
        print(f"| {m} | {s:g} | {int(n)} | {rel / n:.3f} | {int(fb)} | {v:.4f} | {cmp} |")
    print(f"\n{len(rows)} rows")


if __name__ == "__main__":
    main()
