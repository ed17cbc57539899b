"""Training of every model kind: R-step loss, schedules, presets (``train_model``)."""

from controllers.training.api import MODEL_KINDS, TrainReport, train_model
from controllers.training.config import DEFAULT_HORIZON, PRESETS, TrainConfig, resolve_config
from controllers.training.neural import TrainProgress

__all__ = [
    "DEFAULT_HORIZON",
    "MODEL_KINDS",
    "PRESETS",
    "TrainConfig",
    "TrainProgress",
    "TrainReport",
    "resolve_config",
    "train_model",
]
