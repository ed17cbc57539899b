"""The console's GUI panel: target, controller and model, imaging budget, Go, Cancel, E-stop.

Callbacks are plain functions, so viser runs them in its thread pool; each one only reads
the panel's own state and calls the backend, which enqueues work for the worker thread
and returns at once. Nothing here touches the hardware.

The panel honours the REST API's token policy: where a token is required, every client
gets an "API token" field of its own, and Go, Cancel and Reset e-stop check the pressing
client's token on every press (a press without the right one does nothing and says why).
The E-STOP button needs no token, as on the API.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable

import numpy as np
import viser

from controllers.control import METHOD_KINDS
from hardware.errors import ConsoleError
from hardware.pose import angle_difference_deg
from server.scene.backend import (
    ModelChoice,
    SceneBackend,
    SceneState,
    TargetCheck,
    TargetPose,
    TrialOutcome,
)
from server.scene.picking import Pick, Picker

log = logging.getLogger(__name__)

LATCH_WORDS = {"estop": "e-stop pressed", "watchdog": "firmware watchdog: the link went "
               "silent", "sensor": "pressure sensor fault"}
NO_MODEL = "(no model)"
NO_CONTROLLER = "(no controller)"


def _fmt(value: float | None, unit: str, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f} {unit}"


def model_label(m: ModelChoice) -> str:
    """The dropdown text of a model: unique because it carries the registry id."""
    return f"{m.name or m.kind} #{m.model_id}" + (" (active)" if m.active else "")


def _with_nearest(message: str, nearest: tuple[float, ...] | None) -> str:
    """A refusal's reason, with the nearest reachable point unless it names it already."""
    if not nearest or "nearest" in message:
        return message
    return f"{message}  \nNearest reachable: " + ", ".join(f"{v:.1f}" for v in nearest)


def check_markdown(check: TargetCheck, auto: bool) -> str:
    """What the panel says about a target before Go (the API's own check)."""
    if not check.reachable:
        return "**Not reachable:** " + _with_nearest(check.message, check.nearest)
    if auto:
        return f"Stage offset {check.stage_offset_mm:.1f} mm proposed: {check.message}"
    return check.message.capitalize()


def _fmt_target(t: TargetPose) -> str:
    theta = "any" if t.theta_deg is None else f"{t.theta_deg:.1f} deg"
    return f"x {t.x_mm:.1f} mm, y {t.y_mm:.1f} mm, theta {theta}"


def status_markdown(state: SceneState, target: TargetPose | None) -> str:
    """The live status box: pose, pressures, stage, job and the error to the target."""
    lines = []
    if not state.connected:
        lines.append("**Rig: disconnected**")
    if state.estop_latched:
        why = LATCH_WORDS.get(state.latch_reason, state.latch_reason)
        lines.append(f"**E-STOP LATCHED** ({why}): an operator must reset it before the "
                     "next job")
    p = state.pose
    if not state.camera_available:
        lines.append("Pose: unavailable (no camera): trials and collections need one")
    else:
        lines.append(
            "Pose: -" if p is None
            else f"Pose: x {p.x_mm:.1f} mm, y {p.y_mm:.1f} mm, theta {p.theta_deg:.1f} deg"
        )
    kpa = ", ".join(f"{v:.1f}" for v in state.pressures_kpa) or "-"
    commanded = ", ".join(f"{v:.1f}" for v in state.commanded_kpa) or "-"
    vented = " (vented)" if state.vented else ""
    lines.append(f"Pressures: {kpa} kPa, commanded {commanded} kPa{vented}; "
                 f"stage {state.stage_mm:.1f} mm")
    if p is not None and target is not None:
        err = math.hypot(p.x_mm - target.x_mm, p.y_mm - target.y_mm)
        text = f"Error to target: {err:.1f} mm"
        if target.theta_deg is not None:
            dtheta = angle_difference_deg(p.theta_deg, target.theta_deg)
            text += f", {abs(dtheta):.1f} deg"
        lines.append(text)
    job = state.active_job
    if job is not None:
        progress = "" if job.progress is None else f" {100.0 * job.progress:.0f}%"
        doing = "" if not job.message else f": {job.message}"
        lines.append(f"Job {job.job_id}: {job.status}{progress} ({job.controller}){doing}")
    return "  \n".join(lines)


def trial_markdown(last: TrialOutcome | None) -> str:
    if last is None:
        return "No trial yet."
    f = last.final_pose
    final = "-" if f is None else f"x {f.x_mm:.1f}, y {f.y_mm:.1f} mm, {f.theta_deg:.1f} deg"
    lines = [
        f"Trial {last.trial_id}: **{last.status}** ({last.controller}, "
        f"{'no model' if last.model_id is None else f'model #{last.model_id}'})",
        f"Target: {_fmt_target(last.target)}",
    ]
    if last.status != "succeeded" and last.error:
        lines.append("Why: " + _with_nearest(last.error, last.nearest))
    lines += [
        f"Final: {final}",
        f"Error: {_fmt(last.position_error_mm, 'mm')}"
        + ("" if last.orientation_error_deg is None
           else f", {_fmt(last.orientation_error_deg, 'deg')}"),
        f"Time to stable: {_fmt(last.time_to_stable_s, 's')}",
    ]
    return "  \n".join(lines)


class ControlPanel:
    """GUI elements, the selected target, and the callbacks that feed the backend."""

    def __init__(
        self,
        server: viser.ViserServer,
        backend: SceneBackend,
        picker: Picker,
        on_target: Callable[[TargetPose | None], None],
        stage_limits_mm: tuple[float, float],
        authorize: Callable[[str | None], bool] | None = None,
    ) -> None:
        self._backend = backend
        self._authorize = authorize
        self._tokens: dict[int, viser.GuiTextHandle] = {}
        self._picker = picker
        self._on_target = on_target
        self._lock = threading.Lock()
        self._target: TargetPose | None = None
        self._pick_source = ""
        self._outline: np.ndarray | None = None
        self._active_job: int | None = None
        self._models: list[ModelChoice] = []
        self._model_ids: dict[str, int] = {}
        gui = server.gui
        gui.configure_theme(show_share_button=False, control_width="medium")
        gui.set_panel_label("Catheter console")
        with gui.add_folder("Target"):
            self.target_md = gui.add_markdown("Click the table or the phantom to set a target.")
            self.auto_offset = gui.add_checkbox("Auto stage offset", True)
            self.stage_offset = gui.add_number(
                "Stage offset (mm)", 0.0, min=stage_limits_mm[0] - stage_limits_mm[1],
                max=stage_limits_mm[1] - stage_limits_mm[0], step=0.1,
            )
        with gui.add_folder("Job"):
            self.controller = gui.add_dropdown("Controller", [NO_CONTROLLER])
            self.model = gui.add_dropdown("Model", [NO_MODEL])
            self.imaging_budget = gui.add_number("Imaging budget", 0, min=0, max=50, step=1)
            self.go = gui.add_button("Go", color="green")
            self.cancel = gui.add_button("Cancel")
            self.message_md = gui.add_markdown("")
        self.estop = gui.add_button("E-STOP", color="red")
        self.reset_estop = gui.add_button("Reset e-stop", color="gray")
        with gui.add_folder("Status"):
            self.status_md = gui.add_markdown("Waiting for the rig...")
        with gui.add_folder("Last trial"):
            self.trial_md = gui.add_markdown(trial_markdown(None))
        self.go.on_click(lambda e: self._if_allowed(e, "Go", self.submit))
        self.cancel.on_click(lambda e: self._if_allowed(e, "Cancel", self.cancel_job))
        self.estop.on_click(self._press_estop)
        self.reset_estop.on_click(lambda e: self._if_allowed(
            e, "Reset e-stop", lambda: self._call("Reset e-stop", self._backend.reset_estop)))
        if authorize is not None:
            server.on_client_connect(self._add_token_field)
            server.on_client_disconnect(self._drop_token_field)
        self.controller.on_update(lambda _: self._filter_models())
        self.model.on_update(lambda _: self.check_selected())
        self.auto_offset.on_update(lambda _: self.check_selected())
        self.stage_offset.on_update(lambda _: self._update_outline() if self.auto_offset.value
                                    else self.check_selected())
        server.scene.on_click()(lambda event: self.click(event.ray_origin, event.ray_direction))

    async def _press_estop(self, _event: viser.GuiEvent) -> None:
        """On viser's event loop, not its thread pool: a busy pool never delays the e-stop,
        and the backend's estop only latches and sends the vent (it does not wait)."""
        self._call("E-stop", self._backend.estop)

    # ----------------------------------------------------------------- the token
    def _add_token_field(self, client: viser.ClientHandle) -> None:
        field = client.gui.add_text("API token", "", order=-1.0,
                                    hint="the console's API token: Go, Cancel and Reset "
                                    "e-stop need it (E-STOP does not)")
        with self._lock:
            self._tokens[client.client_id] = field

    def _drop_token_field(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._tokens.pop(client.client_id, None)

    def _if_allowed(self, event: viser.GuiEvent, what: str, action: Callable[[], object]
                    ) -> None:
        """Run `action` when the pressing client's token passes (or none is needed)."""
        if self._authorize is not None:
            with self._lock:
                field = self._tokens.get(event.client_id)
            if not self._authorize(None if field is None else field.value.strip()):
                log.warning("scene: %s refused: no valid token (client %s)", what,
                            event.client_id)
                self.message_md.content = (f"{what} refused: enter the console's API token "
                                           "in the API token field first.")
                return
        action()

    # ----------------------------------------------------------------- actions
    def selected_target(self) -> TargetPose | None:
        with self._lock:
            return self._target

    def click(self, ray_origin: tuple[float, ...], ray_direction: tuple[float, ...]) -> None:
        """A click ray from a client: pick a target and suggest the stage offset."""
        pick = self._picker.pick(np.asarray(ray_origin), np.asarray(ray_direction))
        if pick is None:
            self.message_md.content = "The click missed the table and the phantom."
            return
        self.set_target(pick)

    def set_target(self, pick: Pick) -> None:
        with self._lock:
            self._target = pick.target
            self._pick_source = pick.source
        self.check_selected()
        self._on_target(pick.target)

    def _selected_model_id(self) -> int | None:
        with self._lock:
            return self._model_ids.get(self.model.value)

    def check_selected(self) -> TargetCheck | None:
        """Ask the server's own check about the selected target with the panel's choices:
        the shared rule's offset when "Auto stage offset" is on (shown in the offset field),
        and why not with the nearest reachable point when it is unreachable."""
        with self._lock:
            target, source = self._target, self._pick_source
        if target is None:
            self._update_outline()
            return None
        auto = bool(self.auto_offset.value)
        check = self._backend.check_target(
            target_x_mm=target.x_mm, target_y_mm=target.y_mm, target_theta_deg=target.theta_deg,
            controller=self.controller.value, model_id=self._selected_model_id(),
            stage_offset_mm=None if auto else float(self.stage_offset.value))
        if auto and check.stage_offset_mm is not None:
            self.stage_offset.value = check.stage_offset_mm
        self.target_md.content = (f"**Target** ({source}): {_fmt_target(target)}  \n"
                                  + check_markdown(check, auto))
        self._update_outline()
        return check

    def _update_outline(self) -> None:
        """The selected model's outline where the next trial starts, moved by the offset
        in the field: where a target is reachable with it."""
        model_id = self._selected_model_id()
        outline = None if model_id is None else self._backend.workspace_outline(
            model_id, float(self.stage_offset.value))
        with self._lock:
            self._outline = outline

    def outline(self) -> np.ndarray | None:
        """What the scene draws as the workspace (None: the backend's default)."""
        with self._lock:
            return self._outline

    def submit(self) -> int | None:
        target = self.selected_target()
        if target is None:
            self.message_md.content = "Click a target first."
            return None
        controller = self.controller.value
        with self._lock:
            model_id = self._model_ids.get(self.model.value)
        if controller == NO_CONTROLLER:
            self.message_md.content = "No controller is available."
            return None
        if model_id is None:
            self.message_md.content = f"No model is available for {controller}."
            return None
        try:
            job_id = self._backend.submit_job(
                target_x_mm=target.x_mm,
                target_y_mm=target.y_mm,
                target_theta_deg=target.theta_deg,
                controller=controller,
                model_id=model_id,
                imaging_budget=int(self.imaging_budget.value),
                stage_offset_mm="auto" if self.auto_offset.value
                else float(self.stage_offset.value),
            )
        except ConsoleError as e:
            log.info("scene job refused: %s", e)
            self.message_md.content = "Refused: " + _with_nearest(str(e),
                                                                   getattr(e, "nearest", None))
            return None
        with self._lock:
            self._active_job = job_id
        self.message_md.content = f"Job {job_id} queued."
        log.info("scene queued job %s to %s", job_id, _fmt_target(target))
        return job_id

    def cancel_job(self) -> None:
        with self._lock:
            job_id = self._active_job
        if job_id is None:
            self.message_md.content = "No job to cancel."
            return
        self._call(f"Cancel job {job_id}", lambda: self._backend.cancel_job(job_id))

    def _call(self, what: str, action: Callable[[], None]) -> None:
        try:
            action()
        except ConsoleError as e:
            self.message_md.content = f"{what} failed: {e}"
            return
        self.message_md.content = f"{what}: done."

    # ----------------------------------------------------------------- refresh
    def refresh(self, state: SceneState, last: TrialOutcome | None) -> None:
        """Called by the refresh loop with the latest snapshot."""
        with self._lock:
            if state.active_job is not None:
                self._active_job = state.active_job.job_id
            target = self._target
        _set_if_changed(self.status_md, status_markdown(state, target))
        _set_if_changed(self.trial_md, trial_markdown(last))

    def refresh_choices(self) -> None:
        """Reload the controller and model lists from the backend, and the outline (a
        model activated or retrained, the stage homed)."""
        controllers = self._backend.list_controllers() or [NO_CONTROLLER]
        models = self._backend.list_models()
        with self._lock:
            changed = models != self._models
            self._models = models
        if tuple(controllers) != self.controller.options:
            self.controller.options = controllers
            changed = True
        if changed:
            self._filter_models()
        else:
            self._update_outline()

    def _filter_models(self) -> None:
        """Offer the models of the selected controller's kind, its active model first."""
        with self._lock:
            models = list(self._models)
        kind = METHOD_KINDS.get(self.controller.value)
        fitting = sorted(
            (m for m in models if kind is None or m.kind == kind),
            key=lambda m: (not m.active, -m.model_id),
        )
        ids = {model_label(m): m.model_id for m in fitting}
        with self._lock:
            self._model_ids = ids
        labels = tuple(ids) or (NO_MODEL,)
        if labels != self.model.options:
            self.model.options = labels
        self.check_selected()


def _set_if_changed(handle: viser.GuiMarkdownHandle, content: str) -> None:
    if handle.content != content:
        handle.content = content
