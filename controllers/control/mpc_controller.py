"""The four MPC methods (NNKM, LNKM, MBKM, SSM): eq. 13 on a lifted linear model."""

from __future__ import annotations

import numpy as np

from controllers.control.controller import Controller, Plan
from controllers.control.target import Target
from controllers.control.workspace import Workspace
from controllers.models.base import LiftedLinearModel
from controllers.mpc import LiftedMPC, MPCSettings
from hardware.limits import SafetyLimits


class MPCController(Controller):
    """Lifted MPC; the QP is built once, at the first plan, with the workspace's spreads."""

    def __init__(self, method: str, model: LiftedLinearModel, limits: SafetyLimits,
                 control_period_s: float = 0.5, settings: MPCSettings | None = None) -> None:
        super().__init__(model, limits, control_period_s)
        self.method = method
        self.settings = settings or MPCSettings()
        self._mpc: LiftedMPC | None = None

    @property
    def n_state(self) -> int:
        return self.model.n_state

    def _sample_workspace(self, rest_state: np.ndarray) -> Workspace:
        return Workspace.of_lifted_model(self.model, rest_state, self.limits)

    def mpc(self, rest_state: np.ndarray) -> LiftedMPC:
        if self._mpc is None:
            workspace = self.workspace(rest_state)
            self._mpc = LiftedMPC(self.model, self.limits, self.control_period_s, self.settings,
                                  state_samples=workspace.samples,
                                  input_samples=workspace.pressures_kpa.reshape(
                                      -1, self.model.n_input))
        return self._mpc

    def prepare(self, rest_state: np.ndarray) -> None:
        self.mpc(rest_state)

    def simulate(self, x0: np.ndarray, pressures_kpa: np.ndarray,
                 u_start_kpa: np.ndarray) -> np.ndarray:
        return self.model.predict(x0, pressures_kpa, u_before=u_start_kpa)

    def plan(self, x0: np.ndarray, target: Target, steps: int, *,
             u_prev_kpa: np.ndarray | None = None) -> Plan:
        x0 = np.asarray(x0, dtype=float).reshape(self.n_state)
        workspace = self.workspace(x0)
        x_des = workspace.check(target)
        u_des = workspace.locate(target.position_mm).pressures_kpa
        result = self.mpc(x0).plan(x0, x_des, steps, u_prev_kpa, u_des)
        return Plan(result.pressures_kpa, result.predicted_states,
                    [r.as_dict() for r in result.log], result.clipped_steps)
