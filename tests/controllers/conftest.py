"""Fixtures: the small synthetic catheter of controllers.training.synthetic (not the bench)."""

from __future__ import annotations

import pytest

from controllers.training.synthetic import simulate_catheter
from hardware.dataset import Dataset


@pytest.fixture(scope="session")
def pose_dataset() -> Dataset:
    """Three trials of 200 samples, pose states, two chambers."""
    return simulate_catheter(n_trials=3, n_samples=200, seed=0)


@pytest.fixture(scope="session")
def position_dataset(pose_dataset: Dataset) -> Dataset:
    return pose_dataset.with_states(("x_mm", "y_mm"))


@pytest.fixture(scope="session")
def three_chamber_dataset() -> Dataset:
    return simulate_catheter(n_trials=3, n_samples=150, n_chambers=3, seed=1)
