"""The project's exception family.

Every error raised on purpose derives from :class:`ConsoleError` and also from the builtin
it resembles, so callers can catch either. `controllers` and `server` import these from here
(imports run server -> controllers -> hardware).
"""

from __future__ import annotations


class ConsoleError(Exception):
    """Base class of every error the console raises on purpose."""


class ConfigError(ConsoleError, ValueError):
    """A configuration file or value is invalid (unknown key, out of range, wrong unit)."""


class SafetyLimitError(ConsoleError, ValueError):
    """A command would exceed the configured safety limits; nothing was sent."""


class ProtocolError(ConsoleError, ValueError):
    """A serial line is malformed, garbled, truncated or fails its checksum."""


class DeviceError(ConsoleError, RuntimeError):
    """The device answered with an error reply or is in a state that forbids the command."""


class StageNotHomedError(DeviceError):
    """An absolute stage move was asked for before the stage homed."""


class StageBusyError(DeviceError):
    """The stage is homing and cannot take another motion command."""


class SensorFaultError(DeviceError):
    """A chamber's pressure sensor cannot be read (ERR 10); the firmware vents and latches."""


class DeviceTimeoutError(ConsoleError, TimeoutError):
    """The device did not answer before the deadline (after the configured retries)."""


class DeviceConnectionError(ConsoleError, ConnectionError):
    """The serial port or camera cannot be opened or was lost."""


class CameraUnavailableError(DeviceConnectionError):
    """The session has no camera (a serial rig configured without one): no pose to measure."""


class FirmwareRestartedError(DeviceConnectionError):
    """The firmware's clock went back: it restarted (reset, brown-out, port reopened), so its
    targets are zero, its valves open and its stage unhomed, whatever the host last sent."""


class MarkerNotFoundError(ConsoleError, RuntimeError):
    """A tracking marker is not visible in the camera frame."""


class RigBusyError(ConsoleError, RuntimeError):
    """Another client holds the rig; only one may command it at a time."""


class EStopLatchedError(ConsoleError, RuntimeError):
    """The emergency stop is latched; it must be reset before the rig moves again."""


class DatasetError(ConsoleError, ValueError):
    """A dataset or CSV file is malformed or inconsistent with its manifest."""


class ModelArtifactError(ConsoleError, ValueError):
    """A saved model is corrupt, incomplete or does not match what was asked for."""


class TrainingDivergedError(ConsoleError, RuntimeError):
    """A model's training loss, validation loss or weights became NaN or inf (usually a
    learning rate too large)."""


class UnreachableTargetError(ConsoleError, ValueError):
    """A target lies outside the reachable workspace.

    ``nearest`` holds the nearest reachable point (same units as the target) when known.
    """

    def __init__(self, message: str, nearest: tuple[float, ...] | None = None) -> None:
        super().__init__(message)
        self.nearest = nearest


class NotFittedError(ConsoleError, RuntimeError):
    """A model or estimator was used before `fit()`."""
