"""Frame sources: where camera frames come from (a real camera, a file, or the simulator).

A source either returns a whole BGR frame or raises: a failed read is never a ``None`` frame,
because a tracker fed ``None`` fails far from the cause.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from hardware.errors import ConsoleError, DeviceConnectionError, DeviceTimeoutError

log = logging.getLogger(__name__)


class FrameError(ConsoleError, ValueError):
    """An array handed over as a frame is not an (H, W, 3) uint8 BGR image."""


@runtime_checkable
class FrameSource(Protocol):
    """Anything that yields camera frames: ``read()`` -> (H, W, 3) uint8 BGR, ``close()``."""

    def read(self) -> np.ndarray: ...

    def close(self) -> None: ...


def check_frame(frame: np.ndarray) -> np.ndarray:
    """Return `frame` as an array, or raise FrameError if it is not (H, W, 3) uint8."""
    frame = np.asarray(frame)
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise FrameError(f"a frame is an (H, W, 3) uint8 BGR image, got {frame.dtype} "
                         f"{frame.shape}")
    return frame


class OpenCVFrameSource:
    """Frames from ``cv2.VideoCapture``: a device index (an int, or a string of digits), a
    video file, an image-sequence pattern (``frame_%04d.png``), or a stream URL. Opening fails
    loudly, naming the source; so does every failed read."""

    def __init__(self, source: int | str, *, timeout_s: float = 5.0) -> None:
        if isinstance(source, bool) or not isinstance(source, int | str):
            raise DeviceConnectionError(f"camera source must be an index or a path, not {source!r}")
        if isinstance(source, str) and source.isdigit():
            source = int(source)  # "0" from a command line or config file means device 0
        if isinstance(source, str) and _is_local_path(source) and not Path(source).exists():
            raise DeviceConnectionError(f"camera source {source!r}: no such file or device")
        self.source = source
        self.timeout_s = float(timeout_s)
        timeout_ms = int(self.timeout_s * 1000)
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC,
                  timeout_ms]
        self._capture = cv2.VideoCapture(source, cv2.CAP_ANY, params)
        if not self._capture.isOpened():
            self._capture.release()
            raise DeviceConnectionError(f"cannot open camera source {source!r}")
        log.info("opened camera source %r", source)

    def read(self) -> np.ndarray:
        """The next frame as (H, W, 3) uint8 BGR; raises instead of returning nothing."""
        if self._capture is None:
            raise DeviceConnectionError(f"camera source {self.source!r} is closed")
        started = time.monotonic()
        ok, frame = self._capture.read()
        if not ok or frame is None:
            waited_s = time.monotonic() - started
            if waited_s >= self.timeout_s:
                raise DeviceTimeoutError(
                    f"camera source {self.source!r} gave no frame within {self.timeout_s} s"
                )
            raise DeviceConnectionError(
                f"camera source {self.source!r} returned no frame (end of stream or device lost)"
            )
        if frame.ndim == 2:
            frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        elif frame.shape[2] == 4:
            frame = cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR)
        return check_frame(frame)

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None
            log.info("closed camera source %r", self.source)

    def __enter__(self) -> OpenCVFrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _is_local_path(source: str) -> bool:
    """True for a plain file or device path; False for a URL or an image-sequence pattern
    (``frame_%04d.png``), which do not exist as one file."""
    return "://" not in source and "%" not in source
