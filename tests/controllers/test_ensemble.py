"""The ensemble controller: the mean of its members' plans, their mean prediction."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.control.controller import Controller, Plan
from controllers.control.ensemble import EnsembleController
from controllers.control.target import Target
from controllers.control.workspace import Workspace
from hardware.errors import ConfigError
from hardware.limits import SafetyLimits


class _Fixed(Controller):
    """A member whose plan is a constant pressure and whose model adds `gain` * u to x."""

    def __init__(self, pressure_kpa: float, gain: float, method: str = "nnkm") -> None:
        super().__init__(None, SafetyLimits(), 0.5)
        self.method, self.pressure_kpa, self.gain = method, pressure_kpa, gain

    @property
    def n_state(self) -> int:
        return 2

    def _sample_workspace(self, rest_state: np.ndarray) -> Workspace:
        raise AssertionError("not used")

    def simulate(self, x0: np.ndarray, pressures_kpa: np.ndarray,
                 u_start_kpa: np.ndarray) -> np.ndarray:
        return np.vstack([x0, x0 + self.gain * pressures_kpa])

    def plan(self, x0: np.ndarray, target: Target, steps: int, *,
             u_prev_kpa: np.ndarray | None = None) -> Plan:
        u = np.full((steps, 2), self.pressure_kpa)
        return Plan(u, self.simulate(x0, u, np.zeros(2)), [{"member": self.pressure_kpa}],
                    clipped_steps=int(self.pressure_kpa))


def test_the_plan_is_the_members_mean_and_predicts_with_their_mean_model() -> None:
    ensemble = EnsembleController([_Fixed(10.0, 1.0), _Fixed(20.0, 3.0), _Fixed(30.0, 2.0)])
    x0 = np.array([80.0, 0.0])
    plan = ensemble.plan(x0, Target(80.0, 10.0), 4)
    np.testing.assert_allclose(plan.pressures_kpa, np.full((4, 2), 20.0))
    # each member predicts x0 + gain * 20 under the mean plan; the mean gain is 2
    np.testing.assert_allclose(plan.predicted_states[1:], np.tile(x0 + 40.0, (4, 1)))
    assert len(plan.solver_log) == 3 and plan.clipped_steps == 30
    assert ensemble.method == "nnkm" and ensemble.n_state == 2


def test_an_ensemble_needs_two_members_of_one_method() -> None:
    with pytest.raises(ConfigError, match="at least 2"):
        EnsembleController([_Fixed(10.0, 1.0)])
    with pytest.raises(ConfigError, match="one method"):
        EnsembleController([_Fixed(10.0, 1.0), _Fixed(10.0, 1.0, method="lnkm")])
