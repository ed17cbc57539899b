"""Start the standalone rig (``python -m hardware.firmware``) as a child process and read what
it prints: the pty's path, the camera's snapshot URL, and its log lines as they come.

For tests, benchmarks and scripts that need a rig outside the console's process (crash
recovery, the serial path of the e-stop benchmark). Its stderr is drained by a thread, so
a chatty rig never blocks on a full pipe, and each line is kept with the time.monotonic()
it arrived (the same clock across processes on Linux), so a caller can time what the rig
did, such as its watchdog firing.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from hardware.errors import DeviceConnectionError

WATCHDOG_FIRED = "watchdog: no valid request"
"""What the emulator logs when its watchdog vents (hardware.firmware.emulator)."""


@dataclass
class RigProcess:
    """A running standalone rig: its process, pty path and (if served) camera URL."""

    process: subprocess.Popen
    port: str
    camera_url: str | None
    log: queue.Queue[tuple[float, str]]

    def wait_for_log(self, text: str, timeout_s: float) -> float:
        """The time.monotonic() of the next stderr line containing `text`; raises
        DeviceConnectionError after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                at, line = self.log.get(timeout=left)
            except queue.Empty:
                break
            if text in line:
                return at
        raise DeviceConnectionError(f"the standalone rig never logged {text!r} in "
                                    f"{timeout_s} s")

    def kill_and_time_watchdog(self, client: subprocess.Popen, timeout_s: float = 10.0
                               ) -> float:
        """SIGKILL `client` (a process holding this rig's link while it is energised) and
        wait for the watchdog: the seconds from the kill to its firing. DeviceConnectionError
        when it had fired before the kill (the link was not kept alive)."""
        if any(WATCHDOG_FIRED in line for line in self.logged()):
            raise DeviceConnectionError("the watchdog fired before the client was killed")
        killed = time.monotonic()
        os.kill(client.pid, signal.SIGKILL)
        client.wait(timeout=10.0)
        return self.wait_for_log(WATCHDOG_FIRED, timeout_s) - killed

    def logged(self) -> list[str]:
        """The stderr lines not yet consumed by wait_for_log."""
        return [line for _, line in list(self.log.queue)]

    def stop(self, signum: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        """Signal it (SIGTERM: a clean stop), wait, kill if it must; its exit code."""
        if self.process.poll() is None:
            self.process.send_signal(signum)
        try:
            return self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            return self.process.wait()


def start_rig(*options: str, command: tuple[str, ...] | None = None,
              cwd: Path | None = None, timeout_s: float = 120.0) -> RigProcess:
    """Start ``python -m hardware.firmware <options>`` (or `command` + options) and wait until
    it serves. With ``--camera-port`` the camera URL is read too."""
    argv = [*(command or (sys.executable, "-m", "hardware.firmware")), *options]
    process = subprocess.Popen(argv, cwd=cwd, stdin=subprocess.DEVNULL,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log: queue.Queue[tuple[float, str]] = queue.Queue()

    def pump() -> None:
        assert process.stderr is not None
        for line in process.stderr:
            log.put((time.monotonic(), line))

    threading.Thread(target=pump, name="standalone rig stderr", daemon=True).start()
    lines: queue.Queue[str] = queue.Queue()

    def read_stdout() -> None:
        assert process.stdout is not None
        for line in process.stdout:
            lines.put(line.strip())

    threading.Thread(target=read_stdout, name="standalone rig stdout", daemon=True).start()
    wanted = 2 if "--camera-port" in options else 1
    printed: list[str] = []
    deadline = time.monotonic() + timeout_s
    while len(printed) < wanted:
        try:
            printed.append(lines.get(timeout=0.1))
            continue
        except queue.Empty:
            if process.poll() is None and time.monotonic() < deadline:
                continue
        process.kill()
        time.sleep(0.1)  # the last lines of its stderr
        tail = "".join(line for _, line in list(log.queue)[-5:])
        raise DeviceConnectionError(f"the standalone rig did not start within {timeout_s} s "
                                    f"(exit code {process.wait()}): {tail}")
    port = printed[0]
    camera_url = printed[1].split(" ", 1)[1] if wanted == 2 else None
    return RigProcess(process, port, camera_url, log)
