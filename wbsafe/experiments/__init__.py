"""Experiments: one trial (:func:`run_trial`), its metrics, and the ``wbsafe run`` command."""

from wbsafe.experiments.trial import PinvNominal, StepRecord, TrialObserver, TrialResult, make_controller, run_trial

__all__ = ["PinvNominal", "StepRecord", "TrialObserver", "TrialResult", "make_controller", "run_trial"]
