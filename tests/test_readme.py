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


def test_quickstart_runs_and_moves_the_arm_away():
    code = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)[0]
    ns: dict = {}
    exec(compile(code, "README quickstart", "exec"), ns)
    result = ns["result"]
    assert str(result.status) == "solved"
    assert np.all(np.isfinite(result.u))
    assert np.linalg.norm(result.u) > 0.1  # the zero nominal command was overridden to dodge
    assert result.min_margin >= -1e-7
