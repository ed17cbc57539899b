"""Bring-up checks of a rig through its session: what a lab runs first on a new rig.

Each check gives one row: pass, fail or skipped, with the figure it measured. Times are on
the session's clock (the simulator's virtual time, wall time on the real rig), except the
serial round trip, which is always wall time. The order keeps the rig usable: reads first,
then the pressure steps and the hold, the stage, and the vent last, because venting latches
the e-stop. Whatever happens, the rig is left at zero pressure (vented by the last check, or
zero targets), and the report says whether the vent test's latch was cleared or left set.

The firmware's protocol has no command that closes the valves with the pumps stopped, so
the leak row measures what matters for control: how much pressure a chamber loses over
10 s while the pump holds a constant target.
"""

from __future__ import annotations

import logging
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from hardware.errors import ConsoleError

if TYPE_CHECKING:
    from hardware.session import RigSession

log = logging.getLogger(__name__)

Status = Literal["pass", "fail", "skipped"]


@dataclass(frozen=True)
class RigCheckConfig:
    """What each check does and the bounds it passes within (units in the names)."""

    step_kpa: float = 30.0
    sample_s: float = 0.05
    step_window_s: float = 4.0
    max_rise_s: float = 1.5
    max_overshoot_pct: float = 10.0
    max_steady_error_kpa: float = 1.0
    hold_s: float = 10.0
    max_leak_kpa: float = 1.0
    stage_travel_mm: float = 20.0
    max_stage_error_mm: float = 0.01
    backlash_frames: int = 5
    max_backlash_mm: float = 0.3
    jitter_frames: int = 20
    max_jitter_mm: float = 0.1
    max_jitter_deg: float = 0.5
    round_trips: int = 50
    max_round_trip_ms: float = 20.0
    vent_below_kpa: float = 1.0
    max_vent_s: float = 2.0
    max_settle_s: float = 10.0


@dataclass(frozen=True)
class CheckRow:
    """One line of the report: the check, its verdict, the figure, and the numbers."""

    check: str
    status: Status
    figure: str
    values: dict[str, float] = field(default_factory=dict)


@dataclass
class RigCheckReport:
    rows: list[CheckRow]
    latch: str
    provenance: dict
    config: RigCheckConfig
    traces: dict[str, list[tuple[float, float]]] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(r.status != "fail" for r in self.rows)

    def to_dict(self) -> dict:
        return {"passed": self.passed, "latch": self.latch, "provenance": self.provenance,
                "config": asdict(self.config), "rows": [asdict(r) for r in self.rows],
                "traces": self.traces}

    def markdown(self) -> str:
        lines = ["| check | result | figure |", "| --- | --- | --- |"]
        lines += [f"| {r.check} | {r.status} | {r.figure} |" for r in self.rows]
        return "\n".join(lines)


def _verdict(ok: bool) -> Status:
    return "pass" if ok else "fail"


class _Checks:
    """The checks of one run; they share the session, the config and the traces."""

    def __init__(self, session: RigSession, config: RigCheckConfig) -> None:
        self.s = session
        self.c = config
        self.traces: dict[str, list[tuple[float, float]]] = {}
        self.has_camera = session.has_camera

    # ----------------------------------------------------------------- helpers
    def _zero_and_settle(self) -> None:
        """Zero targets, then wait until both chambers read below the vent threshold."""
        self.s.set_pressures_kpa(np.zeros(self.s.n_inputs))
        started = self.s.now_s()
        while np.max(self.s.read_pressures_kpa()) > self.c.vent_below_kpa \
                and self.s.now_s() - started < self.c.max_settle_s:
            self.s.wait_s(self.c.sample_s)

    def _pressurise(self) -> float:
        """Both chambers to the step level, held for one step window; the level, kPa."""
        level = min(self.c.step_kpa, self.s.limits.max_pressure_kpa)
        self.s.set_pressures_kpa(np.full(self.s.n_inputs, level))
        settle_until = self.s.now_s() + self.c.step_window_s
        while self.s.now_s() < settle_until:
            self.s.wait_s(self.c.sample_s)
        return level

    def _wait_stage(self) -> float:
        """Wait while the stage moves; the seconds it took."""
        started = self.s.now_s()
        while self.s.stage_moving():
            self.s.wait_s(self.c.sample_s)
        return self.s.now_s() - started

    def _mean_x_mm(self, frames: int) -> float:
        return float(np.mean([self.s.measure_pose().x_mm for _ in range(frames)]))

    # ----------------------------------------------------------------- checks
    def serial_round_trip(self) -> CheckRow:
        times = []
        for _ in range(self.c.round_trips):
            started = time.perf_counter()
            self.s.status()
            times.append(1e3 * (time.perf_counter() - started))
        median = statistics.median(times)
        return CheckRow("serial round trip", _verdict(median <= self.c.max_round_trip_ms),
                        f"median {median:.2f} ms, max {max(times):.2f} ms over {len(times)} "
                        "STATUS exchanges", {"median_ms": median, "max_ms": max(times)})

    def camera(self) -> CheckRow:
        if not self.has_camera:
            return CheckRow("camera: frame, marker, jitter", "skipped", "no camera")
        poses = np.array([self.s.measure_pose().as_array(3)
                          for _ in range(self.c.jitter_frames)])
        xy_mm = float(np.max(np.std(poses[:, :2], axis=0)))
        theta_deg = float(np.std(poses[:, 2]))
        ok = xy_mm <= self.c.max_jitter_mm and theta_deg <= self.c.max_jitter_deg
        x, y, theta = poses.mean(axis=0)
        return CheckRow("camera: frame, marker, jitter", _verdict(ok),
                        f"marker at ({x:.1f}, {y:.1f}) mm, {theta:.1f} deg; jitter (std over "
                        f"{len(poses)} frames) {xy_mm:.3f} mm, {theta_deg:.2f} deg",
                        {"jitter_mm": xy_mm, "jitter_deg": theta_deg})

    def pressure_step(self, chamber: int) -> CheckRow:
        c = self.c
        name = f"pressure step, chamber {chamber + 1}"
        step = min(c.step_kpa, self.s.limits.max_pressure_kpa)
        self._zero_and_settle()
        target = np.zeros(self.s.n_inputs)
        target[chamber] = step
        self.s.set_pressures_kpa(target)
        started = self.s.now_s()
        trace: list[tuple[float, float]] = []
        while (t := self.s.now_s() - started) < c.step_window_s:
            trace.append((t, float(self.s.read_pressures_kpa()[chamber])))
            self.s.wait_s(c.sample_s)
        self._zero_and_settle()
        self.traces[f"chamber {chamber + 1}"] = trace
        times, p = np.array([x[0] for x in trace]), np.array([x[1] for x in trace])
        t10 = times[np.argmax(p >= 0.1 * step)] if np.any(p >= 0.1 * step) else np.inf
        t90 = times[np.argmax(p >= 0.9 * step)] if np.any(p >= 0.9 * step) else np.inf
        rise = float(t90 - t10)
        overshoot = max(0.0, 100.0 * (float(p.max()) - step) / step)
        steady = float(abs(np.mean(p[times >= c.step_window_s - 1.0]) - step))
        ok = rise <= c.max_rise_s and overshoot <= c.max_overshoot_pct \
            and steady <= c.max_steady_error_kpa
        return CheckRow(name, _verdict(ok), f"0 -> {step:.0f} kPa: rise (10-90 %) {rise:.2f} s, "
                        f"overshoot {overshoot:.1f} %, steady error {steady:.2f} kPa",
                        {"rise_s": rise, "overshoot_pct": overshoot, "steady_error_kpa": steady})

    def hold(self) -> CheckRow:
        c = self.c
        level = self._pressurise()
        first = self.s.read_pressures_kpa()
        end = self.s.now_s() + c.hold_s
        while self.s.now_s() < end:
            self.s.wait_s(min(c.sample_s * 10, end - self.s.now_s()))
        last = self.s.read_pressures_kpa()
        self._zero_and_settle()
        loss = float(np.max(first - last))
        readings = ", ".join(f"{a:.2f} -> {b:.2f}" for a, b in zip(first, last, strict=True))
        return CheckRow(f"leak over {c.hold_s:.0f} s", _verdict(loss <= c.max_leak_kpa),
                        f"holding {level:.0f} kPa: largest loss {loss:.2f} kPa ({readings})",
                        {"loss_kpa": loss})

    def stage(self) -> CheckRow:
        c = self.c
        limits = self.s.limits
        self.s.home_stage()
        home_s = self._wait_stage()
        home = self.s.stage_mm()
        far = min(home + c.stage_travel_mm, limits.stage_max_mm)
        self.s.move_stage_mm(far)
        travel_s = self._wait_stage()
        reached = self.s.stage_mm()
        error = abs(reached - far)
        speed = (far - home) / travel_s if travel_s > 0 else float("inf")
        figure = (f"homed in {home_s:.1f} s; {far - home:.0f} mm in {travel_s:.1f} s "
                  f"({speed:.1f} mm/s), position error {error:.3f} mm")
        values = {"home_s": home_s, "travel_s": travel_s, "speed_mm_s": speed,
                  "position_error_mm": error}
        ok = error <= c.max_stage_error_mm
        if self.has_camera:
            backlash = self._backlash(home, far)
            values["backlash_mm"] = backlash
            figure += f"; backlash {backlash:.2f} mm (camera)"
            ok = ok and backlash <= c.max_backlash_mm
        else:
            figure += "; backlash skipped (no camera)"
        self.s.move_stage_mm(home)
        self._wait_stage()
        return CheckRow("stage: homing, travel, backlash", _verdict(ok), figure, values)

    def _backlash(self, home: float, far: float) -> float:
        """|tip x reached from below - tip x reached from above| at the middle of travel,
        both commands to the same step count (vented chambers, tip at rest)."""
        middle = (home + far) / 2
        self.s.move_stage_mm(home)
        self._wait_stage()
        self.s.move_stage_mm(middle)
        self._wait_stage()
        from_below = self._mean_x_mm(self.c.backlash_frames)
        self.s.move_stage_mm(far)
        self._wait_stage()
        self.s.move_stage_mm(middle)
        self._wait_stage()
        from_above = self._mean_x_mm(self.c.backlash_frames)
        return abs(from_below - from_above)

    def vent(self) -> CheckRow:
        c = self.c
        self._pressurise()
        before = float(np.max(self.s.read_pressures_kpa()))
        self.s.vent()
        started = self.s.now_s()
        while (p := float(np.max(self.s.read_pressures_kpa()))) > c.vent_below_kpa \
                and self.s.now_s() - started < c.max_settle_s:
            self.s.wait_s(c.sample_s)
        took = self.s.now_s() - started
        latched = bool(self.s.status().estop_latched)
        ok = p <= c.vent_below_kpa and took <= c.max_vent_s and latched
        return CheckRow("vent", _verdict(ok), f"{before:.1f} -> {p:.2f} kPa in {took:.2f} s; "
                        f"e-stop {'latched' if latched else 'NOT latched'}",
                        {"vent_s": took, "from_kpa": before, "to_kpa": p})


def run_rig_check(session: RigSession, config: RigCheckConfig | None = None,
                  keep_latch: bool = False) -> RigCheckReport:
    """Run every check through `session` (the caller has claimed it); see the module doc."""
    config = config or RigCheckConfig()
    checks = _Checks(session, config)
    reads: list[tuple[str, Callable[[], CheckRow]]] = [
        ("serial round trip", checks.serial_round_trip),
        ("camera: frame, marker, jitter", checks.camera),
    ]
    actuation: list[tuple[str, Callable[[], CheckRow]]] = [
        *[(f"pressure step, chamber {i + 1}", lambda i=i: checks.pressure_step(i))
          for i in range(session.n_inputs)],
        (f"leak over {config.hold_s:.0f} s", checks.hold),
        ("stage: homing, travel, backlash", checks.stage),
        ("vent", checks.vent),
    ]
    rows = [_run(name, check) for name, check in reads]
    if session.status().estop_latched:  # set before the check: reported, never reset here
        rows.append(CheckRow("e-stop latch", "fail", "latched before the check: find out why "
                             "and reset it, then run the check again"))
        rows += [CheckRow(name, "skipped", "e-stop latched before the check")
                 for name, _ in actuation]
        latch = "latched before the check; left as found (chambers vented)"
    else:
        rows += [_run(name, check) for name, check in actuation]
        latch = _leave_at_zero(session, keep_latch)
    return RigCheckReport(rows, latch, session.provenance(), config, checks.traces)


def _run(name: str, check: Callable[[], CheckRow]) -> CheckRow:
    try:
        return check()
    except ConsoleError as e:
        log.warning("rig check %s failed: %s", name, e)
        return CheckRow(name, "fail", f"{type(e).__name__}: {e}")


def _leave_at_zero(session: RigSession, keep_latch: bool) -> str:
    """Zero pressure at the end, and what became of the vent test's latch."""
    if session.status().estop_latched:
        if keep_latch:
            return "left set by the vent test (--keep-latch): chambers vented"
        session.reset_estop()
        session.set_pressures_kpa(np.zeros(session.n_inputs))
        return "cleared after the vent test; zero pressure targets sent"
    session.set_pressures_kpa(np.zeros(session.n_inputs))
    return "not set; zero pressure targets sent"
