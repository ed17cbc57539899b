"""Algorithm 1 on the rig: plan from one image, apply open loop, measure once stable.

A trial (units: mm, deg, kPa, s on the session's clock):

1. one camera image gives x_0; the controller plans K steps on its model alone;
2. the pressures are applied through the session, one per control period
   (``session.config.control_period_s``, 2 Hz by default);
3. with an imaging budget of k, k more images are taken during the motion, evenly spaced,
   and the rest of the plan is re-planned from each (k = 0 is the paper's open loop;
   k >= K - 1 images every step, i.e. closed loop at the control rate). Each image gives
   an output-disturbance estimate d: the gap between the measured pose y and x_sim, what
   the model predicts from x_0 under the pressures applied so far. The re-plan starts from
   the model's own state x_sim = y - d and aims at the target minus d (offset-free MPC
   with an output disturbance; beyond the paper). A re-plan that merely restarted from y
   would keep a model's gain error: a lifted linear model settles where the pressure alone
   says, and restarting it from a lagging measurement makes it overdrive, not converge;
4. optionally (``approach``) the last planned pressure is approached once more by a
   decaying dither around it, which leaves the catheter on its central hysteresis curve
   whatever path the plan took (beyond the paper; docs/control.md);
5. optionally the linear stage then moves by ``stage_offset_mm`` (Exp 2's dx = x_w - x_d);
6. the tip is watched until a :class:`StableDetector` declares it stable; those images only
   judge stillness and never feed the controller. The last one is the final pose.

The trial assumes the stage sits where the model's training data were recorded, so the
model's frame and the world frame agree at the start.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from controllers.control.controller import Controller, Plan
from controllers.control.image_guard import DEFAULT_GUARD, ImageGuard
from controllers.control.stable import StableDetector
from controllers.control.target import Target
from hardware.collect import decaying_dither
from hardware.errors import ConfigError, ConsoleError, UnreachableTargetError
from hardware.limits import SafetyLimits
from hardware.pose import Pose

if TYPE_CHECKING:
    from hardware.session import RigSession

log = logging.getLogger(__name__)

DEFAULT_MAX_SETTLE_S = 60.0


class TrialCancelledError(ConsoleError, RuntimeError):
    """The trial was cancelled; the pressures were left at the last command."""


class _Cancel(Protocol):
    def is_set(self) -> bool: ...


@dataclass(frozen=True)
class Approach:
    """How the final planned pressure is reached after the plan: a decaying dither.

    ``dither_kpa`` 0 applies nothing (the paper's open loop); otherwise ``swings`` more
    control periods alternate around the final pressure with amplitudes falling linearly
    from ``dither_kpa`` to 0, each step kept inside the rate window and the safety box.
    """

    dither_kpa: float = 0.0
    swings: int = 6

    def __post_init__(self) -> None:
        if not np.isfinite(self.dither_kpa) or self.dither_kpa < 0 or self.swings < 1:
            raise ConfigError(f"an approach needs dither_kpa >= 0 and swings >= 1, got "
                              f"{self.dither_kpa} and {self.swings}")

    @property
    def active(self) -> bool:
        return self.dither_kpa > 0

    def pressures(self, final_kpa: np.ndarray, limits: SafetyLimits,
                  period_s: float) -> np.ndarray:
        """(swings, m) commands ending at `final_kpa`; empty when inactive."""
        if not self.active:
            return np.empty((0, np.size(final_kpa)))
        rows = decaying_dither(final_kpa, self.dither_kpa, self.swings,
                               limits.min_pressure_kpa, limits.max_pressure_kpa)
        step = limits.max_pressure_rate_kpa_s * period_s
        previous = np.asarray(final_kpa, dtype=float)
        for i, row in enumerate(rows):
            rows[i] = previous = np.clip(row, previous - step, previous + step)
        rows[-1] = final_kpa
        return rows


NO_APPROACH = Approach()
DEFAULT_APPROACH = NO_APPROACH
"""The approach every trial uses unless told otherwise (docs/control.md says why)."""


@dataclass(frozen=True)
class TrialSample:
    """One control period (or settle check) of a trial, as the live view and records see it."""

    time_s: float
    phase: str            # "initial", "move", "hold", "image", "restore", "approach",
                          # "stage", "settle"
    p_cmd_kpa: tuple[float, ...] | None
    p_meas_kpa: tuple[float, ...]
    stage_mm: float
    predicted: tuple[float | None, float | None, float | None] | None
    measured: Pose | None


@dataclass(frozen=True)
class TrialResult:
    """The outcome of one attempt: final pose, errors against the target, time to stable."""

    target: Target
    final_pose: Pose
    error_mm: float
    error_deg: float | None
    time_to_stable_s: float | None           # from the first command; None: never stable
    samples: list[TrialSample]
    plan: Plan
    images_used: int = 0
    replans: list[Plan] = field(default_factory=list)
    disturbances: list[np.ndarray] = field(default_factory=list)
    guard_fired_at: int | None = None        # the step whose image made the guard fire
    restored: bool = False                   # the first plan ran again from rest

    @property
    def stable(self) -> bool:
        return self.time_to_stable_s is not None


def imaging_steps(steps: int, budget: int) -> list[int]:
    """The steps (1..K-1) before which an image is taken: `budget` of them, evenly spaced."""
    if budget < 0:
        raise ConsoleError(f"imaging budget must be >= 0, got {budget}")
    if budget >= steps - 1:
        return list(range(1, steps))
    return sorted({int(round(j * steps / (budget + 1))) for j in range(1, budget + 1)})


def run_open_loop_trial(
    session: RigSession,
    controller: Controller,
    target: Target,
    steps: int,
    imaging_budget: int = 0,
    stage_offset_mm: float | None = None,
    on_sample: Callable[[TrialSample], None] | None = None,
    cancel: _Cancel | None = None,
    detector: StableDetector | None = None,
    max_settle_s: float = DEFAULT_MAX_SETTLE_S,
    approach: Approach = DEFAULT_APPROACH,
    guard: ImageGuard = DEFAULT_GUARD,
    goal: Target | None = None,
) -> TrialResult:
    """Run one attempt of Algorithm 1 through `session` (which the caller has claimed).

    `goal` (default `target`) is where images at rest correct toward and what their
    keep-or-restore check measures against: an attempt aimed at the nearest reachable point
    of a target outside the model's workspace passes the target itself, since the image
    shows where the catheter really is and the model's reach is only its estimate.

    Raises UnreachableTargetError before anything moves when the target lies outside the
    model's workspace, and TrialCancelledError when `cancel` is set.
    """
    period = float(session.config.control_period_s)
    if abs(period - controller.control_period_s) > 1e-9:
        raise ConfigError(f"the controller plans for a {controller.control_period_s} s period "
                          f"but the session runs at {period} s")
    n = controller.n_state
    goal = goal or target
    detector = detector or StableDetector()
    samples: list[TrialSample] = []

    def record(phase: str, p_cmd: np.ndarray | None, predicted: np.ndarray | None,
               pose: Pose | None) -> None:
        pred = None
        if predicted is not None:
            values = [float(v) for v in predicted[:3]]
            pred = (values[0], values[1], values[2] if len(values) > 2 else None)
        sample = TrialSample(
            session.now_s(), phase, None if p_cmd is None else tuple(map(float, p_cmd)),
            tuple(map(float, session.read_pressures_kpa())), session.stage_mm(), pred, pose)
        samples.append(sample)
        if on_sample is not None:
            on_sample(sample)

    def check_cancel() -> None:
        if cancel is not None and cancel.is_set():
            raise TrialCancelledError(f"trial to {target.as_dict()} cancelled")

    pose0 = session.measure_pose()
    record("initial", None, None, pose0)
    limits = session.limits
    u_prev = np.clip(session.read_pressures_kpa(), limits.min_pressure_kpa,
                     limits.max_pressure_kpa)
    plan = controller.plan(pose0.as_array(n), target, steps, u_prev_kpa=u_prev)
    current, offset = plan, 0
    replans: list[Plan] = []
    x_initial, u_start = pose0.as_array(n), u_prev.copy()
    applied: list[np.ndarray] = []
    image_at = set(imaging_steps(steps, imaging_budget))
    disturbances: list[np.ndarray] = []
    fired_at: int | None = None
    started_s = session.now_s()

    def command(u: np.ndarray, predicted: np.ndarray) -> None:
        check_cancel()
        session.set_pressures_kpa(u)
        applied.append(u)
        session.wait_s(period)
        record("move", u, predicted, None)

    def held(pose: Pose) -> None:  # a period of holding the last command, for the model too
        applied.append(u_prev)
        record("hold", None, None, pose)

    def settled_pose() -> Pose:
        return _wait_until_stable(session, period, max_settle_s, check_cancel, held)

    restored, images_at_rest = False, guard.at_rest and imaging_budget > 0
    if images_at_rest:  # before any stage offset, as images while moving are
        for k, u_prev in enumerate(plan.pressures_kpa):
            command(u_prev, plan.predicted_states[k + 1])
        open_loop_mm = None
        for _ in range(imaging_budget):
            pose = settled_pose()
            record("image", None, None, pose)
            if open_loop_mm is None:  # what the open-loop twin ends at
                open_loop_mm = goal.position_error_mm(pose)
            x_sim = controller.simulate(x_initial, np.array(applied), u_start)[-1]
            bias = pose.as_array(n) - x_sim
            disturbances.append(bias)
            current = controller.plan(x_sim, _aim(controller, goal, bias, x_sim), steps,
                                      u_prev_kpa=u_prev)
            replans.append(current)
            for k, u_prev in enumerate(current.pressures_kpa):
                command(u_prev, current.predicted_states[k + 1])
        corrected_mm = goal.position_error_mm(settled_pose())
        restored = corrected_mm > open_loop_mm
        if restored:
            log.info("corrections at rest ended %.2f mm off against the open loop's %.2f mm; "
                     "running the first plan again from rest", corrected_mm, open_loop_mm)
    for k in range(0 if images_at_rest else steps):
        check_cancel()
        if k in image_at:
            pose = session.measure_pose()
            record("image", None, None, pose)
            x_sim = controller.simulate(x_initial, np.array(applied), u_start)[-1]
            bias = pose.as_array(n) - x_sim
            disturbances.append(bias)
            aim = _aim(controller, target, bias, x_sim)
            replan = None if guard.estimates_grew(disturbances) else controller.plan(
                x_sim, aim, steps - k, u_prev_kpa=u_prev)
            if replan is None or guard.plan_misses(replan, aim):
                log.info("image guard fired at step %d: disturbance estimates %s mm", k,
                         [round(float(np.linalg.norm(d[:2])), 2) for d in disturbances])
                fired_at = k
                break
            current, offset = replan, k
            replans.append(current)
        u_prev = current.pressures_kpa[k - offset]
        command(u_prev, current.predicted_states[k - offset + 1])
    if restored or fired_at is not None:  # the open-loop twin's run: the first plan, from rest
        restored, vented = True, np.zeros_like(u_start)
        session.set_pressures_kpa(vented)
        _wait_until_stable(session, period, max_settle_s, check_cancel,
                           lambda pose: record("restore", vented, None, pose))
        for k, u_prev in enumerate(plan.pressures_kpa):
            command(u_prev, plan.predicted_states[k + 1])
    final_kpa = u_prev
    for u in approach.pressures(final_kpa, limits, period):
        check_cancel()
        session.set_pressures_kpa(u)
        session.wait_s(period)
        record("approach", u, None, None)
    if stage_offset_mm:
        session.move_stage_mm(session.stage_mm() + float(stage_offset_mm))
        while session.stage_moving():
            check_cancel()
            session.wait_s(period)
            record("stage", None, None, None)
    motion_end_s = session.now_s()
    final_pose = pose0
    while True:
        check_cancel()
        final_pose = session.measure_pose()
        record("settle", None, None, final_pose)
        if detector.add(session.now_s(), final_pose):
            break
        if session.now_s() - motion_end_s >= max_settle_s:
            log.warning("tip not stable %.0f s after the motion; taking the last pose",
                        max_settle_s)
            break
        session.wait_s(period)
    since = detector.stable_since_s
    return TrialResult(
        target=target,
        final_pose=final_pose,
        error_mm=target.position_error_mm(final_pose),
        error_deg=target.orientation_error_deg(final_pose),
        time_to_stable_s=None if since is None else since - started_s,
        samples=samples,
        plan=plan,
        images_used=len(disturbances),
        replans=replans,
        disturbances=disturbances,
        guard_fired_at=fired_at,
        restored=restored,
    )


def _wait_until_stable(session: RigSession, period_s: float, max_s: float,
                       check_cancel: Callable[[], None], seen: Callable[[Pose], None]) -> Pose:
    """Hold the commanded pressures until the tip is stable (at most `max_s`); its pose."""
    detector = StableDetector()
    started_s = session.now_s()
    while True:
        check_cancel()
        session.wait_s(period_s)
        pose = session.measure_pose()
        seen(pose)
        if detector.add(session.now_s(), pose) or session.now_s() - started_s >= max_s:
            return pose


def _aim(controller: Controller, target: Target, bias: np.ndarray, x: np.ndarray) -> Target:
    """The target less the disturbance estimate, pulled back into the workspace if need be."""
    theta = target.theta_deg
    if theta is not None and bias.size > 2:
        theta -= float(bias[2])
    aim = Target(target.x_mm - float(bias[0]), target.y_mm - float(bias[1]), theta)
    try:
        controller.workspace(x).check(aim)
    except UnreachableTargetError as e:
        log.info("corrected target %s is unreachable; aiming at %s", aim.as_dict(), e.nearest)
        aim = Target(e.nearest[0], e.nearest[1], theta)
    return aim


def trial_summary(result: TrialResult) -> dict[str, Any]:
    """The JSON-friendly numbers of a trial (for trial records and reports)."""
    return {
        "target": result.target.as_dict(),
        "final_pose": asdict(result.final_pose),
        "error_mm": result.error_mm,
        "error_deg": result.error_deg,
        "time_to_stable_s": result.time_to_stable_s,
        "images_used": result.images_used,
        "disturbances_mm": [np.round(d, 3).tolist() for d in result.disturbances],
        "guard_fired_at": result.guard_fired_at,
        "restored": result.restored,
        "clipped_steps": result.plan.clipped_steps,
        "fallback_steps": sum(bool(r.get("fallback")) for r in result.plan.solver_log),
    }
