"""Frame sources: cv2.VideoCapture behind clear errors, and the simulated source's contract."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from hardware.camera import FrameError, FrameSource, MarkerTracker, OpenCVFrameSource, check_frame
from hardware.camera.simulated import SimulatedCamera, planar_backbone_mm
from hardware.errors import DeviceConnectionError


def write_video(path, n_frames: int) -> list[np.ndarray]:
    frames = [np.full((48, 64, 3), 40 * (i + 1), dtype=np.uint8) for i in range(n_frames)]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    assert writer.isOpened()
    for frame in frames:
        writer.write(frame)
    writer.release()
    return frames


def test_missing_file_is_named(tmp_path):
    path = tmp_path / "no-such-video.avi"
    with pytest.raises(DeviceConnectionError, match="no-such-video.avi.*no such file"):
        OpenCVFrameSource(str(path))


def test_file_that_is_not_a_video_cannot_be_opened(tmp_path):
    path = tmp_path / "notes.avi"
    path.write_text("not a video")
    with pytest.raises(DeviceConnectionError, match="cannot open camera source"):
        OpenCVFrameSource(str(path))


def test_absent_device_index_cannot_be_opened():
    with pytest.raises(DeviceConnectionError, match="cannot open camera source 97"):
        OpenCVFrameSource("97")


def test_source_must_be_an_index_or_a_path():
    with pytest.raises(DeviceConnectionError, match="index or a path"):
        OpenCVFrameSource(1.5)  # type: ignore[arg-type]


def test_video_frames_then_a_clear_end_of_stream(tmp_path):
    path = tmp_path / "clip.avi"
    written = write_video(path, 3)
    with OpenCVFrameSource(str(path)) as source:
        assert isinstance(source, FrameSource)
        for expected in written:
            frame = source.read()
            assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
            assert abs(float(frame.mean()) - float(expected.mean())) < 3.0  # MJPG is lossy
        with pytest.raises(DeviceConnectionError, match="returned no frame"):
            source.read()
    with pytest.raises(DeviceConnectionError, match="is closed"):
        source.read()


def test_saved_frame_tracks_like_the_rendered_one(tmp_path):
    """The real source's path end to end: a rendered frame as a PNG image sequence."""
    backbone = planar_backbone_mm(12.0, (35.0, -50.0))
    camera = SimulatedCamera(lambda: backbone, seed=4)
    tracker = MarkerTracker(camera.calibrate())
    frame = camera.read()
    cv2.imwrite(str(tmp_path / "frame_000.png"), frame)
    with OpenCVFrameSource(str(tmp_path / "frame_%03d.png")) as source:
        from_file = tracker.track(source.read())
    np.testing.assert_allclose(from_file.as_array(), tracker.track(frame).as_array(), atol=1e-6)


def test_simulated_camera_is_a_frame_source():
    assert isinstance(SimulatedCamera(lambda: planar_backbone_mm(0.0, (0.0,)), seed=0),
                      FrameSource)


@pytest.mark.parametrize(
    "array",
    [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 4), np.uint8), np.zeros((4, 4, 3), np.float32)],
)
def test_check_frame_refuses_non_bgr_arrays(array):
    with pytest.raises(FrameError, match=r"\(H, W, 3\) uint8 BGR"):
        check_frame(array)
