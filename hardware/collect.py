"""The paper's data-collection protocol (section IV-B), run through a rig session.

Each chamber's target follows ``q[k+1] = q[k] + d[k] * dq[k]`` with ``d`` in {-1, +1} and
``dq`` an integer 0..10 kPa, both random, clipped to the pressure range. The camera samples
at 2 Hz. Because it only uses the session, the same code collects from the real rig.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from datetime import UTC, datetime

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from hardware.dataset import Dataset
from hardware.errors import MarkerNotFoundError
from hardware.pose import STATE_NAMES
from hardware.session import RigSession
from hardware.version import software_version

log = logging.getLogger(__name__)

INPUT_COLUMNS = ("p1_cmd_kpa", "p2_cmd_kpa")
MEASURED_COLUMNS = ("p1_meas_kpa", "p2_meas_kpa")
TIME_COLUMNS = ("step", "time_s", "stage_mm")

ProgressCallback = Callable[[int, int], None]


class CollectionProtocol(BaseModel):
    """The random-walk protocol; defaults are the paper's (2,586 samples in five trials)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    trial_sizes: tuple[int, ...] = (500, 500, 500, 500, 586)
    sample_period_s: float = Field(0.5, gt=0.0, description="camera period (2 Hz)")
    max_step_kpa: int = Field(10, ge=0, description="largest |dq| per step")
    pressure_min_kpa: float = Field(0.0, ge=0.0)
    pressure_max_kpa: float = Field(60.0, gt=0.0)
    settle_s: float = Field(5.0, ge=0.0, description="vented rest before each trial")
    frame_retries: int = Field(2, ge=0, description="re-reads when a marker is not seen")

    @model_validator(mode="after")
    def _valid(self) -> CollectionProtocol:
        if not self.trial_sizes or min(self.trial_sizes) < 2:
            raise ValueError("every trial needs at least 2 samples")
        if self.pressure_min_kpa >= self.pressure_max_kpa:
            raise ValueError("pressure_min_kpa must be below pressure_max_kpa")
        return self

    @property
    def n_samples(self) -> int:
        return sum(self.trial_sizes)


class CollectionInterruptedError(MarkerNotFoundError):
    """Tracking failed mid-collection; ``partial`` holds every sample recorded before."""

    def __init__(self, message: str, partial: Dataset | None) -> None:
        super().__init__(message)
        self.partial = partial


def collect_dataset(
    session: RigSession,
    protocol: CollectionProtocol | None = None,
    seed: int = 0,
    progress: ProgressCallback | None = None,
) -> Dataset:
    """Run the protocol and return the dataset (manifest: protocol, seed, rig provenance)."""
    protocol = protocol or CollectionProtocol()
    low = max(protocol.pressure_min_kpa, session.limits.min_pressure_kpa)
    high = min(protocol.pressure_max_kpa, session.limits.max_pressure_kpa)
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    n_in = session.n_inputs
    rows: list[list[float]] = []
    done = 0
    for trial, size in enumerate(protocol.trial_sizes):
        session.set_pressures_kpa(np.full(n_in, low))
        session.wait_s(protocol.settle_s)
        q = np.full(n_in, low)
        for step in range(size):
            try:
                pose = _measure(session, protocol.frame_retries)
            except MarkerNotFoundError as e:
                partial = _build(rows, protocol, seed, session) if rows else None
                raise CollectionInterruptedError(
                    f"trial {trial} step {step}: {e}; {len(rows)} samples kept", partial
                ) from e
            status = session.status()  # pressures and stage in one exchange
            measured, stage, t = status.pressures_kpa, status.stage_mm, status.time_s
            direction = rng.choice((-1.0, 1.0), size=n_in)
            magnitude = rng.integers(0, protocol.max_step_kpa + 1, size=n_in)
            q = np.clip(q + direction * magnitude, low, high)
            session.set_pressures_kpa(q)
            rows.append([trial, step, t, stage, *q, *measured, *pose.as_array(3)])
            session.wait_s(protocol.sample_period_s)
            done += 1
            if progress is not None:
                progress(done, protocol.n_samples)
    session.set_pressures_kpa(np.full(n_in, low))
    return _build(rows, protocol, seed, session)


def _measure(session: RigSession, retries: int):
    """One pose, re-reading the camera up to `retries` times when a marker is not seen."""
    for attempt in range(retries):
        try:
            return session.measure_pose()
        except MarkerNotFoundError:
            log.warning("marker not seen, re-reading the camera (attempt %d)", attempt + 1)
    return session.measure_pose()


def _build(rows, protocol: CollectionProtocol, seed: int, session: RigSession) -> Dataset:
    table = np.array(rows, dtype=float)
    columns = ("trial", *TIME_COLUMNS, *INPUT_COLUMNS, *MEASURED_COLUMNS, *STATE_NAMES)
    manifest = {
        "source": "catheter collect",
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "protocol": protocol.model_dump(mode="json"),
        "seed": seed,
        "rig": session.provenance(),
        "software_version": software_version(),
        "measured_input_columns": list(MEASURED_COLUMNS),
    }
    return Dataset(columns, table, INPUT_COLUMNS, STATE_NAMES, manifest)
