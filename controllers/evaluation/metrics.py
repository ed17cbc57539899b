"""Per-state error metrics of the paper's Fig. 5: RMSE and Acc (share within sigma).

Arrays are row-wise (S, n): S samples of n states in the dataset's units (mm, deg).
sigma for a state is ``fraction`` (5 % in the paper) of that state's range, max - min of the
reference values unless a range is passed.
"""

from __future__ import annotations

import numpy as np

from hardware.errors import ConsoleError

ACC_FRACTION = 0.05


class MetricInputError(ConsoleError, ValueError):
    """Reference and prediction arrays do not line up."""


def _pair(true: np.ndarray, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    true, pred = np.atleast_2d(np.asarray(true, float)), np.atleast_2d(np.asarray(pred, float))
    if true.shape != pred.shape or true.ndim != 2 or len(true) == 0:
        raise MetricInputError(f"need two (S, n) arrays of one shape, got {true.shape} "
                               f"and {pred.shape}")
    return true, pred


def rmse(true: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """(n,) root mean square error of each state."""
    true, pred = _pair(true, pred)
    return np.sqrt(np.mean((true - pred) ** 2, axis=0))


def state_range(values: np.ndarray) -> np.ndarray:
    """(n,) max - min of each state over the samples."""
    values = np.atleast_2d(np.asarray(values, float))
    return values.max(axis=0) - values.min(axis=0)


def accuracy(true: np.ndarray, pred: np.ndarray, ranges: np.ndarray | None = None,
             fraction: float = ACC_FRACTION) -> np.ndarray:
    """(n,) share of samples with |true - pred| <= fraction * range, per state."""
    true, pred = _pair(true, pred)
    ranges = state_range(true) if ranges is None else np.asarray(ranges, float)
    if ranges.shape != (true.shape[1],):
        raise MetricInputError(f"ranges must have {true.shape[1]} entries, got {ranges.shape}")
    sigma = fraction * ranges
    return np.mean(np.abs(true - pred) <= sigma, axis=0)
