"""Compiling ahead of a run (wbsafe.jit): the child's signatures cover every step path,
the stamps, and the two-process road."""

from __future__ import annotations

import time

import numpy as np
import pytest

import wbsafe
from wbsafe import jit
from wbsafe.barriers import BARRIERS
from wbsafe.filter import InfeasibilityPolicy


def test_child_signatures_cover_every_path(panda: wbsafe.Robot) -> None:
    """Every signature the filter calls the solver kernels with is one the child compiles,
    over every method, the slack problem, a static cell and a capsule obstacle; otherwise a
    cold start would compile it again in the parent."""
    cell = [wbsafe.HalfSpace([0, 0, 1], 0.0), wbsafe.Box([0.5, 0.0, 0.2], [0.1, 0.1, 0.1])]
    for method in sorted(BARRIERS):
        wbsafe.SafetyFilter(panda, method=method).warmup()
    wbsafe.SafetyFilter(panda, environment=cell).warmup()
    wbsafe.SafetyFilter(panda, policy=InfeasibilityPolicy(("slack", "brake"))).warmup()

    class PythonRoad(InfeasibilityPolicy):
        """A subclass walks the chain in Python: the slack QP called from Python."""

    wbsafe.SafetyFilter(panda, policy=PythonRoad()).warmup()
    sigs = jit.solver_signatures()
    assert set(sigs) == {f"wbsafe.filter._kernels:{k}" for k in ("_first_solve", "_relaxed_linear_qp", "_relaxed_step")}
    for qualified, listed in sigs.items():
        used = jit._dispatcher(qualified).signatures
        assert used, qualified  # the warm-ups above ran it
        assert set(used) <= set(listed), (qualified, used)


def test_stamps_skip_a_second_precompile(panda: wbsafe.Robot, monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.setenv("WBSAFE_CACHE_DIR", str(tmp_path))
    assert not jit.kernels_cached(["drcbf-tight", "fixed-margin"])
    lines: list[str] = []
    assert jit.precompile(panda, ["drcbf-tight"], workers=1, progress=lines.append) is True
    assert lines[0].startswith("compiling the filter's kernels") and lines[-1].startswith("compiled in")
    assert jit.kernels_cached(["drcbf-tight"]) and not jit.kernels_cached(["drcbf-tight", "fixed-margin"])
    stamps = sorted(p.name.split("-", 1)[1] for p in (tmp_path / "kernels").iterdir())
    assert stamps == ["drcbf-tight.done", "solvers.done"]
    t = time.perf_counter()
    assert jit.precompile(panda, ["drcbf-tight"], workers=1) is False
    assert time.perf_counter() - t < 0.5  # a stat of the sources, no filter built
    assert jit.precompile(panda, ["none"]) is False  # the unfiltered run needs no kernels
    assert jit.start_child() is False  # the solver kernels are stamped: no child to start
    # another numba cache folder is another cache: the stamps no longer apply
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert not jit.kernels_cached(["drcbf-tight"])


def test_two_processes(panda: wbsafe.Robot, monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """The child process road: it loads (here: from the warm numba cache) the solver kernels
    while this process assembles the rows; the filter then steps as before."""
    monkeypatch.setenv("WBSAFE_CACHE_DIR", str(tmp_path))
    assert jit.start_child(workers=1) is False  # one process: nothing to start
    assert jit.start_child() is True and jit.start_child() is True  # started once, then running
    assert jit.precompile(panda, ["fixed-margin"], workers=2) is True
    assert jit._child is None  # waited for and released
    assert jit.kernels_cached(["fixed-margin"])
    sf = wbsafe.SafetyFilter(panda, method="fixed-margin")
    res = sf.solve(panda.home, np.zeros(panda.nv), [])
    assert res.solver == "passthrough" and np.all(res.u == 0.0)


def test_no_child_left_behind(panda: wbsafe.Robot, monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """A child started at a command's entry is stopped when nothing needs it: an unfiltered
    run, a one-process precompile (which compiles here), numba's JIT disabled."""
    monkeypatch.setenv("WBSAFE_CACHE_DIR", str(tmp_path))
    assert jit.start_child() is True
    child = jit._child
    assert jit.precompile(panda, ["none"]) is False
    assert jit._child is None and child is not None and child.poll() is not None
    assert jit.start_child() is True
    child = jit._child
    assert jit.precompile(panda, ["nominal"], workers=1) is True  # compiled (loaded) here
    assert jit._child is None and child is not None and child.poll() is not None
    import numba

    monkeypatch.setattr(numba.config, "DISABLE_JIT", 1)
    monkeypatch.setenv("WBSAFE_CACHE_DIR", str(tmp_path / "other"))
    assert jit.start_child() is False and jit.precompile(panda, ["drcbf-tight"]) is False


def test_the_kernels_import_without_scipy_stats_or_filterpy() -> None:
    """The child process of :func:`wbsafe.jit.precompile` imports the kernels first thing,
    on a cold start's critical path: scipy.stats (0.8 s) and filterpy (which imports it)
    are imported where they are used, not by the kernels' modules."""
    import subprocess
    import sys

    code = ("import sys; import wbsafe.jit, wbsafe.filter._kernels, wbsafe.solvers.cutting_planes; "
            "print(sorted(m for m in ('scipy.stats', 'scipy.optimize', 'scipy.spatial', 'filterpy') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout
    # and the modules that need them still work once imported
    from wbsafe.ambiguity import tau
    from wbsafe.estimation import ObstacleTracker

    assert tau(0.05) == pytest.approx(2.0627, abs=1e-4)
    assert ObstacleTracker(0.01, 0.01, gate_prob=0.99).gate_threshold == pytest.approx(11.345, abs=1e-3)
