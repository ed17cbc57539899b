"""The marker tracker: coloured markers in a frame -> tip pose in the world frame (OpenCV only).

Each marker is found in two passes. A coarse pass thresholds a half-size HSV image and keeps
the largest blob of the marker's colour; a fine pass re-thresholds a small full-resolution
window around it, cleans it with an opening, keeps the largest contour and takes the centroid
from its moments. Only the centroids are undistorted and mapped to mm, which is far cheaper
than undistorting the frame and is what keeps tracking near a millisecond per frame.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from typing import Annotated

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from hardware.camera.calibration import CameraCalibration
from hardware.camera.frames import check_frame
from hardware.errors import MarkerNotFoundError
from hardware.pose import Pose

log = logging.getLogger(__name__)

MARKER_NAMES: tuple[str, str, str] = ("tip", "near_tip", "base")
_Hue = Annotated[int, Field(ge=0, le=179)]
_Byte = Annotated[int, Field(ge=0, le=255)]
_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))


class MarkerNotVisibleError(MarkerNotFoundError):
    """One named marker is not usable in the frame: absent, cut off by the frame's edge, or
    too small. ``marker`` holds its name (one of MARKER_NAMES)."""

    def __init__(self, marker: str, reason: str) -> None:
        super().__init__(f"marker '{marker}' {reason}")
        self.marker = marker


class MarkerGeometryError(MarkerNotFoundError):
    """The tip and near-tip markers were seen but are implausibly far apart (a reflection or
    a stray blob of the same colour). Like a missing marker, the frame gives no pose, so
    callers that handle MarkerNotFoundError handle this too."""


class HsvRange(BaseModel):
    """An OpenCV HSV box (H 0..179, S and V 0..255). A lower hue above the upper hue wraps
    through 0, for red markers."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    lower: tuple[_Hue, _Byte, _Byte]
    upper: tuple[_Hue, _Byte, _Byte]

    def mask(self, hsv: np.ndarray) -> np.ndarray:
        lo, hi = self.lower, self.upper
        if lo[0] <= hi[0]:
            return cv2.inRange(hsv, lo, hi)
        low_hues = cv2.inRange(hsv, (0, lo[1], lo[2]), hi)
        return cv2.bitwise_or(low_hues, cv2.inRange(hsv, lo, (179, hi[1], hi[2])))


class MarkerSpec(BaseModel):
    """Marker colours and the geometry the tracker checks the pose against."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    tip: HsvRange = HsvRange(lower=(45, 110, 50), upper=(80, 255, 255))
    near_tip: HsvRange = HsvRange(lower=(95, 110, 50), upper=(125, 255, 255))
    base: HsvRange = HsvRange(lower=(18, 120, 60), upper=(35, 255, 255))
    tip_spacing_mm: float = Field(5.0, gt=0.0, description="tip to near-tip marker distance")
    spacing_tolerance: float = Field(0.5, gt=0.0, lt=1.0, description="relative")
    min_area_px: int = Field(20, ge=1, description="smallest full-resolution blob accepted")

    def colour(self, name: str) -> HsvRange:
        if name not in MARKER_NAMES:
            raise KeyError(f"unknown marker {name!r}; markers are {MARKER_NAMES}")
        return getattr(self, name)


class MarkerTracker:
    """Finds the markers of a :class:`MarkerSpec` and reports them in world mm."""

    def __init__(self, calibration: CameraCalibration, markers: MarkerSpec | None = None) -> None:
        self.calibration = calibration
        self.markers = markers or MarkerSpec()

    def track(self, frame: np.ndarray) -> Pose:
        """Tip pose: the tip marker's position, theta = angle of (tip - near_tip) from +x."""
        found = self.track_markers(frame, ("tip", "near_tip"))
        tip, near = found["tip"], found["near_tip"]
        dx, dy = tip[0] - near[0], tip[1] - near[1]
        spacing = math.hypot(dx, dy)
        expected = self.markers.tip_spacing_mm
        if abs(spacing - expected) > self.markers.spacing_tolerance * expected:
            raise MarkerGeometryError(
                f"markers 'tip' and 'near_tip' are {spacing:.2f} mm apart, expected {expected} mm"
            )
        return Pose(float(tip[0]), float(tip[1]), math.degrees(math.atan2(dy, dx)))

    def track_markers(
        self, frame: np.ndarray, names: Iterable[str] = MARKER_NAMES
    ) -> dict[str, tuple[float, float]]:
        """World (x_mm, y_mm) of each named marker; MarkerNotVisibleError names a missing one.

        The base marker shows where the stage carried the catheter's base.
        """
        frame = check_frame(frame)
        names = tuple(names)
        small_hsv = cv2.cvtColor(
            cv2.resize(frame, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA),
            cv2.COLOR_BGR2HSV,
        )
        centroids = np.array([self._centroid_px(frame, small_hsv, n) for n in names])
        world = self.calibration.pixels_to_mm(centroids)
        return {n: (float(p[0]), float(p[1])) for n, p in zip(names, world, strict=True)}

    def _centroid_px(self, frame: np.ndarray, small_hsv: np.ndarray, name: str) -> np.ndarray:
        colour = self.markers.colour(name)
        min_area = self.markers.min_area_px
        # findContours is ~20x cheaper than connectedComponentsWithStats on a sparse mask.
        coarse, _ = cv2.findContours(
            colour.mask(small_hsv), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        if not coarse:
            raise MarkerNotVisibleError(name, "is not visible in the frame")
        x, y, w, h = cv2.boundingRect(max(coarse, key=cv2.contourArea))
        if 4 * w * h < min_area:
            raise MarkerNotVisibleError(name, "is not visible in the frame")
        h_img, w_img = frame.shape[:2]
        x0, y0 = max(0, 2 * x - 4), max(0, 2 * y - 4)
        x1, y1 = min(w_img, 2 * (x + w) + 4), min(h_img, 2 * (y + h) + 4)
        window = cv2.cvtColor(frame[y0:y1, x0:x1], cv2.COLOR_BGR2HSV)
        mask = cv2.morphologyEx(colour.mask(window), cv2.MORPH_OPEN, _KERNEL)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if not contours:
            raise MarkerNotVisibleError(name, "is not visible in the frame")
        blob = max(contours, key=cv2.contourArea)
        bx, by, bw, bh = cv2.boundingRect(blob)
        if bx + x0 == 0 or by + y0 == 0 or bx + x0 + bw == w_img or by + y0 + bh == h_img:
            raise MarkerNotVisibleError(name, "is cut off by the edge of the frame")
        solid = np.zeros_like(mask)
        cv2.drawContours(solid, [blob], 0, 255, cv2.FILLED)
        m = cv2.moments(cv2.bitwise_and(mask, solid), binaryImage=True)
        if m["m00"] < min_area:
            raise MarkerNotVisibleError(name, f"is too small ({m['m00']:.0f} px): partly hidden?")
        return np.array([x0 + m["m10"] / m["m00"], y0 + m["m01"] / m["m00"]])
