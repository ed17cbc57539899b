"""The simulated overhead camera: renders frames of the catheter from the plant's shape.

Frames go through the same optics a webcam has, so the real tracker has real work to do:
table texture, the catheter drawn on the table plane through a slightly tilted pinhole camera,
radial and tangential lens distortion, blur, vignetting and a lighting gradient, sensor read
noise, and JPEG compression. Everything static (texture, distortion maps, gain map, blur
kernel, a pool of noise) is built once, because the data collection renders thousands of
frames and must stay fast. Only ``hardware.bench`` (and tests) import this module.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Annotated

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from hardware.camera.calibration import BoardSpec, CameraCalibration, calibrate_from_board
from hardware.errors import ConsoleError, DeviceConnectionError

log = logging.getLogger(__name__)

Colour = tuple[
    Annotated[int, Field(ge=0, le=255)],
    Annotated[int, Field(ge=0, le=255)],
    Annotated[int, Field(ge=0, le=255)],
]
_SHIFT = 4  # fixed-point bits for sub-pixel drawing
_ONE = 1 << _SHIFT
_NOISE_PAD = 32  # the noise pool is this much larger than a frame; frames take random windows
_BOARD_SUPERSAMPLE = 3


class BackboneError(ConsoleError, ValueError):
    """The backbone provider returned something that is not a finite (K, 2) polyline."""


class SimCameraConfig(BaseModel):
    """Optics, pose and appearance of the simulated overhead camera.

    The camera hangs ``camera_position_mm[2]`` above the table over (x, y) and looks down;
    ``camera_tilt_deg`` rotates it about world x, y, z (roll, pitch, yaw) so the view is
    slightly non-fronto-parallel. Distortion is OpenCV's (k1, k2, p1, p2).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    width_px: int = Field(640, ge=64, le=4096)
    height_px: int = Field(480, ge=64, le=4096)
    focal_px: tuple[float, float] = (620.0, 617.0)
    principal_point_px: tuple[float, float] = (323.5, 236.5)
    dist_coeffs: tuple[float, float, float, float] = (-0.08, 0.02, 0.0008, -0.0005)
    camera_position_mm: tuple[float, float, float] = (60.0, 0.0, 165.0)
    camera_tilt_deg: tuple[float, float, float] = (2.5, -1.5, 1.0)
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
        self._px_per_mm = _local_scale(self._H_world_to_canvas, c.camera_position_mm[:2])
        self._background = _table_texture(self._canvas_size, c.table_bgr, texture_seq)
        self._noise_pos, self._noise_neg = _noise_pool(self._size, c.noise_sigma_dn, noise_seq)
        self._jpeg_params = [cv2.IMWRITE_JPEG_QUALITY, c.jpeg_quality]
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
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        ideal = cv2.undistortPoints(grid, self._K, self._dist, P=self._K, criteria=criteria)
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
        self._blur = (
            cv2.getGaussianKernel(2 * int(np.ceil(3 * c.blur_sigma_px)) + 1, c.blur_sigma_px)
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
        """One frame of the catheter with backbone (K, 2) world mm, base to tip."""
        pts = _check_backbone(backbone_mm)
        with self._lock:
            canvas = self._background.copy()
            self._draw_catheter(canvas, pts)
            return self._finish(canvas)

    def calibration_board_frame(self) -> np.ndarray:
        """A frame of the chessboard of ``config.board`` lying on the empty table."""
        with self._lock:
            canvas = self._background.copy()
            _draw_board(canvas, self.config.board, self._H_world_to_canvas)
            return self._finish(canvas)

    def calibrate(self) -> CameraCalibration:
        """Calibrate as on the rig: the lens model plus one rendered board frame."""
        K, dist = self.intrinsics()
        return calibrate_from_board(self.calibration_board_frame(), self.config.board, K, dist)

    def _finish(self, canvas: np.ndarray) -> np.ndarray:
        """Lens distortion, blur, gain, sensor noise and JPEG, in the order light meets them."""
        frame = cv2.remap(canvas, self._map1, self._map2, cv2.INTER_LINEAR)
        if self._blur is not None:
            frame = cv2.sepFilter2D(frame, -1, self._blur, self._blur)
        frame = cv2.multiply(frame, self._gain, scale=1.0 / 255.0)
        w, h = self._size
        oy, ox = self._rng.integers(0, _NOISE_PAD + 1, size=2)
        oy2, ox2 = self._rng.integers(0, _NOISE_PAD + 1, size=2)
        frame = cv2.add(frame, self._noise_pos[oy : oy + h, ox : ox + w])
        frame = cv2.subtract(frame, self._noise_neg[oy2 : oy2 + h, ox2 : ox2 + w])
        ok, buf = cv2.imencode(".jpg", frame, self._jpeg_params)
        if not ok:
            raise DeviceConnectionError("simulated camera: JPEG encoding failed")
        return cv2.imdecode(buf, cv2.IMREAD_COLOR)

    def _draw_catheter(self, canvas: np.ndarray, pts_mm: np.ndarray) -> None:
        c = self.config
        H = self._H_world_to_canvas
        body_px = max(1, round(c.body_diameter_mm * self._px_per_mm))
        heading = pts_mm[min(1, len(pts_mm) - 1)] - pts_mm[0]
        heading = heading / max(float(np.linalg.norm(heading)), 1e-9)
        normal = np.array([-heading[1], heading[0]])
        clamp = pts_mm[0] + np.array(
            [-2.0 * heading + 9.0 * normal, -16.0 * heading + 9.0 * normal,
             -16.0 * heading - 9.0 * normal, -2.0 * heading - 9.0 * normal]
        )
        shadow = pts_mm + np.array([0.6, -0.9])
        dark = (52, 56, 62)
        cv2.polylines(canvas, [_fixed(H, shadow)], False, dark, body_px, cv2.LINE_AA, _SHIFT)
        cv2.fillConvexPoly(canvas, _fixed(H, clamp), (70, 70, 74), cv2.LINE_AA, _SHIFT)
        cv2.polylines(canvas, [_fixed(H, pts_mm)], False, c.body_bgr, body_px, cv2.LINE_AA, _SHIFT)
        highlight = pts_mm + 0.25 * c.body_diameter_mm * np.array([-0.3, 0.95])
        bright = tuple(min(255, v + 22) for v in c.body_bgr)
        cv2.polylines(
            canvas, [_fixed(H, highlight)], False, bright, max(1, body_px // 4), cv2.LINE_AA,
            _SHIFT,
        )
        r = c.marker_radius_mm
        for centre, colour in (
            (pts_mm[0], c.base_bgr),
            (_point_back_from_tip(pts_mm, c.near_tip_back_mm), c.near_tip_bgr),
            (pts_mm[-1], c.tip_bgr),
        ):
            disc = _fixed(H, centre + r * self._circle)
            cv2.fillConvexPoly(canvas, disc, colour, cv2.LINE_AA, _SHIFT)


def _check_backbone(backbone_mm: np.ndarray) -> np.ndarray:
    pts = np.asarray(backbone_mm, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
        raise BackboneError(f"a backbone is a (K >= 2, 2) array in mm, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise BackboneError("the backbone contains NaN or infinite coordinates")
    return pts


def _point_back_from_tip(pts_mm: np.ndarray, back_mm: float) -> np.ndarray:
    """The backbone point `back_mm` of arc length before the distal end."""
    seg = np.linalg.norm(np.diff(pts_mm, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    target = max(0.0, s[-1] - back_mm)
    return np.array([np.interp(target, s, pts_mm[:, 0]), np.interp(target, s, pts_mm[:, 1])])


def _project(H: np.ndarray, pts_mm: np.ndarray) -> np.ndarray:
    homog = np.column_stack([pts_mm, np.ones(len(pts_mm))]) @ H.T
    return homog[:, :2] / homog[:, 2:3]


def _fixed(H: np.ndarray, pts_mm: np.ndarray) -> np.ndarray:
    """World mm -> canvas pixels as the fixed-point int32 points OpenCV draws sub-pixel."""
    # OpenCV's fixed-point drawing puts pixel centres at integer coordinates, like the maps.
    return np.rint(_project(H, np.atleast_2d(pts_mm)) * _ONE).astype(np.int32)


def _local_scale(H: np.ndarray, at_mm: tuple[float, float]) -> float:
    """Pixels per mm around a world point (mean of the two axes)."""
    p = np.array([at_mm, (at_mm[0] + 1.0, at_mm[1]), (at_mm[0], at_mm[1] + 1.0)])
    q = _project(H, p)
    return float((np.linalg.norm(q[1] - q[0]) + np.linalg.norm(q[2] - q[0])) / 2.0)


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
    """Paint the chessboard on the table, anti-aliased by supersampling each canvas pixel."""
    h, w = canvas.shape[:2]
    n = _BOARD_SUPERSAMPLE
    offsets = (np.arange(n) + 0.5) / n - 0.5
    u = (np.arange(w)[:, None] + offsets[None, :]).ravel()
    v = (np.arange(h)[:, None] + offsets[None, :]).ravel()
    uu, vv = np.meshgrid(u, v)
    pts = np.stack([uu.ravel(), vv.ravel()], axis=1)
    world = _project(np.linalg.inv(H_world_to_canvas), pts)
    cols, rows = board.inner_corners
    a = np.floor((world[:, 0] - board.origin_mm[0]) / board.square_mm) + 1
    b = np.floor((world[:, 1] - board.origin_mm[1]) / board.square_mm) + 1
    in_squares = (a >= 0) & (a <= cols) & (b >= 0) & (b <= rows)
    margin = 0.8
    on_paper = (a >= -margin) & (a <= cols + 1 + margin) & (b >= -margin) & (b <= rows + 1 + margin)
    black = in_squares & ((a + b) % 2 == 0)
    paper = np.where(black, 30.0, 228.0)
    weight = on_paper.reshape(h, n, w, n).mean(axis=(1, 3))
    value = (paper * on_paper).reshape(h, n, w, n).sum(axis=(1, 3)) / np.maximum(
        on_paper.reshape(h, n, w, n).sum(axis=(1, 3)), 1
    )
    blended = canvas * (1.0 - weight[..., None]) + value[..., None] * weight[..., None]
    canvas[:] = np.clip(np.rint(blended), 0, 255).astype(np.uint8)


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
