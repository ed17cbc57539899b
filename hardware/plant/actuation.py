"""Actuation layers between a pressure target and the rod's rest curvature.

One chamber's chain: syringe pump (PID, speed scaled to the target step) -> true pressure ->
Prandtl-Ishlinskii hysteresis -> Prony creep -> dead band and saturating map -> bend
fraction. Each class holds one chamber's state in plain floats: the plant advances them
50 times per 0.5 s sample, and scalar Python is several times faster than numpy on
two-element arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from hardware.plant.config import ActuationConfig, PumpConfig


class PlayHysteresis:
    """Rate-independent Prandtl-Ishlinskii hysteresis: linear part plus a sum of plays.

    Output is a pressure-equivalent (kPa), normalised so that an ascending branch from rest
    reaches ``full_scale_kpa`` at ``full_scale_kpa``. In mid-scale the branches are the
    linear map shifted by -/+ sum(w_i r_i), so the pressure gap between them at equal output
    is ``2 sum(w_i r_i)`` (see :func:`hardware.plant.config.play_weight_total`).
    """

    def __init__(self, radii_kpa: Sequence[float], total_weight: float,
                 full_scale_kpa: float) -> None:
        self._radii = [float(r) for r in radii_kpa]
        self._weight = total_weight / len(self._radii)
        self._linear = 1.0 - total_weight
        shift = self._weight * sum(self._radii)
        self._scale = full_scale_kpa / (full_scale_kpa - shift)
        self._plays = [0.0] * len(self._radii)

    def update(self, pressure_kpa: float) -> float:
        """Advance every play to ``pressure_kpa`` and return the hysteretic output."""
        plays = self._plays
        total = 0.0
        for i, radius in enumerate(self._radii):
            value = plays[i]
            if pressure_kpa - radius > value:
                value = pressure_kpa - radius
            elif pressure_kpa + radius < value:
                value = pressure_kpa + radius
            plays[i] = value
            total += value
        return self._scale * (self._linear * pressure_kpa + self._weight * total)


class PronyCreep:
    """Viscoelastic creep: part of a drive change arrives with Prony time constants.

    Output = (1 - sum a_k) u + sum a_k z_k with dz_k/dt = (u - z_k)/tau_k, integrated
    exactly for a drive held over each substep; the steady-state gain is 1.
    """

    def __init__(self, amplitudes: Sequence[float], time_constants_s: Sequence[float],
                 substep_s: float) -> None:
        self._amplitudes = [float(a) for a in amplitudes]
        self._instant = 1.0 - sum(self._amplitudes)
        self._alpha = [1.0 - math.exp(-substep_s / tau) for tau in time_constants_s]
        self._states = [0.0] * len(self._amplitudes)

    def update(self, drive: float) -> float:
        """Advance one substep under ``drive`` and return the crept output."""
        out = self._instant * drive
        states = self._states
        for k, alpha in enumerate(self._alpha):
            states[k] += (drive - states[k]) * alpha
            out += self._amplitudes[k] * states[k]
        return out


class SyringePump:
    """One motor-driven syringe pump with a PID loop on its (noisy) pressure sensor.

    As in the paper, the motor speed limit is scaled to the size of the target step, so any
    step is ramped in about ``ramp_time_s`` and settles within about 1.5 s. The chamber
    leaks slowly, which the integral term removes. ``vent()`` opens a valve to atmosphere
    until the next target arrives.
    """

    def __init__(self, config: PumpConfig) -> None:
        self._c = config
        self._motor_alpha = (
            1.0 if config.motor_time_constant_s == 0.0
            else 1.0 - math.exp(-config.substep_s / config.motor_time_constant_s)
        )
        self._vent_decay = math.exp(-config.substep_s / config.vent_time_constant_s)
        self.pressure_kpa = 0.0
        self.target_kpa = 0.0
        self.venting = False
        self._rate_limit_kpa_s = config.min_rate_kpa_s
        self._speed_kpa_s = 0.0
        self._integral = 0.0
        self._last_error: float | None = None

    def set_target(self, target_kpa: float) -> None:
        """New target; a changed target rescales the pump speed to the step size."""
        step = abs(target_kpa - self.target_kpa)
        if step > 0.0:
            c = self._c
            self._rate_limit_kpa_s = min(max(step / c.ramp_time_s, c.min_rate_kpa_s),
                                         c.max_rate_kpa_s)
        if self.venting:
            self.venting = False
            self._integral = 0.0
            self._last_error = None
        self.target_kpa = target_kpa

    def vent(self) -> None:
        """Open the vent valve: the target drops to 0 and the chamber empties."""
        self.venting = True
        self.target_kpa = 0.0
        self._speed_kpa_s = 0.0
        self._integral = 0.0
        self._last_error = None

    def advance(self, sensed_kpa: float) -> None:
        """One substep of the loop, given the sensor reading taken at its start."""
        c = self._c
        dt = c.substep_s
        if self.venting:
            self.pressure_kpa *= self._vent_decay
            return
        error = self.target_kpa - sensed_kpa
        derivative = 0.0 if self._last_error is None else (error - self._last_error) / dt
        self._last_error = error
        command = c.kp_per_s * error + c.ki_per_s2 * self._integral + c.kd * derivative
        limit = self._rate_limit_kpa_s
        if -limit < command < limit:
            self._integral += error * dt  # conditional integration: no wind-up
        else:
            command = limit if command > 0.0 else -limit
        self._speed_kpa_s += (command - self._speed_kpa_s) * self._motor_alpha
        pressure = self.pressure_kpa + dt * (self._speed_kpa_s - c.leak_per_s * self.pressure_kpa)
        self.pressure_kpa = pressure if pressure > 0.0 else 0.0


def bend_fraction(drive_kpa: float, config: ActuationConfig) -> float:
    """Dead band, then a tanh saturation: 0 below the dead band, 1 at full-scale pressure."""
    over = drive_kpa - config.dead_band_kpa
    if over <= 0.0:
        return 0.0
    full = config.full_scale_pressure_kpa - config.dead_band_kpa
    return math.tanh(over / config.saturation_kpa) / math.tanh(full / config.saturation_kpa)


def twist_factor(fraction: float, config: ActuationConfig) -> float:
    """cos(twist): how much of a segment's curvature stays in the camera's plane."""
    onset = config.twist_onset_fraction
    if fraction <= onset:
        return 1.0
    ramp = (fraction - onset) / (1.0 - onset)
    return math.cos(math.radians(config.max_twist_deg) * ramp * ramp)
