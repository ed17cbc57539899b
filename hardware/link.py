"""Requests out and replies in for several threads at once, matched by sequence number.

The driver's exchanges run one at a time under its exchange lock, but an e-stop must not
wait for that lock: :meth:`hardware.driver.RigDriver.vent` writes its line while another
thread may be waiting for a TICK's reply. So writing and reading are split here:

- a short **write lock** covers one line, so two lines never interleave on the wire;
- every request waiting for its reply is registered by seq; whichever waiting thread holds
  the **reader role** reads the next line and files it under its seq, so each waiter gets its
  own reply whoever read it. Replies for no waiting seq are stale (late answers to an earlier
  attempt, already answered from memory) and are dropped.
- A line that names no seq (a garbled reply, an ``ERR`` with seq 0) is charged to the oldest
  waiting request: the firmware answers in arrival order, so that is its most likely owner.
  A lost port is reported to every waiter.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence

from hardware.errors import DeviceConnectionError, DeviceTimeoutError, ProtocolError
from hardware.protocol import (
    MAX_REPLY_BYTES,
    SEQ_MAX,
    UNTRUSTED_SEQ,
    Reply,
    Request,
    next_seq,
)
from hardware.transport import Transport

log = logging.getLogger(__name__)


class UnreadableRequestError(ProtocolError):
    """The firmware answered ERR with seq 0: our line reached it garbled."""


class Link:
    """One transport shared by threads: numbered requests, replies routed by seq."""

    def __init__(self, transport: Transport, name: str) -> None:
        self.transport = transport
        self.name = name
        self.write_lock = threading.Lock()
        self.last_write_monotonic = float("-inf")
        self._seq_lock = threading.Lock()
        self._seq = SEQ_MAX  # the first request gets SEQ_MIN
        self._cond = threading.Condition()
        self._waiting: dict[int, None] = {}  # seqs waiting for a reply, oldest write first
        self._arrived: dict[int, Reply | Exception] = {}
        self._reading = False

    def new_request(self, verb: str, args: Sequence[str] = ()) -> Request:
        """The next request, numbered 1..9999 and wrapping (thread-safe)."""
        with self._seq_lock:
            self._seq = next_seq(self._seq)
            return Request(self._seq, verb, tuple(args))

    def send(self, line: bytes, seq: int, *, wait: bool = True) -> bool:
        """Write `line` (whole, never interleaved) and wait-list its seq. With `wait` False
        nothing is waited for: when another line is being written this instant, nothing is
        sent and False comes back."""
        if not self.write_lock.acquire(blocking=wait):
            return False
        try:
            with self._cond:
                self._waiting.pop(seq, None)
                self._waiting[seq] = None  # a re-sent line becomes the newest write
                self._arrived.pop(seq, None)  # what came for an earlier attempt is stale now
            self.transport.write_line(line)
            self.last_write_monotonic = time.monotonic()
        finally:
            self.write_lock.release()
        return True

    def forget(self, seq: int) -> None:
        """The exchange of `seq` is over: a reply that still comes for it is stale."""
        with self._cond:
            self._waiting.pop(seq, None)
            self._arrived.pop(seq, None)

    def await_reply(self, seq: int, deadline: float) -> Reply:
        """The reply to `seq`, read by this thread or filed by another before `deadline`.

        DeviceTimeoutError when none came; ProtocolError for a garbled line charged to it;
        DeviceConnectionError when the port was lost.
        """
        while True:
            with self._cond:
                while True:
                    if seq in self._arrived:
                        outcome = self._arrived.pop(seq)
                        if isinstance(outcome, Exception):
                            raise outcome
                        return outcome
                    if not self._reading:
                        self._reading = True
                        break
                    left_s = deadline - time.monotonic()
                    if left_s <= 0.0:
                        raise DeviceTimeoutError(f"{self.name}: no reply to seq {seq} before "
                                                 "the deadline")
                    self._cond.wait(left_s)
            try:
                self._read_one(deadline)
            except DeviceTimeoutError:
                with self._cond:
                    if seq not in self._arrived:
                        raise
            finally:
                with self._cond:
                    self._reading = False
                    self._cond.notify_all()

    def _read_one(self, deadline: float) -> None:
        """Read one line as the reader and file it (or its failure) under its owner."""
        try:
            raw = self.transport.read_line(deadline, MAX_REPLY_BYTES)
            reply = Reply.decode(raw)
        except DeviceConnectionError as e:
            with self._cond:
                for waiting in self._waiting:
                    self._arrived[waiting] = e
            return
        except ProtocolError as e:
            self._charge_oldest(e)
            return
        if reply.seq == UNTRUSTED_SEQ and not reply.ok:
            code = reply.code.name if reply.code is not None else "?"
            self._charge_oldest(UnreadableRequestError(
                f"firmware could not read a line ({code}): {reply.message}"))
            return
        with self._cond:
            if reply.seq in self._waiting:
                self._arrived[reply.seq] = reply
                return
        log.debug("%s: dropped stale reply %r", self.name, raw)

    def _charge_oldest(self, error: Exception) -> None:
        with self._cond:
            if self._waiting:
                self._arrived[next(iter(self._waiting))] = error
            else:
                log.debug("%s: unattributable line dropped: %s", self.name, error)


__all__ = ["Link", "UnreadableRequestError"]
