"""Safety limits enforced by the driver and, independently, by the firmware."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from hardware.errors import SafetyLimitError


class SafetyLimits(BaseModel):
    """Hard limits of the rig. Nothing above them is ever sent to the pumps or the stage."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    min_pressure_kpa: float = Field(0.0, ge=0.0, description="lowest chamber pressure target")
    max_pressure_kpa: float = Field(60.0, gt=0.0, le=200.0, description="highest target")
    max_pressure_rate_kpa_s: float = Field(
        40.0, gt=0.0, description="largest target change per second the MPC may plan"
    )
    stage_min_mm: float = Field(-5.0, description="stage soft limit, low end")
    stage_max_mm: float = Field(40.0, description="stage soft limit, high end")

    @model_validator(mode="after")
    def _ordered(self) -> SafetyLimits:
        if self.min_pressure_kpa >= self.max_pressure_kpa:
            raise ValueError("min_pressure_kpa must be below max_pressure_kpa")
        if self.stage_min_mm >= self.stage_max_mm:
            raise ValueError("stage_min_mm must be below stage_max_mm")
        return self

    def check_pressures(self, pressures_kpa: np.ndarray | list[float]) -> np.ndarray:
        """Return the pressures as an array, or raise if any is NaN or out of limits."""
        p = np.asarray(pressures_kpa, dtype=float).ravel()
        if not np.all(np.isfinite(p)):
            raise SafetyLimitError(f"pressure targets must be finite, got {p.tolist()}")
        low, high = self.min_pressure_kpa, self.max_pressure_kpa
        bad = (p < low) | (p > high)
        if np.any(bad):
            raise SafetyLimitError(
                f"pressure targets {p.tolist()} kPa outside the safety limits "
                f"[{low}, {high}] kPa (chamber {int(np.flatnonzero(bad)[0]) + 1})"
            )
        return p

    def check_stage(self, position_mm: float) -> float:
        """Return the stage target, or raise if it is NaN or beyond the soft limits."""
        x = float(position_mm)
        if not np.isfinite(x):
            raise SafetyLimitError(f"stage target must be finite, got {x}")
        if not self.stage_min_mm <= x <= self.stage_max_mm:
            raise SafetyLimitError(
                f"stage target {x} mm outside the soft limits "
                f"[{self.stage_min_mm}, {self.stage_max_mm}] mm"
            )
        return x
