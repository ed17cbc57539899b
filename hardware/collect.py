"""The data-collection protocols: the paper's random walk (section IV-B), optionally with holds.

Each chamber's target follows ``q[k+1] = q[k] + d[k] * dq[k]`` with ``d`` in {-1, +1} and
``dq`` an integer 0..10 kPa, both random, clipped to the pressure range. The camera samples
at 2 Hz. Because it only uses the session, the same code collects from the real rig.

The paper's walk changes the pressures every 0.5 s, so its data never show a settled
catheter: creep with a 15 s time constant, and the plant's pose after a long hold, are
outside what a model trained on it has seen, yet an open-loop plan ends in exactly such a
hold. With ``hold_probability`` > 0, each sample may start a hold instead: a jump to a
uniformly drawn pressure pair (optionally reached by a decaying dither, see
:func:`decaying_dither`), held for a drawn number of samples, after which the walk goes on
from there. ``PROTOCOLS["paper"]`` is the paper's protocol, which reproduces its tables.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from hardware.dataset import Dataset
from hardware.errors import ConfigError, MarkerNotFoundError
from hardware.pose import STATE_NAMES
from hardware.session import RigSession
from hardware.version import software_version

log = logging.getLogger(__name__)

INPUT_COLUMNS = ("p1_cmd_kpa", "p2_cmd_kpa")
MEASURED_COLUMNS = ("p1_meas_kpa", "p2_meas_kpa")
TIME_COLUMNS = ("step", "time_s", "stage_mm")

ProgressCallback = Callable[[int, int], None]

HoldApproach = Literal["step", "dither"]


def decaying_dither(final_kpa: np.ndarray, amplitude_kpa: float, swings: int,
                    low_kpa: float, high_kpa: float) -> np.ndarray:
    """(swings, m) pressures alternating around `final_kpa` with a linearly decaying
    amplitude, each clipped to [low, high]; the last row is `final_kpa` itself.

    Rate-independent (play) hysteresis keeps the branch of the last reversal; an alternation
    that shrinks to zero leaves every play near the final pressure whatever came before, so
    the catheter ends on its central (anhysteretic) curve, the one a model fitted to data
    from both branches predicts. Amplitudes: A, -A (s-2)/(s-1), ..., then 0.
    """
    final = np.asarray(final_kpa, dtype=float)
    if swings < 1:
        raise ValueError(f"a dither needs at least one swing, got {swings}")
    if swings == 1 or amplitude_kpa <= 0.0:
        return np.repeat(final[None], max(swings, 1), axis=0)
    scale = amplitude_kpa * (1.0 - np.arange(swings) / (swings - 1))
    signs = np.where(np.arange(swings) % 2 == 0, 1.0, -1.0)
    return np.clip(final[None] + (scale * signs)[:, None], low_kpa, high_kpa)


class CollectionProtocol(BaseModel):
    """The random-walk protocol, optionally with holds (2,586 samples in five trials)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    trial_sizes: tuple[int, ...] = (500, 500, 500, 500, 586)
    sample_period_s: float = Field(0.5, gt=0.0, description="camera period (2 Hz)")
    max_step_kpa: int = Field(10, ge=0, description="largest |dq| per step")
    pressure_min_kpa: float = Field(0.0, ge=0.0)
    pressure_max_kpa: float = Field(60.0, gt=0.0)
    settle_s: float = Field(5.0, ge=0.0, description="vented rest before each trial")
    frame_retries: int = Field(2, ge=0, description="re-reads when a marker is not seen")
    hold_probability: float = Field(0.0, ge=0.0, lt=1.0, description="chance per walk "
                                    "sample that a hold begins (0: the paper's walk)")
    hold_samples: tuple[int, int] = Field((20, 60), description="shortest and longest hold, "
                                          "samples (both inclusive)")
    hold_approach: HoldApproach = Field("step", description="a hold's pressure is reached "
                                        "by a step, or by a decaying dither around it")
    dither_amplitude_kpa: float = Field(10.0, ge=0.0, description="first swing of a dither")
    dither_swings: int = Field(6, ge=1, description="samples a dither takes, the last one "
                               "at the hold's pressure")

    @model_validator(mode="after")
    def _valid(self) -> CollectionProtocol:
        if not self.trial_sizes or min(self.trial_sizes) < 2:
            raise ValueError("every trial needs at least 2 samples")
        if self.pressure_min_kpa >= self.pressure_max_kpa:
            raise ValueError("pressure_min_kpa must be below pressure_max_kpa")
        if not 1 <= self.hold_samples[0] <= self.hold_samples[1]:
            raise ValueError("hold_samples must be (shortest, longest) with 1 <= shortest "
                             "<= longest")
        return self

    @property
    def n_samples(self) -> int:
        return sum(self.trial_sizes)


PROTOCOLS: dict[str, CollectionProtocol] = {
    "paper": CollectionProtocol(),
    "holds": CollectionProtocol(hold_probability=0.03),
    "dithered-holds": CollectionProtocol(hold_probability=0.03, hold_approach="dither"),
}
"""Named protocols: ``paper`` reproduces the paper's tables (section IV-B)."""
DEFAULT_PROTOCOL = "paper"
"""What ``catheter collect`` uses unless told otherwise."""

TRIAL_SETS: dict[str, tuple[int, ...]] = {
    "paper": (500, 500, 500, 500, 586),
    "paper3x": (500,) * 14 + (586,),
}
"""Named trial sizes: ``paper`` is the paper's 2,586 samples (reproduces its tables; the
console's first start collects these, for a start within a minute); ``paper3x`` is three
times as many samples in trials of the same length (7,586), which measured better open loop
on the selection seeds (docs/results.md). The last trial is always the held-out one, the one
before it the validation trial."""
DEFAULT_TRIAL_SET = "paper3x"
"""What ``catheter collect`` and a collection job take unless told otherwise: the set that
measured best (at 2 Hz on the real rig, 63 minutes against the paper's 22)."""


def trial_sizes_of(spec: str) -> tuple[int, ...]:
    """A named trial set (TRIAL_SETS) or comma-separated samples per trial."""
    if spec in TRIAL_SETS:
        return TRIAL_SETS[spec]
    try:
        sizes = tuple(int(s) for s in spec.split(",") if s.strip())
    except ValueError:
        raise ConfigError(f"trials must be one of {sorted(TRIAL_SETS)} or comma-separated "
                          f"sample counts, got {spec!r}") from None
    if not sizes:
        raise ConfigError("trials must name at least one trial")
    return sizes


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
        queued: list[np.ndarray] = []  # the pressures of a hold under way, one per sample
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
            if not queued and protocol.hold_probability > 0.0 \
                    and rng.random() < protocol.hold_probability:
                queued = list(_hold(protocol, rng, n_in, low, high))
            if queued:
                q = queued.pop(0)
            else:
                direction = rng.choice((-1.0, 1.0), size=n_in)
                magnitude = rng.integers(0, protocol.max_step_kpa + 1, size=n_in)
                q = np.clip(q + direction * magnitude, low, high)
            session.set_pressures_kpa(q)
            rows.append([trial, step, t, stage, *q, *measured, *pose.as_array(3)])
            session.wait_s(protocol.sample_period_s)
            done += 1
            if progress is not None:
                progress(done, protocol.n_samples)
    session.zero_targets()  # the normal end of a collection: targets to zero (VENT is the e-stop's)
    return _build(rows, protocol, seed, session)


def _hold(protocol: CollectionProtocol, rng: np.random.Generator, n_in: int, low: float,
          high: float) -> np.ndarray:
    """One hold's pressures, one row per sample: the approach, then the held pressure."""
    target = rng.uniform(low, high, size=n_in)
    length = int(rng.integers(protocol.hold_samples[0], protocol.hold_samples[1] + 1))
    if protocol.hold_approach == "dither":
        approach = decaying_dither(target, protocol.dither_amplitude_kpa,
                                   protocol.dither_swings, low, high)
    else:
        approach = target[None]
    return np.vstack([approach, np.repeat(target[None], length, axis=0)])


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
