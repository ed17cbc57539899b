"""The two prediction regimes of the modelling evaluation, on held-out trials.

* R-step: from every measured state x_s of a trial, predict R steps with the recorded
  inputs u_s..u_{s+R-1}; every predicted step 1..R of every window is scored.
* Open loop: from the first state of each trial, predict the whole trial.

Any model with ``rollout(X0 (B, n), U (B, K, m)) -> (B, K+1, n)`` works (every lifted model
and the PCC model).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from hardware.dataset import Dataset
from hardware.errors import DatasetError


class Predictor(Protocol):
    state_columns_: tuple[str, ...]

    def rollout(self, X0: np.ndarray, U: np.ndarray) -> np.ndarray: ...


def window_rows(dataset: Dataset, horizon: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """States (T, n) and inputs (T, m) trial after trial, and rows (W, R+1): the sample
    numbers of every window of R steps that stays inside one trial."""
    if horizon < 1:
        raise DatasetError(f"the horizon must be >= 1 step, got {horizon}")
    states, inputs, rows = [], [], []
    offset = 0
    for x, u in dataset.trial_arrays():
        if len(x) > horizon:
            rows.append(offset + np.arange(len(x) - horizon)[:, None] + np.arange(horizon + 1))
        states.append(x)
        inputs.append(u)
        offset += len(x)
    if not rows:
        raise DatasetError(f"no trial has the {horizon + 1} samples an R={horizon} window needs")
    return np.concatenate(states), np.concatenate(inputs), np.concatenate(rows)


def trial_windows(dataset: Dataset, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """X (W, R+1, n) and U (W, R, m): every window of R steps that stays inside one trial."""
    states, inputs, rows = window_rows(dataset, horizon)
    return states[rows], inputs[rows[:, :-1]]


def r_step_predictions(model: Predictor, dataset: Dataset,
                       horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """(true, predicted), each (W * R, n): all predicted steps of all R-step windows."""
    X, U = trial_windows(dataset, horizon)
    pred = model.rollout(X[:, 0], U)
    n = X.shape[-1]
    return X[:, 1:].reshape(-1, n), pred[:, 1:].reshape(-1, n)


def open_loop_predictions(model: Predictor, dataset: Dataset) -> tuple[np.ndarray, np.ndarray]:
    """(true, predicted), each (S - trials, n): whole-trial rollouts from each first state."""
    true, pred = [], []
    for states, inputs in dataset.trial_arrays():
        if len(states) < 2:
            continue
        out = model.rollout(states[:1], inputs[None, :-1])[0]
        true.append(states[1:])
        pred.append(out[1:])
    if not true:
        raise DatasetError("open-loop evaluation needs a trial with at least 2 samples")
    return np.concatenate(true), np.concatenate(pred)
