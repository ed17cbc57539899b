"""The emulated firmware behind a pseudo-terminal: the bytes, the threads, the timer.

The driver opens the pty's slave device path with pyserial exactly as it opens the Arduino's
/dev/ttyACM0, so the simulator exercises the real serial path. Three daemon threads:

- the **reader** splits the byte stream into lines and hands each to ``receive`` the moment it
  arrives: the watchdog hears it, and a VENT is acted on and answered there and then; every
  other line is queued;
- the **executor** answers the queued lines in order with ``respond`` and writes the replies,
  so a long TICK delays the replies queued behind it, but never a VENT;
- the **timer** calls ``service`` every ``tick_s`` (real-time plant and stage, watchdog).
"""

from __future__ import annotations

import errno
import logging
import os
import queue
import select
import threading
import tty
from typing import Protocol

from hardware.errors import DeviceConnectionError
from hardware.protocol import MAX_REQUEST_BYTES, UNTRUSTED_SEQ, ErrorCode, Reply

log = logging.getLogger(__name__)

POLL_S = 0.05  # how often the reader looks at its stop flag


class LineReader:
    """Splits the incoming byte stream into request lines, as the Uno's 96-byte buffer does.

    A line that outgrows MAX_REQUEST_BYTES before its newline is dropped up to that newline;
    `feed` reports it once as None, which the firmware answers with ERR MALFORMED (seq 0).
    The Uno sees bytes one at a time, so a line is judged the same whether it arrives in
    pieces or in one chunk: MAX_REQUEST_BYTES characters and a newline are still one line
    (refused by its length), one character more is dropped.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._dropping = False

    def feed(self, chunk: bytes) -> list[bytes | None]:
        """The lines completed by `chunk`, newline included; None for a dropped overlong line."""
        self._buffer += chunk
        lines: list[bytes | None] = []
        while (end := self._buffer.find(b"\n")) >= 0:
            line = bytes(self._buffer[: end + 1])
            del self._buffer[: end + 1]
            if self._dropping:
                self._dropping = False
            elif len(line) > MAX_REQUEST_BYTES + 1:
                lines.append(None)
            else:
                lines.append(line)
        if len(self._buffer) > MAX_REQUEST_BYTES:
            self._buffer.clear()
            if not self._dropping:
                self._dropping = True
                lines.append(None)
        return lines


OVERLONG_REPLY = Reply.error(UNTRUSTED_SEQ, ErrorCode.MALFORMED,
                             f"request longer than {MAX_REQUEST_BYTES} bytes dropped").encode()


class Firmware(Protocol):
    """What the server needs from hardware.firmware.FirmwareEmulator."""

    tick_s: float

    def receive(self, line: bytes) -> bytes | None: ...
    def respond(self, line: bytes) -> bytes: ...
    def service(self) -> None: ...


class PtyServer:
    """Serves one firmware on a fresh pty until `stop`."""

    def __init__(self, firmware: Firmware) -> None:
        self.firmware = firmware
        self.path = ""
        self._fds: tuple[int, int] | None = None
        self._lines: queue.Queue[bytes | None | _Stop] = queue.Queue()
        self._stop = threading.Event()
        self._write_lock = threading.Lock()  # reader (VENT replies) and executor both write
        self._threads: list[threading.Thread] = []

    def start(self) -> str:
        """Open the pty, start the threads, and return the slave device path."""
        if self._fds is not None:
            raise DeviceConnectionError("firmware emulator already started")
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing, no CR/LF translation
        os.set_blocking(master, False)
        self.path = os.ttyname(slave)
        self._fds = (master, slave)
        self._stop.clear()
        for name, target in (("reader", self._read), ("executor", self._execute),
                             ("timer", self._time)):
            thread = threading.Thread(target=target, args=(master,) if name != "timer" else (),
                                      name=f"firmware {name} {self.path}", daemon=True)
            thread.start()
            self._threads.append(thread)
        log.info("firmware emulator serving %s", self.path)
        return self.path

    def stop(self) -> None:
        """Stop the threads and close the pty (a driver on it then finds its port lost)."""
        if self._fds is None:
            return
        self._stop.set()
        self._lines.put(_STOP)
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._threads.clear()
        for fd in self._fds:
            os.close(fd)
        self._fds = None
        log.info("firmware emulator on %s stopped", self.path)

    def _read(self, master: int) -> None:
        reader = LineReader()
        while not self._stop.is_set():
            ready, _, _ = select.select([master], [], [], POLL_S)
            if not ready:
                continue
            try:
                chunk = os.read(master, 4096)
            except BlockingIOError:
                continue
            except OSError as e:
                if e.errno != errno.EIO:  # EIO: no slave side open right now
                    log.error("firmware pty read failed: %s", e)
                    return
                self._stop.wait(POLL_S)
                continue
            for line in reader.feed(chunk):
                at_once = None if line is None else self.firmware.receive(line)
                if at_once is not None:
                    self._send(master, at_once)
                else:
                    self._lines.put(line)

    def _execute(self, master: int) -> None:
        while not isinstance(line := self._lines.get(), _Stop):
            self._send(master, OVERLONG_REPLY if line is None else self.firmware.respond(line))

    def _time(self) -> None:
        while not self._stop.wait(self.firmware.tick_s):
            try:
                self.firmware.service()
            except Exception:  # the watchdog must outlive a plant bug: log, keep beating
                log.exception("firmware timer beat failed")

    def _send(self, master: int, data: bytes) -> None:
        with self._write_lock:
            self._write(master, data)

    def _write(self, master: int, data: bytes) -> None:
        while data:
            try:
                data = data[os.write(master, data):]
            except BlockingIOError:
                log.warning("host is not reading; reply dropped: %r", data)
                return
            except OSError as e:
                log.warning("firmware pty write failed (%s); reply dropped", e)
                return


class _Stop:
    """The executor's end-of-queue marker."""


_STOP = _Stop()
