"""The 3D console: a viser server with the scene layers, the control panel and a refresh loop.

The server calls :func:`start_scene` in its lifespan (after the worker's queue exists) and
:meth:`SceneConsole.stop` on the way down. viser binds 127.0.0.1 by default, on its own
port (settings ``viser_port``, 8080), because viser has no authentication of its own: the
server refuses a host beyond loopback unless a token is required, and then the panel asks
each client for it (``SceneConfig.authorize``). ``SceneConfig.handshake_refusal`` refuses a
foreign Origin and an unknown Host on the websocket (server/scene/handshake.py).

One refresh thread reads the backend's snapshots and maps them onto the scene and the
panel, so every scene write comes from one place; viser's callbacks only pick targets and
enqueue jobs through the backend.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import viser

from controllers.phantom import Phantom, load_phantom
from hardware.limits import SafetyLimits
from server.scene.backend import SceneBackend, TargetPose
from server.scene.handshake import HandshakeCheck, start_guarded_viser
from server.scene.layers import SceneLayers, frame_camera
from server.scene.panel import ControlPanel
from server.scene.picking import Picker
from server.scene.shape import CatheterGeometry

log = logging.getLogger(__name__)

CLICK_HISTORY = 12


@dataclass(frozen=True)
class SceneConfig:
    """Where the console listens and how often it refreshes.

    port 0 takes a free port (tests); viser moves to the next free port when the given one
    is busy, so read :attr:`SceneConsole.port` for the one it got.
    """

    host: str = "127.0.0.1"
    port: int = 8080
    refresh_interval_s: float = 0.1
    choices_interval_s: float = 2.0
    # The rig's stage_min_mm / stage_max_mm: bound the stage offset field.
    stage_limits_mm: tuple[float, float] = (SafetyLimits().stage_min_mm,
                                            SafetyLimits().stage_max_mm)
    geometry: CatheterGeometry = field(default_factory=CatheterGeometry)
    # The reason to refuse a handshake with these headers (None: accept), or no check.
    handshake_refusal: HandshakeCheck | None = None
    # Whether a client's token may press Go, Cancel and Reset; None: no token is needed.
    authorize: Callable[[str | None], bool] | None = None


class SceneConsole:
    """A running 3D console; stop() ends the refresh thread and the viser server."""

    def __init__(
        self, backend: SceneBackend, config: SceneConfig, phantom: Phantom | None = None
    ) -> None:
        self._backend = backend
        self._config = config
        phantom = phantom if phantom is not None else load_phantom()
        viser_args = dict(host=config.host, port=config.port, label="Catheter console",
                          verbose=False)
        self.server = (viser.ViserServer(**viser_args) if config.handshake_refusal is None
                       else start_guarded_viser(config.handshake_refusal, **viser_args))
        frame_camera(self.server, phantom)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._clicked: deque[TargetPose] = deque(maxlen=CLICK_HISTORY)
        self._clicked_lock = threading.Lock()
        self.layers = SceneLayers(self.server, phantom, config.geometry)
        self.panel = ControlPanel(
            self.server, backend, Picker(phantom), self._on_target,
            config.stage_limits_mm, config.authorize,
        )
        self.refresh()
        self.panel.refresh_choices()
        self._thread = threading.Thread(
            target=self._loop, name="scene-refresh", daemon=True
        )
        self._thread.start()
        log.info("3D console at %s", self.url)

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self._config.host}:{self.port}/"

    def _on_target(self, target: TargetPose | None) -> None:
        if target is not None:
            with self._clicked_lock:
                self._clicked.append(target)
        self._wake.set()

    def refresh(self) -> None:
        """Read one snapshot from the backend and draw it, with the workspace of the model
        the panel has selected (where a click is accepted with the offset shown)."""
        state = self._backend.latest_state()
        outline = self.panel.outline()
        if outline is not None:
            state = replace(state, workspace_boundary_mm=outline)
        last = self._backend.last_trial_result()
        with self._clicked_lock:
            clicked = tuple(self._clicked)
        self.layers.update(state, last, self.panel.selected_target(), clicked)
        self.panel.refresh(state, last)

    def _loop(self) -> None:
        next_choices = time.monotonic() + self._config.choices_interval_s
        while not self._stop.is_set():
            self._wake.wait(self._config.refresh_interval_s)
            self._wake.clear()
            if self._stop.is_set():
                return
            try:
                self.refresh()
                if time.monotonic() >= next_choices:
                    next_choices = time.monotonic() + self._config.choices_interval_s
                    self.panel.refresh_choices()
            except Exception:  # the loop must outlive one bad snapshot; log it loudly
                log.exception("scene refresh failed")

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=5.0)
        self.server.stop()
        log.info("3D console stopped")


def start_scene(
    backend: SceneBackend, config: SceneConfig | None = None, phantom: Phantom | None = None
) -> SceneConsole:
    """Start the 3D console on `config.host`:`config.port` (loopback, 8080 by default)."""
    return SceneConsole(backend, config or SceneConfig(), phantom)
