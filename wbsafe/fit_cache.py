"""An on-disk cache of capsule fits, so that a robot's capsules are fitted once per machine.

A fit (``wbsafe.capsules.fit_link_capsule``: a Nelder-Mead search over axes, a second or
two per robot) depends only on the link's name, the points it is fitted to (the URDF's
collision geometry placed in the link frame: mesh contents and placements) and the fitting
code. The key hashes all three (the source of ``wbsafe/capsules.py`` stands for the fit
settings), so an edited mesh, URDF or fit gets a new entry and never a stale capsule.

Entries are small JSON files, one per key, written atomically (so parallel sweep workers
cannot tear one), under ``$WBSAFE_CACHE_DIR`` or else ``$XDG_CACHE_HOME/wbsafe`` or
``~/.cache/wbsafe``, in ``capsules/``. An unreadable or malformed entry is ignored and
refitted; a cache folder that cannot be written is skipped silently (the fit still works).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from wbsafe.capsules import Capsule

__all__ = ["cache_dir", "cached_fit_key", "load_capsule", "store_capsule"]


def cache_dir() -> Path:
    """The cache folder: ``$WBSAFE_CACHE_DIR``, else ``$XDG_CACHE_HOME/wbsafe``, else ``~/.cache/wbsafe``."""
    env = os.environ.get("WBSAFE_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "wbsafe"


@functools.cache
def _fit_code_hash() -> str:
    import wbsafe.capsules as capsules

    return hashlib.sha256(Path(capsules.__file__).read_bytes()).hexdigest()[:16]


def cached_fit_key(link: str, points: np.ndarray) -> str:
    """The key of a fit: link name, the points' shape and bytes, and the fitting code."""
    h = hashlib.sha256()
    h.update(link.encode())
    h.update(repr(points.shape).encode())
    h.update(np.ascontiguousarray(points, dtype=np.float64).tobytes())
    h.update(_fit_code_hash().encode())
    return h.hexdigest()


def _path(key: str) -> Path:
    return cache_dir() / "capsules" / f"{key}.json"


def load_capsule(key: str, link: str) -> Capsule | None:
    """The cached capsule of ``key``, or None (absent, unreadable or malformed)."""
    try:
        data = json.loads(_path(key).read_text())
        a, b, r = np.array(data["a"], dtype=float), np.array(data["b"], dtype=float), float(data["radius"])
        if a.shape != (3,) or b.shape != (3,) or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))) \
                or not r > 0 or data.get("link") != link:
            return None
        return Capsule(link, a, b, r)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def store_capsule(key: str, cap: Capsule) -> None:
    """Write ``cap`` under ``key`` (atomically; a folder that cannot be written is skipped)."""
    path = _path(key)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            json.dump({"link": cap.link, "a": cap.a.tolist(), "b": cap.b.tolist(), "radius": cap.radius}, fh)
        os.replace(tmp, path)
    except OSError:
        return
