"""The plant-config file: every parameter of the simulated catheter, validated by pydantic.

A lab describes its own catheter design in one JSON file (docs/plant-config.md documents each
field). Unknown keys and out-of-range values raise :class:`~hardware.errors.ConfigError`
naming the file and the field.
"""

from __future__ import annotations

import hashlib
import json
import logging
from importlib import resources
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from hardware.errors import ConfigError

log = logging.getLogger(__name__)

DEFAULT_CONFIG_RESOURCE = "default_plant.json"


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GeometryConfig(_Section):
    """Lengths along the backbone: base, bend 1, link, bend 2, tip (paper Fig. 3, eq. 18)."""

    base_length_mm: float = Field(5.0, ge=0.0, le=100.0, description="straight base, mm")
    segment_lengths_mm: tuple[float, float] = Field(
        (30.0, 30.0), description="unpressurised lengths of bend segments 1 and 2, mm"
    )
    link_length_mm: float = Field(10.0, ge=0.0, le=100.0, description="straight link, mm")
    tip_length_mm: float = Field(
        8.0, ge=6.0, le=30.0,
        description="rigid straight tip, mm (the camera's near-tip marker sits 5 mm back)",
    )
    element_length_mm: float = Field(
        2.5, ge=0.2, le=10.0, description="target length of one rod element, mm"
    )

    @model_validator(mode="after")
    def _segments(self) -> GeometryConfig:
        if not all(5.0 <= length <= 200.0 for length in self.segment_lengths_mm):
            raise ValueError("segment_lengths_mm must lie in [5, 200] mm")
        return self


class StiffnessConfig(_Section):
    """Bending stiffness of the rod sections."""

    segment_ei_n_mm2: tuple[float, float] = Field(
        (15.0, 15.0), description="bending stiffness EI of bend segments 1 and 2, N mm^2"
    )
    straight_ei_n_mm2: float = Field(
        25.0, gt=0.0, le=1e5, description="EI of the base and the link, N mm^2"
    )
    pressure_stiffening: float = Field(
        0.25, ge=0.0, le=2.0,
        description="fractional EI increase of a segment at full-scale actuation",
    )

    @model_validator(mode="after")
    def _positive(self) -> StiffnessConfig:
        if not all(0.0 < ei <= 1e5 for ei in self.segment_ei_n_mm2):
            raise ValueError("segment_ei_n_mm2 must lie in (0, 1e5] N mm^2")
        return self


class ActuationConfig(_Section):
    """Pressure -> bending: dead band, saturation, elongation, twist and coupling."""

    full_scale_pressure_kpa: float = Field(
        60.0, gt=0.0, le=200.0, description="pressure at which the full-scale bend is reached"
    )
    full_scale_bend_deg: tuple[float, float] = Field(
        (36.0, -53.0),
        description="signed bend of segments 1 and 2 at full scale, deg (+: towards +y)",
    )
    dead_band_kpa: float = Field(
        4.0, ge=0.0, le=30.0, description="no bending below this drive, kPa"
    )
    saturation_kpa: float = Field(
        45.0, gt=0.0, le=1000.0, description="tanh scale of the saturating map above the dead band"
    )
    curvature_taper: float = Field(
        0.6, ge=-0.9, le=0.9,
        description="linear curvature taper along a segment (+: more bending at its base)",
    )
    elongation_fraction: float = Field(
        0.05, ge=0.0, le=0.2, description="segment lengthening at full-scale actuation"
    )
    twist_onset_fraction: float = Field(
        0.6, ge=0.0, lt=1.0, description="actuation fraction where off-plane twist starts"
    )
    max_twist_deg: float = Field(
        25.0, ge=0.0, le=80.0,
        description="off-plane twist at full scale; projected curvature scales by cos(twist)",
    )
    coupling_fraction: float = Field(
        0.1, ge=0.0, le=0.5,
        description="fraction of segment 2's bend that its lumen adds to segment 1",
    )

    @model_validator(mode="after")
    def _bends(self) -> ActuationConfig:
        if not all(0.5 <= abs(b) <= 150.0 for b in self.full_scale_bend_deg):
            raise ValueError("full_scale_bend_deg magnitudes must lie in [0.5, 150] deg")
        if self.dead_band_kpa >= self.full_scale_pressure_kpa:
            raise ValueError("dead_band_kpa must be below full_scale_pressure_kpa")
        return self


class HysteresisConfig(_Section):
    """Rate-independent Prandtl-Ishlinskii hysteresis on each chamber's pressure."""

    loop_width_fraction: float = Field(
        0.07, ge=0.0, le=0.2,
        description="mid-scale loop width (pressure gap between branches at equal bend) "
        "as a fraction of full-scale pressure",
    )
    n_play_operators: int = Field(5, ge=1, le=50, description="number of play operators")
    max_play_radius_kpa: float = Field(
        12.0, gt=0.0, description="largest play radius, kPa (radii spread evenly up to it)"
    )


class CreepConfig(_Section):
    """Viscoelastic creep: a Prony series on the bending drive."""

    amplitudes: tuple[float, ...] = Field(
        (0.03, 0.04), description="fraction of the drive that arrives late, one per term"
    )
    time_constants_s: tuple[float, ...] = Field(
        (2.0, 15.0), description="time constant of each Prony term, s"
    )

    @model_validator(mode="after")
    def _terms(self) -> CreepConfig:
        if len(self.amplitudes) != len(self.time_constants_s):
            raise ValueError("amplitudes and time_constants_s must have the same length")
        if any(a < 0.0 for a in self.amplitudes) or sum(self.amplitudes) > 0.5:
            raise ValueError("amplitudes must be >= 0 and sum to at most 0.5")
        if any(not 0.05 <= t <= 1000.0 for t in self.time_constants_s):
            raise ValueError("time_constants_s must lie in [0.05, 1000] s")
        return self


class PumpConfig(_Section):
    """Syringe pumps: PID on the sensed pressure, speed scaled to the target step."""

    kp_per_s: float = Field(8.0, ge=0.0, le=100.0, description="proportional gain, 1/s")
    ki_per_s2: float = Field(4.0, ge=0.0, le=500.0, description="integral gain, 1/s^2")
    kd: float = Field(0.0, ge=0.0, le=1.0, description="derivative gain, dimensionless")
    ramp_time_s: float = Field(
        1.2, gt=0.05, le=10.0,
        description="pump speed = |target step| / ramp_time_s, so a target settles in ~1.5 s",
    )
    min_rate_kpa_s: float = Field(5.0, gt=0.0, le=1000.0, description="slowest pump speed, kPa/s")
    max_rate_kpa_s: float = Field(80.0, gt=0.0, le=1000.0, description="fastest pump speed, kPa/s")
    motor_time_constant_s: float = Field(
        0.04, ge=0.0, le=1.0, description="motor speed lag, s"
    )
    leak_per_s: float = Field(0.02, ge=0.0, le=1.0, description="chamber leak rate, 1/s")
    vent_time_constant_s: float = Field(
        0.08, gt=0.0, le=5.0, description="pressure decay time when vented, s"
    )
    max_pressure_kpa: float = Field(
        100.0, gt=0.0, le=500.0, description="highest target the pumps can physically hold"
    )
    substep_s: float = Field(
        0.01, ge=0.001, le=0.05, description="fixed integration step of the pump loop, s"
    )


class SensorConfig(_Section):
    """Pressure sensors (MPRLS-like)."""

    noise_sigma_kpa: float = Field(0.15, ge=0.0, le=5.0, description="white noise, kPa")


class FabricationConfig(_Section):
    """Spread between printed catheters: each seed draws one catheter (all may be zero)."""

    curvature_gain_sigma: float = Field(
        0.04, ge=0.0, le=0.3, description="relative spread of each segment's bend gain"
    )
    pre_bend_sigma_deg: float = Field(
        1.5, ge=0.0, le=20.0, description="spread of each segment's unpressurised bend, deg"
    )
    base_angle_sigma_deg: float = Field(
        0.8, ge=0.0, le=10.0, description="spread of the clamp heading, deg"
    )
    stage_misalignment_sigma_deg: float = Field(
        0.5, ge=0.0, le=10.0, description="spread of the stage axis direction from +x, deg"
    )


class GravityConfig(_Section):
    """In-plane gravity from a tilted table."""

    tilt_deg: float = Field(2.5, ge=0.0, le=30.0, description="table tilt from horizontal, deg")
    direction_deg: float = Field(
        -90.0, ge=-180.0, le=180.0, description="downhill direction in the table plane, deg from +x"
    )
    mass_per_length_g_mm: float = Field(
        0.014, ge=0.0, le=1.0, description="catheter mass per length, g/mm"
    )


class PlantConfig(_Section):
    """All parameters of the simulated catheter bench."""

    geometry: GeometryConfig = GeometryConfig()
    stiffness: StiffnessConfig = StiffnessConfig()
    actuation: ActuationConfig = ActuationConfig()
    hysteresis: HysteresisConfig = HysteresisConfig()
    creep: CreepConfig = CreepConfig()
    pump: PumpConfig = PumpConfig()
    sensor: SensorConfig = SensorConfig()
    fabrication: FabricationConfig = FabricationConfig()
    gravity: GravityConfig = GravityConfig()

    @model_validator(mode="after")
    def _consistent(self) -> PlantConfig:
        full = self.actuation.full_scale_pressure_kpa
        if self.hysteresis.max_play_radius_kpa > full / 4.0:
            raise ValueError(
                "hysteresis.max_play_radius_kpa must be at most a quarter of "
                "actuation.full_scale_pressure_kpa"
            )
        if play_weight_total(self.hysteresis, full) > 1.0:
            raise ValueError(
                "hysteresis.loop_width_fraction is too wide for max_play_radius_kpa "
                "(raise the radius)"
            )
        if self.pump.min_rate_kpa_s > self.pump.max_rate_kpa_s:
            raise ValueError("pump.min_rate_kpa_s must not exceed pump.max_rate_kpa_s")
        return self

    def config_hash(self) -> str:
        """sha256 of the canonical JSON (sorted keys, no spaces): the provenance key."""
        canonical = json.dumps(self.model_dump(mode="json"), sort_keys=True,
                               separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()


def play_radii_kpa(hysteresis: HysteresisConfig) -> list[float]:
    """Play radii spread evenly up to the largest one."""
    n = hysteresis.n_play_operators
    return [hysteresis.max_play_radius_kpa * (i + 1) / n for i in range(n)]


def play_weight_total(hysteresis: HysteresisConfig, full_scale_kpa: float) -> float:
    """Total play weight giving the configured loop width.

    In mid-scale every play is saturated, so the ascending and descending branches are the
    linear part shifted by -/+ sum(w_i r_i): the pressure gap at equal output is
    2 sum(w_i r_i). With equal weights that sets the total to width * p_full / (2 mean r).
    """
    radii = play_radii_kpa(hysteresis)
    mean_radius = sum(radii) / len(radii)
    return hysteresis.loop_width_fraction * full_scale_kpa / (2.0 * mean_radius)


def _describe(error: ValidationError) -> str:
    parts = []
    for item in error.errors():
        field = ".".join(str(part) for part in item["loc"]) or "(top level)"
        parts.append(f"{field}: {item['msg']}")
    return "; ".join(parts)


def parse_plant_config(data: object, source: str) -> PlantConfig:
    """Validate a decoded JSON object; errors name ``source`` and the offending field."""
    try:
        return PlantConfig.model_validate(data)
    except ValidationError as e:
        raise ConfigError(f"invalid plant config {source}: {_describe(e)}") from e


def load_plant_config(path: str | Path | None = None) -> PlantConfig:
    """Load and validate a plant-config JSON; None loads the packaged default."""
    if path is None:
        source = f"hardware/data/{DEFAULT_CONFIG_RESOURCE}"
        text = resources.files("hardware").joinpath("data", DEFAULT_CONFIG_RESOURCE).read_text()
    else:
        source = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as e:
            raise ConfigError(f"cannot read plant config {source}: {e}") from e
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(
            f"plant config {source} is not valid JSON (line {e.lineno}, column {e.colno}): "
            f"{e.msg}"
        ) from e
    config = parse_plant_config(data, source)
    log.debug("loaded plant config %s (hash %s)", source, config.config_hash()[:12])
    return config
