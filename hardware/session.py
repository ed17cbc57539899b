"""The one object that owns the rig: pumps and stage (over serial) and the camera.

Everything above `hardware` talks to a :class:`RigSession`, never to the simulator, so that
the real rig is a configuration change (serial port, camera source, calibration file) and not
a code change. Only one client may command the rig at a time: a session is claimed by one
owner, and commands from anyone else raise :class:`RigBusyError`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from hardware.camera import CameraCalibration, FrameSource, MarkerTracker, OpenCVFrameSource
from hardware.driver import RigDriver
from hardware.errors import ConfigError, ConsoleError, RigBusyError
from hardware.limits import SafetyLimits
from hardware.pose import Pose
from hardware.version import software_version

log = logging.getLogger(__name__)


class RigConfig(BaseModel):
    """How to reach the rig. The simulated bench is the default backend."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    backend: Literal["simulated", "serial"] = "simulated"
    serial_port: str | None = Field(None, description="device path or pyserial URL (serial)")
    camera_source: int | str | None = Field(None, description="cv2 device index or path")
    calibration_path: Path | None = Field(None, description="camera calibration JSON (serial)")
    plant_config_path: Path | None = Field(None, description="plant config JSON (simulated)")
    seed: int = Field(0, ge=0, description="seed of the simulated bench")
    limits: SafetyLimits = SafetyLimits()
    control_period_s: float = Field(0.5, gt=0.0, le=10.0)

    @model_validator(mode="after")
    def _serial_needs_devices(self) -> RigConfig:
        if self.backend == "serial":
            missing = [
                name
                for name in ("serial_port", "camera_source", "calibration_path")
                if getattr(self, name) is None
            ]
            if missing:
                raise ValueError(f"the serial backend needs {', '.join(missing)}")
        return self


@dataclass(frozen=True)
class RigStatus:
    """A snapshot of the rig for health checks and the live view."""

    connected: bool
    pressures_kpa: tuple[float, ...]
    stage_mm: float
    estop_latched: bool
    time_s: float
    last_pose: Pose | None


class _Clock(Protocol):
    def wait_s(self, dt_s: float) -> None: ...
    def now_s(self) -> float: ...


class _WallClock:
    """The real rig's clock: seconds since the session opened."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def wait_s(self, dt_s: float) -> None:
        time.sleep(dt_s)

    def now_s(self) -> float:
        return time.monotonic() - self._t0


class _FirmwareClock:
    """The simulator's virtual clock, advanced by the firmware's TICK command."""

    def __init__(self, driver: RigDriver) -> None:
        self._driver = driver
        self._now = 0.0

    def wait_s(self, dt_s: float) -> None:
        self._now = self._driver.advance_sim_time_s(dt_s)

    def now_s(self) -> float:
        return self._now


class RigSession:
    """Pumps, stage and camera of one rig, commanded by one owner at a time."""

    def __init__(
        self,
        config: RigConfig,
        driver: RigDriver,
        camera: FrameSource,
        tracker: MarkerTracker,
        clock: _Clock,
        provenance: dict,
        backbone_provider=None,
        on_close=None,
    ) -> None:
        self.config = config
        self.limits = config.limits
        self._driver = driver
        self._camera = camera
        self._tracker = tracker
        self._clock = clock
        self._provenance = provenance
        self._backbone_provider = backbone_provider
        self._on_close = on_close
        self._lock = threading.RLock()
        self._owner: int | None = None
        self._owner_name = ""
        self._last_pose: Pose | None = None
        self._closed = False

    # ----------------------------------------------------------------- ownership
    @property
    def is_simulated(self) -> bool:
        return self.config.backend == "simulated"

    @property
    def n_inputs(self) -> int:
        return 2

    @contextmanager
    def claim(self, owner: str) -> Iterator[RigSession]:
        """Hold the rig for `owner` (the calling thread) until the block ends."""
        me = threading.get_ident()
        with self._lock:
            if self._owner is not None and self._owner != me:
                raise RigBusyError(f"the rig is held by {self._owner_name}")
            previous = (self._owner, self._owner_name)
            self._owner, self._owner_name = me, owner
        try:
            yield self
        finally:
            with self._lock:
                self._owner, self._owner_name = previous

    def _check_owner(self) -> None:
        if self._closed:
            raise RigBusyError("the rig session is closed")
        if self._owner is not None and self._owner != threading.get_ident():
            raise RigBusyError(f"the rig is held by {self._owner_name}")

    # ----------------------------------------------------------------- actuation
    def set_pressures_kpa(self, targets_kpa: np.ndarray | list[float]) -> None:
        targets = self.limits.check_pressures(targets_kpa)
        with self._lock:
            self._check_owner()
            self._driver.set_pressures_kpa(targets)

    def read_pressures_kpa(self) -> np.ndarray:
        with self._lock:
            return self._driver.read_pressures_kpa()

    def move_stage_mm(self, position_mm: float) -> None:
        target = self.limits.check_stage(position_mm)
        with self._lock:
            self._check_owner()
            self._driver.move_stage_mm(target)

    def stage_mm(self) -> float:
        with self._lock:
            return float(self._driver.read_stage().position_mm)

    def stage_moving(self) -> bool:
        with self._lock:
            return bool(self._driver.read_stage().moving)

    def home_stage(self) -> None:
        with self._lock:
            self._check_owner()
            self._driver.home_stage()

    def vent(self) -> None:
        """E-stop: vent both chambers at once and latch; allowed for anyone, owner or not."""
        with self._lock:
            self._driver.vent()
        log.warning("rig vented (e-stop latched in the firmware)")

    def reset_estop(self) -> None:
        with self._lock:
            self._driver.reset_estop()

    # ----------------------------------------------------------------- sensing and time
    def measure_pose(self) -> Pose:
        """One camera frame through the marker tracker."""
        with self._lock:
            frame = self._camera.read()
            pose = self._tracker.track(frame)
            self._last_pose = pose
            return pose

    def wait_s(self, dt_s: float) -> None:
        if not np.isfinite(dt_s) or dt_s < 0:
            raise ConfigError(f"wait time must be a finite, non-negative number of s: {dt_s}")
        with self._lock:
            self._clock.wait_s(dt_s)

    def now_s(self) -> float:
        return self._clock.now_s()

    def status(self) -> RigStatus:
        with self._lock:
            fw = self._driver.status()
            return RigStatus(
                connected=not self._closed,
                pressures_kpa=tuple(float(p) for p in fw.pressures_kpa),
                stage_mm=float(fw.stage_mm),
                estop_latched=bool(fw.estop_latched),
                time_s=self.now_s(),
                last_pose=self._last_pose,
            )

    @property
    def last_pose(self) -> Pose | None:
        return self._last_pose

    def backbone_mm(self) -> np.ndarray | None:
        """The catheter's shape in the world frame on the simulator; None on the real rig."""
        if self._backbone_provider is None:
            return None
        with self._lock:
            return np.array(self._backbone_provider(), dtype=float)

    def provenance(self) -> dict:
        return dict(self._provenance)

    # ----------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Command zero pressure, then release the port and camera. Safe to call twice.

        Zero targets rather than VENT, because the e-stop latch is firmware state that would
        outlive the session on the real rig and block the next one until someone resets it.
        """
        if self._closed:
            return
        with self._lock:
            try:
                self._driver.set_pressures_kpa(np.zeros(self.n_inputs))
            except ConsoleError as e:  # latched, or the port is already gone: log, still close
                log.warning("could not zero the pressures on close: %s", e)
            try:
                self._driver.close()
            finally:
                self._camera.close()
                self._closed = True
                if self._on_close is not None:
                    self._on_close()

    def __enter__(self) -> RigSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_session(config: RigConfig | None = None) -> RigSession:
    """Open the rig described by `config` (the simulated bench by default)."""
    config = config or RigConfig()
    if config.backend == "simulated":
        from hardware.bench import SimulatedBench

        bench = SimulatedBench.build(config)
        try:
            driver = RigDriver(bench.port, config.limits)
            driver.open()
        except Exception:
            bench.close()
            raise
        provenance = {**bench.provenance(), "firmware_version": driver.version()}
        return RigSession(
            config,
            driver,
            bench.camera,
            MarkerTracker(bench.calibration),
            _FirmwareClock(driver),
            provenance,
            backbone_provider=bench.backbone_mm,
            on_close=bench.close,
        )
    driver = RigDriver(config.serial_port, config.limits)
    driver.open()
    calibration = CameraCalibration.load(config.calibration_path)
    camera = OpenCVFrameSource(config.camera_source)
    provenance = {
        "backend": "serial",
        "serial_port": config.serial_port,
        "camera_source": str(config.camera_source),
        "software_version": software_version(),
        "firmware_version": driver.version(),
    }
    return RigSession(config, driver, camera, MarkerTracker(calibration), _WallClock(),
                      provenance)
