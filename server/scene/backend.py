"""What the viser scene needs from the rest of the server, and the snapshots it reads.

The scene never touches the hardware: it reads snapshots from a :class:`SceneBackend` and
hands requests back to it. The server implements the backend on top of its job queue and
worker, so every method here must be safe to call from any thread (viser runs plain
callbacks in its thread pool, and the scene's refresh loop runs in its own thread) and must
return quickly (enqueue, never wait for a job).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from hardware.pose import Pose


@dataclass(frozen=True, slots=True)
class TargetPose:
    """A requested tip target; theta_deg None means position-only."""

    x_mm: float
    y_mm: float
    theta_deg: float | None = None


@dataclass(frozen=True, slots=True)
class ModelChoice:
    """One model the operator may pick: its registry id (the API's model id), kind (nink,
    link, ...) and name; ``active`` marks its kind's active model, which the panel
    preselects."""

    model_id: int
    kind: str
    name: str = ""
    active: bool = False


@dataclass(frozen=True)
class ActiveJob:
    """The job the worker runs now (or the head of the queue).

    ``predicted_states`` is the plan's predicted trajectory, (K+1, n) with n = 2 (x_mm,
    y_mm) or 3 (x_mm, y_mm, theta_deg) in the world frame, or None before planning ends.
    """

    job_id: int
    status: str
    controller: str
    model_id: int | None
    target: TargetPose
    stage_offset_mm: float = 0.0
    progress: float | None = None
    predicted_states: np.ndarray | None = None
    message: str | None = None  # what the worker says it is doing: "step 3 of about 20"


@dataclass(frozen=True)
class TrialOutcome:
    """The last finished trial, as the worker recorded it; ``error`` is the worker's reason
    when it failed or was cancelled, ``nearest`` the nearest reachable point (x_mm, y_mm)
    when it was refused as unreachable."""

    trial_id: int
    job_id: int | None
    status: str
    controller: str
    model_id: int | None
    target: TargetPose
    final_pose: Pose | None
    position_error_mm: float | None
    orientation_error_deg: float | None
    time_to_stable_s: float | None
    predicted_states: np.ndarray | None = None
    error: str | None = None
    nearest: tuple[float, ...] | None = None


@dataclass(frozen=True)
class TargetCheck:
    """The server's verdict on a target before it is queued (the same check as the API):
    whether it is reachable, with which stage offset, why not, and the nearest reachable
    point (x_mm, y_mm[, theta_deg]) when there is one."""

    reachable: bool
    stage_offset_mm: float | None
    message: str
    nearest: tuple[float, ...] | None = None


@dataclass(frozen=True)
class SceneState:
    """A snapshot of the rig and the job queue for one scene refresh.

    ``backbone_mm`` is (K, 2) world-frame points base -> tip on the simulator, None on the
    real rig (the scene then draws a PCC shape through the tracked tip pose).
    ``workspace_boundary_mm`` is the closed (P, 2) outline of the tip positions the default
    model can reach, in the world frame with the stage where the next trial starts (home;
    the same workspace the API checks targets against), or None when unknown.
    ``latch_reason`` says why the e-stop is latched (estop, watchdog, sensor; none when
    not); ``commanded_kpa`` are the targets beside the measured ``pressures_kpa``;
    ``vented``: the vent valves are open; ``camera_available``: False on a rig without a
    camera (or while its camera is gone), when no pose can be measured.
    """

    connected: bool
    pose: Pose | None
    pressures_kpa: tuple[float, ...]
    stage_mm: float
    estop_latched: bool
    backbone_mm: np.ndarray | None = None
    workspace_boundary_mm: np.ndarray | None = None
    active_job: ActiveJob | None = None
    latch_reason: str = "none"
    commanded_kpa: tuple[float, ...] = ()
    vented: bool = False
    camera_available: bool = True


@runtime_checkable
class SceneBackend(Protocol):
    """The server side of the scene. Errors are ConsoleError subclasses with a reason
    (UnreachableTargetError, EStopLatchedError, RigBusyError, ConfigError for an unknown
    controller or model); the scene shows their message to the operator."""

    def submit_job(
        self,
        *,
        target_x_mm: float,
        target_y_mm: float,
        target_theta_deg: float | None,
        controller: str,
        model_id: int | None,
        imaging_budget: int,
        stage_offset_mm: float | str,
    ) -> int:
        """Queue a trial job; returns its job id at once. ``stage_offset_mm`` "auto" takes
        the shared offset rule's number (the one check_target proposed)."""
        ...

    def cancel_job(self, job_id: int) -> None: ...

    def estop(self) -> None:
        """Vent now, bypassing the queue, cancel the running job and latch."""
        ...

    def reset_estop(self) -> None: ...

    def check_target(
        self,
        *,
        target_x_mm: float,
        target_y_mm: float,
        target_theta_deg: float | None,
        controller: str,
        model_id: int | None,
        stage_offset_mm: float | None,
    ) -> TargetCheck:
        """The API's own check of a target, without queueing anything; ``stage_offset_mm``
        None asks for the shared offset rule's proposal."""
        ...

    def workspace_outline(self, model_id: int | None, stage_offset_mm: float = 0.0
                          ) -> np.ndarray | None:
        """The outline (P, 2) that `model_id` (None: the default model) reaches with the
        stage where the next trial starts, moved by `stage_offset_mm`."""
        ...

    def list_controllers(self) -> list[str]: ...

    def list_models(self) -> list[ModelChoice]: ...

    def latest_state(self) -> SceneState: ...

    def last_trial_result(self) -> TrialOutcome | None: ...
