"""A real Monte Carlo sweep, end to end through ``wbsafe sweep``, at a size CI affords.

Marked ``study``: the default test run (and CI) runs it with a few trials per cell;
``WBSAFE_STUDY_SCALE=10 python -m pytest -m study`` runs it ten times larger. The full
study is a documented command (docs/results.md), not a test.
"""

from __future__ import annotations

import json
import os

import pytest

from wbsafe.cli import main
from wbsafe.experiments.sweep import SweepSpec, is_timing_field, read_rows, run_task

pytestmark = pytest.mark.study

SCALE = float(os.environ.get("WBSAFE_STUDY_SCALE", "1"))
TRIALS = max(2, round(3 * SCALE))


def _strip(row):
    return {k: v for k, v in row.items() if not is_timing_field(k)}


def test_reduced_panda_crossing_sweep(tmp_path, capsys):
    out = tmp_path / "sweep"
    rc = main(
        [
            "sweep",
            "--scenario",
            "panda-crossing",
            "--methods",
            "none,drcbf-tight",
            "--sigmas",
            "0.1",
            "--trials",
            str(TRIALS),
            "--workers",
            "1",
            "--out",
            str(out),
            "--no-radius-plot",
        ]
    )
    assert rc == 0
    rows = read_rows(out)
    assert len(rows) == 2 * TRIALS and len({r["key"] for r in rows}) == 2 * TRIALS
    by_method: dict[str, list[dict]] = {}
    for r in rows:
        assert r["outcome"] in ("success", "collision", "stuck")
        by_method.setdefault(r["method"], []).append(r)
    # the scenario's premise: the sphere crosses the unfiltered hand's path in every trial,
    # and the tight DR-CBF avoids it (0 collisions in 1000 trials at this sigma in the study)
    assert all(r["outcome"] == "collision" for r in by_method["none"])
    assert all(r["outcome"] != "collision" for r in by_method["drcbf-tight"])
    assert all(r["min_distance"] > 0.0 for r in by_method["drcbf-tight"])
    assert all(r["status_solved"] + r.get("status_passthrough", 0) > 0 for r in by_method["drcbf-tight"])
    # the summary: rates sum to one, intervals contain them
    summary = json.loads((out / "summary.json").read_text())
    cells = summary["cells"] if isinstance(summary, dict) else summary
    assert len(cells) == 2
    for c in cells:
        assert c["success"] + c["collision"] + c["stuck"] == pytest.approx(1.0)
        for k in ("success", "collision", "stuck"):
            lo, hi = c[f"{k}_ci"]
            assert lo <= c[k] <= hi
    assert "| drcbf-tight |" in capsys.readouterr().out
    # any trial reruns alone to the same row
    spec = SweepSpec("panda-crossing", ("none", "drcbf-tight"), (0.1,), TRIALS)
    task = spec.tasks()[-1]
    again = run_task(task)
    (row,) = [r for r in rows if r["key"] == task.key]
    assert _strip(again) == _strip(row)


def test_sensor_fault_override_reaches_the_trials(tmp_path):
    out = tmp_path / "dropout"
    rc = main(
        [
            "sweep",
            "--scenario",
            "panda-crossing",
            "--methods",
            "drcbf-tight",
            "--sigmas",
            "0.05",
            "--trials",
            "2",
            "--workers",
            "1",
            "--set",
            "sensor.dropout_prob=0.5",
            "--out",
            str(out),
            "--no-radius-plot",
        ]
    )
    assert rc == 0
    rows = read_rows(out)
    ticks = sum(r["sensor_ticks"] for r in rows)
    dropped = sum(r["sensor_dropped"] for r in rows)
    assert ticks > 100
    assert 0.35 < dropped / ticks < 0.65  # one obstacle, half its readings lost
    assert json.loads((out / "sweep.json").read_text())["overrides"] == {"sensor.dropout_prob": 0.5}
