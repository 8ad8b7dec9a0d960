"""The scenario scripts in scenarios/ run as a user runs them (a fresh process, public API
only) and print what they claim."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scenarios"


def run(name: str, *args: str, tmp: Path | None = None) -> str:
    out = subprocess.run([sys.executable, str(SCRIPTS / name), *args], capture_output=True, text=True, timeout=600,
                         cwd=tmp)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def number(pattern: str, text: str) -> float:
    m = re.search(pattern, text)
    assert m, (pattern, text)
    return float(m.group(1))


def test_every_script_is_short_and_tested() -> None:
    scripts = sorted(p.name for p in SCRIPTS.glob("*.py") if p.name != "__init__.py")
    assert len(scripts) >= 5
    for p in SCRIPTS.glob("*.py"):
        if p.name == "__init__.py":
            continue
        assert len(p.read_text().splitlines()) <= 80, p.name
        assert f'"{p.name}"' in Path(__file__).read_text(), f"{p.name} has no test here"


def test_own_urdf() -> None:
    out = run("own_urdf.py")
    assert "ur5: 8 capsules, status solved" in out
    assert number(r"\|u\| = ([0-9.]+)", out) > 0.1  # the ball made it move


def test_loop_to_rerun(tmp_path: Path) -> None:
    out = run("loop_to_rerun.py", "--steps", "200", "--rrd", str(tmp_path / "loop.rrd"))
    assert (tmp_path / "loop.rrd").stat().st_size > 10_000
    assert 0.0 < number(r"closest link-ball distance ([0-9.]+)", out) < 0.3


def test_placo_nominal() -> None:
    pytest.importorskip("placo")
    out = run("placo_nominal.py", "--steps", "300")
    assert "'solved'" in out and number(r"closest ([0-9.]+) m", out) > 0.0
    assert number(r"target error ([0-9.]+) m", out) < 0.05


def test_tracker_bank_dropouts() -> None:
    out = run("tracker_bank_dropouts.py", "--steps", "100")
    assert number(r"^(\d+) readings lost", out) > 30
    assert "last step solved" in out or "last step relaxed" in out


def test_static_cell() -> None:
    out = run("static_cell.py", "--steps", "250")
    assert number(r"(\d+) solids", out) == 8
    assert number(r"closest capsule-solid distance ([0-9.]+) m", out) >= 0.009  # the 1 cm margin, kept
