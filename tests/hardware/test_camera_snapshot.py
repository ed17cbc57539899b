"""An IP camera's snapshot URL as a frame source, and any source served as one: the pose
through HTTP is the pose of the frame, and every way a network camera fails is named."""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from hardware.bench import build_camera
from hardware.camera import (
    HttpSnapshotFrameSource,
    MarkerTracker,
    open_frame_source,
)
from hardware.camera.snapshot_server import SnapshotServer
from hardware.errors import DeviceConnectionError, DeviceTimeoutError
from hardware.plant import SimulatedPlant, load_plant_config


class FrozenFrames:
    """The same frame on every read, so both paths see identical pixels."""

    def __init__(self, frame: np.ndarray) -> None:
        self.frame = frame
        self.reads = 0

    def read(self) -> np.ndarray:
        self.reads += 1
        return self.frame.copy()

    def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def plant_and_camera():
    plant = SimulatedPlant(load_plant_config(None), np.random.SeedSequence(4))
    return plant, build_camera(plant, 4)


@pytest.fixture(scope="module")
def camera(plant_and_camera):
    return plant_and_camera[1]


def test_the_pose_through_the_snapshot_url_is_the_pose_of_the_frame(plant_and_camera) -> None:
    """The served JPEG adds less error than one frame of the camera's own noise (about
    0.2 deg frame to frame, docs/camera.md's budget is 0.3 mm and 1 deg)."""
    plant, camera = plant_and_camera
    tracker = MarkerTracker(camera.calibrate())
    source = FrozenFrames(camera.read())
    server = SnapshotServer(source)
    url = server.start()
    rng = np.random.default_rng(5)
    errors = []
    try:
        with open_frame_source(url) as snapshots:
            assert isinstance(snapshots, HttpSnapshotFrameSource)
            for _ in range(8):
                plant.set_pressure_targets_kpa(rng.uniform(0.0, 60.0, 2))
                plant.step(2.0)
                source.frame = camera.read()
                frame = snapshots.read()
                assert frame.shape == source.frame.shape and frame.dtype == np.uint8
                direct, served = tracker.track(source.frame), tracker.track(frame)
                errors.append((served.position_error_mm(direct),
                               served.orientation_error_deg(direct)))
        assert source.reads == 9  # one fresh frame per GET (the first when it opened)
    finally:
        server.stop()
    error_mm, error_deg = np.array(errors).T
    assert error_mm.mean() < 0.05 and error_deg.mean() < 0.4


def test_other_sources_stay_opencvs(tmp_path) -> None:
    with pytest.raises(DeviceConnectionError, match="clip.avi.*no such file"):
        open_frame_source(str(tmp_path / "clip.avi"))


@pytest.fixture
def answering() -> Iterator:
    """A web server whose answer each test chooses: (status, content type, body) or a hang."""
    answer: dict = {"status": 200, "type": "image/jpeg", "body": b"", "hang": None}

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802
            if answer["hang"] is not None:
                answer["hang"].wait(10.0)
                return
            self.send_response(answer["status"])
            self.send_header("Content-Type", answer["type"])
            self.send_header("Content-Length", str(len(answer["body"])))
            self.end_headers()
            self.wfile.write(answer["body"])

        def log_message(self, *args: object) -> None:
            pass

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    httpd.daemon_threads = True
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    answer["url"] = f"http://127.0.0.1:{httpd.server_address[1]}/snapshot.jpg"
    try:
        yield answer
    finally:
        if answer["hang"] is not None:
            answer["hang"].set()
        httpd.shutdown()
        httpd.server_close()


def test_an_http_error_names_its_code(answering) -> None:
    answering.update(status=404, body=b"no")
    with pytest.raises(DeviceConnectionError, match="answered HTTP 404"):
        HttpSnapshotFrameSource(answering["url"])


def test_bytes_that_are_no_image_are_refused(answering) -> None:
    answering.update(body=b"<html>login</html>", type="text/html")
    with pytest.raises(DeviceConnectionError, match="18 bytes that are no image"):
        HttpSnapshotFrameSource(answering["url"])


def test_a_video_stream_url_is_told_apart(answering) -> None:
    answering.update(type="multipart/x-mixed-replace; boundary=frame", body=b"--frame\r\n")
    with pytest.raises(DeviceConnectionError, match="is a video stream"):
        HttpSnapshotFrameSource(answering["url"])


def test_a_camera_that_does_not_answer_times_out(answering) -> None:
    answering["hang"] = threading.Event()
    with pytest.raises(DeviceTimeoutError, match="no frame within 0.3 s"):
        HttpSnapshotFrameSource(answering["url"], timeout_s=0.3)


def test_a_camera_that_is_gone_is_a_lost_device() -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DeviceConnectionError, match="cannot be reached"):
        HttpSnapshotFrameSource(f"http://127.0.0.1:{port}/snapshot.jpg")


def test_the_server_serves_only_the_snapshot_path(camera) -> None:
    server = SnapshotServer(FrozenFrames(camera.read()))
    url = server.start()
    try:
        with pytest.raises(DeviceConnectionError, match="HTTP 404"):
            HttpSnapshotFrameSource(url.replace("/snapshot.jpg", "/video"))
    finally:
        server.stop()
