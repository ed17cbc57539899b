"""The simulated rig as a process of its own: ``python -m hardware.firmware`` (or
``catheter emulate``).

Plant, stage and firmware of one seed serve one pty in real time (no TICK), with the
watchdog, until SIGTERM or Ctrl-C. The console's serial backend opens it as it opens an Uno
(``CATHETER_HARDWARE_BACKEND=serial``, ``CATHETER_SERIAL_PORT=<the printed path>``), so the
rig outlives a console that crashes, and the watchdog can be seen to act.

With ``--camera-port`` the rig's simulated overhead camera is served as an IP camera's
snapshot URL (``http://127.0.0.1:<port>/snapshot.jpg``, one fresh JPEG per GET), and
``--calibration-out`` writes its calibration JSON: the console reads it with
``CATHETER_CAMERA_SOURCE=<the URL>`` and ``CATHETER_CALIBRATION_PATH=<the file>``, as it
would read a lab's network camera. stdout says ``<pty path>`` on its first line and, with a
camera, ``camera <url>`` on the second.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import sys
import threading
from pathlib import Path
from typing import TextIO

from hardware.bench import build_camera, build_firmware
from hardware.camera.snapshot_server import SnapshotServer
from hardware.errors import ConfigError, ConsoleError
from hardware.firmware.emulator import ClockMode
from hardware.limits import SafetyLimits
from hardware.plant import load_plant_config
from hardware.protocol import DEFAULT_WATCHDOG_MS

log = logging.getLogger(__name__)

READER_SWITCH_INTERVAL_S = 0.001


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=0, help="seed of the plant (default 0)")
    parser.add_argument("--plant-config", type=Path, default=None,
                        help="plant config JSON (default: the packaged one)")
    parser.add_argument("--watchdog-ms", type=int, default=DEFAULT_WATCHDOG_MS,
                        help=f"watchdog timeout in ms (default {DEFAULT_WATCHDOG_MS})")
    parser.add_argument("--port-file", type=Path, default=None,
                        help="also write the pty's path to this file (removed on exit)")
    parser.add_argument("--vent-log", type=Path, default=None,
                        help="append the time.monotonic() arrival of every VENT line, one a "
                             "line (for the e-stop latency benchmark)")
    parser.add_argument("--camera-port", type=int, default=None,
                        help="serve the simulated camera at http://127.0.0.1:PORT/snapshot.jpg "
                             "(0: a free port; the URL is printed); default: no camera")
    parser.add_argument("--calibration-out", type=Path, default=None,
                        help="write the camera's calibration JSON here (needs --camera-port)")


def run(args: argparse.Namespace) -> int:
    """Serve until SIGTERM or SIGINT; prints the pty's path first (and the camera's URL)."""
    if args.calibration_out is not None and args.camera_port is None:
        raise ConfigError("--calibration-out needs --camera-port (no camera, no calibration)")
    # The reader thread that hears a VENT competes for the GIL with the plant's timer and
    # the camera's renders: a short switch interval lets it in sooner (Python's is 5 ms).
    sys.setswitchinterval(READER_SWITCH_INTERVAL_S)
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    with contextlib.ExitStack() as stack:
        vent_log: TextIO | None = None
        if args.vent_log is not None:
            vent_log = stack.enter_context(args.vent_log.open("a", encoding="ascii"))
        firmware = build_firmware(
            load_plant_config(args.plant_config), args.seed, SafetyLimits(),
            watchdog_ms=args.watchdog_ms, clock_mode=ClockMode.REAL,
            on_vent_arrival=None if vent_log is None else _line_writer(vent_log))
        camera_url = None
        if args.camera_port is not None:
            camera = build_camera(firmware.plant, args.seed)
            if args.calibration_out is not None:
                camera.calibrate().save(args.calibration_out)
            snapshots = SnapshotServer(camera, port=args.camera_port)
            camera_url = snapshots.start()
            stack.callback(snapshots.stop)
        path = firmware.start()
        stack.callback(firmware.stop)
        if args.port_file is not None:
            _write_atomically(args.port_file, path + "\n")
            stack.callback(args.port_file.unlink, missing_ok=True)
        print(path, flush=True)
        if camera_url is not None:
            print(f"camera {camera_url}", flush=True)
        log.info("standalone rig on %s (seed %d, watchdog %d ms); SIGTERM or Ctrl-C stops it",
                 path, args.seed, args.watchdog_ms)
        stop.wait()
        log.info("stopping the standalone rig")
    return 0


def _line_writer(stream: TextIO):
    def write(monotonic_s: float) -> None:
        stream.write(f"{monotonic_s:.6f}\n")
        stream.flush()

    return write


def _write_atomically(path: Path, text: str) -> None:
    """A reader polling for the file never sees it half written."""
    partial = path.with_name(path.name + ".partial")
    partial.write_text(text, encoding="ascii")
    os.replace(partial, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hardware.firmware",
                                     description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return run(args)
    except ConsoleError as e:
        print(f"python -m hardware.firmware: error: {e}", file=sys.stderr)
        return 2
