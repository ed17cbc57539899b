"""The 3D content of the console: phantom, targets, catheter, workspace, plan and poses.

Scene units are millimetres (viser's defaults assume metres, so every size is given
explicitly). Static nodes are built once; dynamic nodes are updated only when their data
changes, so a 10 Hz refresh of an idle rig sends nothing over the websocket.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import viser

from controllers.phantom import Phantom
from hardware.pose import Pose
from server.scene.backend import SceneState, TargetPose, TrialOutcome
from server.scene.shape import CatheterGeometry, pcc_backbone_mm

log = logging.getLogger(__name__)

CATHETER_RGB = (235, 120, 40)
PLAN_RGB = (40, 110, 230)
MEASURED_RGB = (30, 170, 80)
TARGET_RGB = (220, 30, 40)
WORKSPACE_RGB = (120, 120, 120)
CLICKED_RGB = (250, 140, 150)
WALL_RGB = (235, 170, 170)
TARGET_TRIANGLE_RGB = (
    (250, 200, 40),
    (60, 180, 230),
    (170, 90, 220),
    (60, 200, 120),
    (240, 110, 60),
)
HEADING_MM = 8.0
PLAN_Z_MM = 0.4


def _lift(points_xy: np.ndarray, z_mm: float = 0.0) -> np.ndarray:
    p = np.asarray(points_xy, dtype=float)[:, :2]
    return np.column_stack([p, np.full(len(p), z_mm)])


def _heading_segment(x_mm: float, y_mm: float, theta_deg: float, z_mm: float) -> np.ndarray:
    th = math.radians(theta_deg)
    start = (x_mm, y_mm, z_mm)
    end = (x_mm + HEADING_MM * math.cos(th), y_mm + HEADING_MM * math.sin(th), z_mm)
    return np.array([[start, end]], dtype=float)


def _polyline_segments(points_xyz: np.ndarray, closed: bool) -> np.ndarray:
    p = points_xyz if not closed else np.vstack([points_xyz, points_xyz[:1]])
    return np.stack([p[:-1], p[1:]], axis=1)


def frame_camera(server: viser.ViserServer, phantom: Phantom) -> None:
    """Point every new client's camera at the phantom and the catheter, in mm."""
    cx = phantom.cavity.center_x_mm
    span = max(phantom.cavity.length_mm, phantom.cavity.width_mm)
    look_at = np.array([cx * 0.8, 0.0, 0.0])
    server.initial_camera.look_at = look_at
    server.initial_camera.position = look_at + np.array([-0.15, -1.6, 1.9]) * span * 0.9
    server.initial_camera.up = (0.0, 0.0, 1.0)
    server.initial_camera.near = 1.0
    server.initial_camera.far = 5000.0


class SceneLayers:
    """Owns the scene nodes; `update` maps a backend snapshot onto them."""

    def __init__(
        self, server: viser.ViserServer, phantom: Phantom, geometry: CatheterGeometry
    ) -> None:
        self._scene = server.scene
        self._geometry = geometry
        self._last: dict[str, Any] = {}
        self._pcc_cache: tuple[tuple[float, float, float, float], np.ndarray] | None = None
        self._add_static(phantom)
        s = self._scene
        self._catheter = s.add_spline_catmull_rom(
            "/catheter/backbone", points=np.zeros((2, 3)), thickness=2.5,
            color=CATHETER_RGB, visible=False,
        )
        self._base = s.add_box(
            "/catheter/base", color=(90, 90, 90), dimensions=(8.0, 8.0, 6.0),
            position=(-4.0, 0.0, 0.0),
        )
        self._tip = s.add_line_segments(
            "/catheter/tip_heading", np.zeros((1, 2, 3)), CATHETER_RGB, thickness=1.2,
            visible=False,
        )
        self._workspace = s.add_line_segments(
            "/workspace/boundary", np.zeros((1, 2, 3)), WORKSPACE_RGB, thickness=0.6,
            visible=False,
        )
        self._clicked = s.add_point_cloud(
            "/target/clicked", points=np.zeros((1, 3)), colors=CLICKED_RGB,
            point_size=1.4, point_shape="circle", precision="float32", visible=False,
        )
        self._target = s.add_icosphere(
            "/target/point", radius=1.6, color=TARGET_RGB, visible=False
        )
        self._target_heading = s.add_line_segments(
            "/target/heading", np.zeros((1, 2, 3)), TARGET_RGB, thickness=1.0, visible=False
        )
        self._plan = s.add_spline_catmull_rom(
            "/plan/predicted", points=np.zeros((2, 3)), thickness=1.0, color=PLAN_RGB,
            visible=False,
        )
        self._plan_end = s.add_icosphere(
            "/plan/predicted_final", radius=1.2, color=PLAN_RGB, visible=False
        )
        self._measured = s.add_icosphere(
            "/trial/measured_final", radius=1.4, color=MEASURED_RGB, visible=False
        )
        self._measured_heading = s.add_line_segments(
            "/trial/measured_heading", np.zeros((1, 2, 3)), MEASURED_RGB, thickness=1.0,
            visible=False,
        )

    def _add_static(self, phantom: Phantom) -> None:
        s = self._scene
        cx = phantom.cavity.center_x_mm
        s.add_grid(
            "/table", width=220.0, height=180.0, plane="xy", cell_size=5.0,
            section_size=25.0, position=(cx * 0.6, 0.0, -0.05), shadow_opacity=0.0,
            fade_distance=2000.0,
        )
        s.add_frame("/world", axes_length=12.0, axes_radius=0.5)
        vertices, faces = phantom.mesh()
        s.add_mesh_simple(
            "/phantom/wall", vertices=vertices, faces=faces, color=WALL_RGB, opacity=0.55,
            side="double",
        )
        for i, t in enumerate(phantom.targets):
            tri = _lift(phantom.target_triangle_mm(t), 0.25)
            rgb = TARGET_TRIANGLE_RGB[i % len(TARGET_TRIANGLE_RGB)]
            s.add_mesh_simple(
                f"/phantom/targets/T{t.id}", vertices=tri, faces=np.array([[0, 1, 2]]),
                color=rgb, side="double",
            )
            label_at = tri.mean(axis=0) + np.array([0.0, 0.0, 3.0])
            s.add_label(f"/phantom/labels/T{t.id}", f"T{t.id}", position=label_at)

    # ----------------------------------------------------------------- updates
    def _changed(self, key: str, value: Any) -> bool:
        """Remember value under key; True when it differs from last time."""
        old = self._last.get(key, _MISSING)
        if _same(old, value):
            return False
        self._last[key] = value
        return True

    def update(
        self,
        state: SceneState,
        last: TrialOutcome | None,
        target: TargetPose | None,
        clicked: tuple[TargetPose, ...] = (),
    ) -> None:
        """Map one snapshot onto the scene; `clicked` is the recent click history."""
        self._update_catheter(state)
        self._update_workspace(state.workspace_boundary_mm)
        self.show_target(target)
        self._update_clicked(clicked)
        job = state.active_job
        plan = job.predicted_states if job is not None else None
        if plan is None and last is not None:
            plan = last.predicted_states
        self._update_plan(plan)
        self._update_measured(last.final_pose if last is not None else None)

    def _backbone(self, state: SceneState) -> np.ndarray | None:
        if state.backbone_mm is not None:
            return np.asarray(state.backbone_mm, dtype=float)
        if state.pose is None:
            return None
        p = state.pose
        key = (p.x_mm, p.y_mm, p.theta_deg, state.stage_mm)
        if self._pcc_cache is None or self._pcc_cache[0] != key:
            self._pcc_cache = (key, pcc_backbone_mm(p, state.stage_mm, self._geometry))
        return self._pcc_cache[1]

    def _update_catheter(self, state: SceneState) -> None:
        if self._changed("stage", state.stage_mm):
            self._base.position = (state.stage_mm - 4.0, 0.0, 0.0)
        backbone = self._backbone(state)
        if not self._changed("backbone", backbone):
            return
        if backbone is None or len(backbone) < 2:
            self._catheter.visible = False
            self._tip.visible = False
            return
        pts = _lift(backbone, 1.5)
        self._catheter.points = pts
        self._catheter.visible = True
        d = pts[-1] - pts[-2]
        theta = math.degrees(math.atan2(d[1], d[0]))
        self._tip.points = _heading_segment(pts[-1, 0], pts[-1, 1], theta, 1.5)
        self._tip.visible = True

    def _update_workspace(self, boundary: np.ndarray | None) -> None:
        """Draw the outline the default model reaches now (world frame, from the backend:
        the workspace the API checks targets against)."""
        if not self._changed("workspace", boundary):
            return
        if boundary is None or len(boundary) < 3:
            self._workspace.visible = False
            return
        outline = np.asarray(boundary, dtype=float)[:, :2]
        self._workspace.points = _polyline_segments(_lift(outline, 0.1), closed=True)
        self._workspace.visible = True

    def _update_clicked(self, clicked: tuple[TargetPose, ...]) -> None:
        if not self._changed("clicked", clicked):
            return
        if not clicked:
            self._clicked.visible = False
            return
        self._clicked.points = np.array([(t.x_mm, t.y_mm, 0.6) for t in clicked])
        self._clicked.colors = np.tile(np.array(CLICKED_RGB, dtype=np.uint8), (len(clicked), 1))
        self._clicked.visible = True

    def show_target(self, target: TargetPose | None) -> None:
        if not self._changed("target", target):
            return
        self._target.visible = target is not None
        self._target_heading.visible = target is not None and target.theta_deg is not None
        if target is None:
            return
        self._target.position = (target.x_mm, target.y_mm, 1.0)
        if target.theta_deg is not None:
            self._target_heading.points = _heading_segment(
                target.x_mm, target.y_mm, target.theta_deg, 1.0
            )

    def _update_plan(self, predicted: np.ndarray | None) -> None:
        if not self._changed("plan", predicted):
            return
        if predicted is None or len(predicted) < 2:
            self._plan.visible = False
            self._plan_end.visible = False
            return
        pts = _lift(np.asarray(predicted, dtype=float), PLAN_Z_MM)
        self._plan.points = pts
        self._plan_end.position = tuple(pts[-1])
        self._plan.visible = True
        self._plan_end.visible = True

    def _update_measured(self, pose: Pose | None) -> None:
        if not self._changed("measured", pose):
            return
        self._measured.visible = pose is not None
        self._measured_heading.visible = pose is not None
        if pose is None:
            return
        self._measured.position = (pose.x_mm, pose.y_mm, 1.0)
        self._measured_heading.points = _heading_segment(
            pose.x_mm, pose.y_mm, pose.theta_deg, 1.0
        )


_MISSING = object()


def _same(a: Any, b: Any) -> bool:
    """Equality that compares arrays by value, also inside tuples."""
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
            and a.shape == b.shape and bool(np.array_equal(a, b))
        )
    return a is not _MISSING and a == b
