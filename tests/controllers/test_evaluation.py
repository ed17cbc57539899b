"""Metrics against a hand-computed example; regimes and report files."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from controllers.evaluation import (
    accuracy,
    evaluate_models,
    open_loop_predictions,
    r_step_predictions,
    rmse,
    trial_windows,
)
from controllers.evaluation.metrics import MetricInputError
from controllers.models.linear import LinearStateSpace
from controllers.models.monomial import MonomialKoopman
from hardware.dataset import Dataset


def test_metrics_match_a_hand_computed_example() -> None:
    true = np.array([[0.0, 10.0], [1.0, 20.0], [2.0, 30.0], [10.0, 50.0]])
    pred = np.array([[0.3, 10.0], [1.0, 24.0], [2.6, 28.0], [10.0, 50.0]])
    # x: errors 0.3, 0, 0.6, 0 -> sqrt((0.09 + 0.36) / 4) = sqrt(0.1125)
    # y: errors 0, 4, 2, 0 -> sqrt(20 / 4) = sqrt(5)
    assert np.allclose(rmse(true, pred), [np.sqrt(0.1125), np.sqrt(5.0)])
    # ranges 10 and 40 -> sigma 0.5 and 2.0: x within: 0.3 yes, 0, 0.6 no, 0 -> 3/4;
    # y within: 0, 4 no, 2 yes (<=), 0 -> 3/4.
    assert np.allclose(accuracy(true, pred), [0.75, 0.75])
    # With a wider range given, sigma_y = 5 % of 100 = 5 -> every y sample counts.
    assert np.allclose(accuracy(true, pred, ranges=np.array([10.0, 100.0])), [0.75, 1.0])
    with pytest.raises(MetricInputError, match="one shape"):
        rmse(true, pred[:3])


def _ramp_dataset() -> Dataset:
    trials = np.repeat([0, 1], [6, 4])
    states = np.arange(10, dtype=float)[:, None] * np.array([1.0, 2.0])
    inputs = np.ones((10, 1))
    return Dataset.from_arrays(trials, inputs, states, ["p1_cmd_kpa"], ["x_mm", "y_mm"])


def test_windows_and_regimes_stay_inside_trials() -> None:
    ds = _ramp_dataset()
    X, U = trial_windows(ds, 3)
    # Trial 0 (6 rows) gives 3 windows, trial 1 (4 rows) gives 1.
    assert X.shape == (4, 4, 2) and U.shape == (4, 3, 1)
    assert X[3, 0, 0] == 6.0 and X[2, -1, 0] == 5.0

    class Exact:
        """Predicts x + 1 per step (the ramp's truth), to check the bookkeeping."""

        state_columns_ = ("x_mm", "y_mm")

        def rollout(self, X0, U):
            steps = np.arange(U.shape[1] + 1)[None, :, None]
            return X0[:, None, :] + steps * np.array([1.0, 2.0])

    true, pred = r_step_predictions(Exact(), ds, 3)
    assert true.shape == (12, 2) and np.array_equal(true, pred)
    true, pred = open_loop_predictions(Exact(), ds)
    assert true.shape == (8, 2) and np.array_equal(true, pred)


def test_report_files_and_ranking(pose_dataset: Dataset, tmp_path) -> None:
    train, test = pose_dataset.split_by_trial()
    models = {"mbkm": MonomialKoopman().fit(train), "ssm": LinearStateSpace().fit(train),
              "ssm-xy": LinearStateSpace().fit(train.with_states(("x_mm", "y_mm")))}
    result = evaluate_models(models, test, horizon=10)
    assert {r.regime for r in result.rows} == {"r_step", "open_loop"}
    assert len(result.rows) == 2 * (3 + 3 + 2)
    assert [name for name, _ in result.ranking()][-1] in models
    paths = result.write(tmp_path / "eval")
    with paths["csv"].open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(result.rows) and rows[0]["model"] == "mbkm"
    assert "| mbkm |" in paths["markdown"].read_text()
    assert paths["png"].read_bytes()[:4] == b"\x89PNG"
    metrics = result.metrics_of("ssm")
    assert set(metrics["open_loop"]) == {"x_mm", "y_mm", "theta_deg"}
