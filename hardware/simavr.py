"""The firmware in simavr: build the Uno firmware and its harness, run them, inject faults.

The harness (hardware/uno/harness, built by ``make firmware harness``) runs the AVR
firmware's ELF in simavr on a simulated board, paced to wall time, and serves the UART on a
pseudo-terminal that a host opens exactly as it opens an Uno's /dev/ttyACM0. Its stdin takes
control lines that inject what a bench sees (a reset, a dead pressure sensor, a hung control
loop) and read the simulated board; each is answered by one line starting with ``@``.

`SimulatedUno` starts and drives one harness; `LineLink` exchanges raw protocol lines with
it (tests need byte-level access the driver hides on purpose).
"""

from __future__ import annotations

import logging
import queue
import shutil
import subprocess
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import serial

from hardware.errors import (
    ConfigError,
    ConsoleError,
    DeviceConnectionError,
    DeviceError,
    DeviceTimeoutError,
)
from hardware.plant.config import PlantConfig, load_plant_config
from hardware.protocol import MAX_REQUEST_BYTES, Reply, encode_frame, next_seq
from hardware.stage import StageConfig

log = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parents[1]
BUILD_DIR = REPO_ROOT / "build" / "uno"
FIRMWARE_ELF = BUILD_DIR / "catheter-uno.elf"
HARNESS = BUILD_DIR / "uno-harness"
FIRMWARE_STEPS_PER_MM = 400.0  # hardware/uno/rig.h, RIG_STAGE_STEPS_PER_MM
_TOOLS = ("make", "cc", "avr-gcc", "avr-objcopy")
_HEADERS = ("/usr/include/simavr/sim_avr.h", "/usr/include/simavr/parts/uart_pty.h",
            "/usr/lib/avr/include/avr/io.h", "/usr/include/libelf.h")
_PACKAGES = "gcc-avr avr-libc simavr libsimavr-dev libelf-dev"


class FirmwareBuildError(ConsoleError, RuntimeError):
    """`make firmware harness` failed; the message carries make's output."""


def missing_toolchain() -> str | None:
    """What is missing to build and run the firmware in simavr, or None when all is there."""
    missing = [tool for tool in _TOOLS if shutil.which(tool) is None]
    missing += [header for header in _HEADERS if not Path(header).exists()]
    if not missing:
        return None
    return f"{', '.join(missing)} (Debian packages: {_PACKAGES})"


def build(timeout_s: float = 600.0) -> tuple[Path, Path]:
    """Build the firmware ELF and the harness with make; returns their paths."""
    reason = missing_toolchain()
    if reason:
        raise FirmwareBuildError(f"cannot build the firmware in simavr: missing {reason}")
    result = subprocess.run(["make", "-s", "firmware", "harness"], cwd=REPO_ROOT,
                            capture_output=True, text=True, timeout=timeout_s, check=False)
    if result.returncode != 0:
        raise FirmwareBuildError(f"make firmware harness failed:\n{result.stdout}{result.stderr}")
    return FIRMWARE_ELF, HARNESS


@dataclass(frozen=True, slots=True)
class BoardState:
    """The simulated board as the harness's ``state`` line reports it."""

    time_s: float  # simulated time since the harness started (resets do not restart it)
    pressures_kpa: tuple[float, float]  # true chamber pressures
    valves_open: tuple[bool, bool]
    drivers_enabled: bool
    motor_mm: float  # world frame, 0 at the home switch
    carriage_mm: float
    switch_pressed: bool
    pump_steps: tuple[int, int]
    resets: int  # MCU resets: injected ones and the hardware watchdog's
    lag_ms: float  # the most simulated time has run behind wall time
    dropped_bytes: int

    @classmethod
    def parse(cls, line: str) -> BoardState:
        fields = dict(item.split("=", 1) for item in line.split()[1:])
        try:
            return cls(
                float(fields["t_s"]), (float(fields["p1_kpa"]), float(fields["p2_kpa"])),
                (fields["valve1_open"] == "1", fields["valve2_open"] == "1"),
                fields["drivers"] == "1", float(fields["motor_mm"]),
                float(fields["carriage_mm"]), fields["switch"] == "1",
                (int(fields["pump1_steps"]), int(fields["pump2_steps"])),
                int(fields["resets"]), float(fields["lag_ms"]), int(fields["dropped"]))
        except (KeyError, ValueError) as e:
            raise DeviceConnectionError(f"unreadable harness state line {line!r}") from e


class SimulatedUno:
    """One harness process: the firmware in simavr on a simulated board.

    The chamber physics (leak, vent time constant, sensor noise) and the stage's backlash and
    power-on position come from the plant and stage configs, so the board matches the Python
    plant; the firmware's own figures (PID gains, steps per mm) are compiled in.
    """

    def __init__(self, elf: Path = FIRMWARE_ELF, harness: Path = HARNESS,
                 plant_config: PlantConfig | None = None,
                 stage_config: StageConfig | None = None, seed: int = 0,
                 trace_path: Path | None = None, pty_file: Path | None = None) -> None:
        plant = plant_config or load_plant_config()
        stage = stage_config or StageConfig()
        if stage.steps_per_mm != FIRMWARE_STEPS_PER_MM:
            raise ConfigError(f"the firmware is built for {FIRMWARE_STEPS_PER_MM:g} steps/mm, "
                              f"the stage config says {stage.steps_per_mm:g}")
        self.args = [
            str(harness), str(elf), "--seed", str(int(seed)),
            "--leak-per-s", repr(plant.pump.leak_per_s),
            "--vent-time-constant-s", repr(plant.pump.vent_time_constant_s),
            "--noise-kpa", repr(plant.sensor.noise_sigma_kpa),
            "--backlash-mm", repr(stage.backlash_mm),
            "--stage-start-mm", repr(stage.power_on_mm),
        ]
        if trace_path is not None:
            self.args += ["--trace", str(trace_path)]
        if pty_file is not None:
            self.args += ["--pty-file", str(pty_file)]
        self.port: str | None = None
        self._process: subprocess.Popen[str] | None = None
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._control_lock = threading.Lock()

    # ----------------------------------------------------------------- lifetime
    def start(self, timeout_s: float = 10.0) -> str:
        """Start the harness; returns the pty path the host opens."""
        if self._process is not None:
            raise DeviceConnectionError("harness already started")
        self._process = subprocess.Popen(self.args, stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, text=True, bufsize=1)
        threading.Thread(target=self._read_stdout, name="uno-harness stdout",
                         daemon=True).start()
        self.port = self._answer(timeout_s, "start").split()[1]
        log.info("firmware in simavr serving %s", self.port)
        return self.port

    def stop(self) -> None:
        """Stop the harness (the pty goes away with it)."""
        process, self._process = self._process, None
        if process is None:
            return
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        if process.stdin:
            process.stdin.close()

    def __enter__(self) -> SimulatedUno:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ----------------------------------------------------------------- control input
    def command(self, line: str, timeout_s: float = 5.0) -> str:
        """Send one control line; returns the harness's ``@`` answer."""
        with self._control_lock:
            process = self._process
            if process is None or process.stdin is None or process.poll() is not None:
                raise DeviceConnectionError("the harness is not running")
            process.stdin.write(line + "\n")
            process.stdin.flush()
            answer = self._answer(timeout_s, line)
        if answer.startswith("@error"):
            raise DeviceConnectionError(f"harness refused {line!r}: {answer}")
        return answer

    def reset(self) -> None:
        """A reset or brown-out: the MCU restarts; EEPROM, plant and stage stay."""
        self.command("reset")

    def fail_sensor(self, chamber: int, failed: bool = True) -> None:
        """Chamber `chamber` (1-based)'s sensor output reads 0 V (open wire), or works again."""
        self.command(f"sensor {int(chamber)} {'fail' if failed else 'ok'}")

    def stick_switch(self, pressed: bool | None) -> None:
        """The home switch stuck pressed (a broken wire reads pressed) or open; None frees it."""
        self.command(f"switch {'free' if pressed is None else 'pressed' if pressed else 'open'}")

    def hang(self) -> None:
        """Stop the control loop's timer, as a firmware hang would."""
        self.command("hang")

    def state(self) -> BoardState:
        return BoardState.parse(self.command("state"))

    def loop_stats(self) -> dict[str, float]:
        """Control-loop timing from the loop pin: period mean/min/max/std, busy max (us)."""
        answer = self.command("stats")
        return {k: float(v) for k, v in (item.split("=", 1) for item in answer.split()[1:])}

    def wait_simulated(self, duration_s: float, keepalive: LineLink | None = None,
                       poll_s: float = 0.05, keepalive_s: float = 0.25) -> BoardState:
        """Block until `duration_s` of simulated time has passed (the host may run slower
        than real time). Reading the board sends nothing on the serial line; with
        `keepalive` a STATUS goes out every `keepalive_s` so the link watchdog stays fed."""
        end_s = self.state().time_s + duration_s
        next_keepalive = time.monotonic()
        while (state := self.state()).time_s < end_s:
            if keepalive is not None and time.monotonic() >= next_keepalive:
                keepalive.values("STATUS")
                next_keepalive = time.monotonic() + keepalive_s
            time.sleep(poll_s)
        return state

    # ----------------------------------------------------------------- internals
    def _read_stdout(self) -> None:
        process = self._process
        if process is None or process.stdout is None:
            return
        for line in process.stdout:
            line = line.rstrip("\n")
            if line.startswith("@"):
                self._lines.put(line)
            else:
                log.debug("harness: %s", line)
        self._lines.put(None)

    def _answer(self, timeout_s: float, what: str) -> str:
        try:
            line = self._lines.get(timeout=timeout_s)
        except queue.Empty as e:
            raise DeviceTimeoutError(f"harness did not answer {what!r} in {timeout_s} s") from e
        if line is None or line.startswith("@crashed"):
            self._lines.put(None)
            raise DeviceConnectionError(f"harness ended while answering {what!r}: {line}")
        return line


class LineLink:
    """Raw request/reply lines over the harness's pty, framed by hardware.protocol."""

    def __init__(self, port: str, timeout_s: float = 2.0) -> None:
        self.serial = serial.Serial(port, 115200, timeout=timeout_s)
        self.timeout_s = timeout_s
        self.seq = 0

    def close(self) -> None:
        self.serial.close()

    def send_bytes(self, data: bytes) -> bytes:
        """Write raw bytes; returns the next reply line (raises on a timeout)."""
        self.serial.write(data)
        return self.read_line()

    def read_line(self) -> bytes:
        line = self.serial.readline()
        if not line.endswith(b"\n"):
            raise DeviceTimeoutError(f"no reply line within {self.timeout_s} s (got {line!r})")
        return line

    def request_line(self, verb: str, *args: str) -> bytes:
        """The next request's line (new seq), as the driver frames it."""
        self.seq = next_seq(self.seq)
        return encode_frame(self.seq, (verb, *args), MAX_REQUEST_BYTES)

    def ask(self, verb: str, *args: str) -> Reply:
        """One exchange; the reply decoded (ERR replies are returned, not raised)."""
        return Reply.decode(self.send_bytes(self.request_line(verb, *args)))

    def values(self, verb: str, *args: str) -> Sequence[str]:
        """The values of an OK reply; DeviceError names any other answer."""
        reply = self.ask(verb, *args)
        if not reply.ok:
            raise DeviceError(f"{verb} answered ERR {reply.code}: {reply.message}")
        return reply.values
