"""Open-loop control: targets, controllers (lifted MPC, PCC DLS), workspace, Algorithm 1."""

from controllers.control.controller import (
    METHOD_KINDS,
    METHODS,
    Controller,
    Plan,
    build_controller,
)
from controllers.control.dls import DLSController, dls_step
from controllers.control.image_guard import (
    DEFAULT_GUARD,
    NO_GUARD,
    PLAN_MISS_GUARD,
    REST_GUARD,
    ImageGuard,
)
from controllers.control.mpc_controller import MPCController
from controllers.control.planner import (
    DEFAULT_APPROACH,
    NO_APPROACH,
    Approach,
    TrialCancelledError,
    TrialResult,
    TrialSample,
    imaging_steps,
    run_open_loop_trial,
    trial_summary,
)
from controllers.control.stable import StableDetector
from controllers.control.target import Target
from controllers.control.workspace import Location, Workspace

__all__ = [
    "DEFAULT_APPROACH",
    "DEFAULT_GUARD",
    "METHODS",
    "METHOD_KINDS",
    "Controller",
    "DLSController",
    "Approach",
    "Location",
    "MPCController",
    "ImageGuard",
    "NO_APPROACH",
    "NO_GUARD",
    "PLAN_MISS_GUARD",
    "REST_GUARD",
    "Plan",
    "StableDetector",
    "Target",
    "TrialCancelledError",
    "TrialResult",
    "TrialSample",
    "Workspace",
    "build_controller",
    "dls_step",
    "imaging_steps",
    "run_open_loop_trial",
    "trial_summary",
]
