"""The controller face the planner, experiments and server use: plan(x0, target, steps).

A plan is computed offline from one measured state and applied open loop (Algorithm 1);
methods are the paper's five: "nnkm" (NINK + MPC), "lnkm" (LINK + MPC), "mbkm", "ssm"
(MPC on those models) and "pcc" (the PCC Jacobian with damped least squares).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controllers.control.target import Target
from controllers.control.workspace import Workspace
from hardware.errors import ConfigError
from hardware.limits import SafetyLimits

METHOD_KINDS: dict[str, str] = {"nnkm": "nink", "lnkm": "link", "mbkm": "mbkm", "ssm": "ssm",
                                "pcc": "pcc"}
"""Control method name -> the model kind it needs."""
METHODS: tuple[str, ...] = tuple(METHOD_KINDS)


@dataclass(frozen=True)
class Plan:
    """An open-loop plan: pressures (K, m) kPa and the model's predicted states (K+1, n).

    ``solver_log`` has one dict per step (status, iterations, solve_time_s, fallback,
    clipped); ``clipped_steps`` counts the steps whose pressure was clipped to the limits.
    """

    pressures_kpa: np.ndarray
    predicted_states: np.ndarray
    solver_log: list[dict[str, Any]] = field(default_factory=list)
    clipped_steps: int = 0


class Controller(ABC):
    """Plans pressures for one model; the workspace is sampled once, at the first plan."""

    method: str

    def __init__(self, model: Any, limits: SafetyLimits, control_period_s: float) -> None:
        if control_period_s <= 0:
            raise ConfigError(f"control period must be positive, got {control_period_s} s")
        self.model = model
        self.limits = limits
        self.control_period_s = float(control_period_s)
        self._workspace: Workspace | None = None

    @property
    @abstractmethod
    def n_state(self) -> int:
        """How many pose components the controller's states have (2 position, 3 pose)."""

    @abstractmethod
    def _sample_workspace(self, rest_state: np.ndarray) -> Workspace: ...

    def workspace(self, rest_state: np.ndarray) -> Workspace:
        """The model's reachable workspace, sampled from `rest_state` on first use."""
        if self._workspace is None:
            self._workspace = self._sample_workspace(rest_state)
        return self._workspace

    def prepare(self, rest_state: np.ndarray) -> None:
        """Do the once-per-model work now (the workspace; the MPC's QP), not at the first
        plan, so a trial's first command does not wait for it."""
        self.workspace(rest_state)

    @abstractmethod
    def simulate(self, x0: np.ndarray, pressures_kpa: np.ndarray,
                 u_start_kpa: np.ndarray) -> np.ndarray:
        """The model's states (K+1, n) from x0 under pressures (K, m) applied after u_start.

        The planner compares images with this to estimate the model's output error.
        """

    @abstractmethod
    def plan(self, x0: np.ndarray, target: Target, steps: int, *,
             u_prev_kpa: np.ndarray | None = None) -> Plan:
        """Plan `steps` control periods from the measured state x0 (n,).

        `u_prev_kpa` is the pressure applied now (default: vented, zeros). Raises
        UnreachableTargetError when the target is outside the workspace.
        """


def build_controller(method: str, model: Any, limits: SafetyLimits,
                     control_period_s: float = 0.5, **options: Any) -> Controller:
    """The controller for `method` on `model` (whose kind must match the method).

    `options` go to the controller: ``settings`` (MPCSettings) for the MPC methods;
    ``damping``, ``gain`` for "pcc".
    """
    from controllers.control.dls import DLSController
    from controllers.control.mpc_controller import MPCController

    if method not in METHODS:
        raise ConfigError(f"control method must be one of {METHODS}, got {method!r}")
    kind = getattr(model, "kind", None)
    expected = METHOD_KINDS[method]
    if kind != expected:
        raise ConfigError(f"method {method!r} needs a {expected!r} model, got {kind!r}")
    if method == "pcc":
        return DLSController(model, limits, control_period_s, **options)
    return MPCController(method, model, limits, control_period_s, **options)
