"""Any frame source served as an IP camera's snapshot URL (``GET /snapshot.jpg``).

The standalone rig serves its simulated camera this way, so the console on the serial
backend reads it with :class:`~hardware.camera.snapshot.HttpSnapshotFrameSource`, exactly as
it would read a lab's network camera. Each GET reads one fresh frame from the source and
answers it as one JPEG; loopback only unless told otherwise.
"""

from __future__ import annotations

import logging
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2

from hardware.camera.frames import FrameSource
from hardware.errors import ConsoleError

log = logging.getLogger(__name__)

SNAPSHOT_PATH = "/snapshot.jpg"
SERVED_JPEG_QUALITY = 95
"""High, because a simulated frame went through the camera's own JPEG already."""


class SnapshotServer:
    """Serves `source` at ``http://<host>:<port>/snapshot.jpg`` from a daemon thread.

    Port 0 picks a free port (``url`` says which). Reads are serialised: a frame source is
    one camera.
    """

    def __init__(self, source: FrameSource, host: str = "127.0.0.1", port: int = 0) -> None:
        self.source = source
        self._read_lock = threading.Lock()
        self._httpd = ThreadingHTTPServer((host, port), self._handler_class())
        self._httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}{SNAPSHOT_PATH}"

    def start(self) -> str:
        self._thread = threading.Thread(target=self._httpd.serve_forever,
                                        name="snapshot server", daemon=True)
        self._thread.start()
        log.info("camera snapshots at %s", self.url)
        return self.url

    def stop(self) -> None:
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join(timeout=5.0)
            self._thread = None
        self._httpd.server_close()

    def snapshot_jpeg(self) -> bytes:
        with self._read_lock:
            frame = self.source.read()
        ok, data = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, SERVED_JPEG_QUALITY])
        if not ok:
            raise ConsoleError("the frame could not be encoded as JPEG")
        return data.tobytes()

    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                if self.path.split("?", 1)[0] != SNAPSHOT_PATH:
                    self.send_error(HTTPStatus.NOT_FOUND, f"only {SNAPSHOT_PATH} is served")
                    return
                try:
                    body = server.snapshot_jpeg()
                except ConsoleError as e:
                    self.send_error(HTTPStatus.SERVICE_UNAVAILABLE, str(e))
                    return
                self.send_response(HTTPStatus.OK)
                self.send_header("Content-Type", "image/jpeg")
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format: str, *args: object) -> None:  # noqa: A002
                log.debug("snapshot request: " + format, *args)

        return Handler
