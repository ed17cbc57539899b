"""The rig's firmware, emulated: the command logic (`emulator`) and its pty (`serving`).

``python -m hardware.firmware`` (or ``catheter emulate``) runs it as a standalone rig in real
time; see ``hardware.firmware.standalone``.
"""

from hardware.firmware.emulator import (
    ClockMode,
    FirmwareEmulator,
    Plant,
    PumpFaultError,
    TickRefusedError,
)
from hardware.firmware.serving import OVERLONG_REPLY, LineReader, PtyServer

__all__ = [
    "OVERLONG_REPLY",
    "ClockMode",
    "FirmwareEmulator",
    "LineReader",
    "Plant",
    "PtyServer",
    "PumpFaultError",
    "TickRefusedError",
]
