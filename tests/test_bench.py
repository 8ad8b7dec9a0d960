"""``wbsafe bench`` on a tiny configuration: report structure, interleaved mink peer, table."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from wbsafe.bench import PARTS, format_table, run_bench
from wbsafe.cli import main


@pytest.fixture(scope="module")
def report() -> dict:
    return run_bench(["ur3"], [2], ["nominal", "drcbf-tight"], steps=60, mink=True, progress=False)


def test_report_has_every_part_and_an_interleaved_peer(report: dict) -> None:
    (entry,) = report["results"]
    assert (entry["robot"], entry["obstacles"]) == ("ur3", 2)
    assert [r["method"] for r in entry["methods"]] == ["nominal", "drcbf-tight"]
    for r in entry["methods"]:
        assert r["steps"] == 60 and sum(r["statuses"].values()) == 60 and sum(r["solvers"].values()) == 60
        for p in ("step", *PARTS):
            st = r[p]
            assert 0.0 < st["median_us"] <= st["p99_us"], (p, st)
        # the parts are inside the step's wall time; the peer ran once per filter step
        assert r["total"]["median_us"] <= r["step"]["p99_us"]
        assert r["mink"]["median_us"] > 0.0
        assert math.isclose(r["mink_ratio"], r["mink"]["median_us"] / r["step"]["median_us"])
        assert 0.0 <= r["active_share"] <= 1.0


def test_table_has_one_row_per_method_with_its_own_peer(report: dict) -> None:
    lines = format_table(report).splitlines()
    assert len(lines) == 2 + 2
    for line, r in zip(lines[2:], report["results"][0]["methods"], strict=True):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[:5] == ["ur3", "2", "sweep", "none", r["method"]]
        assert float(cells[7]) == pytest.approx(r["step"]["max_us"], abs=0.5) and float(cells[7]) >= float(cells[6])
        assert float(cells[13]) == pytest.approx(r["mink"]["median_us"], abs=0.5)
        assert float(cells[14]) == pytest.approx(r["mink_ratio"], abs=0.005)


def test_the_cell_scene_adds_three_solids_near_the_sweep_and_their_rows() -> None:
    from wbsafe.bench import cell_environment, record_scene, time_filter
    from wbsafe.environment import HalfSpace
    from wbsafe.robot import Robot

    scene = record_scene(Robot.load("ur3"), 2, 80)
    env = cell_environment(scene)
    assert len(env) == 3 and all(isinstance(s, HalfSpace) for s in env)
    robot = scene.robot
    kin = robot.kinematics(scene.q_ref[0])
    use = ~robot.capsule_fixed
    gaps = [float(s.contacts(kin.a, kin.b, robot.capsule_radius, use, 1.0).distance.min()) for s in env]
    assert all(0.0 < g < 0.5 for g in gaps), gaps  # clear of the sweep's start, near enough to count
    r = time_filter(scene, "drcbf-tight", warmup=5, environment=env)
    assert r["steps"] == 80 and sum(r["statuses"].values()) == 80


def test_cli_writes_json_and_rejects_unknown_methods(tmp_path, capsys) -> None:
    out = tmp_path / "b.json"
    rc = main(["bench", "--robots", "ur3", "--obstacles", "1", "--methods", "nominal", "--steps", "60", "--no-mink",
               "--json", str(out)])
    assert rc == 0
    rep = json.loads(out.read_text())
    assert rep["steps"] == 60 and "mink" not in rep["results"][0]["methods"][0]
    rc = main(["bench", "--robots", "ur3", "--obstacles", "1", "--methods", "nominal,drcbf-tight", "--steps", "60",
               "--mink-timing", "separate", "--json", str(out)])
    rep = json.loads(out.read_text())
    assert rc == 0 and rep["mink_timing"] == "separate"
    a, b = rep["results"][0]["methods"]
    assert a["mink"] == b["mink"]  # one mink loop per scene, timed alone
    assert math.isclose(b["mink_ratio"], b["mink"]["median_us"] / b["step"]["median_us"])
    assert main(["bench", "--methods", "nominal,magic"]) == 2
    assert "unknown method(s) ['magic']" in capsys.readouterr().err


def test_the_crowded_scene_is_infeasible_at_every_step() -> None:
    from wbsafe.bench import crowded_scene, time_filter
    from wbsafe.robot import Robot

    robot = Robot.load("ur3")
    scene = crowded_scene(robot, 7, 60)
    kin = robot.kinematics(scene.q_ref[0])
    pairs = kin.obstacle_pairs(scene.true_centres[0], np.full(7, scene.radius))
    gaps = [float(pairs.distance[pairs.obstacle == j].min()) for j in range(7)]
    assert all(0.005 < g < 0.035 for g in gaps), gaps  # 1-3 cm off the nearest link (a little jitter)
    r = time_filter(scene, "drcbf-tight", warmup=5)
    assert r["statuses"] == {"relaxed": 60}
    assert r["step"]["max_us"] >= r["step"]["p99_us"] >= r["step"]["median_us"] > 0

