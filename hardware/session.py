"""The one object that owns the rig: pumps and stage (over serial) and the camera.

Everything above `hardware` talks to a :class:`RigSession`, never to the simulator, so that
the real rig is a configuration change (serial port, camera source, calibration file) and not
a code change. Only one client may command the rig at a time: a session is claimed by one
owner, and commands from anyone else raise :class:`RigBusyError`.

The session lock guards only ownership and short commands. The e-stop (`vent`) takes no lock
of the session's and none of the driver's exchange lock; waits and camera reads hold neither,
so nothing long ever stands between an e-stop and the wire.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from hardware.camera import CameraCalibration, FrameSource, MarkerTracker, open_frame_source
from hardware.driver import FaultEvent, FaultKind, RigDriver
from hardware.errors import (
    CameraUnavailableError,
    ConfigError,
    ConsoleError,
    DeviceConnectionError,
    DeviceTimeoutError,
    EStopLatchedError,
    FirmwareRestartedError,
    ProtocolError,
    RigBusyError,
)
from hardware.limits import SafetyLimits
from hardware.pose import Pose
from hardware.protocol import LatchReason
from hardware.transport import SerialTransport, Transport
from hardware.version import software_version

log = logging.getLogger(__name__)

FRAME_RETRIES = 1
"""A camera read that times out is tried again this many times (recorded as a fault event)."""

TransportFactory = Callable[[str], Transport]
CameraWrapper = Callable[[FrameSource], FrameSource]


class RigConfig(BaseModel):
    """How to reach the rig. The simulated bench is the default backend."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    backend: Literal["simulated", "serial"] = "simulated"
    serial_port: str | None = Field(None, description="device path or pyserial URL (serial)")
    camera_source: int | str | None = Field(None, description="cv2 device index, path, "
                                            "stream or http(s) snapshot URL; "
                                            "none for a rig without camera (serial)")
    calibration_path: Path | None = Field(None, description="camera calibration JSON (serial)")
    plant_config_path: Path | None = Field(None, description="plant config JSON (simulated)")
    seed: int = Field(0, ge=0, description="seed of the simulated bench")
    sim_link_timeout_s: float = Field(
        0.5, gt=0.0, le=60.0, description="simulated bench: the driver's wait for each reply "
        "(wall time). The bench runs on its own simulated clock, so only a loaded host makes "
        "a reply late: long experiments on a shared machine raise it (measured: replies "
        "missed 0.5 s at a load average of 20 on 2 cores)")
    limits: SafetyLimits = SafetyLimits()
    control_period_s: float = Field(0.5, gt=0.0, le=10.0)

    @model_validator(mode="after")
    def _serial_needs_a_port(self) -> RigConfig:
        if self.backend == "serial":
            if self.serial_port is None:
                raise ValueError("the serial backend needs serial_port")
            if (self.camera_source is None) != (self.calibration_path is None):
                raise ValueError("a camera needs both camera_source and calibration_path "
                                 "(leave both out for a rig without camera)")
        return self


@dataclass(frozen=True)
class RigStatus:
    """A snapshot of the rig for health checks and the live view.

    `commanded_kpa` are the firmware's accepted targets (0 after a vent); `latch_reason` is
    "none", "estop", "watchdog" or "sensor"; `sensor_faults` has bit i set while chamber
    i+1's sensor fails (its pressure is then the last good reading). While the port is gone
    `connected` is False and the other fields are the last ones read.
    """

    connected: bool
    pressures_kpa: tuple[float, ...]
    stage_mm: float
    estop_latched: bool
    time_s: float
    last_pose: Pose | None
    commanded_kpa: tuple[float, ...] = ()
    latch_reason: str = LatchReason.NONE.value
    vented: bool = False
    sensor_faults: int = 0
    camera_available: bool = False


class _Clock(Protocol):
    def wait_s(self, dt_s: float) -> None: ...
    def now_s(self) -> float: ...
    def hold(self) -> None: ...
    def release(self) -> None: ...


class _WallClock:
    """The real rig's clock: seconds since the session opened; waits are sleeps."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def wait_s(self, dt_s: float) -> None:
        time.sleep(dt_s)

    def now_s(self) -> float:
        return time.monotonic() - self._t0

    def hold(self) -> None:
        """Claims change nothing on the real rig."""

    def release(self) -> None:
        """Claims change nothing on the real rig."""


class _Bench(Protocol):
    """What the session needs of hardware.bench.SimulatedBench."""

    port: str
    camera: FrameSource
    calibration: CameraCalibration

    @property
    def ticked(self) -> bool: ...
    def clock_s(self) -> float: ...
    def hold(self) -> None: ...
    def release(self) -> None: ...
    def backbone_mm(self) -> np.ndarray: ...
    def provenance(self) -> dict: ...
    def close(self) -> None: ...


class _BenchClock:
    """The simulator's clock: TICKs while the bench is ticked (a claim is held, or no claim
    has ended yet), real sleeps while it runs in real time."""

    def __init__(self, driver: RigDriver, bench: _Bench) -> None:
        self._driver = driver
        self._bench = bench

    def wait_s(self, dt_s: float) -> None:
        if self._bench.ticked:
            self._driver.advance_sim_time_s(dt_s)
        else:
            time.sleep(dt_s)

    def now_s(self) -> float:
        return self._bench.clock_s()

    def hold(self) -> None:
        self._bench.hold()

    def release(self) -> None:
        self._bench.release()


class RigSession:
    """Pumps, stage and camera (if any) of one rig, commanded by one owner at a time."""

    def __init__(
        self,
        config: RigConfig,
        driver: RigDriver,
        camera: FrameSource | None,
        tracker: MarkerTracker | None,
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
        self._lock = threading.RLock()  # ownership and short commands; never the e-stop
        self._camera_lock = threading.Lock()
        self._faults_lock = threading.Lock()
        self._faults: list[FaultEvent] = []
        self._owner: int | None = None
        self._owner_name = ""
        self._last_pose: Pose | None = None
        self._last_status: RigStatus | None = None
        self._camera_lost = False
        self._closed = False
        driver.on_fault = self._note_fault

    # ----------------------------------------------------------------- ownership
    @property
    def is_simulated(self) -> bool:
        return self.config.backend == "simulated"

    @property
    def n_inputs(self) -> int:
        return 2

    @contextmanager
    def claim(self, owner: str) -> Iterator[RigSession]:
        """Hold the rig for `owner` (the calling thread) until the block ends. On the
        simulated bench the outermost claim runs the ticked clock."""
        me = threading.get_ident()
        with self._lock:
            if self._owner is not None and self._owner != me:
                raise RigBusyError(f"the rig is held by {self._owner_name}")
            previous = (self._owner, self._owner_name)
            self._owner, self._owner_name = me, owner
        outermost = previous[0] is None
        if outermost:
            self._clock.hold()
        try:
            yield self
        finally:
            with self._lock:
                self._owner, self._owner_name = previous
            if outermost:
                self._clock.release()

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

    def zero_targets(self) -> None:
        """Zero pressure targets for every chamber: the normal end of every job. Nothing is
        sent while the e-stop is latched (the chambers are vented already)."""
        with self._lock:
            self._check_owner()
            try:
                self._driver.set_pressures_kpa(np.zeros(self.n_inputs))
            except EStopLatchedError:
                log.info("targets not zeroed: the e-stop is latched and the chambers vented")
                return
        log.info("pressure targets zeroed")

    def read_pressures_kpa(self) -> np.ndarray:
        return self._driver.read_pressures_kpa()

    def move_stage_mm(self, position_mm: float) -> None:
        target = self.limits.check_stage(position_mm)
        with self._lock:
            self._check_owner()
            self._driver.move_stage_mm(target)

    def stage_mm(self) -> float:
        return float(self._driver.read_stage().position_mm)

    def stage_moving(self) -> bool:
        return bool(self._driver.read_stage().moving)

    def home_stage(self) -> None:
        with self._lock:
            self._check_owner()
            self._driver.home_stage()

    def vent(self) -> None:
        """E-stop: vent both chambers and latch, at once, from any thread, owner or not.

        Takes no lock a job could hold: the VENT line goes to the transport now; returns when
        its reply arrived, raises after the driver's timeout and retries.
        """
        self.send_vent()()

    def send_vent(self) -> Callable[[], None]:
        """:meth:`vent` in two halves: the VENT line leaves now, from the calling thread,
        blocking on nothing (for an event loop); the callable returned waits for the reply
        on any thread and raises as :meth:`vent` does."""
        confirm = self._driver.send_vent()

        def confirmed() -> None:
            confirm()
            log.warning("rig vented (e-stop latched in the firmware)")

        return confirmed

    def reset_estop(self) -> None:
        with self._lock:
            self._driver.reset_estop()

    # ----------------------------------------------------------------- sensing and time
    @property
    def has_camera(self) -> bool:
        return self._camera is not None

    @property
    def camera_available(self) -> bool:
        """A camera is configured and its last read did not find the device gone."""
        return self._camera is not None and not self._camera_lost

    def measure_pose(self) -> Pose:
        """One camera frame through the marker tracker (a timed-out frame is read again).

        CameraUnavailableError without a camera, MarkerNotFoundError when the marker is lost,
        DeviceTimeoutError when frames keep timing out, DeviceConnectionError when the camera
        device is gone.
        """
        if self._camera is None or self._tracker is None:
            raise CameraUnavailableError(
                "this rig session has no camera (RigConfig.camera_source and calibration_path "
                "are not set): no pose can be measured")
        with self._camera_lock:
            frame = self._read_frame(self._camera)
        pose = self._tracker.track(frame)
        self._last_pose = pose
        return pose

    def _read_frame(self, camera: FrameSource) -> np.ndarray:
        timeouts: list[DeviceTimeoutError] = []
        while True:
            try:
                frame = camera.read()
            except DeviceTimeoutError as e:
                timeouts.append(e)
                if len(timeouts) > FRAME_RETRIES:
                    raise DeviceTimeoutError(f"camera: no frame in {len(timeouts)} reads: "
                                             f"{e}") from e
                log.warning("camera frame timed out (%s); reading again", e)
                continue
            except DeviceConnectionError as e:
                self._camera_lost = True
                raise DeviceConnectionError(f"camera device gone: {e}") from e
            self._camera_lost = False
            for e in timeouts:
                self._note_fault("camera", f"frame timed out and was read again: {e}")
            return frame

    def wait_s(self, dt_s: float) -> None:
        """Let `dt_s` pass on the rig's clock. Holds no lock: an e-stop goes out meanwhile."""
        if not np.isfinite(dt_s) or dt_s < 0:
            raise ConfigError(f"wait time must be a finite, non-negative number of s: {dt_s}")
        self._clock.wait_s(dt_s)

    def now_s(self) -> float:
        return self._clock.now_s()

    def status(self) -> RigStatus:
        """The firmware's STATUS; while the port is gone, the last one with connected=False.

        FirmwareRestartedError when the firmware restarted since the last exchange.
        """
        if not self._closed:
            try:
                fw = self._driver.status()
            except FirmwareRestartedError:
                raise
            except (DeviceConnectionError, DeviceTimeoutError, ProtocolError) as e:
                log.warning("rig status unavailable: %s", e)
            else:
                self._last_status = RigStatus(
                    connected=True,
                    pressures_kpa=tuple(float(p) for p in fw.pressures_kpa),
                    stage_mm=float(fw.stage_mm),
                    estop_latched=bool(fw.estop_latched),
                    time_s=self.now_s(),
                    last_pose=self._last_pose,
                    commanded_kpa=tuple(float(q) for q in fw.targets_kpa),
                    latch_reason=fw.latch_reason.value,
                    vented=bool(fw.vented),
                    sensor_faults=int(fw.sensor_faults),
                    camera_available=self.camera_available,
                )
                return self._last_status
        zeros = (0.0,) * self.n_inputs
        last = self._last_status or RigStatus(False, zeros, 0.0, False, 0.0, None, zeros)
        return replace(last, connected=False, last_pose=self._last_pose,
                       camera_available=self.camera_available)

    @property
    def last_pose(self) -> Pose | None:
        return self._last_pose

    def backbone_mm(self) -> np.ndarray | None:
        """The catheter's shape in the world frame on the simulator; None on the real rig."""
        if self._backbone_provider is None:
            return None
        return np.array(self._backbone_provider(), dtype=float)

    def provenance(self) -> dict:
        return dict(self._provenance)

    # ----------------------------------------------------------------- faults
    def take_fault_events(self) -> list[FaultEvent]:
        """The faults recovered since the last call (retried exchanges and frames, reopened
        ports), oldest first."""
        with self._faults_lock:
            events, self._faults = self._faults, []
        return events

    def _note_fault(self, kind: FaultKind, message: str) -> None:
        event = FaultEvent(kind, message, self.now_s())
        with self._faults_lock:
            self._faults.append(event)

    # ----------------------------------------------------------------- lifetime
    def reconnect(self) -> None:
        """Close and reopen the port (VERSION, LIMITS, keepalive): after the port was lost.

        DeviceConnectionError when it still cannot be used. Targets are not touched: where
        the link was gone while energised, the watchdog has vented and latched.
        """
        with self._lock:
            if self._closed:
                raise RigBusyError("the rig session is closed")
            self._driver.close()
            self._driver.open()
        self._note_fault("reconnect", "port reopened by reconnect()")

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
                if self._camera is not None:
                    self._camera.close()
                self._closed = True
                if self._on_close is not None:
                    self._on_close()

    def __enter__(self) -> RigSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _start_up(self) -> None:
        """Zero targets before anything else, unless latched (then the chambers stay vented
        until an operator resets, and status() says why)."""
        try:
            self.zero_targets()
        except Exception:
            self.close()
            raise


def open_session(config: RigConfig | None = None, *,
                 transport_factory: TransportFactory | None = None,
                 camera_wrapper: CameraWrapper | None = None) -> RigSession:
    """Open the rig described by `config` (the simulated bench by default).

    `transport_factory(port)` and `camera_wrapper(camera)` are for fault-injection tests and
    tools (hardware.transport.FaultyTransport, hardware.camera.faults.FaultyCamera).
    """
    config = config or RigConfig()
    if config.backend == "simulated":
        from hardware.bench import SimulatedBench

        return open_bench_session(SimulatedBench.build(config), config,
                                  transport_factory=transport_factory,
                                  camera_wrapper=camera_wrapper)
    port = config.serial_port
    assert port is not None  # RigConfig's validator
    driver = RigDriver(port, config.limits, transport=(transport_factory or SerialTransport)(port))
    driver.open()
    camera: FrameSource | None = None
    tracker: MarkerTracker | None = None
    try:
        if config.camera_source is not None and config.calibration_path is not None:
            tracker = MarkerTracker(CameraCalibration.load(config.calibration_path))
            camera = open_frame_source(config.camera_source)
            camera = camera_wrapper(camera) if camera_wrapper is not None else camera
    except Exception:
        driver.close()
        raise
    provenance = {
        "backend": "serial",
        "serial_port": port,
        "camera_source": None if camera is None else str(config.camera_source),
        "software_version": software_version(),
        "firmware_version": driver.version(),
    }
    session = RigSession(config, driver, camera, tracker, _WallClock(), provenance)
    session._start_up()
    return session


def open_bench_session(bench: _Bench, config: RigConfig, *,
                       transport_factory: TransportFactory | None = None,
                       camera_wrapper: CameraWrapper | None = None) -> RigSession:
    """A session on a built simulated bench (open_session's path; tests that also need the
    bench's firmware, to inject a fault or read its state, build the bench themselves)."""
    try:
        transport = (transport_factory or SerialTransport)(bench.port)
        driver = RigDriver(bench.port, config.limits, timeout_s=config.sim_link_timeout_s,
                           transport=transport)
        driver.open()
    except Exception:
        bench.close()
        raise
    camera = camera_wrapper(bench.camera) if camera_wrapper is not None else bench.camera
    provenance = {**bench.provenance(), "firmware_version": driver.version()}
    session = RigSession(config, driver, camera, MarkerTracker(bench.calibration),
                         _BenchClock(driver, bench), provenance,
                         backbone_provider=bench.backbone_mm, on_close=bench.close)
    session._start_up()
    return session
