"""Experiments: one trial (:func:`run_trial`), its metrics, and the ``wbsafe run`` command.

The names below are imported on first use, so that the command line can register its
sub-commands without loading the simulators.
"""

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from wbsafe.experiments.trial import (
        PinvNominal,
        StepRecord,
        TrialObserver,
        TrialResult,
        make_controller,
        run_trial,
    )

__all__ = ["PinvNominal", "StepRecord", "TrialObserver", "TrialResult", "make_controller", "run_trial"]


def __getattr__(name: str) -> Any:
    if name not in __all__:
        raise AttributeError(f"module 'wbsafe.experiments' has no attribute {name!r}")
    value = getattr(importlib.import_module("wbsafe.experiments.trial"), name)
    globals()[name] = value
    return value
