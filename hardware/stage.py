"""The linear stage: a NEMA 17 stepper on a lead screw, as the firmware sees and drives it.

The firmware knows only its step counter (`position_mm`, `commanded_mm`); the carriage that
carries the catheter base (`carriage_mm`, world frame) lags the motor by up to the backlash
after a direction reversal. The step counter means nothing until the stage has homed against
its switch at world 0 mm, so absolute moves are refused before that.

Backlash is a play operator: the carriage stays in ``[motor - backlash, motor]``, touching the
nut on its low side after a move in -x (homing approaches -x, so -x moves land exactly and +x
moves land ``backlash_mm`` short).
"""

from __future__ import annotations

import logging
import math
from enum import Enum

from pydantic import BaseModel, ConfigDict, Field, model_validator

from hardware.errors import SafetyLimitError, StageBusyError, StageNotHomedError

log = logging.getLogger(__name__)

HOME_SWITCH_MM = 0.0


class StageConfig(BaseModel):
    """Mechanics of the stage. Defaults: 200-step motor, 16 microsteps, 8 mm lead screw."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    steps_per_mm: float = Field(400.0, gt=0.0, description="microsteps per mm of travel")
    max_speed_mm_s: float = Field(10.0, gt=0.0, description="speed of a commanded move")
    home_speed_mm_s: float = Field(5.0, gt=0.0, description="speed while homing")
    soft_min_mm: float = Field(-5.0, description="lowest commandable position")
    soft_max_mm: float = Field(40.0, description="highest commandable position")
    backlash_mm: float = Field(0.1, ge=0.0, le=2.0, description="lost motion on reversal")
    home_backoff_mm: float = Field(1.0, gt=0.0, description="travel off a pressed switch")
    power_on_mm: float = Field(0.0, description="carriage position (world) at power-up")

    @model_validator(mode="after")
    def _consistent(self) -> StageConfig:
        if self.soft_min_mm >= self.soft_max_mm:
            raise ValueError("soft_min_mm must be below soft_max_mm")
        if self.home_speed_mm_s > self.max_speed_mm_s:
            raise ValueError("home_speed_mm_s must not exceed max_speed_mm_s")
        if not math.isfinite(self.power_on_mm):
            raise ValueError("power_on_mm must be finite")
        return self


class _Phase(Enum):
    IDLE = "idle"
    MOVE = "move"
    RELEASE = "release"  # homing started on the switch: back off it first
    SEEK = "seek"  # homing: approach the switch in -x


class LinearStage:
    """Stepper, lead screw and carriage, advanced on the simulator's virtual clock."""

    def __init__(self, config: StageConfig) -> None:
        self.config = config
        self._motor_mm = config.power_on_mm  # world frame, where the nut is
        self._carriage_mm = config.power_on_mm  # world frame
        self._zero_mm = config.power_on_mm  # world position of step count 0
        self._target_mm = config.power_on_mm  # world frame motor target of the current phase
        self._phase = _Phase.IDLE
        self._homed = False

    # ----------------------------------------------------------------- firmware view
    @property
    def position_mm(self) -> float:
        """The step counter in mm (what the firmware believes)."""
        return self._motor_mm - self._zero_mm

    @property
    def commanded_mm(self) -> float:
        """The step-counter target of the current move; the position when idle or homing."""
        if self._phase is _Phase.MOVE:
            return self._target_mm - self._zero_mm
        return self.position_mm

    @property
    def moving(self) -> bool:
        return self._phase is not _Phase.IDLE

    @property
    def homing(self) -> bool:
        return self._phase in (_Phase.RELEASE, _Phase.SEEK)

    @property
    def homed(self) -> bool:
        return self._homed

    # ----------------------------------------------------------------- physical view
    @property
    def carriage_mm(self) -> float:
        """Where the carriage (the catheter base) actually is, world frame."""
        return self._carriage_mm

    # ----------------------------------------------------------------- commands
    def move_to_mm(self, x_mm: float) -> None:
        """Start a move to `x_mm`, rounded to the nearest microstep."""
        if self.homing:
            raise StageBusyError("stage is homing; wait until it finishes")
        if not self._homed:
            raise StageNotHomedError("stage not homed: send HOME before an absolute move")
        x = float(x_mm)
        lo, hi = self.config.soft_min_mm, self.config.soft_max_mm
        if not (math.isfinite(x) and lo <= x <= hi):
            raise SafetyLimitError(f"stage target {x} mm outside the soft limits [{lo}, {hi}] mm")
        steps = round(x * self.config.steps_per_mm)
        self._target_mm = steps / self.config.steps_per_mm + self._zero_mm
        self._phase = _Phase.IDLE if self._target_mm == self._motor_mm else _Phase.MOVE

    def home(self) -> None:
        """Start homing: back off the switch if it is pressed, then approach it in -x."""
        if self.homing:
            raise StageBusyError("stage is already homing")
        self._homed = False
        if self._carriage_mm <= HOME_SWITCH_MM:
            self._phase = _Phase.RELEASE
            # the carriage leaves the switch once the nut has taken up the backlash
            self._target_mm = HOME_SWITCH_MM + self.config.home_backoff_mm + self.config.backlash_mm
        else:
            self._start_seek()

    def stop(self) -> None:
        """Halt at once (e-stop). An interrupted homing leaves the stage unhomed."""
        if self.moving:
            log.info("stage stopped at %.4f mm (%s interrupted)", self.position_mm,
                     self._phase.value)
        self._target_mm = self._motor_mm
        self._phase = _Phase.IDLE

    def step(self, dt_s: float) -> None:
        """Advance the motion by `dt_s` of virtual time (phases may end inside the step)."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"stage step needs a finite dt_s >= 0, got {dt_s}")
        left_s = dt_s
        while left_s > 0.0 and self._phase is not _Phase.IDLE:
            homing = self._phase is not _Phase.MOVE
            speed = self.config.home_speed_mm_s if homing else self.config.max_speed_mm_s
            distance = self._target_mm - self._motor_mm
            if abs(distance) <= speed * left_s:
                self._move_motor(self._target_mm)
                left_s -= abs(distance) / speed
                self._end_phase()
            else:
                self._move_motor(self._motor_mm + math.copysign(speed * left_s, distance))
                left_s = 0.0

    # ----------------------------------------------------------------- internals
    def _move_motor(self, motor_mm: float) -> None:
        self._motor_mm = motor_mm
        b = self.config.backlash_mm
        self._carriage_mm = min(max(self._carriage_mm, motor_mm - b), motor_mm)

    def _start_seek(self) -> None:
        # Moving in -x the carriage rides on the nut, so it trips the switch when the motor
        # reaches it.
        self._phase = _Phase.SEEK
        self._target_mm = HOME_SWITCH_MM

    def _end_phase(self) -> None:
        if self._phase is _Phase.RELEASE:
            self._start_seek()
        elif self._phase is _Phase.SEEK:
            self._zero_mm = self._motor_mm
            self._carriage_mm = self._motor_mm
            self._homed = True
            self._phase = _Phase.IDLE
            log.info("stage homed")
        else:
            self._phase = _Phase.IDLE
