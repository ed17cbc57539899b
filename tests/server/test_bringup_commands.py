"""The bring-up commands on the simulated bench: rig-check, calibrate, import, train --states.

The camera-less rig-check rows are checked here through the simulated session with its
``has_camera`` False: a real camera-less serial session on the bench runs in wall time, and
the check did not finish within 300 s that way.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_fakes import LOCAL_URL, make_settings

from controllers.training.synthetic import simulate_catheter
from hardware.camera import BoardSpec, CalibrationError, CameraCalibration
from hardware.camera.lens import calibrate_lens
from hardware.camera.simulated import SimulatedCamera
from hardware.rig_check import RigCheckConfig, run_rig_check
from hardware.session import RigConfig, open_session
from server.app import create_app
from server.cli import main

QUICK = RigCheckConfig(step_window_s=2.5, hold_s=2.0, stage_travel_mm=10.0, round_trips=10,
                       jitter_frames=8, backlash_frames=3)


# --------------------------------------------------------------------------- rig-check
def test_rig_check_passes_on_the_simulator_and_saves_its_report(tmp_path, capsys):
    assert main(["rig-check", "--out", str(tmp_path / "rc")]) == 0
    out = capsys.readouterr().out
    assert "| vent | pass |" in out and "e-stop latch: cleared" in out
    report = json.loads((tmp_path / "rc" / "report.json").read_text())
    names = [r["check"] for r in report["rows"]]
    assert names == ["serial round trip", "camera: frame, marker, jitter",
                     "pressure step, chamber 1", "pressure step, chamber 2", "leak over 10 s",
                     "stage: homing, travel, backlash", "vent"]
    assert all(r["status"] == "pass" for r in report["rows"]), report["rows"]
    step = report["rows"][2]["values"]
    assert 0.0 < step["rise_s"] < 1.5 and step["steady_error_kpa"] < 1.0
    stage = report["rows"][5]["values"]
    assert stage["backlash_mm"] == pytest.approx(0.1, abs=0.06)  # the bench's 0.1 mm
    assert report["provenance"]["backend"] == "simulated"
    assert report["provenance"]["plant_config_hash"]
    assert (tmp_path / "rc" / "steps.png").stat().st_size > 1000
    assert "| leak over 10 s | pass |" in (tmp_path / "rc" / "report.md").read_text()


@pytest.mark.parametrize("keep_latch", [False, True])
def test_rig_check_leaves_zero_pressure_and_says_what_it_did_with_the_latch(keep_latch):
    with open_session(RigConfig()) as session, session.claim("test"):
        report = run_rig_check(session, QUICK, keep_latch=keep_latch)
        session.wait_s(1.0)
        assert np.all(session.read_pressures_kpa() < 1.0)
        assert session.status().estop_latched is keep_latch
    assert report.passed
    assert report.latch.startswith("left set" if keep_latch else "cleared")


class _NoCamera:
    """A session without a camera (has_camera False)."""

    has_camera = False

    def __init__(self, session) -> None:
        self._session = session

    def __getattr__(self, name):
        return getattr(self._session, name)

    def measure_pose(self):
        raise AssertionError("no camera: nothing may read a frame")


def test_rig_check_skips_what_needs_a_missing_camera():
    with open_session(RigConfig()) as session, session.claim("test"):
        report = run_rig_check(_NoCamera(session), QUICK)
    rows = {r.check: r for r in report.rows}
    assert rows["camera: frame, marker, jitter"].status == "skipped"
    stage = rows["stage: homing, travel, backlash"]
    assert stage.status == "pass" and "backlash skipped (no camera)" in stage.figure
    assert report.passed


def test_rig_check_does_not_reset_a_latch_it_found():
    with open_session(RigConfig()) as session, session.claim("test"):
        session.vent()
        report = run_rig_check(session, QUICK)
        assert session.status().estop_latched
    statuses = {r.check: r.status for r in report.rows}
    assert statuses["e-stop latch"] == "fail" and statuses["vent"] == "skipped"
    assert statuses["serial round trip"] == "pass" and not report.passed
    assert report.latch.startswith("latched before the check")


# --------------------------------------------------------------------------- calibrate
def _board_picture(board: BoardSpec, square_px: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A printed board and the map from its pixels to board mm (first inner corner at 0)."""
    cols, rows = board.inner_corners
    margin = square_px
    h, w = (rows + 1) * square_px + 2 * margin, (cols + 1) * square_px + 2 * margin
    picture = np.full((h, w), 255, np.uint8)
    for j in range(rows + 1):
        for i in range(cols + 1):
            if (i + j) % 2 == 0:
                y0, x0 = margin + j * square_px, margin + i * square_px
                picture[y0:y0 + square_px, x0:x0 + square_px] = 0
    scale = board.square_mm / square_px
    px_to_mm = np.array([[scale, 0, -(margin + square_px) * scale],
                         [0, scale, -(margin + square_px) * scale], [0, 0, 1.0]])
    return picture, px_to_mm


def _views(K: np.ndarray, board: BoardSpec, count: int) -> list[np.ndarray]:
    """The board seen by an ideal camera K from `count` tilted poses (640x480)."""
    picture, px_to_mm = _board_picture(board)
    rng = np.random.default_rng(np.random.SeedSequence(3))
    frames = []
    for _ in range(count):
        rvec = rng.uniform(-0.45, 0.45, size=3)
        rvec[2] = rng.uniform(-0.3, 0.3)
        R, _ = cv2.Rodrigues(rvec)
        t = np.array([rng.uniform(-70, -30), rng.uniform(-50, -20), rng.uniform(280, 340)])
        H = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ px_to_mm
        frames.append(cv2.warpPerspective(picture, H, (640, 480), borderValue=255))
    return frames


def test_the_lens_fit_recovers_the_camera_matrix():
    K = np.array([[620.0, 0, 320.0], [0, 615.0, 240.0], [0, 0, 1.0]])
    board = BoardSpec(inner_corners=(9, 6), square_mm=10.0)
    frames = _views(K, board, 12)
    lens = calibrate_lens(frames, board.inner_corners, board.square_mm)
    assert lens.views_used >= 10 and lens.rms_px < 0.5
    assert np.allclose(lens.camera_matrix[[0, 1], [0, 1]], [620.0, 615.0], rtol=0.02)
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate_lens([np.full((480, 640), 255, np.uint8)] * 4, (9, 6), 10.0)


def test_calibrate_writes_the_json_the_session_reads(tmp_path, capsys):
    camera = SimulatedCamera(lambda: np.array([[0.0, 0.0], [80.0, 0.0]]))
    K, dist = camera.intrinsics()
    CameraCalibration(K, dist, np.eye(3)).save(tmp_path / "lens.json")
    cv2.imwrite(str(tmp_path / "board.png"), camera.calibration_board_frame())
    board = camera.config.board
    origin = ",".join(str(v) for v in board.origin_mm)
    assert main(["calibrate", "--lens-from", str(tmp_path / "lens.json"), "--board-image",
                 str(tmp_path / "board.png"), "--cols", str(board.inner_corners[0]),
                 "--rows", str(board.inner_corners[1]), "--square-mm", str(board.square_mm),
                 "--origin-mm", origin, "--out", str(tmp_path / "cal.json")]) == 0
    out = capsys.readouterr().out
    assert "reprojection RMS" in out
    calibration = CameraCalibration.load(tmp_path / "cal.json")
    assert calibration.reprojection_error_px < 0.5
    world = np.array([[20.0, -20.0], [90.0, 10.0], [60.0, 30.0]])
    ideal = cv2.perspectiveTransform(world.reshape(-1, 1, 2), camera.world_to_ideal_px())
    mm = cv2.perspectiveTransform(ideal, calibration.homography_px_to_mm).reshape(-1, 2)
    assert np.max(np.linalg.norm(mm - world, axis=1)) < 0.3


def test_calibrate_names_what_it_misses(tmp_path, capsys):
    assert main(["calibrate", "--out", str(tmp_path / "cal.json")]) == 2
    assert "--camera" in capsys.readouterr().err


# --------------------------------------------------------------------------- import, train
def _csv(tmp_path, text: str):
    path = tmp_path / "recorded.csv"
    path.write_text(text)
    return path


GOOD = "trial,pa,pb,tip_x,tip_y\n0,0,0,80,0\n0,10,0,79,3\n0,20,5,78,5\n1,0,0,80,0\n1,5,9,79,-1\n"


def test_import_stores_the_csv_where_the_console_lists_it(tmp_path, capsys):
    data_dir = tmp_path / "data"
    assert main(["import", str(_csv(tmp_path, GOOD)), "--inputs", "pa,pb", "--states",
                 "tip_x,tip_y", "--name", "lab-a", "--data-dir", str(data_dir)]) == 0
    assert "dataset lab-a (id 1): 5 samples in 2 trials" in capsys.readouterr().out
    settings = make_settings(tmp_path, data_dir=data_dir)
    from server_fakes import FakeSession, FakeToolkit

    app = create_app(settings, open_rig=lambda _c: FakeSession(),
                     toolkit=FakeToolkit().toolkit())
    with TestClient(app, base_url=LOCAL_URL) as client:
        (row,) = client.get("/api/v1/datasets").json()
    assert (row["name"], row["source"], row["input_columns"], row["state_columns"]) == \
        ("lab-a", "imported", ["pa", "pb"], ["tip_x", "tip_y"])
    assert main(["import", str(_csv(tmp_path, GOOD)), "--inputs", "pa,pb", "--states",
                 "tip_x,tip_y", "--name", "lab-a", "--data-dir", str(data_dir)]) == 2
    assert "exists already" in capsys.readouterr().err


@pytest.mark.parametrize("text,inputs,reason", [
    ("trial,pa,pb,tip_x\n0,1,2,x\n", "pa,pb", "'x' is not a number"),
    ("trial,pa,pb,tip_x\n0,1,2,3\n", "pa,pc", "not in the CSV header"),
    ("pa,pb,tip_x\n1,2,3\n", "pa,pb", "'trial' column"),
])
def test_import_refuses_what_the_api_refuses_with_the_same_reason(tmp_path, capsys, text,
                                                                 inputs, reason):
    data_dir = tmp_path / "data"
    assert main(["import", str(_csv(tmp_path, text)), "--inputs", inputs, "--states",
                 "tip_x", "--data-dir", str(data_dir)]) == 2
    cli_reason = capsys.readouterr().err
    assert reason in cli_reason
    from server_fakes import running_console

    with running_console(tmp_path / "api") as console:
        r = console.post("/api/v1/datasets/import", content=text.encode(),
                         params={"name": "x", "input_columns": inputs,
                                 "state_columns": "tip_x"},
                         headers={"Content-Type": "text/csv"})
    assert r.status_code == 422
    tail = lambda message: message.split(".csv", 1)[-1].strip()  # noqa: E731 (after the path)
    assert tail(r.json()["detail"]) == tail(cli_reason.strip().split("error: ", 1)[1])


def test_train_accepts_any_state_columns_of_the_dataset(tmp_path, capsys):
    base = simulate_catheter(n_trials=3, n_samples=80, seed=4)
    renamed = tuple({"x_mm": "tip_x", "y_mm": "tip_y", "theta_deg": "bend_deg"}.get(c, c)
                    for c in base.columns)
    dataset = type(base)(renamed, base.table, base.input_columns,
                         ("tip_x", "tip_y", "bend_deg"))
    folder = dataset.save(tmp_path / "ds")
    assert main(["train", "--dataset", str(folder), "--kind", "ssm", "--states",
                 "tip_x,bend_deg", "--out", str(tmp_path / "models")]) == 0
    manifest = json.loads((tmp_path / "models/ssm/manifest.json").read_text())
    assert manifest["state_columns"] == ["tip_x", "bend_deg"]
    assert main(["train", "--dataset", str(folder), "--kind", "ssm", "--states", "x_mm",
                 "--out", str(tmp_path / "models")]) == 2
    assert "['x_mm'] not in the dataset's columns" in capsys.readouterr().err
    assert main(["train", "--dataset", str(folder), "--kind", "ssm", "--states",
                 f"tip_x,{base.input_columns[0]}", "--out", str(tmp_path / "models")]) == 2
    assert "inputs or the trial column" in capsys.readouterr().err
