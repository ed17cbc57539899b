"""Click rays to targets: ray-triangle and ray-plane intersection, snapping, stage offsets,
and the PCC shape drawn through a tracked tip pose on the real rig."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.phantom import intersect_ray_mesh, intersect_ray_plane, load_phantom
from hardware.pose import Pose
from server.scene.picking import SNAP_RADIUS_MM, Picker
from server.scene.shape import CatheterGeometry, pcc_backbone_mm, pcc_points_mm

DOWN = np.array([0.0, 0.0, -1.0])


@pytest.fixture(scope="module")
def phantom():
    return load_phantom()


@pytest.fixture(scope="module")
def picker(phantom):
    return Picker(phantom)


def test_ray_meets_table_plane_where_expected():
    hit = intersect_ray_plane(np.array([10.0, 5.0, 50.0]), np.array([1.0, 0.0, -1.0]))
    np.testing.assert_allclose(hit, [60.0, 5.0, 0.0])


def test_ray_parallel_to_or_away_from_plane_misses():
    assert intersect_ray_plane(np.array([0.0, 0.0, 5.0]), np.array([1.0, 0.0, 0.0])) is None
    assert intersect_ray_plane(np.array([0.0, 0.0, 5.0]), np.array([0.0, 0.0, 1.0])) is None


def test_ray_triangle_hit_inside_and_miss_outside():
    vertices = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    faces = np.array([[0, 1, 2]])
    hit = intersect_ray_mesh(np.array([2.0, 3.0, 7.0]), DOWN, vertices, faces)
    assert hit is not None
    np.testing.assert_allclose(hit[0], [2.0, 3.0, 0.0])
    assert hit[1] == 0
    assert intersect_ray_mesh(np.array([8.0, 8.0, 7.0]), DOWN, vertices, faces) is None
    # Behind the origin does not count.
    assert intersect_ray_mesh(np.array([2.0, 3.0, -7.0]), DOWN, vertices, faces) is None


def test_ray_mesh_returns_the_nearest_of_two_faces():
    vertices = np.array(
        [[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 5], [10, 0, 5], [0, 10, 5]], dtype=float
    )
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    point, face = intersect_ray_mesh(np.array([1.0, 1.0, 20.0]), DOWN, vertices, faces)
    assert face == 1
    np.testing.assert_allclose(point, [1.0, 1.0, 5.0])


@settings(max_examples=60, deadline=None)
@given(
    u=st.floats(0.02, 0.96), v=st.floats(0.02, 0.96),
    ox=st.floats(-50, 50), oy=st.floats(-50, 50), oz=st.floats(5, 80),
)
def test_ray_through_a_point_of_the_triangle_hits_that_point(u, v, ox, oy, oz):
    if u + v > 0.98:
        u, v = u / 2, v / 2
    a, b, c = np.array([0.0, 0.0, 0.0]), np.array([30.0, 2.0, 1.0]), np.array([3.0, 25.0, -2.0])
    point = a + u * (b - a) + v * (c - a)
    origin = np.array([ox, oy, oz])
    hit = intersect_ray_mesh(origin, point - origin, np.array([a, b, c]), np.array([[0, 1, 2]]))
    assert hit is not None
    np.testing.assert_allclose(hit[0], point, atol=1e-9)


def test_click_on_a_phantom_target_snaps_to_its_pose(picker, phantom):
    for target in phantom.targets:
        tri = phantom.target_triangle_mm(target)
        above = np.array([*tri.mean(axis=0), 80.0])
        pick = picker.pick(above, DOWN)
        assert pick is not None
        assert pick.source == f"phantom target {target.id}"
        assert pick.target.x_mm == pytest.approx(target.x_mm)
        assert pick.target.y_mm == pytest.approx(target.y_mm)
        assert pick.target.theta_deg == pytest.approx(target.theta_deg)


def test_click_on_the_table_is_a_position_only_target(picker):
    pick = picker.pick(np.array([20.0, -40.0, 60.0]), np.array([0.3, 0.2, -1.0]))
    assert pick is not None and pick.source == "table"
    assert pick.target.theta_deg is None
    assert pick.target.x_mm == pytest.approx(38.0)
    assert pick.target.y_mm == pytest.approx(-28.0)


def test_click_on_the_wall_away_from_targets_faces_the_wall(picker, phantom):
    # A horizontal ray from the cavity centre at 120 deg hits the proximal-side wall, above
    # the floor; the targets all sit on the distal wall, beyond the snap radius.
    cx = phantom.cavity.center_x_mm
    ray = np.array([math.cos(math.radians(120.0)), math.sin(math.radians(120.0)), 0.0])
    pick = picker.pick(np.array([cx, 0.0, 6.0]), ray)
    assert pick is not None and pick.source == "phantom wall"
    foot = np.array([pick.target.x_mm, pick.target.y_mm])
    assert pick.target.x_mm < cx
    assert all(np.linalg.norm(foot - [t.x_mm, t.y_mm]) > SNAP_RADIUS_MM for t in phantom.targets)
    _, distance_mm, normal_deg = phantom.nearest_wall_point_mm(foot)
    assert distance_mm < 1e-6
    # The wall there faces up-left (normal ~120 deg), so the target is position-only: a
    # heading outside (-90, 90) is not one the catheter, pointing +x, can take.
    assert 90.0 < normal_deg < 150.0
    assert pick.target.theta_deg is None


def test_click_on_the_distal_wall_between_targets_takes_the_wall_normal(picker, phantom):
    cx = phantom.cavity.center_x_mm
    wall = phantom.wall_polyline_mm()
    corners = np.vstack([phantom.target_triangle_mm(t) for t in phantom.targets])
    distal = wall[(wall[:, 0] > cx + 5.0)]
    clear = [p for p in distal if np.min(np.linalg.norm(corners - p, axis=1)) > 2 * SNAP_RADIUS_MM]
    assert clear, "the phantom has no distal wall away from its targets"
    aim = clear[len(clear) // 2]
    pick = picker.pick(np.array([cx, 0.0, 6.0]), np.array([aim[0] - cx, aim[1], 0.0]))
    assert pick is not None and pick.source == "phantom wall"
    _, _, normal_deg = phantom.nearest_wall_point_mm(np.array([pick.target.x_mm,
                                                               pick.target.y_mm]))
    assert -90.0 < normal_deg < 90.0
    assert pick.target.theta_deg == pytest.approx(normal_deg)


def test_click_into_the_sky_is_none(picker):
    assert picker.pick(np.array([0.0, 0.0, 50.0]), np.array([0.0, 0.3, 1.0])) is None


def _tracked(angles_rad: tuple[float, float], stage_mm: float, miss_mm: float) -> Pose:
    """A tip pose the PCC model reaches, moved by miss_mm (tracking noise, model error)."""
    tip = pcc_points_mm(CatheterGeometry(), angles_rad, stage_mm)[-1]
    return Pose(tip[0] + miss_mm, tip[1] - miss_mm, math.degrees(sum(angles_rad)))


@pytest.mark.parametrize(
    "angles_rad, stage_mm, miss_mm",
    [((0.0, 0.0), 0.0, 0.0), ((0.9, -0.2), 0.0, 1.5), ((-0.7, -0.5), 12.0, 2.0)],
)
def test_pcc_shape_starts_at_the_base_and_ends_on_the_tracked_tip(angles_rad, stage_mm, miss_mm):
    pose = _tracked(angles_rad, stage_mm, miss_mm)
    points = pcc_backbone_mm(pose, stage_mm)
    np.testing.assert_allclose(points[0], [stage_mm, 0.0], atol=1e-9)
    np.testing.assert_allclose(points[-1], [pose.x_mm, pose.y_mm], atol=1e-6)
    # The arc length stays close to the catheter's length: the shape is not stretched.
    length = np.linalg.norm(np.diff(points, axis=0), axis=1).sum()
    nominal = sum(length for length, _ in CatheterGeometry().sections())
    assert length == pytest.approx(nominal, rel=0.08)


def test_pcc_shape_recovers_the_arcs_of_a_reachable_pose():
    geometry = CatheterGeometry()
    truth = pcc_points_mm(geometry, (0.6, -0.3), 5.0)
    heading = math.degrees(0.6 - 0.3)
    fitted = pcc_backbone_mm(Pose(truth[-1, 0], truth[-1, 1], heading), 5.0, geometry)
    assert np.abs(fitted - truth).max() < 0.5
