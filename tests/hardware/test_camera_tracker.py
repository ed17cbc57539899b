"""Marker tracker on rendered frames: accuracy against the true pose, and clear failures."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from hardware.camera import (
    FrameError,
    MarkerGeometryError,
    MarkerNotVisibleError,
    MarkerSpec,
    MarkerTracker,
)
from hardware.camera.simulated import (
    BackboneError,
    SimCameraConfig,
    SimulatedCamera,
    backbone_tip_pose,
    planar_backbone_mm,
)
from hardware.errors import MarkerNotFoundError

N_SHAPES = 80


def random_shapes(n: int, seed: int) -> list[tuple[float, np.ndarray]]:
    """(stage_mm, backbone) over the stage travel and two bends of -90..90 degrees each."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    shapes = []
    for _ in range(n):
        stage_mm = float(rng.uniform(-5.0, 40.0))
        shapes.append((stage_mm, planar_backbone_mm(stage_mm, rng.uniform(-90.0, 90.0, 2))))
    return shapes


def straight() -> np.ndarray:
    return planar_backbone_mm(0.0, (0.0, 0.0))


@pytest.fixture(scope="module")
def camera() -> SimulatedCamera:
    return SimulatedCamera(straight, seed=np.random.SeedSequence(11))


@pytest.fixture(scope="module")
def tracker(camera: SimulatedCamera) -> MarkerTracker:
    return MarkerTracker(camera.calibrate())


def test_tip_pose_accuracy_over_random_shapes(camera, tracker):
    position_mm, theta_deg = [], []
    for _, backbone in random_shapes(N_SHAPES, seed=3):
        truth = backbone_tip_pose(backbone)
        pose = tracker.track(camera.render(backbone))
        position_mm.append(pose.position_error_mm(truth))
        theta_deg.append(pose.orientation_error_deg(truth))
    # The bounds (the paper's measurement error); max bounds catch rare outliers.
    assert np.mean(position_mm) <= 0.3
    assert np.mean(theta_deg) <= 1.0
    assert np.max(position_mm) < 0.6
    assert np.max(theta_deg) < 3.0


def test_base_marker_follows_the_stage(camera, tracker):
    for stage_mm, backbone in random_shapes(10, seed=4):
        base = tracker.track_markers(camera.render(backbone), ("base",))["base"]
        assert math.hypot(base[0] - stage_mm, base[1]) < 0.3


def test_straight_catheter_points_along_x(camera, tracker):
    pose = tracker.track(camera.render(planar_backbone_mm(0.0, (0.0, 0.0))))
    assert pose.x_mm == pytest.approx(72.0, abs=0.3)
    assert pose.y_mm == pytest.approx(0.0, abs=0.3)
    assert pose.theta_deg == pytest.approx(0.0, abs=1.0)


def test_tip_pointing_backwards_is_still_measured(camera, tracker):
    backbone = planar_backbone_mm(20.0, (90.0, 80.0))  # heading 170 degrees
    pose = tracker.track(camera.render(backbone))
    assert pose.orientation_error_deg(backbone_tip_pose(backbone)) < 1.5


@pytest.mark.parametrize("marker", ["tip", "near_tip", "base"])
def test_marker_without_its_colour_is_named(camera, tracker, marker):
    # Same optics as the fixture's camera, so its calibration still holds.
    body = camera.config.body_bgr
    blind = SimulatedCamera(straight, SimCameraConfig(**{f"{marker}_bgr": body}), seed=1)
    frame = blind.render(planar_backbone_mm(10.0, (30.0, -20.0)))
    with pytest.raises(MarkerNotVisibleError, match=f"marker '{marker}' is not visible") as info:
        tracker.track_markers(frame)
    assert info.value.marker == marker
    assert isinstance(info.value, MarkerNotFoundError)


def test_tip_out_of_view_raises(camera, tracker):
    frame = camera.render(planar_backbone_mm(120.0, (0.0, 0.0)))  # tip at x = 192 mm
    with pytest.raises(MarkerNotVisibleError, match="marker 'tip'"):
        tracker.track(frame)


def test_at_the_frame_edge_a_pose_is_accurate_or_refused(camera, tracker):
    """Sliding the tip out of view: every pose returned is right, the rest raise."""
    outcomes = []
    for stage_mm in np.arange(78.0, 94.0, 0.5):  # tip x 150..166 mm, the view ends near 157
        backbone = planar_backbone_mm(float(stage_mm), (0.0, 0.0))
        try:
            pose = tracker.track(camera.render(backbone))
        except MarkerNotVisibleError as e:
            outcomes.append(str(e))
            continue
        assert pose.position_error_mm(backbone_tip_pose(backbone)) < 0.3
        outcomes.append("tracked")
    assert "tracked" in outcomes
    assert "marker 'tip' is cut off by the edge of the frame" in outcomes
    assert outcomes[-1] == "marker 'tip' is not visible in the frame"


def test_markers_too_far_apart_raise_geometry_error(tracker):
    stretched = SimulatedCamera(straight, SimCameraConfig(near_tip_back_mm=10.0), seed=1)
    backbone = planar_backbone_mm(0.0, (20.0, 20.0))  # points 0.5 mm apart
    with pytest.raises(MarkerGeometryError, match="expected 5.0 mm") as info:
        tracker.track(stretched.render(backbone))
    # 10 mm of arc back from the tip reaches into the bend: the chord is a little shorter.
    chord_mm = float(np.linalg.norm(backbone[-1] - backbone[-21]))
    measured_mm = float(re.search(r"'tip' and 'near_tip' are ([\d.]+) mm", str(info.value))[1])
    assert measured_mm == pytest.approx(chord_mm, abs=0.3)


def test_same_seed_gives_the_same_tracked_poses(tracker):
    shapes = [b for _, b in random_shapes(5, seed=5)]
    first = SimulatedCamera(straight, seed=np.random.SeedSequence(21))
    second = SimulatedCamera(straight, seed=np.random.SeedSequence(21))
    for backbone in shapes:
        a = tracker.track(first.render(backbone)).as_array()
        b = tracker.track(second.render(backbone)).as_array()
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_read_renders_the_provider_shape_and_close_stops_it(tracker):
    backbone = planar_backbone_mm(5.0, (-40.0, 10.0))
    with SimulatedCamera(lambda: backbone, seed=2) as source:
        pose = tracker.track(source.read())
        assert pose.position_error_mm(backbone_tip_pose(backbone)) < 0.3
    with pytest.raises(ConnectionError, match="closed"):
        source.read()


@pytest.mark.parametrize(
    ("backbone", "message"),
    [
        (np.zeros((1, 2)), "K >= 2"),
        (np.array([[0.0, 0.0], [np.nan, 1.0]]), "NaN"),
        (np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]), "repeats a point"),
    ],
)
def test_bad_backbones_are_refused(camera, backbone, message):
    with pytest.raises(BackboneError, match=message):
        camera.render(backbone)


def test_non_frames_are_refused(tracker):
    with pytest.raises(FrameError, match="uint8 BGR"):
        tracker.track(np.zeros((48, 64), dtype=np.uint8))
    with pytest.raises(FrameError, match="float64"):
        tracker.track(np.zeros((48, 64, 3)))


def test_marker_spec_rejects_unknown_marker():
    with pytest.raises(KeyError, match="unknown marker 'shaft'"):
        MarkerSpec().colour("shaft")
