"""The lens model from photos of a chessboard: OpenCV's camera calibration, checked.

Step 1 of a rig's camera calibration (docs/camera.md): about 15 photos of a printed board,
tilted and moved across the whole view, give the camera matrix and distortion. Step 2,
the table homography, is :func:`hardware.camera.calibration.calibrate_from_board`.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from hardware.camera.calibration import CalibrationError

log = logging.getLogger(__name__)

MIN_VIEWS = 3
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-4)


@dataclass(frozen=True)
class LensModel:
    """Camera matrix (3, 3), distortion (OpenCV order), the fit's RMS and how many of the
    frames showed the board."""

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    rms_px: float
    views_used: int
    views_given: int


def calibrate_lens(frames: Iterable[np.ndarray], inner_corners: tuple[int, int],
                   square_mm: float) -> LensModel:
    """Fit the lens model to every frame in which the whole board is found.

    Raises CalibrationError when fewer than MIN_VIEWS frames show the board, or the frames
    differ in size.
    """
    cols, rows = inner_corners
    board = np.zeros((rows * cols, 3), np.float32)
    board[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * float(square_mm)
    object_points, image_points, size, given = [], [], None, 0
    for frame in frames:
        given += 1
        gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        if size is not None and gray.shape[::-1] != size:
            raise CalibrationError(f"frame {given} is {gray.shape[::-1]} px, the first was "
                                   f"{size}: use one camera and resolution")
        size = gray.shape[::-1]
        found, corners = cv2.findChessboardCorners(gray, (cols, rows))
        if not found:
            log.info("frame %d: no %dx%d board", given, cols, rows)
            continue
        object_points.append(board)
        image_points.append(cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                                             _SUBPIX_CRITERIA))
    if len(image_points) < MIN_VIEWS:
        raise CalibrationError(f"the {cols}x{rows} board was found in {len(image_points)} of "
                               f"{given} frames; the lens fit needs at least {MIN_VIEWS}")
    rms, K, dist, _, _ = cv2.calibrateCamera(object_points, image_points, size, None, None)
    return LensModel(np.asarray(K, float), np.asarray(dist, float).ravel(), float(rms),
                     len(image_points), given)
