"""The simulated bench: plant, firmware on a pseudo-terminal, and a rendering camera.

This is the only module that builds the simulator's internals. `open_session` uses it for the
"simulated" backend and then drives it exactly like the real rig: over a serial device path
and through camera frames read by the real tracker.

Clock: the bench starts **paused** (the firmware's ticked clock, and nobody ticks), runs
ticked while a job holds the session's claim, and in real time once a claim has ended, so
a vent, a leak or a creep shows between jobs as on the real rig. Starting paused keeps a
seeded script that opens a session and claims it at once bit-identical run to run: no wall
time enters the plant before its first claim ends. (The firmware's sensor reads come from
its control loop's samples, so the driver's keepalive and status polls draw nothing from
the seeded noise streams either.)
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from hardware.camera import CameraCalibration, MarkerTracker
from hardware.camera.simulated import SimCameraConfig, SimulatedCamera
from hardware.firmware import ClockMode, FirmwareEmulator
from hardware.limits import SafetyLimits
from hardware.plant import PlantConfig, SimulatedPlant, load_plant_config
from hardware.protocol import DEFAULT_WATCHDOG_MS
from hardware.stage import LinearStage, StageConfig
from hardware.version import software_version

log = logging.getLogger(__name__)


@dataclass
class SimulatedBench:
    """Everything the simulated rig is made of; `port` is the device path the driver opens."""

    plant_config: PlantConfig
    seed: int
    plant: SimulatedPlant
    firmware: FirmwareEmulator
    camera: SimulatedCamera
    calibration: CameraCalibration
    port: str

    @classmethod
    def build(cls, config) -> SimulatedBench:
        """Build from a RigConfig: one seed, split into independent SeedSequence streams."""
        plant_config = load_plant_config(config.plant_config_path)
        firmware = build_firmware(plant_config, config.seed, config.limits)
        plant = firmware.plant
        port = firmware.start()
        try:
            camera = build_camera(plant, config.seed)
            calibration = camera.calibrate()
        except Exception:
            firmware.stop()
            raise
        log.info("simulated bench on %s (seed %d), paused until a claim ends", port,
                 config.seed)
        return cls(plant_config, config.seed, plant, firmware, camera, calibration, port)

    @property
    def ticked(self) -> bool:
        """True while time advances only by TICK (paused, or a claim is held)."""
        return self.firmware.clock_mode is ClockMode.TICKED

    def clock_s(self) -> float:
        return self.firmware.clock_s

    def hold(self) -> None:
        """A claim began: time advances only by TICK, faster than real time."""
        self.firmware.set_clock_mode(ClockMode.TICKED)

    def release(self) -> None:
        """The claim ended: the bench runs in real time until the next one."""
        self.firmware.set_clock_mode(ClockMode.REAL)

    def backbone_mm(self) -> np.ndarray:
        return self.plant.backbone_mm()

    def provenance(self) -> dict:
        return {
            "backend": "simulated",
            "seed": self.seed,
            "plant_config_hash": self.plant_config.config_hash(),
            "plant_config": self.plant_config.model_dump(mode="json"),
            "software_version": software_version(),
        }

    def close(self) -> None:
        self.firmware.stop()


def build_firmware(plant_config: PlantConfig, seed: int, limits: SafetyLimits, *,
                   watchdog_ms: int = DEFAULT_WATCHDOG_MS,
                   clock_mode: ClockMode = ClockMode.TICKED,
                   on_vent_arrival=None) -> FirmwareEmulator:
    """Plant, stage and firmware of one seed: the bench's, and the standalone emulator's."""
    plant_seed = np.random.SeedSequence(seed).spawn(2)[0]
    plant = SimulatedPlant(plant_config, plant_seed)
    return FirmwareEmulator(plant, LinearStage(StageConfig()), limits, watchdog_ms=watchdog_ms,
                            clock_mode=clock_mode, on_vent_arrival=on_vent_arrival)


def build_camera(plant: SimulatedPlant, seed: int) -> SimulatedCamera:
    """The overhead camera of `seed` (its own stream, independent of the plant's) looking at
    `plant`: the bench's, and the standalone rig's (which serves it as a snapshot URL)."""
    camera_seed = np.random.SeedSequence(seed).spawn(2)[1]
    return SimulatedCamera(plant.backbone_mm, SimCameraConfig(), camera_seed)


def plant_tracking_errors(n_poses: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Tracker error (mm, deg) against the plant's true tip pose at random pressures and stage.

    The acceptance check of the camera (mean at most 0.3 mm and 1 deg), shared by its test
    and its benchmark.
    """
    seed_plant, seed_camera, seed_inputs = np.random.SeedSequence(seed).spawn(3)
    plant = SimulatedPlant(load_plant_config(None), seed_plant)
    camera = SimulatedCamera(plant.backbone_mm, seed=seed_camera)
    tracker = MarkerTracker(camera.calibrate())
    rng = np.random.default_rng(seed_inputs)
    errors = []
    for _ in range(n_poses):
        plant.set_pressure_targets_kpa(rng.uniform(0.0, 60.0, 2))
        plant.set_stage_carriage_mm(float(rng.uniform(-5.0, 40.0)))
        plant.step(3.0)
        truth = plant.tip_pose()
        pose = tracker.track(camera.read())
        errors.append((pose.position_error_mm(truth), pose.orientation_error_deg(truth)))
    error_mm, error_deg = np.array(errors).T
    return error_mm, error_deg
