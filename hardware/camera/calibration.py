"""Camera calibration: intrinsics, lens distortion and the table-plane homography.

The tracker needs two things to turn a marker's pixel into millimetres: the lens model
(``camera_matrix`` and ``dist_coeffs``, from a prior ``cv2.calibrateCamera`` on the real rig or
from the simulator) to undistort the pixel, and a homography from the undistorted image to the
world frame on the table plane. The homography comes from one frame of a chessboard lying on
the table (:func:`calibrate_from_board`), so a camera bumped out of place is re-calibrated by
taking one picture, not by editing numbers.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from hardware.errors import ConfigError, ConsoleError

log = logging.getLogger(__name__)

FORMAT = "catheter-camera-calibration/1"
# cv2.undistortPoints runs a fixed 5 iterations unless EPS is set; iterate to convergence.
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-4)


class CalibrationError(ConsoleError, ValueError):
    """A calibration frame shows no usable board, or the fitted homography is degenerate."""


class BoardSpec(BaseModel):
    """A printed chessboard lying flat on the table, and where it lies in the world frame.

    ``inner_corners`` is (columns, rows) of inner corners; columns run along world +x and rows
    along world +y. The first inner corner sits at ``origin_mm``, and the square diagonally
    outside it (towards -x, -y) is black. Columns + rows must be odd so that the black corner
    square tells the board's two 180-degree orientations apart.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    inner_corners: tuple[int, int] = (11, 8)
    square_mm: float = Field(10.0, gt=0.0)
    origin_mm: tuple[float, float] = (5.0, -35.0)

    @model_validator(mode="after")
    def _asymmetric(self) -> BoardSpec:
        cols, rows = self.inner_corners
        if cols < 3 or rows < 3:
            raise ValueError(f"a board needs at least 3x3 inner corners, got {cols}x{rows}")
        if (cols + rows) % 2 == 0:
            raise ValueError(
                f"inner corners {cols}x{rows}: columns + rows must be odd, or the board's "
                "orientation is ambiguous"
            )
        return self

    def corner_points_mm(self) -> np.ndarray:
        """World (x, y) of every inner corner, row by row: (rows * columns, 2)."""
        cols, rows = self.inner_corners
        i, j = np.meshgrid(np.arange(cols), np.arange(rows))
        x = self.origin_mm[0] + self.square_mm * i.ravel()
        y = self.origin_mm[1] + self.square_mm * j.ravel()
        return np.column_stack([x, y]).astype(float)


@dataclass(frozen=True)
class CameraCalibration:
    """Lens model plus the homography from undistorted pixels to world mm on the table.

    ``camera_matrix`` (3, 3) and ``dist_coeffs`` (OpenCV order k1, k2, p1, p2[, k3...]) describe
    the lens; ``homography_px_to_mm`` (3, 3) maps undistorted pixel coordinates (those that
    ``cv2.undistortPoints(..., P=camera_matrix)`` returns) to world (x_mm, y_mm).
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    homography_px_to_mm: np.ndarray
    reprojection_error_px: float | None = None

    def __post_init__(self) -> None:
        fields = {
            "camera_matrix": (np.asarray(self.camera_matrix, dtype=float), (3, 3)),
            "homography_px_to_mm": (np.asarray(self.homography_px_to_mm, dtype=float), (3, 3)),
        }
        for name, (value, shape) in fields.items():
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ConfigError(f"{name} must be a finite {shape} matrix, got {value.tolist()}")
            object.__setattr__(self, name, value)
        dist = np.asarray(self.dist_coeffs, dtype=float).ravel()
        if dist.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
            raise ConfigError(
                f"dist_coeffs must be 4, 5, 8, 12 or 14 finite values, got {dist.tolist()}"
            )
        object.__setattr__(self, "dist_coeffs", dist)
        if self.reprojection_error_px is not None:
            rms = float(self.reprojection_error_px)
            if not np.isfinite(rms) or rms < 0:
                raise ConfigError(f"reprojection_error_px must be >= 0, got {rms}")
            object.__setattr__(self, "reprojection_error_px", rms)
        if abs(np.linalg.det(self.homography_px_to_mm)) < 1e-12:
            raise ConfigError("homography_px_to_mm is singular")

    def undistort_px(self, points_px: np.ndarray) -> np.ndarray:
        """Distorted pixel coordinates (N, 2) -> undistorted pixel coordinates (N, 2)."""
        pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 1, 2)
        out = cv2.undistortPoints(
            pts, self.camera_matrix, self.dist_coeffs, P=self.camera_matrix,
            criteria=UNDISTORT_CRITERIA,
        )
        return out.reshape(-1, 2)

    def pixels_to_mm(self, points_px: np.ndarray) -> np.ndarray:
        """Distorted (raw frame) pixel coordinates (N, 2) -> world (x_mm, y_mm) rows (N, 2)."""
        undistorted = self.undistort_px(points_px).reshape(-1, 1, 2)
        return cv2.perspectiveTransform(undistorted, self.homography_px_to_mm).reshape(-1, 2)

    def save(self, path: str | Path) -> Path:
        """Write the calibration as JSON; returns the path written."""
        path = Path(path)
        doc = {
            "format": FORMAT,
            "camera_matrix": self.camera_matrix.tolist(),
            "dist_coeffs": self.dist_coeffs.tolist(),
            "homography_px_to_mm": self.homography_px_to_mm.tolist(),
            "reprojection_error_px": self.reprojection_error_px,
        }
        path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        log.info("saved camera calibration to %s", path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> CameraCalibration:
        """Read a calibration written by :meth:`save`; ConfigError names the path if bad."""
        path = Path(path)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ConfigError(f"camera calibration {path} cannot be read: {e}") from e
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ConfigError(f"camera calibration {path} is not a {FORMAT} file")
        try:
            return cls(
                camera_matrix=np.array(doc["camera_matrix"], dtype=float),
                dist_coeffs=np.array(doc["dist_coeffs"], dtype=float),
                homography_px_to_mm=np.array(doc["homography_px_to_mm"], dtype=float),
                reprojection_error_px=doc.get("reprojection_error_px"),
            )
        except KeyError as e:
            raise ConfigError(f"camera calibration {path} has no {e.args[0]!r}") from e
        except (TypeError, ValueError) as e:
            raise ConfigError(f"camera calibration {path} is invalid: {e}") from e


def calibrate_from_board(
    frame: np.ndarray,
    board: BoardSpec,
    camera_matrix: np.ndarray,
    dist_coeffs: np.ndarray,
) -> CameraCalibration:
    """Fit the undistorted-pixel -> world-mm homography from one frame of the board.

    Corners are found and refined to sub-pixel in the raw frame, put into the board's own
    order (handedness from the top-down view, then the black corner square), undistorted,
    and fitted by least squares over all corners.
    """
    gray = _gray(frame)
    cols, rows = board.inner_corners
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=flags)
    if not found:
        raise CalibrationError(
            f"no {cols}x{rows} chessboard (inner corners) found in the calibration frame"
        )
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), _SUBPIX_CRITERIA)
    grid = _board_order(gray, corners.reshape(rows, cols, 2))
    lens = CameraCalibration(camera_matrix, dist_coeffs, np.eye(3))
    undistorted = lens.undistort_px(grid.reshape(-1, 2))
    world = board.corner_points_mm()
    H, _ = cv2.findHomography(undistorted, world, 0)
    if H is None:
        raise CalibrationError("the board corners give a degenerate homography")
    back = cv2.perspectiveTransform(world.reshape(-1, 1, 2), np.linalg.inv(H)).reshape(-1, 2)
    rms_px = float(np.sqrt(np.mean(np.sum((back - undistorted) ** 2, axis=1))))
    log.info("board calibration: %d corners, reprojection rms %.3f px", len(world), rms_px)
    return CameraCalibration(lens.camera_matrix, lens.dist_coeffs, H / H[2, 2], rms_px)


def _gray(frame: np.ndarray) -> np.ndarray:
    frame = np.asarray(frame)
    if frame.dtype != np.uint8 or frame.ndim not in (2, 3):
        raise CalibrationError(
            f"a calibration frame is a uint8 image, got {frame.dtype} {frame.shape}"
        )
    return frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)


def _board_order(gray: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Reorder detected corners (rows, cols, 2) so that grid[j, i] is board corner (i, j).

    Seen from above, world +x then +y turn clockwise in image coordinates (v points down),
    which fixes the row order; the black square outside corner (0, 0) then fixes the
    remaining 180-degree ambiguity (its opposite corner square is white).
    """
    di = grid[0, -1] - grid[0, 0]
    dj = grid[-1, 0] - grid[0, 0]
    if di[0] * dj[1] - di[1] * dj[0] > 0:
        grid = grid[::-1]
    first = _outer_square_px(grid[0, 0], grid[0, 1], grid[1, 0])
    last = _outer_square_px(grid[-1, -1], grid[-1, -2], grid[-2, -1])
    if _mean_gray(gray, first) > _mean_gray(gray, last):
        grid = grid[::-1, ::-1]
    return np.ascontiguousarray(grid)


def _outer_square_px(corner: np.ndarray, along_i: np.ndarray, along_j: np.ndarray) -> np.ndarray:
    """Centre of the board square diagonally outside `corner`, away from its neighbours."""
    return corner - 0.5 * (along_i - corner) - 0.5 * (along_j - corner)


def _mean_gray(gray: np.ndarray, centre_px: np.ndarray) -> float:
    patch = cv2.getRectSubPix(gray, (5, 5), (float(centre_px[0]), float(centre_px[1])))
    return float(patch.mean())
