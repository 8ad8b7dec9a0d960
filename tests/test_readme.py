"""The README's Python quickstart runs and does what it says."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_opens_with_install_run_and_test_commands():
    text = README.read_text()
    first_block = re.search(r"```bash\n(.*?)```", text, re.S).group(1).strip().splitlines()
    assert first_block[0].startswith('pip install -e ".[dev]" && wbsafe run')
    assert first_block[1].startswith("python -m pytest -q")
    assert "python -m pytest -q" in (README.parent / ".ci" / "run").read_text()


def run_block(i: int, name: str) -> dict:
    """Run the README's ``i``-th Python block; its namespace."""
    code = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)[i]
    ns: dict = {}
    exec(compile(code, name, "exec"), ns)
    return ns


def test_quickstart_runs_and_moves_the_arm_away():
    result = run_block(0, "README quickstart")["result"]
    assert str(result.status) == "solved"
    assert np.all(np.isfinite(result.u))
    assert np.linalg.norm(result.u) > 0.1  # the zero nominal command was overridden to dodge
    assert result.min_margin >= -1e-7


def test_the_cell_example_runs_and_its_rows_hold():
    result = run_block(1, "README cell example")["result"]
    assert str(result.status) == "solved"
    margins = result.constraint_margins
    assert set(margins) == {"environment", "EndEffectorSpeed"} and len(margins["environment"]) > 0
    assert all(float(v.min()) >= -1e-7 for v in margins.values())
    assert len(result.pairs) > 0  # the forearm is near enough to be considered


def test_import_and_cli_help_load_no_heavy_dependency() -> None:
    """``import wbsafe`` and building the command line's parser import none of Pinocchio,
    numba, scipy.stats or filterpy: they load on first use (a fast start, ``wbsafe --help``)."""
    import subprocess
    import sys

    heavy = "('pinocchio', 'numba', 'scipy.stats', 'filterpy', 'coal', 'mujoco')"
    code = (f"import sys, wbsafe, wbsafe.cli as c; c.build_parser(); "
            f"print(','.join(m for m in {heavy} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""
    code2 = "import wbsafe; r = wbsafe.Robot; from wbsafe import SafetyFilter, load_scenario; print(r.__name__)"
    out2 = subprocess.run([sys.executable, "-c", code2], capture_output=True, text=True, check=True).stdout
    assert out2.strip() == "Robot"
