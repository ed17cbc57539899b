"""The 3D console driven as a viser client over its websocket.

The test speaks viser's wire protocol like the browser does: the subprotocol
``viser-v<version>``, a camera message first, then a click ray and a press of Go. Server
frames are zstd-compressed msgpack; the test reads the panel's markdown from them.

Most tests use a recording fake backend, to check the scene's side of the contract: click ->
ray intersection -> target -> job queued with the panel's choices -> the result shown. The
last one runs the server's app (its SceneBackend, queue, worker and database, on the fake
rig of tests/server/server_fakes.py) and finds the clicked trial in the trials API.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field, replace

import msgspec
import numpy as np
import pytest
import viser
import zstandard
from server_fakes import running_console
from viser import _messages as vm
from websockets.sync.client import connect

from controllers.phantom import load_phantom
from hardware.errors import EStopLatchedError
from hardware.pose import Pose
from server.scene import (
    ActiveJob,
    ModelChoice,
    SceneConfig,
    SceneState,
    TargetCheck,
    TargetPose,
    TrialOutcome,
    start_scene,
)

WAIT_S = 20.0
WORKSPACE_X_MM = (55.0, 85.0)  # the fake backend's square workspace, y within +-40 mm


@dataclass
class FakeBackend:
    """Queues jobs like the server does and finishes each one on its own worker thread."""

    jobs: queue.Queue = field(default_factory=queue.Queue)
    submitted: list[dict] = field(default_factory=list)
    checked: list[dict] = field(default_factory=list)
    cancelled: list[int] = field(default_factory=list)
    estops: int = 0
    latched: bool = False
    state: SceneState = field(
        default_factory=lambda: SceneState(
            connected=True, pose=Pose(80.0, 0.0, 0.0), pressures_kpa=(0.0, 0.0), stage_mm=0.0,
            estop_latched=False, backbone_mm=np.column_stack([np.linspace(0, 80, 9), np.zeros(9)]),
            workspace_boundary_mm=np.array([[55.0, -40], [85, -40], [85, 40], [55, 40]]),
        )
    )
    last: TrialOutcome | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def submit_job(self, **params) -> int:
        if self.latched:
            raise EStopLatchedError("the e-stop is latched")
        with self.lock:
            self.submitted.append(params)
            job_id = len(self.submitted)
        self.jobs.put((job_id, params))
        return job_id

    def run_one(self) -> None:
        """The worker: plan a straight line to the target and land 0.5 mm short of it."""
        job_id, p = self.jobs.get(timeout=WAIT_S)
        target = TargetPose(p["target_x_mm"], p["target_y_mm"], p["target_theta_deg"])
        offset = p["stage_offset_mm"]
        if offset == "auto":
            offset = self._auto_offset(target.x_mm)
        plan = np.column_stack(
            [np.linspace(80.0, target.x_mm, 6), np.linspace(0.0, target.y_mm, 6)]
        )
        final = Pose(target.x_mm - 0.5, target.y_mm, target.theta_deg or 0.0)
        with self.lock:
            self.state = replace(
                self.state, pose=final, stage_mm=offset,
                active_job=ActiveJob(job_id, "running", p["controller"], p["model_id"],
                                     target, offset, 0.5, plan),
            )
        with self.lock:
            self.state = replace(self.state, active_job=None)
            self.last = TrialOutcome(
                trial_id=100 + job_id, job_id=job_id, status="succeeded",
                controller=p["controller"], model_id=p["model_id"], target=target,
                final_pose=final, position_error_mm=0.5, orientation_error_deg=0.0,
                time_to_stable_s=3.0, predicted_states=plan,
            )

    @staticmethod
    def _auto_offset(x_mm: float) -> float:
        low, high = WORKSPACE_X_MM
        return max(x_mm - high, 0.0) + min(x_mm - low, 0.0)

    def check_target(self, *, target_x_mm, target_y_mm, target_theta_deg, controller,
                     model_id, stage_offset_mm) -> TargetCheck:
        """The square workspace: the smallest move into it, or the given one checked."""
        self.checked.append({"x_mm": target_x_mm, "model_id": model_id,
                             "stage_offset_mm": stage_offset_mm})
        offset = self._auto_offset(target_x_mm) if stage_offset_mm is None else stage_offset_mm
        low, high = WORKSPACE_X_MM
        if not low <= target_x_mm - offset <= high:
            nearest = (min(max(target_x_mm - offset, low), high) + offset, target_y_mm)
            return TargetCheck(False, None, f"outside with a stage offset of {offset:.1f} mm",
                               nearest)
        return TargetCheck(True, offset, f"reachable with a stage offset of {offset:.1f} mm")

    def workspace_outline(self, model_id, stage_offset_mm=0.0):
        return self.state.workspace_boundary_mm + np.array([stage_offset_mm, 0.0])

    def cancel_job(self, job_id: int) -> None:
        self.cancelled.append(job_id)

    def estop(self) -> None:
        self.estops += 1
        self.latched = True

    def reset_estop(self) -> None:
        self.latched = False

    def list_controllers(self) -> list[str]:
        return ["nnkm", "pcc"]

    def list_models(self) -> list[ModelChoice]:
        return [
            ModelChoice(1, "nink", "nink-old"),
            ModelChoice(2, "nink", "nink-default", active=True),
            ModelChoice(3, "pcc", "pcc-default", active=True),
        ]

    def latest_state(self) -> SceneState:
        with self.lock:
            return replace(self.state, estop_latched=self.latched)

    def last_trial_result(self) -> TrialOutcome | None:
        with self.lock:
            return self.last


class VisClient:
    """A minimal viser client: sends msgpack messages, decodes zstd msgpack frames."""

    def __init__(self, port: int) -> None:
        self.ws = connect(
            f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
            open_timeout=WAIT_S,
        )
        self.markdown: dict[str, str] = {}
        self.theme: dict | None = None
        self._zstd = zstandard.ZstdDecompressor()

    def send(self, message: vm.Message) -> None:
        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def _absorb(self, frame: bytes) -> None:
        size = int.from_bytes(frame[:8], "little")
        compressed = int.from_bytes(frame[8:16], "little")
        inner = self._zstd.decompress(frame[16 : 16 + compressed], max_output_size=size)
        for m in msgspec.msgpack.decode(inner)["messages"]:
            if m["type"] == "ThemeConfigurationMessage":
                self.theme = m
            elif m["type"] == "GuiMarkdownMessage":
                self.markdown[m["uuid"]] = m["props"]["_markdown"]
            elif m["type"] == "GuiUpdateMessage" and "_markdown" in m["updates"]:
                self.markdown[m["uuid"]] = m["updates"]["_markdown"]

    def wait_for_markdown(self, uuid: str, text: str) -> str:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            if text in self.markdown.get(uuid, ""):
                return self.markdown[uuid]
            try:
                self._absorb(self.ws.recv(timeout=0.5))
            except TimeoutError:
                continue
        pytest.fail(f"markdown {uuid} never showed {text!r}: {self.markdown.get(uuid)!r}")

    def close(self) -> None:
        self.ws.close()


@pytest.fixture
def console():
    backend = FakeBackend()
    scene = start_scene(backend, SceneConfig(port=0, refresh_interval_s=0.05))
    try:
        yield scene, backend
    finally:
        scene.stop()


def uuid(handle) -> str:
    """The wire id of a GUI handle (viser keeps it on the handle's state)."""
    return handle._impl.uuid


def camera_message(scene) -> vm.ViewerCameraMessage:
    cam = scene.server.initial_camera
    return vm.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=tuple(cam.position), fov=1.0, near=1.0,
        far=5000.0, image_height=480, image_width=640, look_at=tuple(cam.look_at),
        up_direction=(0.0, 0.0, 1.0),
    )


def test_console_binds_loopback_and_frames_the_phantom_in_mm(console):
    scene, _ = console
    assert scene.server.get_host() == "127.0.0.1"
    phantom = load_phantom()
    look_at = np.asarray(scene.server.initial_camera.look_at)
    distance_mm = np.linalg.norm(np.asarray(scene.server.initial_camera.position) - look_at)
    # Within the phantom's reach, and a few phantom sizes away (not viser's 3 m default).
    assert 0.0 < look_at[0] < phantom.cavity.center_x_mm + phantom.cavity.length_mm
    assert 40.0 < distance_mm < 500.0


def test_click_on_a_phantom_target_then_go_runs_a_job_and_shows_the_trial(console):
    scene, backend = console
    target = load_phantom().target(3)
    client = VisClient(scene.port)
    try:
        client.send(camera_message(scene))
        client.wait_for_markdown(uuid(scene.panel.status_md), "Pose: x 80.0 mm")
        # The click ray comes from the camera straight down onto target 3's triangle.
        client.send(vm.ScenePointerMessage(
            event_type="click", ray_origin=(target.x_mm - 2.0, target.y_mm, 150.0),
            ray_direction=(0.0, 0.0, -1.0), screen_pos=((0.5, 0.5),), modifier=None,
        ))
        proposed = client.wait_for_markdown(uuid(scene.panel.target_md), "phantom target 3")
        client.send(vm.GuiUpdateMessage(uuid(scene.panel.go), {"value": True}))
        client.wait_for_markdown(uuid(scene.panel.message_md), "Job 1 queued")
        backend.run_one()
        shown = client.wait_for_markdown(uuid(scene.panel.trial_md), "Trial 101")
    finally:
        client.close()
    # The share button (a tunnel to an outside service) is hidden.
    assert client.theme is not None and client.theme["show_share_button"] is False
    (params,) = backend.submitted
    assert params["target_x_mm"] == pytest.approx(target.x_mm)
    assert params["target_y_mm"] == pytest.approx(target.y_mm)
    assert params["target_theta_deg"] == pytest.approx(target.theta_deg)
    # The first controller, with its kind's active model preselected.
    assert params["controller"] == "nnkm" and params["model_id"] == 2
    # Target 3 lies beyond x = 85 mm: the server's check proposed the smallest advance, the
    # panel showed it and drew the workspace moved by it, and Go asked for the same rule.
    assert f"Stage offset {target.x_mm - 85.0:.1f} mm proposed" in proposed
    assert backend.checked[-1] == {"x_mm": target.x_mm, "model_id": 2, "stage_offset_mm": None}
    assert scene.panel.stage_offset.value == pytest.approx(target.x_mm - 85.0)
    assert scene.panel.outline()[:, 0].max() == pytest.approx(target.x_mm)
    assert params["stage_offset_mm"] == "auto"
    assert "0.5 mm" in shown and "succeeded" in shown


def test_go_without_a_target_and_while_latched_is_refused(console):
    scene, backend = console
    client = VisClient(scene.port)
    try:
        client.send(camera_message(scene))
        client.send(vm.GuiUpdateMessage(uuid(scene.panel.go), {"value": True}))
        client.wait_for_markdown(uuid(scene.panel.message_md), "Click a target first")
        client.send(vm.GuiUpdateMessage(uuid(scene.panel.estop), {"value": True}))
        client.wait_for_markdown(uuid(scene.panel.status_md), "E-STOP LATCHED")
        client.send(vm.ScenePointerMessage(
            event_type="click", ray_origin=(70.0, 5.0, 150.0), ray_direction=(0.0, 0.0, -1.0),
            screen_pos=((0.5, 0.5),), modifier=None,
        ))
        client.wait_for_markdown(uuid(scene.panel.target_md), "(table)")
        client.send(vm.GuiUpdateMessage(uuid(scene.panel.go), {"value": True}))
        client.wait_for_markdown(uuid(scene.panel.message_md), "Refused: the e-stop is latched")
    finally:
        client.close()
    assert backend.estops == 1 and backend.submitted == []


def test_choosing_a_controller_offers_only_its_kind_of_model(console):
    scene, _ = console
    assert scene.panel.model.options == ("nink-default #2 (active)", "nink-old #1")
    scene.panel.controller.value = "pcc"
    deadline = time.monotonic() + WAIT_S
    while scene.panel.model.options != ("pcc-default #3 (active)",):
        assert time.monotonic() < deadline, scene.panel.model.options
        time.sleep(0.05)


def test_click_and_go_on_the_real_app_stores_the_trial(tmp_path):
    """The server's own SceneBackend (its queue, worker and database, on the fake rig):
    the clicked target becomes a stored trial that the dashboard's API lists."""
    with running_console(tmp_path, scene_enabled=True, viser_port=0) as app:
        app.train(app.collect(), kind="ssm")
        scene = app.state.scene
        x_mm, y_mm = app.state.workspace_outline(None)[:-1].mean(axis=0)
        client = VisClient(scene.port)
        try:
            client.send(camera_message(scene))
            client.wait_for_markdown(uuid(scene.panel.status_md), "Pose:")
            client.send(vm.GuiUpdateMessage(uuid(scene.panel.controller), {"value": "ssm"}))
            deadline = time.monotonic() + WAIT_S
            while not scene.panel.model.value.startswith("ssm"):
                assert time.monotonic() < deadline, scene.panel.model.options
                time.sleep(0.02)
            client.send(vm.ScenePointerMessage(
                event_type="click", ray_origin=(float(x_mm), float(y_mm), 120.0),
                ray_direction=(0.0, 0.0, -1.0), screen_pos=((0.5, 0.5),), modifier=None,
            ))
            client.wait_for_markdown(uuid(scene.panel.target_md), "(table)")
            client.send(vm.GuiUpdateMessage(uuid(scene.panel.go), {"value": True}))
            queued = client.wait_for_markdown(uuid(scene.panel.message_md), "queued")
            job_id = int(queued.split()[1])
            assert app.wait_job(job_id)["state"] == "succeeded"
            shown = client.wait_for_markdown(uuid(scene.panel.trial_md), "succeeded")
        finally:
            client.close()
        page = app.client.get("/api/v1/trials", params={"controller": "ssm"}).json()
        (trial,) = page["items"]
        assert trial["job_id"] == job_id and trial["status"] == "succeeded"
        assert trial["target"]["x_mm"] == pytest.approx(x_mm)
        assert trial["target"]["y_mm"] == pytest.approx(y_mm)
        assert f"Trial {trial['id']}" in shown
        detail = app.client.get(f"/api/v1/trials/{trial['id']}").json()
        assert len(detail["samples"]) >= 2
