"""Test hook: a frame source with camera faults injected on demand.

Wraps any :class:`~hardware.camera.frames.FrameSource` (the simulated camera in tests, a real
one on the bench) and fails the way a webcam does: a frame in which the marker cannot be
seen, a read that times out, a device that is gone until it is plugged back in. Nothing in
the production path knows about it.
"""

from __future__ import annotations

import threading

import numpy as np

from hardware.errors import DeviceConnectionError, DeviceTimeoutError

EMPTY_TABLE_BGR = (118, 124, 128)  # a grey table: no marker colour anywhere


class FaultyCamera:
    """A FrameSource whose next reads fail as injected."""

    def __init__(self, inner, name: str = "camera") -> None:
        self.inner = inner
        self.name = name
        self._lock = threading.Lock()
        self._lost_frames = 0
        self._timeouts = 0
        self._unplugged = False

    def lose_marker(self, n: int = 1) -> None:
        """The next n frames show an empty table (the marker out of view or covered)."""
        with self._lock:
            self._lost_frames += n

    def time_out(self, n: int = 1) -> None:
        """The next n reads give no frame before the camera's timeout."""
        with self._lock:
            self._timeouts += n

    def unplug(self) -> None:
        """The device is gone: every read fails until `replug`."""
        with self._lock:
            self._unplugged = True

    def replug(self) -> None:
        with self._lock:
            self._unplugged = False

    def read(self) -> np.ndarray:
        with self._lock:
            if self._unplugged:
                raise DeviceConnectionError(f"{self.name}: device gone (unplugged), no frame")
            if self._timeouts:
                self._timeouts -= 1
                raise DeviceTimeoutError(f"{self.name}: no frame within its read timeout")
            lost = self._lost_frames > 0
            if lost:
                self._lost_frames -= 1
        frame = self.inner.read()
        if lost:
            frame = np.empty_like(frame)
            frame[...] = EMPTY_TABLE_BGR
        return frame

    def close(self) -> None:
        self.inner.close()
