"""The PCC baseline's damped-least-squares step and its offline plan."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.control import DLSController, Target, build_controller, dls_step
from hardware.errors import ConfigError, UnreachableTargetError
from hardware.limits import SafetyLimits


class AffinePCC:
    """A PCC-like model with a known Jacobian: tip = c + G q (+ a heading row)."""

    kind = "pcc"
    n_input = 2

    def __init__(self, with_heading: bool = False) -> None:
        self.G = np.array([[-0.05, -0.04], [0.6, -0.5]])
        self.c = np.array([60.0, 0.0])
        if with_heading:
            self.G = np.vstack([self.G, [1.2, -1.0]])
            self.c = np.append(self.c, 0.0)

    def tip_state(self, q_kpa: np.ndarray) -> np.ndarray:
        return self.c + self.G @ np.asarray(q_kpa, dtype=float)

    def jacobian(self, q_kpa: np.ndarray) -> np.ndarray:
        return self.G.copy()


def test_dls_step_matches_the_hand_computed_case() -> None:
    # (J'J + I)^-1 J' dx with J = diag(1, 2), dx = (1, 1): diag(1/2, 1/5) (1, 2) = (0.5, 0.4)
    J = np.diag([1.0, 2.0])
    assert np.allclose(dls_step(J, np.ones(2), damping=1.0), [0.5, 0.4])
    # with P = diag(2, 1): J' P dx = (2, 2) -> (1.0, 0.4)
    assert np.allclose(dls_step(J, np.ones(2), 1.0, P=np.diag([2.0, 1.0])), [1.0, 0.4])


def test_dls_step_is_the_damped_least_squares_minimiser() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(3))
    J, dx, lam = rng.normal(size=(3, 2)), rng.normal(size=3), 0.3
    dq = dls_step(J, dx, lam)
    stacked = np.vstack([J, np.sqrt(lam) * np.eye(2)])
    ref = np.linalg.lstsq(stacked, np.concatenate([dx, np.zeros(2)]), rcond=None)[0]
    assert np.allclose(dq, ref)


def test_the_offline_plan_reaches_a_reachable_target() -> None:
    model = AffinePCC()
    controller = build_controller("pcc", model, SafetyLimits())
    assert isinstance(controller, DLSController)
    q_star = np.array([30.0, 10.0])
    x_star = model.tip_state(q_star)
    plan = controller.plan(model.tip_state(np.zeros(2)), Target(*x_star), steps=40)
    assert np.allclose(plan.pressures_kpa[-1], q_star, atol=0.5)
    assert np.linalg.norm(plan.predicted_states[-1] - x_star) < 0.2
    steps = np.diff(np.vstack([np.zeros(2), plan.pressures_kpa]), axis=0)
    assert np.abs(steps).max() <= 20.0 + 1e-9
    assert plan.pressures_kpa.min() >= 0.0 and plan.pressures_kpa.max() <= 60.0


def test_the_plan_carries_the_measured_offset() -> None:
    model = AffinePCC()
    target = Target(*model.tip_state(np.array([20.0, 20.0])))
    measured = model.tip_state(np.zeros(2)) + np.array([0.0, 1.0])  # model 1 mm off in y
    plan = build_controller("pcc", model, SafetyLimits()).plan(measured, target, 40)
    assert np.allclose(plan.predicted_states[0], measured)
    assert np.linalg.norm(plan.predicted_states[-1][:2] - target.position_mm) < 0.2


def test_a_position_target_ignores_the_heading_row() -> None:
    model = AffinePCC(with_heading=True)
    q_star = np.array([10.0, 40.0])
    x_star = model.tip_state(q_star)
    plan = build_controller("pcc", model, SafetyLimits()).plan(
        model.tip_state(np.zeros(2)), Target(x_star[0], x_star[1]), 40)
    assert np.allclose(plan.pressures_kpa[-1], q_star, atol=0.5)


def test_unreachable_targets_and_bad_settings_are_refused() -> None:
    model = AffinePCC()
    with pytest.raises(UnreachableTargetError) as info:
        build_controller("pcc", model, SafetyLimits()).plan(
            model.tip_state(np.zeros(2)), Target(60.0, 80.0), 10)
    assert info.value.nearest is not None
    with pytest.raises(ConfigError, match="damping"):
        DLSController(model, SafetyLimits(), damping=0.0)
    with pytest.raises(ConfigError, match="needs a 'nink' model, got 'pcc'"):
        build_controller("nnkm", model, SafetyLimits())
