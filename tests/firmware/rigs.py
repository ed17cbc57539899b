"""One adapter, two firmwares: the emulator on a pty in real time, and the firmware in simavr.

The conformance suite (tests/firmware/test_conformance_*.py) talks to both through the
serial line only (`LineLink`, or the project's `RigDriver` on `rig.port`); what a bench does
to the board from outside goes through this adapter: a reset (the harness's ``reset``, the
emulator's ``power_cycle()``), a dead pressure sensor, the board's own view of valves,
chambers and carriage, and waiting on the firmware's clock without a byte on the line.

Where the two firmwares answer differently by design, the adapter names the difference
(`Rig.firmware_id_prefix`, `Rig.tick_message`) and docs/protocol.md, "Where the two
firmwares differ", says which behaviour is right.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from pathlib import Path

from hardware.firmware import ClockMode, FirmwareEmulator
from hardware.limits import SafetyLimits
from hardware.plant import SimulatedPlant
from hardware.plant.config import load_plant_config
from hardware.simavr import LineLink, SimulatedUno
from hardware.stage import HOME_SWITCH_MM, LinearStage, StageConfig

KEEPALIVE_S = 0.25  # a STATUS this often while a test waits with a keepalive
POLL_S = 0.02


class Rig(ABC):
    """What a test does to a rig besides talking to it over its pty."""

    kind: str
    firmware_id_prefix: str
    tick_message: str  # TICK is answered ERR 3 by both, in words of their own
    port: str

    def link(self) -> LineLink:
        """A new raw line link on the rig's pty (the caller closes it)."""
        return LineLink(self.port)

    @abstractmethod
    def reset(self) -> None:
        """A reset or brown-out mid-session: the board restarts, the latch record stays."""

    @abstractmethod
    def fail_sensor(self, chamber: int, failed: bool = True) -> None:
        """Chamber `chamber`'s (1-based) pressure sensor stops answering, or answers again."""

    @abstractmethod
    def clock_s(self) -> float:
        """The rig's own time in s (sends nothing on the serial line)."""

    @abstractmethod
    def valves_open(self) -> tuple[bool, bool]:
        """Both vent valves on the board, True = open (sends nothing on the line)."""

    @abstractmethod
    def true_pressures_kpa(self) -> tuple[float, float]:
        """The chambers' true pressures in kPa, without sensor noise."""

    @abstractmethod
    def carriage_mm(self) -> float:
        """The carriage in the world frame, mm (0 at the home switch)."""

    @abstractmethod
    def switch_pressed(self) -> bool:
        """Whether the home switch reads pressed."""

    @abstractmethod
    def internal_fault(self) -> str:
        """Make the firmware answer the next requests ERR 9 INTERNAL; the message it will
        give. A difference: the emulator's cause is an injected pump fault (one PSET), the
        real firmware's a stalled control loop (every verb but VENT, until its hardware
        watchdog resets the board 250 ms later)."""

    @abstractmethod
    def stop(self) -> None:
        """Stop the rig; its pty goes away."""

    def wait(self, duration_s: float, keepalive: LineLink | None = None,
             keepalive_verb: str = "STATUS") -> list[tuple[float, float, float]]:
        """Let `duration_s` pass on the rig's clock (a slow host makes it longer in wall
        time, never shorter); with `keepalive`, a `keepalive_verb` request every KEEPALIVE_S
        feeds the link watchdog. Returns the true chamber pressures sampled on the way:
        (clock_s, p1_kpa, p2_kpa)."""
        start_s = self.clock_s()
        samples = []
        next_keepalive = time.monotonic()
        while (now_s := self.clock_s()) < start_s + duration_s:
            samples.append((now_s - start_s, *self.true_pressures_kpa()))
            if keepalive is not None and time.monotonic() >= next_keepalive:
                keepalive.ask(keepalive_verb)
                next_keepalive = time.monotonic() + KEEPALIVE_S
            time.sleep(POLL_S)
        return samples


class EmulatorRig(Rig):
    """The Python emulator (hardware.firmware) with the bench's plant, on its own pty, in
    the real clock: plant and stage advance with wall time, as the standalone rig's."""

    kind = "emulator"
    firmware_id_prefix = "catheter-sim-fw-"
    tick_message = "TICK needs the ticked clock (this emulator runs in real time)"

    def __init__(self, stage: StageConfig | None = None, seed: int = 0) -> None:
        self.firmware = FirmwareEmulator(SimulatedPlant(load_plant_config(), seed),
                                         LinearStage(stage or StageConfig()), SafetyLimits(),
                                         clock_mode=ClockMode.REAL)
        self.port = self.firmware.start()

    def reset(self) -> None:
        self.firmware.power_cycle()

    def fail_sensor(self, chamber: int, failed: bool = True) -> None:
        if failed:
            self.firmware.fail_sensor(chamber)
        else:
            self.firmware.restore_sensor(chamber)

    def clock_s(self) -> float:
        return self.firmware.clock_s

    def valves_open(self) -> tuple[bool, bool]:
        vented = self.firmware.vented
        return vented, vented

    def true_pressures_kpa(self) -> tuple[float, float]:
        p1, p2 = self.firmware.plant.true_pressures_kpa()
        return float(p1), float(p2)

    def carriage_mm(self) -> float:
        return self.firmware.stage.carriage_mm

    def switch_pressed(self) -> bool:
        return self.carriage_mm() <= HOME_SWITCH_MM

    def internal_fault(self) -> str:
        self.firmware.inject_pump_fault(message="chamber 1 pump stalled")
        return "pump fault: chamber 1 pump stalled"

    def stop(self) -> None:
        self.firmware.stop()


class UnoRig(Rig):
    """The AVR firmware in simavr on the harness's simulated board (hardware.simavr)."""

    kind = "uno"
    firmware_id_prefix = "catheter-uno-fw-"
    tick_message = "unknown command TICK"

    def __init__(self, build: tuple[Path, Path], directory: Path,
                 stage: StageConfig | None = None, seed: int = 0) -> None:
        elf, harness = build
        self.board = SimulatedUno(elf, harness, stage_config=stage, seed=seed,
                                  pty_file=directory / "uno.pty")
        self.port = self.board.start()

    def reset(self) -> None:
        self.board.reset()

    def fail_sensor(self, chamber: int, failed: bool = True) -> None:
        self.board.fail_sensor(chamber, failed)

    def clock_s(self) -> float:
        return self.board.state().time_s

    def valves_open(self) -> tuple[bool, bool]:
        return self.board.state().valves_open

    def true_pressures_kpa(self) -> tuple[float, float]:
        return self.board.state().pressures_kpa

    def carriage_mm(self) -> float:
        return self.board.state().carriage_mm

    def switch_pressed(self) -> bool:
        return self.board.state().switch_pressed

    def internal_fault(self) -> str:
        self.board.hang()  # answered once the stall guard has tripped
        return "control loop stalled"

    def stop(self) -> None:
        self.board.stop()


RIG_KINDS = ("emulator", "uno")


def settle(link: LineLink, timeout_s: float = 30.0) -> tuple[str, ...]:
    """SREAD until the stage stops (each SREAD also feeds the link watchdog)."""
    deadline = time.monotonic() + timeout_s
    while (sread := tuple(link.values("SREAD")))[2] == "1":
        assert time.monotonic() < deadline, "the stage never stopped"
        time.sleep(POLL_S)
    return sread


def home(link: LineLink) -> None:
    """Home the stage and wait until it has (at the switch, counter zeroed)."""
    assert link.values("HOME") == ()
    assert settle(link) == ("0.0000", "0.0000", "0", "1")


Scenario = Callable[[Rig, LineLink], None]


def on_both(rigs: Sequence[Rig], scenario: Scenario) -> None:
    """Run `scenario` on every rig at once, one thread each (a scenario that waits seconds
    for the watchdog or the pressure loop then costs its time once, not once per rig).
    Failures come back together, each noted with its rig."""
    failures: list[BaseException] = []

    def run(rig: Rig) -> None:
        link = rig.link()
        try:
            scenario(rig, link)
        except BaseException as e:  # collected: a thread's failure must fail the test
            e.add_note(f"(on the {rig.kind})")
            failures.append(e)
        finally:
            link.close()

    threads = [threading.Thread(target=run, args=(rig,), name=f"scenario {rig.kind}")
               for rig in rigs]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if failures:
        raise ExceptionGroup("the scenario failed " + ", ".join(
            note for e in failures for note in e.__notes__), failures)
