"""The simulated catheter: pumps, actuation layers and the elastica rod on a virtual clock.

Chamber 1 bends the proximal segment, chamber 2 the distal one (signs from
``actuation.full_scale_bend_deg``). ``step(dt_s)`` integrates the pumps, hysteresis and creep
at the fixed ``pump.substep_s``; the rod is solved lazily, when a shape is asked for, and
cached on its actuation state, so a 0.5 s sample costs well under 2 ms.

One seed is split into independent SeedSequence streams (fabrication spread, the pump loop's
sensor noise, the sensor readings handed out). The same seed and commands give bit-identical
trajectories however often shapes or readings are asked for, however time is split into
steps, and whatever else the caller does with its own copy of the seed.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass

import numpy as np

from hardware.errors import ConsoleError
from hardware.plant.actuation import (
    PlayHysteresis,
    PronyCreep,
    SyringePump,
    bend_fraction,
    twist_factor,
)
from hardware.plant.config import PlantConfig, play_radii_kpa, play_weight_total
from hardware.plant.rod import PlanarRodSolver, RodProblem, RodSolution
from hardware.pose import Pose

log = logging.getLogger(__name__)

GRAVITY_M_S2 = 9.81
N_CHAMBERS = 2
NOISE_BLOCK = 512  # substeps of pump-loop noise drawn at once


class PlantInputError(ConsoleError, ValueError):
    """A command to the simulated plant is malformed (wrong shape, NaN, beyond the pumps)."""


@dataclass(frozen=True)
class Fabrication:
    """One printed catheter's deviations from the nominal design, drawn from the seed."""

    curvature_gain: tuple[float, float]
    pre_bend_deg: tuple[float, float]
    base_angle_deg: float
    stage_misalignment_deg: float

    @classmethod
    def draw(cls, config: PlantConfig, seed: np.random.SeedSequence) -> Fabrication:
        f = config.fabrication
        z = np.random.default_rng(seed).standard_normal(6).tolist()
        return cls(
            curvature_gain=(1.0 + f.curvature_gain_sigma * z[0],
                            1.0 + f.curvature_gain_sigma * z[1]),
            pre_bend_deg=(f.pre_bend_sigma_deg * z[2], f.pre_bend_sigma_deg * z[3]),
            base_angle_deg=f.base_angle_sigma_deg * z[4],
            stage_misalignment_deg=f.stage_misalignment_sigma_deg * z[5],
        )


def _child(seed: np.random.SeedSequence, index: int) -> np.random.SeedSequence:
    """The index-th child of ``seed`` without mutating it (unlike ``spawn``)."""
    return np.random.SeedSequence(entropy=seed.entropy, spawn_key=(*seed.spawn_key, index),
                                  pool_size=seed.pool_size)


class _Layout:
    """Element arrays of the rod: base, bend 1, link, bend 2, rigid tip."""

    def __init__(self, config: PlantConfig) -> None:
        g = config.geometry
        lengths = (g.base_length_mm, g.segment_lengths_mm[0], g.link_length_mm,
                   g.segment_lengths_mm[1])
        counts = [0 if length == 0.0 else max(1, math.ceil(length / g.element_length_mm - 1e-9))
                  for length in lengths]
        counts[1] = max(counts[1], 4)
        counts[3] = max(counts[3], 4)
        self.n_elements = sum(counts) + 1
        edges = np.cumsum([0, *counts, 1])
        self.segment = (slice(edges[1], edges[2]), slice(edges[3], edges[4]))
        self.segment_counts = (counts[1], counts[3])
        self.length_mm = np.concatenate(
            [np.full(n, length / n) for length, n in zip(lengths, counts, strict=True) if n]
            + [np.array([g.tip_length_mm])]
        )
        self.rigid = np.zeros(self.n_elements, dtype=bool)
        self.rigid[-1] = True
        # straight sections' EI; the segments' entries are set per solve (the tip is rigid)
        self.ei_n_mm2 = np.full(self.n_elements, config.stiffness.straight_ei_n_mm2)
        # curvature along a segment relative to its mean: a linear taper, mean exactly 1
        self.taper_profile = tuple(
            1.0 + config.actuation.curvature_taper * (1.0 - 2.0 * (np.arange(n) + 0.5) / n)
            for n in self.segment_counts
        )


class SimulatedPlant:
    """The simulated dual-segment pneumatic catheter (see the module docstring)."""

    def __init__(self, config: PlantConfig, seed: np.random.SeedSequence | int) -> None:
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        self.config = config
        self.fabrication = Fabrication.draw(config, _child(seq, 0))
        self._loop_rng = np.random.default_rng(_child(seq, 1))
        self._read_rng = np.random.default_rng(_child(seq, 2))
        self._lock = threading.RLock()
        full = config.actuation.full_scale_pressure_kpa
        weight = play_weight_total(config.hysteresis, full)
        radii = play_radii_kpa(config.hysteresis)
        substep = config.pump.substep_s
        self._pumps = [SyringePump(config.pump) for _ in range(N_CHAMBERS)]
        self._hysteresis = [PlayHysteresis(radii, weight, full) for _ in range(N_CHAMBERS)]
        self._creep = [PronyCreep(config.creep.amplitudes, config.creep.time_constants_s, substep)
                       for _ in range(N_CHAMBERS)]
        self._drive_kpa = [0.0] * N_CHAMBERS
        self._noise_rows: list[list[float]] = []
        self._noise_index = 0
        self._time_s = 0.0
        self._pending_s = 0.0
        self._stage_mm = 0.0
        self._layout = _Layout(config)
        self._solver = PlanarRodSolver()
        self._cache_key: tuple[float, ...] | None = None
        self._solution: RodSolution | None = None
        g = config.gravity
        load = g.mass_per_length_g_mm * 1e-3 * GRAVITY_M_S2 * math.sin(math.radians(g.tilt_deg))
        direction = math.radians(g.direction_deg)
        self._load_n_mm = np.array([load * math.cos(direction), load * math.sin(direction)])
        misalign = math.radians(self.fabrication.stage_misalignment_deg)
        self._stage_axis = np.array([math.cos(misalign), math.sin(misalign)])
        log.debug("simulated plant %s, %d rod elements, %s", config.config_hash()[:12],
                  self._layout.n_elements, self.fabrication)

    # --- commands -------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """Virtual clock, s."""
        with self._lock:
            return self._time_s

    def set_pressure_targets_kpa(self, targets_kpa: np.ndarray | list[float]) -> None:
        """Both chambers' pressure targets (kPa); safety limits are the firmware's job."""
        targets = np.asarray(targets_kpa, dtype=float).ravel()
        top = self.config.pump.max_pressure_kpa
        if targets.size != N_CHAMBERS or not np.all(np.isfinite(targets)):
            raise PlantInputError(f"expected {N_CHAMBERS} finite targets, got {targets.tolist()}")
        if np.any(targets < 0.0) or np.any(targets > top):
            raise PlantInputError(
                f"pressure targets {targets.tolist()} kPa outside what the pumps hold [0, {top}]"
            )
        with self._lock:
            for pump, target in zip(self._pumps, targets.tolist(), strict=True):
                pump.set_target(target)

    def vent(self) -> None:
        """Open both vent valves; the pressures decay to 0 until new targets arrive."""
        with self._lock:
            for pump in self._pumps:
                pump.vent()

    def set_stage_carriage_mm(self, x_mm: float) -> None:
        """Place the catheter base: the carriage position along the (slightly skew) stage axis."""
        if not math.isfinite(x_mm):
            raise PlantInputError(f"stage position must be finite, got {x_mm!r}")
        with self._lock:
            self._stage_mm = float(x_mm)

    def step(self, dt_s: float) -> None:
        """Advance the virtual clock by ``dt_s``: pumps, hysteresis and creep per substep."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise PlantInputError(f"time step must be finite and >= 0, got {dt_s!r}")
        with self._lock:
            substep = self.config.pump.substep_s
            self._time_s += dt_s
            self._pending_s += dt_s
            n = int(self._pending_s / substep + 1e-6)  # float sums of ticks land just short
            if n == 0:
                return
            self._pending_s = max(self._pending_s - n * substep, 0.0)
            chambers = list(zip(self._pumps, self._hysteresis, self._creep, strict=True))
            drive = self._drive_kpa
            for _ in range(n):
                row = self._next_loop_noise()
                for c, (pump, hysteresis, creep) in enumerate(chambers):
                    pump.advance(pump.pressure_kpa + row[c])
                    drive[c] = creep.update(hysteresis.update(pump.pressure_kpa))

    def _next_loop_noise(self) -> list[float]:
        """The pump loop's sensor noise for one substep, drawn in blocks.

        Block draws keep the cost per substep low and make the trajectory independent of how
        the caller splits time: 50 x step(0.01) equals step(0.5) bit for bit.
        """
        if self._noise_index == len(self._noise_rows):
            sigma = self.config.sensor.noise_sigma_kpa
            self._noise_rows = (sigma * self._loop_rng.standard_normal(
                (NOISE_BLOCK, N_CHAMBERS))).tolist()
            self._noise_index = 0
        row = self._noise_rows[self._noise_index]
        self._noise_index += 1
        return row

    # --- readings -------------------------------------------------------------------------

    def true_pressures_kpa(self) -> np.ndarray:
        """Chamber pressures without sensor noise, kPa, shape (2,)."""
        with self._lock:
            return np.array([pump.pressure_kpa for pump in self._pumps])

    def sensor_pressures_kpa(self) -> np.ndarray:
        """What the pressure sensors read now (true + white noise), kPa, shape (2,)."""
        with self._lock:
            noise = self.config.sensor.noise_sigma_kpa * self._read_rng.standard_normal(2)
            return self.true_pressures_kpa() + noise

    def pressure_targets_kpa(self) -> np.ndarray:
        """The pumps' current targets, kPa, shape (2,)."""
        with self._lock:
            return np.array([pump.target_kpa for pump in self._pumps])

    def bend_angles_deg(self) -> tuple[float, float]:
        """Projected bend of segments 1 and 2 now (deg), after every actuation layer."""
        with self._lock:
            theta1, theta2 = self._segment_state()[:2]
            return math.degrees(theta1), math.degrees(theta2)

    def backbone_mm(self) -> np.ndarray:
        """World-frame backbone (K, 2) in mm, base to tip; the last element is the rigid tip."""
        with self._lock:
            solution = self._solve()
            base = self._stage_mm * self._stage_axis
            return solution.nodes_mm + base

    def tip_pose(self) -> Pose:
        """Tip position (mm) and heading (deg from +x) in the world frame."""
        with self._lock:
            solution = self._solve()
            tip = solution.nodes_mm[-1] + self._stage_mm * self._stage_axis
            heading = math.degrees(math.remainder(float(solution.heading_rad[-1]), 2 * math.pi))
            return Pose(float(tip[0]), float(tip[1]), 180.0 if heading == -180.0 else heading)

    # --- internals ------------------------------------------------------------------------

    def _segment_state(self) -> tuple[float, float, float, float, float, float]:
        """(bend1, bend2 [rad], length1, length2 [mm], EI1, EI2) from the current drives."""
        a = self.config.actuation
        fab = self.fabrication
        n1, n2 = (bend_fraction(d, a) for d in self._drive_kpa)
        full1, full2 = (math.radians(b) for b in a.full_scale_bend_deg)
        bend1 = fab.curvature_gain[0] * (full1 * n1 * twist_factor(n1, a)
                                         + a.coupling_fraction * full2 * n2)
        bend2 = fab.curvature_gain[1] * full2 * n2 * twist_factor(n2, a)
        bend1 += math.radians(fab.pre_bend_deg[0])
        bend2 += math.radians(fab.pre_bend_deg[1])
        l1, l2 = self.config.geometry.segment_lengths_mm
        e = a.elongation_fraction
        length1 = l1 * (1.0 + e * (n1 + a.coupling_fraction * n2))
        length2 = l2 * (1.0 + e * n2)
        ei1, ei2 = self.config.stiffness.segment_ei_n_mm2
        stiffen = self.config.stiffness.pressure_stiffening
        return bend1, bend2, length1, length2, ei1 * (1.0 + stiffen * n1), ei2 * (
            1.0 + stiffen * n2)

    def _solve(self) -> RodSolution:
        key = self._segment_state()
        if key == self._cache_key and self._solution is not None:
            return self._solution
        lay = self._layout
        h = lay.length_mm.copy()
        ei = lay.ei_n_mm2.copy()
        kappa = np.zeros(lay.n_elements)
        for i, (seg, n, profile) in enumerate(
                zip(lay.segment, lay.segment_counts, lay.taper_profile, strict=True)):
            bend, length, stiffness = key[i], key[2 + i], key[4 + i]
            h[seg] = length / n
            ei[seg] = stiffness
            kappa[seg] = bend / length * profile
        problem = RodProblem(h, ei, kappa, lay.rigid, self._load_n_mm,
                             math.radians(self.fabrication.base_angle_deg))
        self._solution = self._solver.solve(problem)
        self._cache_key = key
        return self._solution
