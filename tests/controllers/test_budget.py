"""The error budget on a synthetic rig whose every part is known: a play (hysteresis) per
chamber, first-order creep, a tracking bias, and a controller whose model and plan are off
by chosen amounts."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from controllers.control import Controller, Plan, Target
from controllers.experiments.budget import (
    PARTS,
    format_budget_table,
    measure_budget,
    run_error_budget,
    summarise,
)
from controllers.experiments.exp1 import Exp1Config
from hardware.limits import SafetyLimits
from hardware.pose import Pose

PERIOD_S = 0.5
GAIN = np.array([[0.05, 0.02], [0.6, -0.4]])   # mm per kPa (x, y) of the effective pressure
OFFSET = np.array([80.0, 1.0])                  # mm at zero pressure
PLAY_KPA = 3.0
CREEP_FRACTION, CREEP_TAU_S = 0.05, 4.0
TRACKING_BIAS = np.array([0.12, -0.2])
MODEL_OFFSET = np.array([0.3, 0.8])             # the model's map is the plant's central map + this
PLAN_MISS = np.array([-0.4, 0.5])               # the plan settles (in the model) this far off


class PlayCreepRig:
    """The slice of RigSession the budget uses, over a static map with play and creep."""

    def __init__(self, creep: float = CREEP_FRACTION) -> None:
        self.config = SimpleNamespace(control_period_s=PERIOD_S)
        self.limits = SafetyLimits()
        self.n_inputs = 2
        self.p = np.zeros(2)
        self.play = np.zeros(2)
        self.creep = creep
        self.slow = OFFSET.copy()
        self.t = 0.0

    def static_mm(self) -> np.ndarray:
        return OFFSET + GAIN @ self.play

    def true_mm(self) -> np.ndarray:
        return (1.0 - self.creep) * self.static_mm() + self.creep * self.slow

    def set_pressures_kpa(self, p: np.ndarray) -> None:
        self.p = self.limits.check_pressures(p)
        self.play = np.clip(self.play, self.p - PLAY_KPA, self.p + PLAY_KPA)

    def read_pressures_kpa(self) -> np.ndarray:
        return self.p.copy()

    def wait_s(self, dt_s: float) -> None:
        self.slow = self.static_mm() + (self.slow - self.static_mm()) * math.exp(
            -dt_s / CREEP_TAU_S)
        self.t += dt_s

    def now_s(self) -> float:
        return self.t

    def measure_pose(self) -> Pose:
        x, y = self.true_mm() + TRACKING_BIAS
        return Pose(x, y, 0.0)

    def backbone_mm(self) -> np.ndarray:
        tip = self.true_mm()
        return np.array([tip - [8.0, 0.0], tip])

    def stage_mm(self) -> float:
        return 0.0

    def provenance(self) -> dict:
        return {"backend": "fake"}


def central_map(p: np.ndarray) -> np.ndarray:
    return OFFSET + GAIN @ p


class OvershootController(Controller):
    """A static model (the central map + MODEL_OFFSET) whose plan aims PLAN_MISS off the
    target and reaches its final pressure from above, after an 8 kPa overshoot."""

    method = "fake"

    def __init__(self) -> None:
        super().__init__(None, SafetyLimits(), PERIOD_S)

    @property
    def n_state(self) -> int:
        return 2

    def _sample_workspace(self, rest_state: np.ndarray):
        raise NotImplementedError("the budget needs no workspace at k = 0")

    def model_mm(self, p: np.ndarray) -> np.ndarray:
        return central_map(p) + MODEL_OFFSET

    def final_pressure(self, target: Target) -> np.ndarray:
        return np.linalg.solve(GAIN, target.position_mm + PLAN_MISS - MODEL_OFFSET - OFFSET)

    def simulate(self, x0: np.ndarray, pressures_kpa: np.ndarray,
                 u_start_kpa: np.ndarray) -> np.ndarray:
        return np.vstack([x0, [self.model_mm(p) for p in np.atleast_2d(pressures_kpa)]])

    def plan(self, x0: np.ndarray, target: Target, steps: int, *,
             u_prev_kpa: np.ndarray | None = None) -> Plan:
        p_f = self.final_pressure(target)
        pressures = np.repeat(p_f[None], steps, axis=0)
        pressures[: steps // 2] += np.linspace(1.0, 8.0, steps // 2)[:, None]
        return Plan(pressures, self.simulate(x0, pressures, np.zeros(2)))


TARGET = Target(82.0, 4.0)


def test_each_part_is_the_one_built_into_the_rig() -> None:
    rig, controller = PlayCreepRig(), OvershootController()
    entry = measure_budget(rig, controller, TARGET, 20, target_id=1)
    p_f = controller.final_pressure(TARGET)
    assert np.allclose(entry.final_pressure_kpa, p_f)
    play = np.full(2, PLAY_KPA)
    parts = entry.parts
    assert np.allclose(parts["planning"], PLAN_MISS, atol=1e-9)
    # from rest the plant is on its ascending branch; the model sits on the central one
    assert np.allclose(parts["steady_map"], -GAIN @ play - MODEL_OFFSET, atol=1e-4)
    # the overshoot leaves it on the descending branch: two play widths above the ramp
    assert np.allclose(parts["path"], 2 * GAIN @ play, atol=1e-4)
    assert np.allclose(parts["tracking"], TRACKING_BIAS, atol=1e-9)
    # creep: how far the true tip still was from its settled pose when the detector fired
    settled = central_map(p_f + play)
    assert np.allclose(parts["creep"], np.array(entry.extra["final_true_mm"]) - settled,
                       atol=1e-4)
    assert 0.0 < np.linalg.norm(parts["creep"]) < 0.3
    # a static model on a rate-independent plant: the parts add up to the error exactly
    assert np.allclose(entry.residual, 0.0, atol=1e-4)
    assert np.allclose(sum(parts.values()), entry.total, atol=1e-4)
    final = entry.attempt.result.final_pose.as_array(2)
    assert np.allclose(entry.total, final - TARGET.position_mm)
    along = sum(entry.along_error(p) for p in PARTS)
    assert along == pytest.approx(entry.error_mm, abs=1e-4)


def test_without_creep_the_creep_part_vanishes() -> None:
    entry = measure_budget(PlayCreepRig(creep=0.0), OvershootController(), TARGET, 20,
                           target_id=1)
    assert np.allclose(entry.parts["creep"], 0.0, atol=1e-9)
    assert np.allclose(entry.residual, 0.0, atol=1e-9)


def test_without_a_true_pose_tracking_is_absent(monkeypatch) -> None:
    rig = PlayCreepRig()
    monkeypatch.setattr(rig, "backbone_mm", lambda: None)
    entry = measure_budget(rig, OvershootController(), TARGET, 20, target_id=1)
    assert entry.parts["tracking"] is None
    # the tracked poses now carry the bias in every rig part; the sum still closes
    assert np.allclose(entry.residual, 0.0, atol=1e-4)


def test_the_report_tabulates_every_part(tmp_path: Path, monkeypatch) -> None:
    import controllers.experiments.budget as budget

    targets = [TARGET, Target(82.8, 6.0)]
    monkeypatch.setattr(budget, "draw_targets", lambda session, config: targets)
    out = run_error_budget(PlayCreepRig(), {"fake": OvershootController()}, tmp_path,
                           Exp1Config(n_targets=2, steps=20), hold_s=30.0)
    assert len(out.entries) == 2
    (summary,) = summarise(out.entries)
    assert summary.n == 2 and summary.residual_mm < 1e-3
    table = format_budget_table([summary])
    assert all(p in table for p in PARTS)
    report = (tmp_path / "budget.md").read_text()
    assert "| 0 | fake |" in report and "Table I of these attempts" in report
    assert (tmp_path / "budget.png").read_bytes()[:4] == b"\x89PNG"
    assert len((tmp_path / "budget.csv").read_text().splitlines()) == 3
