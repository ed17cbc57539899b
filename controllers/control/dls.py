"""The PCC baseline (eq. 21-22): resolved-rate control with damped least squares.

Each step solves ``argmin ||J dq - P dx||^2 + lambda ||dq||^2``, i.e.
``dq = (J'J + lambda I)^-1 J' P dx``, with J the PCC model's tip Jacobian with respect to the
chamber pressures (mm/kPa, deg/kPa) and dx the remaining error to the target. As in the
paper the whole sequence is computed offline, on the model alone, and then applied open loop.

The model is used through two methods only (duck type, the PCC model of controllers.models):
``tip_state(q_kpa) -> (n,)`` and ``jacobian(q_kpa) -> (n, m)``. The plan starts from the
measured state: the offset between the measurement and the model's tip at the starting
pressure is carried along the plan (so a re-plan from a new image corrects it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.control.controller import Controller, Plan
from controllers.control.target import Target
from controllers.control.workspace import DEFAULT_RESOLUTION, Workspace
from hardware.errors import ConfigError
from hardware.limits import SafetyLimits

DEFAULT_DAMPING = 0.01
"""lambda of eq. 22, in (mm/kPa)^2: small against J'J (about 0.1 to 1 near the rest pose)."""
DEFAULT_GAIN = 0.5
"""P = gain * I: the fraction of the remaining error each step aims to remove."""
ORIENTATION_MM_PER_DEG = 0.5
"""Weight of one degree of heading error against one mm, for pose targets."""


def dls_step(J: np.ndarray, dx: np.ndarray, damping: float,
             P: np.ndarray | None = None) -> np.ndarray:
    """``argmin_dq ||J dq - P dx||^2 + damping ||dq||^2`` for J (n, m), dx (n,) -> dq (m,)."""
    J = np.asarray(J, dtype=float)
    dx = np.asarray(dx, dtype=float).reshape(J.shape[0])
    rhs = dx if P is None else np.asarray(P, dtype=float) @ dx
    return np.linalg.solve(J.T @ J + damping * np.eye(J.shape[1]), J.T @ rhs)


class DLSController(Controller):
    """The PCC Jacobian controller of the paper, offline and open loop."""

    method = "pcc"

    def __init__(self, model: Any, limits: SafetyLimits, control_period_s: float = 0.5,
                 damping: float = DEFAULT_DAMPING, gain: float = DEFAULT_GAIN) -> None:
        super().__init__(model, limits, control_period_s)
        if damping <= 0 or not np.isfinite(damping):
            raise ConfigError(f"DLS damping must be positive, got {damping}")
        if not 0 < gain <= 1:
            raise ConfigError(f"DLS gain must be in (0, 1], got {gain}")
        self.damping = float(damping)
        self.gain = float(gain)

    @property
    def n_input(self) -> int:
        return int(getattr(self.model, "n_input", 2))

    @property
    def n_state(self) -> int:
        return int(np.ravel(self.model.tip_state(np.zeros(self.n_input))).size)

    def _sample_workspace(self, rest_state: np.ndarray) -> Workspace:
        def tips(p_kpa: np.ndarray) -> np.ndarray:
            return np.array([np.ravel(self.model.tip_state(p)) for p in p_kpa])

        m = self.n_input
        return Workspace.from_steady_state_map(
            tips, np.full(m, self.limits.min_pressure_kpa),
            np.full(m, self.limits.max_pressure_kpa), DEFAULT_RESOLUTION)

    def simulate(self, x0: np.ndarray, pressures_kpa: np.ndarray,
                 u_start_kpa: np.ndarray) -> np.ndarray:
        """The static model's tips, shifted by the gap it had to x0 at u_start."""
        tips = np.vstack([np.ravel(self.model.tip_state(q))
                          for q in [u_start_kpa, *np.atleast_2d(pressures_kpa)]])
        return tips + (np.ravel(x0) - tips[0])

    def plan(self, x0: np.ndarray, target: Target, steps: int, *,
             u_prev_kpa: np.ndarray | None = None) -> Plan:
        if steps < 1:
            raise ConfigError(f"a plan needs at least one step, got {steps}")
        n, m = self.n_state, self.n_input
        x0 = np.asarray(x0, dtype=float).reshape(n)
        x_des = self.workspace(x0).check(target)
        q = np.zeros(m) if u_prev_kpa is None else np.asarray(u_prev_kpa, float).reshape(m)
        q = np.clip(q, self.limits.min_pressure_kpa, self.limits.max_pressure_kpa)
        offset = x0 - np.ravel(self.model.tip_state(q))
        rows = np.ones(n)
        if n > 2:
            rows[2:] = ORIENTATION_MM_PER_DEG if target.is_pose else 0.0
        P = self.gain * np.diag(rows)
        max_step = self.limits.max_pressure_rate_kpa_s * self.control_period_s
        pressures = np.empty((steps, m))
        states = np.empty((steps + 1, n))
        states[0] = x0
        x = np.ravel(self.model.tip_state(q)) + offset
        for k in range(steps):
            J = np.asarray(self.model.jacobian(q), dtype=float).reshape(n, m)
            # rows carry the weights on both sides, so deg rows weigh like mm rows
            dq = dls_step(np.diag(rows) @ J, x_des - x, self.damping, P)
            dq = np.clip(dq, -max_step, max_step)
            q = np.clip(q + dq, self.limits.min_pressure_kpa, self.limits.max_pressure_kpa)
            pressures[k] = q
            x = np.ravel(self.model.tip_state(q)) + offset
            states[k + 1] = x
        return Plan(pressures, states)
