"""Frames from an IP camera's snapshot URL: one HTTP GET, one JPEG, one frame.

Most network cameras (and the standalone rig, ``python -m hardware.firmware --camera-port``)
answer ``GET /snapshot.jpg``-style URLs with the latest image. Each :meth:`read` fetches a
fresh one, so a frame is never older than the request, unlike a buffered video stream, where
the first frames read can be seconds old. :func:`open_frame_source` picks this source for
``http://`` and ``https://`` sources and OpenCV for every other (device index, file, RTSP).
"""

from __future__ import annotations

import logging
import urllib.error
import urllib.request
from urllib.parse import urlsplit

import cv2
import numpy as np

from hardware.camera.frames import FrameSource, OpenCVFrameSource, check_frame
from hardware.errors import DeviceConnectionError, DeviceTimeoutError

log = logging.getLogger(__name__)

SNAPSHOT_SCHEMES = ("http", "https")
MAX_SNAPSHOT_BYTES = 32 << 20
"""A bigger answer is no snapshot (a video stream that never ends, a wrong URL)."""


def is_snapshot_url(source: int | str) -> bool:
    return isinstance(source, str) and urlsplit(source).scheme.lower() in SNAPSHOT_SCHEMES


def open_frame_source(source: int | str, *, timeout_s: float = 5.0) -> FrameSource:
    """The frame source for a configured ``camera_source``: a snapshot URL over HTTP(S),
    else OpenCV (a device index, a video file, an image sequence or a stream URL)."""
    if is_snapshot_url(source):
        return HttpSnapshotFrameSource(str(source), timeout_s=timeout_s)
    return OpenCVFrameSource(source, timeout_s=timeout_s)


class HttpSnapshotFrameSource:
    """One JPEG (or PNG) per ``read()`` from a snapshot URL.

    A read that gets no answer within `timeout_s` raises DeviceTimeoutError (the session
    reads again once); a refused connection, an HTTP error, a stream where one image was
    expected or bytes that do not decode raise DeviceConnectionError naming the URL. The
    constructor fetches one frame, so a wrong URL fails at start-up, not in the first trial.
    """

    def __init__(self, url: str, *, timeout_s: float = 5.0) -> None:
        if not is_snapshot_url(url):
            raise DeviceConnectionError(f"camera source {url!r} is not an http(s) URL")
        self.url = url
        self.timeout_s = float(timeout_s)
        self._closed = False
        first = self.read()
        log.info("camera snapshots from %s (%dx%d)", url, first.shape[1], first.shape[0])

    def read(self) -> np.ndarray:
        if self._closed:
            raise DeviceConnectionError(f"camera source {self.url!r} is closed")
        data = self._fetch()
        frame = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
        if frame is None:
            raise DeviceConnectionError(f"camera source {self.url!r} answered {len(data)} "
                                        "bytes that are no image")
        return check_frame(frame)

    def _fetch(self) -> bytes:
        try:
            with urllib.request.urlopen(self.url, timeout=self.timeout_s) as answer:
                kind = answer.headers.get_content_type()
                if kind.startswith("multipart/"):
                    raise DeviceConnectionError(
                        f"camera source {self.url!r} is a video stream ({kind}), not a "
                        "snapshot URL: give the camera's snapshot (one JPEG) URL")
                data = answer.read(MAX_SNAPSHOT_BYTES + 1)
        except TimeoutError as e:
            raise DeviceTimeoutError(f"camera source {self.url!r} gave no frame within "
                                     f"{self.timeout_s} s") from e
        except urllib.error.HTTPError as e:
            raise DeviceConnectionError(f"camera source {self.url!r} answered HTTP {e.code} "
                                        f"{e.reason}") from e
        except urllib.error.URLError as e:
            if isinstance(e.reason, TimeoutError):
                raise DeviceTimeoutError(f"camera source {self.url!r} gave no frame within "
                                         f"{self.timeout_s} s") from e
            raise DeviceConnectionError(f"camera source {self.url!r} cannot be reached: "
                                        f"{e.reason}") from e
        except OSError as e:
            raise DeviceConnectionError(f"camera source {self.url!r} lost: {e}") from e
        if len(data) > MAX_SNAPSHOT_BYTES:
            raise DeviceConnectionError(f"camera source {self.url!r} answered more than "
                                        f"{MAX_SNAPSHOT_BYTES >> 20} MiB: no snapshot")
        return data

    def close(self) -> None:
        self._closed = True

    def __enter__(self) -> HttpSnapshotFrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
