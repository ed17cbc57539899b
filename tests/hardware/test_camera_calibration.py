"""Camera calibration: the board fit against the true optics, JSON round trip, bad files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from hardware.camera import BoardSpec, CalibrationError, CameraCalibration, calibrate_from_board
from hardware.camera.calibration import _board_order
from hardware.camera.simulated import SimCameraConfig, SimulatedCamera
from hardware.errors import ConfigError


def distorted_px(camera: SimulatedCamera, world_mm: np.ndarray) -> np.ndarray:
    """Where the simulator's true optics put world points in the raw frame."""
    ideal = cv2.perspectiveTransform(world_mm.reshape(-1, 1, 2), camera.world_to_ideal_px())
    K, dist = camera.intrinsics()
    homogeneous = np.column_stack([ideal.reshape(-1, 2), np.ones(len(world_mm))])
    normalised = homogeneous @ np.linalg.inv(K).T
    px, _ = cv2.projectPoints(normalised, np.zeros(3), np.zeros(3), K, dist)
    return px.reshape(-1, 2)


def workspace_grid_mm() -> np.ndarray:
    x, y = np.meshgrid(np.linspace(-5.0, 115.0, 9), np.linspace(-60.0, 60.0, 9))
    return np.column_stack([x.ravel(), y.ravel()])


@pytest.fixture(scope="module")
def camera() -> SimulatedCamera:
    return SimulatedCamera(lambda: np.zeros((2, 2)), seed=np.random.SeedSequence(5))


@pytest.fixture(scope="module")
def calibration(camera) -> CameraCalibration:
    return camera.calibrate()


def test_board_calibration_matches_the_true_optics(camera, calibration):
    world = workspace_grid_mm()
    measured = calibration.pixels_to_mm(distorted_px(camera, world))
    assert np.max(np.linalg.norm(measured - world, axis=1)) < 0.1
    assert calibration.reprojection_error_px < 0.5


def test_board_seen_upside_down_still_gives_the_world_frame():
    """Yawing the camera by 180 degrees flips the detected corner order; the black corner
    square must restore it."""
    flipped = SimulatedCamera(lambda: np.zeros((2, 2)),
                              SimCameraConfig(camera_tilt_deg=(1.0, -1.5, -179.0)), seed=3)
    calibration = flipped.calibrate()
    world = workspace_grid_mm()[::4]
    measured = calibration.pixels_to_mm(distorted_px(flipped, world))
    assert np.max(np.linalg.norm(measured - world, axis=1)) < 0.1


def test_save_load_round_trip(tmp_path, calibration):
    loaded = CameraCalibration.load(calibration.save(tmp_path / "camera.json"))
    np.testing.assert_allclose(loaded.camera_matrix, calibration.camera_matrix, rtol=1e-12)
    np.testing.assert_allclose(loaded.dist_coeffs, calibration.dist_coeffs, rtol=1e-12)
    np.testing.assert_allclose(loaded.homography_px_to_mm, calibration.homography_px_to_mm,
                               rtol=1e-12)
    assert loaded.reprojection_error_px == pytest.approx(calibration.reprojection_error_px)
    px = np.array([[100.0, 80.0], [320.0, 240.0], [600.0, 400.0]])
    np.testing.assert_allclose(loaded.pixels_to_mm(px), calibration.pixels_to_mm(px), atol=1e-9)


def _write_doc(tmp_path, calibration, **changes):
    path = calibration.save(tmp_path / "camera.json")
    doc = json.loads(path.read_text())
    doc.update(changes)
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"format": "something-else/1"}, "is not a catheter-camera-calibration/1 file"),
        ({"homography_px_to_mm": [[1.0, 0.0], [0.0, 1.0]]}, r"must be a finite \(3, 3\)"),
        ({"camera_matrix": [[1.0, 2.0, 3.0], [4.0, "x", 6.0], [0.0, 0.0, 1.0]]}, "invalid"),
        ({"dist_coeffs": [0.1, 0.2, 0.3]}, "dist_coeffs must be 4, 5, 8, 12 or 14"),
        ({"homography_px_to_mm": [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]},
         "singular"),
        ({"reprojection_error_px": -1.0}, "reprojection_error_px must be >= 0"),
    ],
)
def test_corrupt_calibration_files_name_the_problem(tmp_path, calibration, changes, message):
    path = _write_doc(tmp_path, calibration, **changes)
    with pytest.raises(ConfigError, match=message) as info:
        CameraCalibration.load(path)
    assert str(path) in str(info.value)


def test_missing_key_and_broken_json_are_clear(tmp_path, calibration):
    path = calibration.save(tmp_path / "camera.json")
    doc = json.loads(path.read_text())
    del doc["camera_matrix"]
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="has no 'camera_matrix'"):
        CameraCalibration.load(path)
    path.write_text('{"format": "catheter-camera-calibration/1", "camera_ma')
    with pytest.raises(ConfigError, match="cannot be read"):
        CameraCalibration.load(path)
    with pytest.raises(ConfigError, match="cannot be read"):
        CameraCalibration.load(tmp_path / "absent.json")


def test_frame_without_a_board_is_refused(camera):
    K, dist = camera.intrinsics()
    empty_table = camera.render(np.array([[500.0, 500.0], [501.0, 500.0]]))  # nothing in view
    with pytest.raises(CalibrationError, match=r"no 11x8 chessboard"):
        calibrate_from_board(empty_table, BoardSpec(), K, dist)


def test_board_spec_refuses_a_symmetric_board():
    with pytest.raises(ValueError, match="columns \\+ rows must be odd"):
        BoardSpec(inner_corners=(11, 9))


@pytest.mark.parametrize("reorder", [np.s_[::-1], np.s_[:, ::-1], np.s_[::-1, ::-1]])
def test_corner_order_does_not_depend_on_the_detector(camera, reorder):
    """However the detector orders the corners, they come back in the board's own order."""
    gray = cv2.cvtColor(camera.calibration_board_frame(), cv2.COLOR_BGR2GRAY)
    cols, rows = BoardSpec().inner_corners
    found, corners = cv2.findChessboardCorners(gray, (cols, rows))
    assert found
    grid = corners.reshape(rows, cols, 2)
    expected = _board_order(gray, grid)
    np.testing.assert_array_equal(_board_order(gray, np.ascontiguousarray(grid[reorder])), expected)


def test_the_board_drawn_in_bands_over_its_box_equals_the_whole_canvas_drawing(
        camera, monkeypatch):
    from hardware.camera import simulated

    board, H = camera.config.board, camera._H_world_to_canvas
    banded = camera._background.copy()
    simulated._draw_board(banded, board, H)
    # The supersampling of every canvas pixel in one go, as the board was drawn before.
    monkeypatch.setattr(simulated, "_paper_box", lambda shape, *a: (0, shape[0], 0, shape[1]))
    monkeypatch.setattr(simulated, "_BOARD_BAND_ROWS", 10_000)
    whole = camera._background.copy()
    simulated._draw_board(whole, board, H)
    assert np.array_equal(banded, whole)
    changed = np.argwhere((whole != camera._background).any(axis=2))
    assert len(changed) > 10_000  # the board is drawn at all
