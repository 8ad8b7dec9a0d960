"""Fixed-margin CBF: the nominal CBF with a constant extra distance (docs/maths.md, "The other methods")."""

from __future__ import annotations

from typing import ClassVar

from wbsafe.barriers.nominal import NominalBarrier

__all__ = ["FixedMarginBarrier"]


class FixedMarginBarrier(NominalBarrier):
    """Nominal CBF with ``d = d_s + margin``, a margin chosen once for all beliefs.

    Args:
        alpha: CBF gain [1/s], ``> 0``. Default 10.
        margin: Fixed margin ``delta_fixed`` [m], ``>= 0``. Default 0.05, the margin of
            the paper's released code (the paper's released code, scenarios/paper-ur3-released.toml).
    """

    name: ClassVar[str] = "fixed-margin"

    def __init__(self, alpha: float = 10.0, margin: float = 0.05) -> None:
        super().__init__(alpha=alpha, margin=margin)
