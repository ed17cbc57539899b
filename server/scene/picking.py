"""Turning a click ray into a tip target.

viser delivers a click as a ray only (camera origin and direction, in scene units, which
are mm here), so the scene intersects it on the server: first with the phantom's wall mesh,
then with the table plane z = 0. A hit near one of the phantom's targets snaps to that
target's pose; a hit on the wall faces the wall (theta = its outward normal); a hit on the
table is a position-only target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.phantom import Phantom, intersect_ray_mesh, intersect_ray_plane
from server.scene.backend import TargetPose

SNAP_RADIUS_MM = 4.0


@dataclass(frozen=True, slots=True)
class Pick:
    """A click turned into a target, with where it came from (for the status box)."""

    target: TargetPose
    source: str  # "phantom target N", "phantom wall" or "table"


class Picker:
    """Intersects click rays with one phantom and the table plane."""

    def __init__(self, phantom: Phantom, snap_radius_mm: float = SNAP_RADIUS_MM) -> None:
        self._phantom = phantom
        self._vertices, self._faces = phantom.mesh()
        self._snap_radius_mm = snap_radius_mm

    def pick(self, ray_origin: np.ndarray, ray_direction: np.ndarray) -> Pick | None:
        """The target a click ray designates, or None when it hits neither wall nor table."""
        wall = intersect_ray_mesh(ray_origin, ray_direction, self._vertices, self._faces)
        table = intersect_ray_plane(ray_origin, ray_direction, 0.0)
        if wall is not None:
            point = wall[0]
            snapped = self._snap(point[:2])
            if snapped is not None:
                return snapped
            foot, _, normal_deg = self._phantom.nearest_wall_point_mm(point[:2])
            theta = normal_deg if -90.0 < normal_deg < 90.0 else None
            return Pick(TargetPose(float(foot[0]), float(foot[1]), theta), "phantom wall")
        if table is not None:
            snapped = self._snap(table[:2])
            if snapped is not None:
                return snapped
            return Pick(TargetPose(float(table[0]), float(table[1]), None), "table")
        return None

    def _snap(self, xy: np.ndarray) -> Pick | None:
        best = None
        for t in self._phantom.targets:
            tri = self._phantom.target_triangle_mm(t)
            d = float(np.linalg.norm(tri.mean(axis=0) - xy))
            d = min(d, float(np.linalg.norm(tri[0] - xy)))
            if d <= self._snap_radius_mm and (best is None or d < best[0]):
                best = (d, t)
        if best is None:
            return None
        t = best[1]
        return Pick(TargetPose(t.x_mm, t.y_mm, t.theta_deg), f"phantom target {t.id}")

