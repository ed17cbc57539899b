"""The simulated overhead camera: renders frames of the catheter from the plant's shape.

Frames go through the same optics a webcam has, so the real tracker has real work to do:
table texture, the catheter drawn on the table plane through a slightly tilted pinhole camera,
radial and tangential lens distortion, blur, vignetting and a lighting gradient, sensor read
noise, and JPEG compression. Everything static (texture, distortion maps, gain map, blur
kernel, a pool of noise) is built once, because the data collection renders thousands of
frames and must stay fast. A frame re-renders only the window the catheter can influence;
the rest of the frame comes from one of a few finished (noisy, compressed) frames of the empty
table. Only ``hardware.bench`` (and tests) import this module.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable, Sequence
from typing import Annotated

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from hardware.camera.calibration import (
    UNDISTORT_CRITERIA,
    BoardSpec,
    CameraCalibration,
    calibrate_from_board,
)
from hardware.errors import ConsoleError, DeviceConnectionError
from hardware.pose import Pose

log = logging.getLogger(__name__)

Colour = tuple[
    Annotated[int, Field(ge=0, le=255)],
    Annotated[int, Field(ge=0, le=255)],
    Annotated[int, Field(ge=0, le=255)],
]
_SHIFT = 4  # fixed-point bits for sub-pixel drawing
_ONE = 1 << _SHIFT
_NOISE_PAD = 32  # the noise pool is this much larger than a frame; frames take random windows
_EMPTY_FRAMES = 8  # finished frames of the empty table that a rendered window is pasted into
_JPEG_MCU_PX = 16  # JPEG's 4:2:0 coding unit; windows align to it so their blocks match a frame's
_BOARD_SUPERSAMPLE = 3
_BOARD_MARGIN = 0.8  # white paper around the squares, in squares
_BOARD_BAND_ROWS = 32  # canvas rows supersampled at a time
# Round end caps of the body outline: angles from one side, round the end, to the other.
_CAP_ANGLES = np.linspace(0.5 * np.pi, -0.5 * np.pi, 9)[1:-1, None]
_CAP_SIN, _CAP_COS = np.sin(_CAP_ANGLES), np.cos(_CAP_ANGLES)
_SHADOW_BGR = (52, 56, 62)
_CLAMP_BGR = (70, 70, 74)
# Points along the boundary of the unit square, 12 a side: where a box's edge is sampled.
_EDGE_T = np.linspace(0.0, 1.0, 12)
_BOX_EDGE = np.concatenate([
    np.column_stack([_EDGE_T, np.zeros(12)]), np.column_stack([_EDGE_T, np.ones(12)]),
    np.column_stack([np.zeros(12), _EDGE_T]), np.column_stack([np.ones(12), _EDGE_T]),
])


class BackboneError(ConsoleError, ValueError):
    """The backbone provider returned something that is not a finite (K, 2) polyline."""


class SimCameraConfig(BaseModel):
    """Optics, pose and appearance of the simulated overhead camera.

    The camera hangs ``camera_position_mm[2]`` above the table over (x, y) and looks down;
    ``camera_tilt_deg`` rotates it about world x, y, z (roll, pitch, yaw) so the view is
    slightly non-fronto-parallel. Distortion is OpenCV's (k1, k2, p1, p2). The default view
    spans about x -28..156 mm and y -67..71 mm: the base over the whole stage travel
    (-5..40 mm), the plant's tip out to x ~125 mm at full stage, and every tip of two 30 mm
    bends of +-90 degrees (|y| < 60 mm).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    width_px: int = Field(640, ge=64, le=4096)
    height_px: int = Field(480, ge=64, le=4096)
    focal_px: tuple[float, float] = (620.0, 617.0)
    principal_point_px: tuple[float, float] = (323.5, 236.5)
    dist_coeffs: tuple[float, float, float, float] = (-0.08, 0.02, 0.0008, -0.0005)
    camera_position_mm: tuple[float, float, float] = (60.0, 0.0, 180.0)
    camera_tilt_deg: tuple[float, float, float] = (1.0, -1.5, 1.0)
    blur_sigma_px: float = Field(0.7, ge=0.0, le=5.0)
    noise_sigma_dn: float = Field(2.0, ge=0.0, le=30.0)
    jpeg_quality: int = Field(90, ge=10, le=100)
    vignetting: float = Field(0.3, ge=0.0, lt=1.0, description="brightness lost at the corners")
    light_gradient: float = Field(0.1, ge=0.0, lt=0.5, description="brightness ramp amplitude")
    light_direction_deg: float = 30.0
    body_diameter_mm: float = Field(4.0, gt=0.0)
    marker_radius_mm: float = Field(1.7, gt=0.0)
    near_tip_back_mm: float = Field(5.0, gt=0.0, description="near-tip marker, back from tip")
    table_bgr: Colour = (95, 102, 112)
    body_bgr: Colour = (205, 220, 228)
    tip_bgr: Colour = (40, 190, 50)
    near_tip_bgr: Colour = (210, 110, 30)
    base_bgr: Colour = (30, 200, 235)
    board: BoardSpec = BoardSpec()


class SimulatedCamera:
    """A :class:`~hardware.camera.frames.FrameSource` that renders the plant's current shape.

    ``backbone_provider`` returns the (K, 2) world-frame backbone in mm, base to tip, whose
    last few mm are straight; the tip marker is drawn at the distal end, the near-tip marker
    ``near_tip_back_mm`` back along the backbone, the base marker at the first point.
    """

    def __init__(
        self,
        backbone_provider: Callable[[], np.ndarray],
        config: SimCameraConfig | None = None,
        seed: np.random.SeedSequence | int = 0,
    ) -> None:
        self._provider = backbone_provider
        self.config = config or SimCameraConfig()
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        texture_seq, noise_seq, frame_seq = seq.spawn(3)
        self._rng = np.random.Generator(np.random.PCG64(frame_seq))
        self._lock = threading.Lock()
        self._closed = False
        c = self.config
        self._size = (c.width_px, c.height_px)
        self._K = np.array(
            [[c.focal_px[0], 0.0, c.principal_point_px[0]],
             [0.0, c.focal_px[1], c.principal_point_px[1]],
             [0.0, 0.0, 1.0]]
        )
        self._dist = np.array(c.dist_coeffs, dtype=float)
        self._build_optics()
        self._H_world_to_canvas = _translation(self._pad, self._pad) @ self.world_to_ideal_px()
        self._background = _table_texture(self._canvas_size, c.table_bgr, texture_seq)
        self._noise_pos, self._noise_neg = _noise_pool(self._size, c.noise_sigma_dn, noise_seq)
        self._jpeg_params = [cv2.IMWRITE_JPEG_QUALITY, c.jpeg_quality]
        whole = (0, c.height_px, 0, c.width_px)
        empty = self._optics(self._background, whole)
        self._empty_frames = [self._sensor(empty, whole) for _ in range(_EMPTY_FRAMES)]
        self._circle = np.stack(
            [np.cos(np.linspace(0, 2 * np.pi, 40, endpoint=False)),
             np.sin(np.linspace(0, 2 * np.pi, 40, endpoint=False))], axis=1
        )

    # -- geometry -------------------------------------------------------------------------
    def intrinsics(self) -> tuple[np.ndarray, np.ndarray]:
        """The lens model (camera matrix (3, 3), distortion (4,)) as a rig calibration gives."""
        return self._K.copy(), self._dist.copy()

    def world_to_ideal_px(self) -> np.ndarray:
        """True homography from table-plane world mm to undistorted pixels (for tests)."""
        c = self.config
        roll, pitch, yaw = np.radians(c.camera_tilt_deg)
        R_world_cam = _rot_z(yaw) @ _rot_y(pitch) @ _rot_x(roll) @ np.diag([1.0, -1.0, -1.0])
        R_cam_world = R_world_cam.T
        t = -R_cam_world @ np.asarray(c.camera_position_mm, dtype=float)
        H = self._K @ np.column_stack([R_cam_world[:, 0], R_cam_world[:, 1], t])
        return H / H[2, 2]

    def _build_optics(self) -> None:
        """Distortion remap maps, gain (vignetting + light ramp) and blur kernel, once."""
        c = self.config
        w, h = self._size
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        grid = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        ideal = cv2.undistortPoints(grid, self._K, self._dist, P=self._K,
                                    criteria=UNDISTORT_CRITERIA)
        ideal = ideal.reshape(h, w, 2)
        lo = np.floor(ideal.min(axis=(0, 1)))
        hi = np.ceil(ideal.max(axis=(0, 1)))
        self._pad = int(max(0.0, -lo[0], -lo[1], hi[0] - w, hi[1] - h)) + 4
        self._canvas_size = (w + 2 * self._pad, h + 2 * self._pad)
        shifted = (ideal + self._pad).astype(np.float32)
        self._map1, self._map2 = cv2.convertMaps(
            shifted[..., 0], shifted[..., 1], cv2.CV_16SC2
        )
        cx, cy = c.principal_point_px
        r2 = ((u - cx) ** 2 + (v - cy) ** 2) / (cx**2 + cy**2)
        phi = np.radians(c.light_direction_deg)
        ramp = ((u - cx) * np.cos(phi) + (v - cy) * np.sin(phi)) / np.hypot(cx, cy)
        gain = (1.0 - c.vignetting * r2) * (1.0 + c.light_gradient * ramp)
        gain_u8 = np.clip(np.rint(255.0 * gain / gain.max()), 0, 255).astype(np.uint8)
        self._gain = np.ascontiguousarray(np.repeat(gain_u8[..., None], 3, axis=2))
        self._blur_radius_px = int(np.ceil(3 * c.blur_sigma_px))
        self._blur = (
            cv2.getGaussianKernel(2 * self._blur_radius_px + 1, c.blur_sigma_px)
            if c.blur_sigma_px > 0
            else None
        )

    # -- frames ---------------------------------------------------------------------------
    def read(self) -> np.ndarray:
        """Render the provider's current backbone: (H, W, 3) uint8 BGR."""
        if self._closed:
            raise DeviceConnectionError("simulated camera is closed")
        return self.render(self._provider())

    def close(self) -> None:
        self._closed = True

    def __enter__(self) -> SimulatedCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def render(self, backbone_mm: np.ndarray) -> np.ndarray:
        """One frame of the catheter with backbone (K, 2) world mm, base to tip.

        Only the window of the frame that the catheter can influence goes through optics,
        noise and JPEG; it is pasted into one of a few finished frames of the empty table.
        The window is aligned to JPEG's coding units, so its artefacts are a whole frame's.
        """
        pts = _check_backbone(backbone_mm)
        with self._lock:
            canvas = self._background.copy()
            bbox_canvas_px = self._draw_catheter(canvas, pts)
            frame = self._empty_frames[int(self._rng.integers(_EMPTY_FRAMES))].copy()
            window = self._frame_window(bbox_canvas_px)
            if window is not None:
                y0, y1, x0, x1 = window
                frame[y0:y1, x0:x1] = self._sensor(self._optics(canvas, window), window)
            return frame

    def calibration_board_frame(self) -> np.ndarray:
        """A frame of the chessboard of ``config.board`` lying on the empty table."""
        with self._lock:
            canvas = self._background.copy()
            _draw_board(canvas, self.config.board, self._H_world_to_canvas)
            w, h = self._size
            whole = (0, h, 0, w)
            return self._sensor(self._optics(canvas, whole), whole)

    def calibrate(self) -> CameraCalibration:
        """Calibrate as on the rig: the lens model plus one rendered board frame."""
        K, dist = self.intrinsics()
        return calibrate_from_board(self.calibration_board_frame(), self.config.board, K, dist)

    def _frame_window(self, bbox_canvas_px: np.ndarray) -> tuple[int, int, int, int] | None:
        """Frame rows y0:y1, columns x0:x1 whose pixels sample the canvas box (u0, v0, u1, v1)
        after distortion and blur, or None when the box lies outside the view.

        The lens maps the box's boundary onto the boundary of its distorted image, so the
        distorted boundary's bounding box (plus the bilinear and blur footprints) holds every
        affected pixel.
        """
        canvas_w, canvas_h = self._canvas_size
        # Only the canvas reaches the frame; clip before distorting, far outside it the lens
        # polynomial is not monotonic.
        u0, v0, u1, v1 = np.clip(
            bbox_canvas_px + np.array([-1.0, -1.0, 1.0, 1.0]), 0.0, [canvas_w, canvas_h] * 2
        ) - self._pad
        if u0 >= u1 or v0 >= v1:
            return None
        distorted = self._distort_px(np.array([u0, v0]) + np.array([u1 - u0, v1 - v0]) * _BOX_EDGE)
        margin = self._blur_radius_px + 3
        mcu = _JPEG_MCU_PX
        w, h = self._size
        x0, y0 = (np.floor(distorted.min(axis=0)).astype(int) - margin) // mcu * mcu
        x1, y1 = -((-np.ceil(distorted.max(axis=0)).astype(int) - margin - 1) // mcu) * mcu
        x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
        if x0 >= x1 or y0 >= y1:
            return None
        return int(y0), int(y1), int(x0), int(x1)

    def _distort_px(self, ideal_px: np.ndarray) -> np.ndarray:
        """Undistorted pixels (N, 2) -> where the lens puts them in the frame (OpenCV's model)."""
        (fx, _, cx), (_, fy, cy), _ = self._K
        k1, k2, p1, p2 = self._dist
        x = (ideal_px[:, 0] - cx) / fx
        y = (ideal_px[:, 1] - cy) / fy
        r2 = x * x + y * y
        radial = 1.0 + k1 * r2 + k2 * r2 * r2
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.column_stack([fx * xd + cx, fy * yd + cy])

    def _optics(self, canvas: np.ndarray, window: tuple[int, int, int, int]) -> np.ndarray:
        """Lens distortion, blur and gain of frame rows y0:y1, columns x0:x1 of `canvas`.

        The window is remapped with a blur-sized margin that is cut off again, so its pixels
        equal those of the whole frame put through the same optics.
        """
        y0, y1, x0, x1 = window
        w, h = self._size
        k = self._blur_radius_px
        ey0, ey1, ex0, ex1 = max(0, y0 - k), min(h, y1 + k), max(0, x0 - k), min(w, x1 + k)
        patch = cv2.remap(
            canvas, self._map1[ey0:ey1, ex0:ex1], self._map2[ey0:ey1, ex0:ex1], cv2.INTER_LINEAR
        )
        if self._blur is not None:
            patch = cv2.sepFilter2D(patch, -1, self._blur, self._blur)
        patch = patch[y0 - ey0 : y1 - ey0, x0 - ex0 : x1 - ex0]
        return cv2.multiply(patch, self._gain[y0:y1, x0:x1], scale=1.0 / 255.0)

    def _sensor(self, patch: np.ndarray, window: tuple[int, int, int, int]) -> np.ndarray:
        """Read noise and JPEG compression of frame rows y0:y1, columns x0:x1 (`patch`)."""
        y0, y1, x0, x1 = window
        oy, ox, oy2, ox2 = self._rng.integers(0, _NOISE_PAD + 1, size=4)
        patch = cv2.add(patch, self._noise_pos[oy + y0 : oy + y1, ox + x0 : ox + x1])
        patch = cv2.subtract(patch, self._noise_neg[oy2 + y0 : oy2 + y1, ox2 + x0 : ox2 + x1])
        ok, buf = cv2.imencode(".jpg", patch, self._jpeg_params)
        if not ok:
            raise DeviceConnectionError("simulated camera: JPEG encoding failed")
        return cv2.imdecode(buf, cv2.IMREAD_COLOR)

    def _draw_catheter(self, canvas: np.ndarray, pts_mm: np.ndarray) -> np.ndarray:
        """Draw shadow, clamp, body, highlight and markers; returns the canvas-px bbox drawn.

        The body is a filled outline (offset curves and round caps): one scan-line fill is
        about 20 times cheaper than a thick anti-aliased polyline of the same backbone. All
        outlines are projected in one go, because per-shape numpy calls dominated the cost.
        """
        c = self.config
        radius_mm = 0.5 * c.body_diameter_mm
        heading = (pts_mm[1] - pts_mm[0]) / np.linalg.norm(pts_mm[1] - pts_mm[0])
        normal = np.array([-heading[1], heading[0]])
        clamp = pts_mm[0] + np.array([[-2.0, 9.0], [-16.0, 9.0], [-16.0, -9.0], [-2.0, -9.0]]) @ (
            np.stack([heading, normal])
        )
        anchors, directions = _tube_outline(pts_mm)
        body = anchors + radius_mm * directions
        highlight = anchors + 0.25 * c.body_diameter_mm * np.array([-0.3, 0.95]) + (
            0.125 * c.body_diameter_mm * directions
        )
        r = c.marker_radius_mm
        near_tip = _point_back_from_tip(pts_mm, c.near_tip_back_mm)
        shapes = [
            (body + np.array([0.6, -0.9]), _SHADOW_BGR),
            (clamp, _CLAMP_BGR),
            (body, c.body_bgr),
            (highlight, tuple(min(255, v + 22) for v in c.body_bgr)),
            (pts_mm[0] + r * self._circle, c.base_bgr),
            (near_tip + r * self._circle, c.near_tip_bgr),
            (pts_mm[-1] + r * self._circle, c.tip_bgr),
        ]
        outlines = _fixed(self._H_world_to_canvas, np.concatenate([o for o, _ in shapes]))
        ends = np.cumsum([len(o) for o, _ in shapes])
        start = 0
        for (_, colour), end in zip(shapes, ends, strict=True):
            cv2.fillPoly(canvas, [outlines[start:end]], colour, cv2.LINE_AA, _SHIFT)
            start = end
        return np.concatenate([outlines.min(axis=0), outlines.max(axis=0)]) / _ONE


def backbone_tip_pose(backbone_mm: np.ndarray) -> Pose:
    """The true tip pose of a rendered shape: its last point and its last segment's heading."""
    d = backbone_mm[-1] - backbone_mm[-2]
    return Pose(float(backbone_mm[-1, 0]), float(backbone_mm[-1, 1]),
                math.degrees(math.atan2(d[1], d[0])))


def planar_backbone_mm(
    stage_mm: float,
    bend_deg: Sequence[float],
    *,
    base_mm: float = 2.0,
    bend_mm: float = 30.0,
    link_mm: float = 2.0,
    tip_mm: float = 8.0,
    step_mm: float = 0.5,
) -> np.ndarray:
    """A known catheter shape to render, for tests and benchmarks: (K, 2) world mm, base to tip.

    The base sits at (stage_mm, 0) heading +x; then a straight ``base_mm``, one
    constant-curvature bend of ``bend_mm`` per angle in `bend_deg` (straight ``link_mm``
    between bends) and a straight ``tip_mm``. Points lie exactly on the curve, about
    ``step_mm`` apart. Its true tip pose is the last point and the last segment's heading.
    (The plant's rod is not constant-curvature; this is only a shape with a known pose.)
    """
    pieces = [(base_mm, 0.0)]
    for i, angle_deg in enumerate(bend_deg):
        if i:
            pieces.append((link_mm, 0.0))
        pieces.append((bend_mm, np.radians(angle_deg) / bend_mm))
    pieces.append((tip_mm, 0.0))
    steps, theta = [], 0.0
    for length_mm, curvature in pieces:
        n = max(1, int(np.ceil(length_mm / step_mm)))
        ds = length_mm / n
        th = theta + curvature * ds * np.arange(n + 1)
        if curvature == 0.0:
            steps.append(ds * np.column_stack([np.cos(th[:-1]), np.sin(th[:-1])]))
        else:
            steps.append(np.column_stack([np.sin(th[1:]) - np.sin(th[:-1]),
                                          np.cos(th[:-1]) - np.cos(th[1:])]) / curvature)
        theta = float(th[-1])
    return np.array([stage_mm, 0.0]) + np.vstack([np.zeros((1, 2)), np.cumsum(np.vstack(steps), 0)])


def _check_backbone(backbone_mm: np.ndarray) -> np.ndarray:
    pts = np.asarray(backbone_mm, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
        raise BackboneError(f"a backbone is a (K >= 2, 2) array in mm, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise BackboneError("the backbone contains NaN or infinite coordinates")
    if np.any(np.all(np.diff(pts, axis=0) == 0.0, axis=1)):
        raise BackboneError("the backbone repeats a point: consecutive points must differ")
    return pts


def _point_back_from_tip(pts_mm: np.ndarray, back_mm: float) -> np.ndarray:
    """The backbone point `back_mm` of arc length before the distal end."""
    seg = np.linalg.norm(np.diff(pts_mm, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    target = max(0.0, s[-1] - back_mm)
    return np.array([np.interp(target, s, pts_mm[:, 0]), np.interp(target, s, pts_mm[:, 1])])


def _tube_outline(pts_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A tube's closed outline around a polyline, with round caps, as (anchors, directions):
    the outline of radius r is ``anchors + r * directions`` (both (M, 2))."""
    tangent = np.gradient(pts_mm, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    tip_cap = _CAP_SIN * normal[-1] + _CAP_COS * tangent[-1]
    n_cap = len(tip_cap)
    anchors = np.concatenate([pts_mm, np.repeat(pts_mm[-1:], n_cap, axis=0), pts_mm[::-1],
                              np.repeat(pts_mm[:1], n_cap, axis=0)])
    directions = np.concatenate([normal, tip_cap, -normal[::-1],
                                 -(_CAP_SIN * normal[0] + _CAP_COS * tangent[0])])
    return anchors, directions


def _project(H: np.ndarray, pts_mm: np.ndarray) -> np.ndarray:
    homog = np.column_stack([pts_mm, np.ones(len(pts_mm))]) @ H.T
    return homog[:, :2] / homog[:, 2:3]


def _fixed(H: np.ndarray, pts_mm: np.ndarray) -> np.ndarray:
    """World mm -> canvas pixels as the fixed-point int32 points OpenCV draws sub-pixel."""
    # OpenCV's fixed-point drawing puts pixel centres at integer coordinates, like the maps.
    return np.rint(_project(H, np.atleast_2d(pts_mm)) * _ONE).astype(np.int32)


def _table_texture(
    size: tuple[int, int], bgr: tuple[int, int, int], seq: np.random.SeedSequence
) -> np.ndarray:
    """A wood-like table top: slow blotches, grain streaks along x, fine speckle."""
    rng = np.random.Generator(np.random.PCG64(seq))
    w, h = size
    blotch = cv2.resize(rng.normal(0.0, 1.0, (h // 40 + 2, w // 40 + 2)), (w, h),
                        interpolation=cv2.INTER_CUBIC)
    streaks = cv2.resize(rng.normal(0.0, 1.0, (h // 3, 6)), (w, h), interpolation=cv2.INTER_CUBIC)
    speckle = cv2.GaussianBlur(rng.normal(0.0, 1.0, (h, w)), (0, 0), 0.8)
    shade = 7.0 * blotch + 5.0 * streaks + 3.0 * speckle
    tint = np.array([0.9, 1.0, 1.1])
    texture = np.asarray(bgr, dtype=float) + shade[..., None] * tint
    return np.clip(np.rint(texture), 0, 255).astype(np.uint8)


def _noise_pool(
    size: tuple[int, int], sigma_dn: float, seq: np.random.SeedSequence
) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian read noise as positive and negative uint8 parts (saturating add/subtract).

    Drawing fresh normals for every pixel costs about 8 ms a frame here; a frame instead takes
    two independent random windows of a pool, one for each sign.
    """
    rng = np.random.Generator(np.random.PCG64(seq))
    w, h = size
    noise = rng.normal(0.0, sigma_dn, (h + _NOISE_PAD, w + _NOISE_PAD, 3))
    magnitude = np.clip(np.rint(np.abs(noise)), 0, 255).astype(np.uint8)
    positive = noise > 0
    return np.where(positive, magnitude, 0).astype(np.uint8), np.where(
        positive, 0, magnitude
    ).astype(np.uint8)


def _draw_board(canvas: np.ndarray, board: BoardSpec, H_world_to_canvas: np.ndarray) -> None:
    """Paint the chessboard on the table, anti-aliased by supersampling each canvas pixel.

    Only the canvas box around the paper is supersampled, a band of rows at a time: a pixel
    outside the box keeps the table's value exactly (its paper weight is 0), and each pixel's
    arithmetic does not depend on the band. The whole canvas's supersamples at once were
    60 MB arrays, several seconds of the bench's start-up on a loaded machine (measured).
    """
    y0, y1, x0, x1 = _paper_box(canvas.shape, board, _BOARD_MARGIN, H_world_to_canvas)
    H_canvas_to_world = np.linalg.inv(H_world_to_canvas)
    for top in range(y0, y1, _BOARD_BAND_ROWS):
        bottom = min(y1, top + _BOARD_BAND_ROWS)
        table = canvas[top:bottom, x0:x1]
        weight, value = _board_coverage(board, H_canvas_to_world, top, bottom, x0, x1)
        blended = table * (1.0 - weight[..., None]) + value[..., None] * weight[..., None]
        table[:] = np.clip(np.rint(blended), 0, 255).astype(np.uint8)


def _board_coverage(board: BoardSpec, H_canvas_to_world: np.ndarray, y0: int, y1: int,
                    x0: int, x1: int) -> tuple[np.ndarray, np.ndarray]:
    """(share of each pixel's supersamples on the paper, their mean paper value) for canvas
    rows y0:y1, columns x0:x1."""
    h, w = y1 - y0, x1 - x0
    n = _BOARD_SUPERSAMPLE
    offsets = (np.arange(n) + 0.5) / n - 0.5
    u = (np.arange(x0, x1)[:, None] + offsets[None, :]).ravel()
    v = (np.arange(y0, y1)[:, None] + offsets[None, :]).ravel()
    uu, vv = np.meshgrid(u, v)
    pts = np.stack([uu.ravel(), vv.ravel()], axis=1)
    world = _project(H_canvas_to_world, pts)
    cols, rows = board.inner_corners
    margin = _BOARD_MARGIN
    # Square indices: (a, b) = (0, 0) is the black square diagonally outside corner (0, 0).
    fa = (world[:, 0] - board.origin_mm[0]) / board.square_mm + 1.0
    fb = (world[:, 1] - board.origin_mm[1]) / board.square_mm + 1.0
    a, b = np.floor(fa), np.floor(fb)
    in_squares = (a >= 0) & (a <= cols) & (b >= 0) & (b <= rows)
    on_paper = (
        (fa >= -margin) & (fa <= cols + 1 + margin) & (fb >= -margin) & (fb <= rows + 1 + margin)
    )
    black = in_squares & ((a + b) % 2 == 0)
    paper = np.where(black, 30.0, 228.0)
    weight = on_paper.reshape(h, n, w, n).mean(axis=(1, 3))
    value = (paper * on_paper).reshape(h, n, w, n).sum(axis=(1, 3)) / np.maximum(
        on_paper.reshape(h, n, w, n).sum(axis=(1, 3)), 1
    )
    return weight, value


def _paper_box(shape: tuple[int, ...], board: BoardSpec, margin: float,
               H_world_to_canvas: np.ndarray) -> tuple[int, int, int, int]:
    """Canvas rows y0:y1, columns x0:x1 holding every pixel with a supersample on the paper.

    The paper is a rectangle on the table, its image the quadrilateral of its projected
    corners; the box is their bounding box plus two pixels (the supersamples' half pixel
    and rounding), clipped to the canvas.
    """
    cols, rows = board.inner_corners
    a = np.array([-margin, cols + 1 + margin])
    b = np.array([-margin, rows + 1 + margin])
    corners_mm = np.array([[board.origin_mm[0] + (fa - 1.0) * board.square_mm,
                            board.origin_mm[1] + (fb - 1.0) * board.square_mm]
                           for fa in a for fb in b])
    corners_px = _project(H_world_to_canvas, corners_mm)
    h, w = shape[:2]
    x0, y0 = np.floor(corners_px.min(axis=0)).astype(int) - 2
    x1, y1 = np.ceil(corners_px.max(axis=0)).astype(int) + 3
    return max(0, int(y0)), min(h, int(y1)), max(0, int(x0)), min(w, int(x1))


def _translation(dx: float, dy: float) -> np.ndarray:
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
