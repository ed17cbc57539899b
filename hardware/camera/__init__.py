"""The overhead camera: frame sources, calibration and the marker tracker.

The simulated renderer lives in ``hardware.camera.simulated`` and is deliberately not
re-exported: only ``hardware.bench`` builds it, so nothing above ``hardware`` can depend on
the simulator.
"""

from hardware.camera.calibration import (
    BoardSpec,
    CalibrationError,
    CameraCalibration,
    calibrate_from_board,
)
from hardware.camera.frames import FrameError, FrameSource, OpenCVFrameSource, check_frame
from hardware.camera.lens import LensModel, calibrate_lens
from hardware.camera.snapshot import HttpSnapshotFrameSource, open_frame_source
from hardware.camera.tracker import (
    MARKER_NAMES,
    HsvRange,
    MarkerGeometryError,
    MarkerNotVisibleError,
    MarkerSpec,
    MarkerTracker,
)

__all__ = [
    "MARKER_NAMES",
    "BoardSpec",
    "CalibrationError",
    "CameraCalibration",
    "FrameError",
    "FrameSource",
    "HsvRange",
    "HttpSnapshotFrameSource",
    "LensModel",
    "MarkerGeometryError",
    "MarkerNotVisibleError",
    "MarkerSpec",
    "MarkerTracker",
    "OpenCVFrameSource",
    "calibrate_from_board",
    "calibrate_lens",
    "check_frame",
    "open_frame_source",
]
