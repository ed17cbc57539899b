"""The atrium phantom file: its geometry, its targets and its checks."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from controllers.phantom import (
    DEFAULT_PHANTOM_PATH,
    intersect_ray_mesh,
    intersect_ray_plane,
    load_phantom,
)
from hardware.errors import ConfigError


def test_the_default_phantom_matches_the_paper() -> None:
    phantom = load_phantom()
    assert phantom.cavity.length_mm == 43.0 and phantom.entry_channel.diameter_mm == 20.0
    targets = phantom.targets
    assert [t.id for t in targets] == [1, 2, 3, 4, 5]
    for t in targets:
        a, b = phantom.cavity.length_mm / 2, phantom.cavity.width_mm / 2
        on_ellipse = ((t.x_mm - phantom.cavity.center_x_mm) / a) ** 2 + (t.y_mm / b) ** 2
        assert on_ellipse == pytest.approx(1.0)  # the vertex touches the wall
        assert t.x_mm > phantom.cavity.center_x_mm  # on the distal side


def test_the_wall_outline_encloses_the_cavity_counter_clockwise() -> None:
    phantom = load_phantom()
    poly = phantom.wall_polyline_mm()
    x, y = poly[:, 0], poly[:, 1]
    area = 0.5 * np.sum(x[:-1] * y[1:] - x[1:] * y[:-1])
    assert area > 0  # counter-clockwise: the interior lies to the left
    assert poly[0, 0] == phantom.entry_channel.start_x_mm == poly[-1, 0]
    assert poly[0, 1] == pytest.approx(-10.0) and poly[-1, 1] == pytest.approx(10.0)
    # the distal wall's normal at y = 0 points along +x
    point, distance, normal = phantom.nearest_wall_point_mm(np.array([90.0, 0.0]))
    assert point[0] == pytest.approx(96.5, abs=0.05) and distance == pytest.approx(6.5, abs=0.05)
    assert normal == pytest.approx(0.0, abs=2.0)


def test_a_target_triangle_points_its_vertex_along_the_midline() -> None:
    phantom = load_phantom()
    t = phantom.target(5)
    tri = phantom.target_triangle_mm(t)
    assert np.allclose(tri[0], [t.x_mm, t.y_mm])
    base_mid = (tri[1] + tri[2]) / 2
    heading = math.degrees(math.atan2(*(tri[0] - base_mid)[::-1]))
    assert heading == pytest.approx(t.theta_deg)
    assert np.linalg.norm(tri[0] - base_mid) == pytest.approx(phantom.target_triangle.height_mm)
    with pytest.raises(ConfigError, match="no target 9"):
        phantom.target(9)


def test_the_mesh_is_hit_by_a_ray_from_above() -> None:
    phantom = load_phantom()
    vertices, faces = phantom.mesh()
    assert vertices[:, 2].min() == 0.0 and vertices[:, 2].max() == phantom.wall_height_mm
    hit = intersect_ray_mesh(np.array([75.0, 0.0, 6.0]), np.array([1.0, 0.0, 0.0]),
                             vertices, faces)
    assert hit is not None and hit[0][0] == pytest.approx(96.5, abs=0.1)
    assert intersect_ray_mesh(np.array([75.0, 0.0, 50.0]), np.array([0.0, 0.0, 1.0]),
                              vertices, faces) is None
    floor = intersect_ray_plane(np.array([80.0, 5.0, 100.0]), np.array([0.0, 0.0, -1.0]))
    assert np.allclose(floor, [80.0, 5.0, 0.0])
    assert intersect_ray_plane(np.zeros(3), np.array([1.0, 0.0, 0.0])) is None


def _write(tmp_path: Path, change) -> Path:
    raw = json.loads(DEFAULT_PHANTOM_PATH.read_text())
    change(raw)
    path = tmp_path / "phantom.json"
    path.write_text(json.dumps(raw))
    return path


def test_inconsistent_files_are_refused_with_the_field(tmp_path: Path) -> None:
    def wide_channel(raw):
        raw["entry_channel"]["diameter_mm"] = 80.0

    def off_wall(raw):
        raw["targets"][0]["wall_y_mm"] = 30.0

    def along_wall(raw):
        raw["targets"][4]["theta_deg"] = -80.0

    def unknown(raw):
        raw["colour"] = "red"

    for change, message in ((wide_channel, "narrower"), (off_wall, "off the cavity"),
                            (along_wall, "points along the wall"), (unknown, "colour")):
        with pytest.raises(ConfigError, match=message):
            load_phantom(_write(tmp_path, change))
    with pytest.raises(ConfigError, match="cannot read"):
        load_phantom(tmp_path / "missing.json")
