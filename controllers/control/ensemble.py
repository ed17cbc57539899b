"""An ensemble of one method's controllers: the plan is the mean of the members' plans.

Why: open loop, what is left of the neural controllers' error is each model's settled-map
error (docs/results.md, the error budget), which varies across the workspace and between
models trained with other seeds. Averaging the pressures of members that each aim at their
own equilibrium at the target averages those errors. The box and rate limits are convex,
so the mean of feasible plans is feasible.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controllers.control.controller import Controller, Plan
from controllers.control.target import Target
from controllers.control.workspace import Workspace
from hardware.errors import ConfigError


class EnsembleController(Controller):
    """Plans with every member and applies the mean pressure; predicts with the members'
    mean. The workspace is the first member's (each member checks the target too)."""

    def __init__(self, members: Sequence[Controller]) -> None:
        if len(members) < 2:
            raise ConfigError(f"an ensemble needs at least 2 members, got {len(members)}")
        methods = {m.method for m in members}
        if len(methods) != 1:
            raise ConfigError(f"an ensemble's members share one method, got {sorted(methods)}")
        first = members[0]
        super().__init__(first.model, first.limits, first.control_period_s)
        self.members = list(members)
        self.method = first.method

    @property
    def n_state(self) -> int:
        return self.members[0].n_state

    def _sample_workspace(self, rest_state: np.ndarray) -> Workspace:
        return self.members[0].workspace(rest_state)

    def prepare(self, rest_state: np.ndarray) -> None:
        for member in self.members:
            member.prepare(rest_state)

    def simulate(self, x0: np.ndarray, pressures_kpa: np.ndarray,
                 u_start_kpa: np.ndarray) -> np.ndarray:
        return np.mean([m.simulate(x0, pressures_kpa, u_start_kpa) for m in self.members],
                       axis=0)

    def plan(self, x0: np.ndarray, target: Target, steps: int, *,
             u_prev_kpa: np.ndarray | None = None) -> Plan:
        plans = [m.plan(x0, target, steps, u_prev_kpa=u_prev_kpa) for m in self.members]
        pressures = np.mean([p.pressures_kpa for p in plans], axis=0)
        u_start = (np.zeros(pressures.shape[1]) if u_prev_kpa is None
                   else np.asarray(u_prev_kpa, dtype=float))
        return Plan(pressures, self.simulate(np.asarray(x0, dtype=float), pressures, u_start),
                    [entry for p in plans for entry in p.solver_log],
                    max(p.clipped_steps for p in plans))
