"""Modelling evaluation (paper Fig. 5): RMSE and Acc per state, R-step and open loop."""

from controllers.evaluation.metrics import ACC_FRACTION, accuracy, rmse, state_range
from controllers.evaluation.regimes import (
    open_loop_predictions,
    r_step_predictions,
    trial_windows,
)
from controllers.evaluation.report import EvaluationResult, MetricRow, evaluate_models

__all__ = [
    "ACC_FRACTION",
    "EvaluationResult",
    "MetricRow",
    "accuracy",
    "evaluate_models",
    "open_loop_predictions",
    "r_step_predictions",
    "rmse",
    "state_range",
    "trial_windows",
]
