"""Loop forms of numpy operations for the compiled kernels.

Each function here replaces a numpy call whose numba implementation costs seconds of
compilation on a cold start, because numba links it into every kernel that uses it:

- an array-to-slice assignment (``dst[a:b] = src``) brings a string-formatting error path
  for mismatched shapes (the kernels get their shapes right: :func:`copy_1d`,
  :func:`copy_rows`).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@njit(cache=True, inline="always")
def copy_1d(dst: NDArray[np.generic], start: int, src: NDArray[np.generic]) -> None:
    """``dst[start:start + len(src)] = src`` for 1-D arrays."""
    for i in range(src.shape[0]):
        dst[start + i] = src[i]


@njit(cache=True, inline="always")
def copy_rows(dst: FloatArray, start: int, src: FloatArray) -> None:
    """``dst[start:start + m, :n] = src`` for a 2-D ``src`` of shape (m, n)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[start + i, j] = src[i, j]
