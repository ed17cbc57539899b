"""`catheter emulate`: the simulated rig as a process of its own, on a pty, in real time.

The same program as ``python -m hardware.firmware``; point the console's serial backend at
the path it prints (``CATHETER_HARDWARE_BACKEND=serial CATHETER_SERIAL_PORT=<path>``).
"""

from __future__ import annotations

import argparse

from hardware.firmware.standalone import add_arguments
from hardware.firmware.standalone import run as run_emulator


def register(parser: argparse.ArgumentParser) -> None:
    add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    return run_emulator(args)
