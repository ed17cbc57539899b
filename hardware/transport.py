"""Byte transports under the driver: a pyserial port, a replayed exchange, a faulty wrapper.

The transport moves lines and knows nothing of the command vocabulary (that is the driver's
job). `Transport.write_line` and `Transport.read_line` are the one choke point every byte
goes through: they log and time each line. A read either returns a whole line or raises; it
never returns short data.
"""

from __future__ import annotations

import logging
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Iterable

import serial

from hardware.errors import DeviceConnectionError, DeviceTimeoutError
from hardware.protocol import (
    MAX_REPLY_BYTES,
    MAX_REQUEST_BYTES,
    MalformedLineError,
    decode_frame,
    encode_frame,
)

log = logging.getLogger(__name__)


class Transport(ABC):
    """A line-oriented byte link; subclasses supply the raw I/O."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._buffer = bytearray()

    @property
    @abstractmethod
    def is_open(self) -> bool: ...

    @abstractmethod
    def open(self) -> None:
        """Open the link; DeviceConnectionError when it cannot be opened."""

    @abstractmethod
    def close(self) -> None:
        """Release the link. Safe to call when closed."""

    @abstractmethod
    def _write(self, data: bytes) -> None: ...

    @abstractmethod
    def _read_chunk(self, deadline: float) -> bytes:
        """Some bytes, blocking until there are any; b'' once `deadline` has passed."""

    def _drop_input(self) -> None:
        """Drop bytes the link has received but nobody read yet (subclasses add theirs)."""
        self._buffer.clear()

    def discard_input(self) -> None:
        """Forget everything received so far (stale replies after a reconnect)."""
        if self._buffer:
            log.debug("%s: discarding %r", self.name, bytes(self._buffer))
        self._drop_input()

    def write_line(self, line: bytes) -> None:
        started = time.perf_counter()
        self._write(line)
        log.debug("%s -> %r (%.0f us)", self.name, line, 1e6 * (time.perf_counter() - started))

    def read_line(self, deadline: float, max_bytes: int) -> bytes:
        """The next whole line (newline included), read before `deadline` (time.monotonic).

        DeviceTimeoutError when no whole line arrived in time: a part of one is kept, as a
        slow link (a loaded host, the firmware in simavr) finishes it later and the retry that
        follows takes it whole (a retry re-sends the same seq). MalformedLineError when no
        newline came within `max_bytes` (those bytes are dropped).
        """
        started = time.perf_counter()
        while (end := self._buffer.find(b"\n")) < 0:
            if len(self._buffer) > max_bytes:
                junk = bytes(self._buffer)
                self._buffer.clear()
                raise MalformedLineError(f"{self.name}: no newline in {len(junk)} bytes: "
                                         f"{junk[:max_bytes]!r}")
            chunk = self._read_chunk(deadline)
            if not chunk:
                if self._buffer:
                    raise DeviceTimeoutError(f"{self.name}: part of a line before the deadline, "
                                             f"kept for the next read: {bytes(self._buffer)!r}")
                raise DeviceTimeoutError(f"{self.name}: nothing received before the deadline")
            self._buffer += chunk
        line = bytes(self._buffer[: end + 1])
        del self._buffer[: end + 1]
        log.debug("%s <- %r (%.0f us)", self.name, line, 1e6 * (time.perf_counter() - started))
        return line


class SerialTransport(Transport):
    """A pyserial port: a device path (/dev/ttyACM0, a pty) or a URL such as loop://.

    The port's own timeout is only a polling slice; the deadline decides when a read gives up,
    so a stale line read first cannot stretch the wait.
    """

    def __init__(self, port: str, baudrate: int = 115200, poll_s: float = 0.05) -> None:
        super().__init__(port)
        self.port = port
        self.baudrate = baudrate
        self._poll_s = poll_s
        self._serial: serial.SerialBase | None = None

    @property
    def is_open(self) -> bool:
        return self._serial is not None and self._serial.is_open

    def open(self) -> None:
        self.close()
        try:
            self._serial = serial.serial_for_url(
                self.port, baudrate=self.baudrate, timeout=self._poll_s, write_timeout=1.0
            )
        except (serial.SerialException, OSError, ValueError) as e:
            raise DeviceConnectionError(f"cannot open serial port {self.port!r}: {e}") from e
        self._buffer.clear()
        log.info("opened serial port %s at %d baud", self.port, self.baudrate)

    def close(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except (serial.SerialException, OSError) as e:
                log.warning("closing %s: %s", self.port, e)
            self._serial = None

    def _port(self) -> serial.SerialBase:
        if self._serial is None or not self._serial.is_open:
            raise DeviceConnectionError(f"serial port {self.port!r} is not open")
        return self._serial

    def _lost(self, e: Exception) -> DeviceConnectionError:
        self.close()
        return DeviceConnectionError(f"serial port {self.port!r} lost: {e}")

    def _write(self, data: bytes) -> None:
        port = self._port()
        try:
            port.write(data)
        except serial.SerialTimeoutException as e:
            raise DeviceTimeoutError(f"{self.port}: write did not finish in time") from e
        except (serial.SerialException, OSError) as e:
            raise self._lost(e) from e

    def _read_chunk(self, deadline: float) -> bytes:
        port = self._port()
        try:
            while (left_s := deadline - time.monotonic()) > 0.0:
                slice_s = min(self._poll_s, left_s)
                if port.timeout != slice_s:  # reconfigures the port: only near a deadline
                    port.timeout = slice_s
                chunk = port.read(port.in_waiting or 1)
                if chunk:
                    return chunk
        except (serial.SerialException, OSError) as e:
            raise self._lost(e) from e
        return b""

    def _drop_input(self) -> None:
        super()._drop_input()
        if self.is_open:
            try:
                self._port().reset_input_buffer()
            except (serial.SerialException, OSError) as e:
                raise self._lost(e) from e


class _PortLost:
    def __repr__(self) -> str:
        return "PORT_LOST"


PORT_LOST = _PortLost()
"""A ReplayTransport reply: the port disappears while the driver waits for the answer."""

ReplayReply = str | bytes | _PortLost | None


class ReplayTransport(Transport):
    """A fake port that replays a listed exchange (after pymeasure's `expected_protocol`).

    Each pair is ``(request, reply)``. A str request is compared with the words after the
    sequence number of the line the driver wrote (framing and checksum checked); bytes must
    match exactly. A str reply ("OK 1.000 2.000", "ERR 5 too high") is framed with the
    request's seq; bytes are delivered raw (garbled, partial or stale lines); None sends
    nothing, so the read times out at once; PORT_LOST closes the port under the driver.
    `assert_all_used()` fails if pairs are left.
    """

    def __init__(self, exchanges: Iterable[tuple[str | bytes, ReplayReply]]) -> None:
        super().__init__("replay")
        self._pending = deque(exchanges)
        self._incoming: deque[bytes | _PortLost] = deque()
        self._open = False
        self.opens = 0
        self.written: list[bytes] = []

    @property
    def is_open(self) -> bool:
        return self._open

    def open(self) -> None:
        self._open = True
        self.opens += 1

    def close(self) -> None:
        self._open = False

    def _write(self, data: bytes) -> None:
        if not self._open:
            raise DeviceConnectionError("replay port is not open")
        self.written.append(data)
        if not self._pending:
            raise AssertionError(f"unexpected write {data!r}: the listed exchange is used up")
        expected, reply = self._pending.popleft()
        if isinstance(expected, bytes):
            if data != expected:
                raise AssertionError(f"wrote {data!r}, expected {expected!r}")
            seq = 0
        else:
            frame = decode_frame(data, MAX_REQUEST_BYTES)
            if " ".join(frame.words) != expected:
                raise AssertionError(f"wrote {data!r}, expected command {expected!r}")
            seq = frame.seq
        if isinstance(reply, str):
            self._incoming.append(encode_frame(seq, reply.split(" ")))
        elif reply is not None:
            self._incoming.append(reply)

    def _read_chunk(self, deadline: float) -> bytes:
        if not self._incoming:
            return b""
        chunk = self._incoming.popleft()
        if isinstance(chunk, _PortLost):
            self._open = False
            raise DeviceConnectionError("replay port lost")
        return chunk

    def _drop_input(self) -> None:
        super()._drop_input()
        self._incoming = deque(c for c in self._incoming if isinstance(c, _PortLost))

    def assert_all_used(self) -> None:
        if self._pending:
            raise AssertionError(f"{len(self._pending)} listed exchanges never happened, "
                                 f"next: {self._pending[0]!r}")


class FaultyTransport(Transport):
    """Test hook: a real transport with faults injected on demand (nothing in the production
    path knows about it). Each fault applies to the next reply line(s) read through it:

    - `inject_garbage(data)`: `data` arrives before the next reply (noise on the line);
    - `drop_replies(n)`: the next n reply lines vanish (the read times out);
    - `delay_replies(n, by_s)`: the next n replies arrive `by_s` late (after the timeout);
    - `unplug(failed_opens)`: the port is gone (USB pulled): reads and writes fail, and it
      cannot be reopened until `replug()` (or until `failed_opens` reopenings have failed).
    """

    def __init__(self, inner: Transport) -> None:
        super().__init__(f"faulty {inner.name}")
        self.inner = inner
        self._lock = threading.Lock()
        self._garbage = b""
        self._drop = 0
        self._delay: tuple[int, float] = (0, 0.0)
        self._late: deque[tuple[float, bytes]] = deque()
        self._unplugged = False
        self._failed_opens_left: int | None = None
        self.injected: dict[str, int] = {"garbage": 0, "dropped": 0, "delayed": 0, "unplugged": 0}

    # ----------------------------------------------------------------- faults
    def inject_garbage(self, data: bytes = b"\x00\xff#~garbage~#\r\n") -> None:
        with self._lock:
            self._garbage += data
            self.injected["garbage"] += 1

    def drop_replies(self, n: int = 1) -> None:
        with self._lock:
            self._drop += n

    def delay_replies(self, n: int = 1, by_s: float = 1.0) -> None:
        with self._lock:
            self._delay = (n, by_s)

    def unplug(self, failed_opens: int | None = None) -> None:
        """The port vanishes now. It comes back after `failed_opens` failed attempts to
        reopen it (0: the first reopen works, a USB glitch), or at `replug()` (None)."""
        with self._lock:
            self._unplugged = True
            self._failed_opens_left = failed_opens
            self.injected["unplugged"] += 1
        self.inner.close()

    def replug(self) -> None:
        with self._lock:
            self._unplugged = False

    # ----------------------------------------------------------------- Transport
    @property
    def is_open(self) -> bool:
        return not self._unplugged and self.inner.is_open

    def open(self) -> None:
        with self._lock:
            if self._unplugged and self._failed_opens_left is not None:
                if self._failed_opens_left <= 0:
                    self._unplugged = False
                else:
                    self._failed_opens_left -= 1
            if self._unplugged:
                raise DeviceConnectionError(f"cannot open serial port {self.inner.name!r}: "
                                            "no such device (unplugged)")
        self.inner.open()
        self._buffer.clear()

    def close(self) -> None:
        self.inner.close()

    def _check_plugged(self) -> None:
        if self._unplugged:
            raise DeviceConnectionError(f"serial port {self.inner.name!r} lost: device "
                                        "unplugged")

    def _write(self, data: bytes) -> None:
        self._check_plugged()
        self.inner.write_line(data)

    def _read_chunk(self, deadline: float) -> bytes:
        while True:
            self._check_plugged()
            with self._lock:
                if self._garbage:
                    garbage, self._garbage = self._garbage, b""
                    return garbage
                if self._late and self._late[0][0] <= time.monotonic():
                    return self._late.popleft()[1]
                wake = min(deadline, self._late[0][0]) if self._late else deadline
            try:
                line = self.inner.read_line(wake, MAX_REPLY_BYTES)
            except DeviceTimeoutError:
                if time.monotonic() >= deadline:
                    return b""
                continue
            with self._lock:
                if self._drop:
                    self._drop -= 1
                    self.injected["dropped"] += 1
                    continue
                n, by_s = self._delay
                if n:
                    self._delay = (n - 1, by_s)
                    self.injected["delayed"] += 1
                    self._late.append((time.monotonic() + by_s, line))
                    continue
            return line

    def _drop_input(self) -> None:
        super()._drop_input()
        self.inner.discard_input()
