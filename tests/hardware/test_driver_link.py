"""The driver with several threads: a VENT that never waits for a running exchange, replies
routed by seq whoever reads them, the keepalive, restart detection, recovered-fault reports."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterator

import pytest

from hardware.driver import RigDriver
from hardware.errors import (
    DeviceConnectionError,
    DeviceTimeoutError,
    FirmwareRestartedError,
    ProtocolError,
    SensorFaultError,
)
from hardware.firmware import FirmwareEmulator
from hardware.limits import SafetyLimits
from hardware.link import Link, UnreadableRequestError
from hardware.protocol import LatchReason, Reply, Request, encode_frame
from hardware.stage import LinearStage, StageConfig
from hardware.transport import PORT_LOST, ReplayTransport, Transport
from tests.hardware.test_driver import HANDSHAKE
from tests.hardware.test_firmware import FakePlant
from tests.hardware.test_firmware_safety import SlowPlant


class Recording(FirmwareEmulator):
    """Notes every line's verb and arrival time."""

    def __init__(self, plant: FakePlant, watchdog_ms: int = 2000) -> None:
        super().__init__(plant, LinearStage(StageConfig()), SafetyLimits(),
                         watchdog_ms=watchdog_ms)
        self.arrivals: list[tuple[float, str]] = []

    def receive(self, line: bytes) -> bytes | None:
        self.arrivals.append((time.monotonic(), line.decode().split(" ")[1].split("*")[0]))
        return super().receive(line)


def serve(firmware: FirmwareEmulator) -> Iterator[tuple[FirmwareEmulator, RigDriver]]:
    path = firmware.start()
    driver = RigDriver(path, SafetyLimits(), timeout_s=2.0)
    try:
        driver.open()
        yield firmware, driver
    finally:
        driver.close()
        firmware.stop()


@pytest.fixture
def slow() -> Iterator[tuple[FirmwareEmulator, RigDriver]]:
    """A firmware whose TICK 1000 takes about a second of wall time."""
    yield from serve(Recording(SlowPlant()))


def test_a_vent_goes_out_and_returns_while_another_thread_is_inside_a_long_tick(
        slow: tuple[Recording, RigDriver]) -> None:
    firmware, driver = slow
    driver.set_pressures_kpa([30.0, 30.0])
    tick_done: list[float] = []
    ticking = threading.Thread(
        target=lambda: (driver.advance_sim_time_s(2.0), tick_done.append(time.monotonic())))
    ticking.start()
    while not any(verb == "TICK" for _, verb in firmware.arrivals):
        time.sleep(0.005)
    time.sleep(0.2)  # well inside the first TICK (about 1 s of wall time)
    called = time.monotonic()
    driver.vent()
    returned = time.monotonic()
    ticking.join()
    arrived = firmware.vent_arrivals_monotonic[0]
    assert firmware.latch_reason is LatchReason.ESTOP
    assert not tick_done or returned < tick_done[0]  # it did not wait for the TICKs
    assert tick_done[0] - returned > 0.5
    assert arrived - called < 0.25 and returned - called < 0.5  # generous: ~1 ms unloaded
    assert driver.status().time_s == 2.0  # the TICK thread got its own replies


def test_send_vent_writes_before_it_returns_and_blocks_on_nothing() -> None:
    for firmware, driver in serve(Recording(FakePlant())):
        driver.set_pressures_kpa([30.0, 30.0])
        confirm = driver.send_vent()  # what an event loop calls: the line is out now
        deadline = time.monotonic() + 2.0
        while not firmware.vent_arrivals_monotonic and time.monotonic() < deadline:
            time.sleep(0.001)
        assert firmware.vent_arrivals_monotonic  # arrived before anyone waited for a reply
        confirm()
        assert firmware.latch_reason is LatchReason.ESTOP
        driver.reset_estop()
        # another thread is writing a line this very instant: nothing waits, the
        # confirmation sends it
        with driver._link.write_lock:
            started = time.monotonic()
            confirm = driver.send_vent()
            assert time.monotonic() - started < 0.1
        assert len(firmware.vent_arrivals_monotonic) == 1
        confirm()
        assert len(firmware.vent_arrivals_monotonic) == 2
        assert firmware.latch_reason is LatchReason.ESTOP


def test_the_keepalive_keeps_an_energised_rig_from_its_watchdog() -> None:
    for firmware, driver in serve(Recording(FakePlant(), watchdog_ms=200)):
        driver.set_pressures_kpa([20.0, 20.0])
        time.sleep(1.0)  # no call from us: only the keepalive speaks
        assert not firmware.estop_latched
        times = [t for t, verb in firmware.arrivals if verb == "STATUS"]
        assert len(times) >= 8  # every ~50 ms (watchdog_ms / 4)
        gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
        assert max(gaps) < 0.2


def test_the_keepalive_never_queues_behind_a_long_exchange_and_stops_on_close(
        slow: tuple[Recording, RigDriver]) -> None:
    firmware, driver = slow
    driver.set_pressures_kpa([10.0, 10.0])
    time.sleep(0.7)  # idle: keepalive STATUS lines (every 500 ms)
    assert any(verb == "STATUS" for _, verb in firmware.arrivals)
    started = time.monotonic()
    driver.advance_sim_time_s(1.0)  # ~1 s of wall time under the exchange lock
    ended = time.monotonic()
    during = [v for t, v in firmware.arrivals if started < t < ended and v != "TICK"]
    assert during == []  # it neither wrote meanwhile nor piled up to write right after
    just_after = [v for t, v in firmware.arrivals if ended <= t < ended + 0.3]
    assert just_after == []
    driver.close()
    count = len(firmware.arrivals)
    time.sleep(1.2)
    assert len(firmware.arrivals) == count
    assert not any(t.name == f"keepalive {driver.port}" for t in threading.enumerate())


def test_a_firmware_restart_is_reported_once_by_status_and_by_tick() -> None:
    for firmware, driver in serve(Recording(FakePlant())):
        driver.advance_sim_time_s(1.5)
        assert driver.status().time_s == 1.5
        firmware.power_cycle()
        with pytest.raises(FirmwareRestartedError, match="clock went back from 1.500 s to 0.000"):
            driver.status()
        assert driver.status().time_s == 0.0  # reported once; the new clock is the baseline
        driver.advance_sim_time_s(0.5)
        firmware.power_cycle()
        with pytest.raises(FirmwareRestartedError, match="restarted"):
            driver.advance_sim_time_s(0.1)


def test_a_restart_the_keepalive_saw_stops_the_next_command_before_it_is_sent() -> None:
    for firmware, driver in serve(Recording(FakePlant(), watchdog_ms=200)):
        driver.advance_sim_time_s(1.0)
        driver.status()
        firmware.power_cycle()
        time.sleep(0.3)  # a keepalive STATUS sees the clock go back
        with pytest.raises(FirmwareRestartedError, match="restarted"):
            driver.set_pressures_kpa([30.0, 30.0])
        assert firmware.targets_kpa == (0.0, 0.0)  # the PSET never went out
        driver.set_pressures_kpa([5.0, 5.0])  # once only
        assert firmware.targets_kpa == (5.0, 5.0)


def test_reopening_the_driver_starts_the_clock_comparison_afresh() -> None:
    for firmware, driver in serve(Recording(FakePlant())):
        driver.advance_sim_time_s(2.0)
        driver.status()
        firmware.power_cycle()
        driver.close()
        driver.open()
        assert driver.status().time_s == 0.0


# ----------------------------------------------------------------- recovered-fault reports
@pytest.mark.parametrize(
    ("reply", "kind"),
    [(None, "timeout"), (b"2 OK*00\n", "garbled"), (PORT_LOST, "reconnect")],
)
def test_recovered_faults_are_reported(reply: object, kind: str) -> None:
    heard: list[tuple[str, str]] = []
    transport = ReplayTransport([*HANDSHAKE, ("PREAD", reply), ("PREAD", "OK 1.000 2.000")])
    driver = RigDriver("replay", SafetyLimits(), timeout_s=0.05, transport=transport,
                       on_fault=lambda k, m: heard.append((k, m)))
    driver.open()
    try:
        driver.read_pressures_kpa()
    finally:
        driver.close()
    assert [k for k, _ in heard] == [kind]
    assert "PREAD" in heard[0][1]


def test_a_failed_exchange_reports_nothing_as_recovered() -> None:
    heard: list[str] = []
    transport = ReplayTransport([*HANDSHAKE, *[("PREAD", None)] * 3])
    driver = RigDriver("replay", SafetyLimits(), timeout_s=0.05, transport=transport,
                       on_fault=lambda k, m: heard.append(k))
    driver.open()
    try:
        with pytest.raises(DeviceTimeoutError):
            driver.read_pressures_kpa()
    finally:
        driver.close()
    assert heard == []


def test_sensor_fault_replies_raise_sensor_fault_error() -> None:
    transport = ReplayTransport([*HANDSHAKE,
                                 ("PREAD", "ERR 10 pressure sensor of chamber 2 not answering")])
    driver = RigDriver("replay", SafetyLimits(), timeout_s=0.05, transport=transport)
    driver.open()
    try:
        with pytest.raises(SensorFaultError, match="SENSOR_FAULT.*chamber 2 not answering"):
            driver.read_pressures_kpa()
    finally:
        driver.close()


def test_a_vent_on_a_lost_port_raises_at_once_without_reopening() -> None:
    transport = ReplayTransport([*HANDSHAKE, ("VENT", PORT_LOST)])
    driver = RigDriver("replay", SafetyLimits(), timeout_s=0.05, transport=transport)
    driver.open()
    try:
        with pytest.raises(DeviceConnectionError, match="VENT not sent, port lost"):
            driver.vent()
        assert transport.opens == 1
    finally:
        driver.close()


# ----------------------------------------------------------------- the link alone
class QueueTransport(Transport):
    """Lines pushed by the test arrive; reads block until one does."""

    def __init__(self) -> None:
        super().__init__("queue")
        self.incoming: queue.Queue[bytes | Exception] = queue.Queue()
        self.written: list[bytes] = []

    @property
    def is_open(self) -> bool:
        return True

    def open(self) -> None:
        """Always open."""

    def close(self) -> None:
        """Nothing to release."""

    def _write(self, data: bytes) -> None:
        self.written.append(data)

    def _read_chunk(self, deadline: float) -> bytes:
        try:
            item = self.incoming.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            return b""
        if isinstance(item, Exception):
            raise item
        return item


def reply(seq: int, *words: str) -> bytes:
    return encode_frame(seq, ("OK", *words))


def waiter(link: Link, seq: int, results: dict, timeout_s: float = 2.0) -> threading.Thread:
    def run() -> None:
        try:
            results[seq] = link.await_reply(seq, time.monotonic() + timeout_s)
        except Exception as e:
            results[seq] = e

    thread = threading.Thread(target=run)
    thread.start()
    return thread


def two_sent(first_verb: str) -> tuple[QueueTransport, Link, Request, Request]:
    """A link with two requests written, `first_verb` then a VENT, both waiting."""
    transport = QueueTransport()
    link = Link(transport, "queue")
    first, vent = link.new_request(first_verb), link.new_request("VENT")
    link.send(first.encode(), first.seq)
    link.send(vent.encode(), vent.seq)
    return transport, link, first, vent


def test_each_waiter_gets_its_own_reply_whichever_thread_read_it() -> None:
    transport, link, a, v = two_sent("TICK")
    results: dict = {}
    threads = [waiter(link, v.seq, results), waiter(link, a.seq, results)]
    transport.incoming.put(reply(a.seq, "1.000"))
    transport.incoming.put(reply(99, "stale"))  # nobody waits for 99: dropped
    transport.incoming.put(reply(v.seq))
    for thread in threads:
        thread.join()
    assert results[a.seq] == Reply(a.seq, ("1.000",)) and results[v.seq] == Reply(v.seq)


def test_a_line_without_a_seq_is_charged_to_the_oldest_waiter() -> None:
    transport, link, old, new = two_sent("PREAD")
    results: dict = {}
    threads = [waiter(link, new.seq, results, 1.0), waiter(link, old.seq, results, 1.0)]
    transport.incoming.put(b"2 OK*00\n")  # garbled
    transport.incoming.put(encode_frame(new.seq, ("OK",)))
    for thread in threads:
        thread.join()
    assert isinstance(results[old.seq], ProtocolError)
    assert results[new.seq] == Reply(new.seq)
    link.forget(new.seq)  # that exchange is over
    link.send(old.encode(), old.seq)  # the oldest re-sends; an ERR with seq 0 is its too
    transport.incoming.put(encode_frame(0, ("ERR", "1", "checksum", "mismatch")))
    with pytest.raises(UnreadableRequestError, match="CHECKSUM"):
        link.await_reply(old.seq, time.monotonic() + 1.0)


def test_a_lost_port_reaches_every_waiter() -> None:
    transport, link, first, second = two_sent("PREAD")
    results: dict = {}
    threads = [waiter(link, first.seq, results), waiter(link, second.seq, results)]
    transport.incoming.put(DeviceConnectionError("gone"))
    for thread in threads:
        thread.join()
    assert all(isinstance(results[s], DeviceConnectionError) for s in (first.seq, second.seq))


def test_sending_again_forgets_what_came_for_the_earlier_attempt() -> None:
    transport = QueueTransport()
    link = Link(transport, "queue")
    request = link.new_request("PREAD")
    link.send(request.encode(), request.seq)
    transport.incoming.put(DeviceConnectionError("gone"))
    with pytest.raises(DeviceConnectionError):
        link.await_reply(request.seq, time.monotonic() + 1.0)
    link.send(request.encode(), request.seq)
    transport.incoming.put(reply(request.seq, "1.000", "2.000"))
    assert link.await_reply(request.seq, time.monotonic() + 1.0).values == ("1.000", "2.000")
    link.forget(request.seq)
    transport.incoming.put(reply(request.seq, "late"))
    other = link.new_request("STATUS")
    link.send(other.encode(), other.seq)
    transport.incoming.put(reply(other.seq))
    assert link.await_reply(other.seq, time.monotonic() + 1.0) == Reply(other.seq)
