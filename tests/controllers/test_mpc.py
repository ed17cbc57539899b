"""The lifted MPC on systems whose answer is known: a linear plant and a fake NINK.

The toy models here are also the plants of the planner tests (test_planner.py imports them).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pytest
import scipy.sparse as sp

from controllers.models.base import LiftedLinearModel
from controllers.mpc import LiftedMPC, MPCSettings, QPSolver, SolveResult
from controllers.mpc.equilibrium import equilibrium_target, shared_unit_spread
from hardware.errors import ConfigError
from hardware.limits import SafetyLimits

PERIOD_S = 0.5


class ToyLinearModel(LiftedLinearModel):
    """x[k+1] = A x[k] + B u[k] with the identity lift: a model whose MPC answer is known."""

    kind: ClassVar[str] = "ssm"
    input_is_linear: ClassVar[bool] = True

    def __init__(self, A: np.ndarray | None = None, B: np.ndarray | None = None,
                 box_kpa: tuple[float, float] = (0.0, 60.0)) -> None:
        self._A = np.array([[0.6, 0.1], [0.0, 0.7]]) if A is None else np.asarray(A, float)
        self._B = np.array([[0.2, 0.0], [0.05, 0.15]]) if B is None else np.asarray(B, float)
        self._box = box_kpa

    n_state = property(lambda self: self._A.shape[0])
    n_input = property(lambda self: self._B.shape[1])
    n_lift = property(lambda self: self._A.shape[0])
    A = property(lambda self: self._A)
    B = property(lambda self: self._B)

    def lift(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=float)

    def decode_state(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z, dtype=float)

    def encode_input(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(u, dtype=float)

    def decode_input(self, x: np.ndarray, u_tilde: np.ndarray) -> np.ndarray:
        return np.asarray(u_tilde, dtype=float)

    @property
    def input_tilde_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.full(self.n_input, self._box[0]), np.full(self.n_input, self._box[1])

    @property
    def linear_readout(self) -> np.ndarray:
        return np.eye(self.n_state)

    @property
    def manifest(self) -> dict[str, Any]:
        return {"kind": self.kind}

    def steady_state(self, u_kpa: np.ndarray) -> np.ndarray:
        return np.linalg.solve(np.eye(self.n_state) - self._A, self._B @ u_kpa)


class ToyNonlinearInputModel(ToyLinearModel):
    """A fake NINK: u_tilde = u/60 + 0.2 tanh(x_0/10), whose box decodes beyond 0..60 kPa."""

    kind: ClassVar[str] = "nink"
    input_is_linear: ClassVar[bool] = False

    def __init__(self) -> None:
        super().__init__(B=np.array([[12.0, 0.0], [3.0, 9.0]]))

    def _offset(self, x: np.ndarray) -> np.ndarray:
        return 0.2 * np.tanh(np.asarray(x, dtype=float)[..., :1] / 10.0)

    def encode_input(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(u, dtype=float) / 60.0 + self._offset(x)

    def decode_input(self, x: np.ndarray, u_tilde: np.ndarray) -> np.ndarray:
        return (np.asarray(u_tilde, dtype=float) - self._offset(x)) * 60.0

    @property
    def input_tilde_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.full(2, -0.5), np.full(2, 1.6)

    @property
    def linear_readout(self) -> None:
        return None


def make_mpc(model: LiftedLinearModel, limits: SafetyLimits | None = None,
             **settings: Any) -> LiftedMPC:
    return LiftedMPC(model, limits or SafetyLimits(), PERIOD_S, MPCSettings(**settings))


def test_reaches_a_reachable_target_within_the_constraints() -> None:
    model = ToyLinearModel()
    u_star = np.array([30.0, 20.0])
    target = model.steady_state(u_star)
    plan = make_mpc(model).plan(np.zeros(2), target, steps=30)
    assert np.linalg.norm(plan.predicted_states[-1] - target) < 0.05
    assert np.allclose(plan.pressures_kpa[-1], u_star, atol=0.5)
    assert plan.pressures_kpa.min() >= 0.0 and plan.pressures_kpa.max() <= 60.0
    steps = np.diff(np.vstack([np.zeros(2), plan.pressures_kpa]), axis=0)
    assert np.abs(steps).max() <= 40.0 * PERIOD_S + 1e-9
    assert plan.fallback_steps == 0 and len(plan.log) == 30
    assert all(r.status == "solved" and r.iterations > 0 for r in plan.log)


def test_the_plan_matches_the_model_rollout_of_its_own_pressures() -> None:
    model = ToyLinearModel()
    plan = make_mpc(model).plan(np.array([1.0, -1.0]), model.steady_state(np.array([10, 40.0])),
                                steps=12)
    assert np.allclose(model.predict(plan.predicted_states[0], plan.pressures_kpa),
                       plan.predicted_states)


def test_an_unreachable_target_saturates_at_the_pressure_box() -> None:
    model = ToyLinearModel()
    plan = make_mpc(model).plan(np.zeros(2), model.steady_state(np.array([90.0, 90.0])), 40)
    assert np.allclose(plan.pressures_kpa[-1], [60.0, 60.0], atol=1e-2)
    assert plan.pressures_kpa.max() <= 60.0
    assert plan.clipped_steps == 0


def test_a_tight_rate_limit_holds_on_every_step() -> None:
    model = ToyLinearModel()
    limits = SafetyLimits(max_pressure_rate_kpa_s=4.0)  # 2 kPa per 0.5 s step
    u0 = np.array([10.0, 10.0])
    plan = make_mpc(model, limits).plan(model.steady_state(u0),
                                        model.steady_state(np.array([50.0, 0.0])), 25,
                                        u_prev_kpa=u0)
    steps = np.diff(np.vstack([u0, plan.pressures_kpa]), axis=0)
    assert np.abs(steps).max() <= 2.0 + 1e-9
    assert steps[:, 0].max() > 1.9  # it does move at the limit toward the far target


def test_a_start_outside_the_box_walks_in_at_the_rate_limit() -> None:
    model = ToyLinearModel(box_kpa=(0.0, 40.0))
    target = model.steady_state(np.array([40.0, 0.0]))
    plan = make_mpc(model).plan(np.zeros(2), target, 5, u_prev_kpa=np.array([58.0, 0.0]))
    assert plan.fallback_steps == 0
    assert plan.pressures_kpa[0, 0] == pytest.approx(40.0, abs=1e-2)
    low = make_mpc(model).plan(np.zeros(2), np.zeros(2), 5, u_prev_kpa=np.array([58.0, 0.0]))
    assert low.pressures_kpa[0, 0] == pytest.approx(38.0, abs=1e-2)  # 20 kPa per step down


def test_the_readout_cost_needs_a_linear_readout() -> None:
    with pytest.raises(ConfigError, match="linear read-out"):
        make_mpc(ToyNonlinearInputModel(), readout_weight=1.0)
    plan = make_mpc(ToyLinearModel(), readout_weight=1.0, lifted_weight=0.0).plan(
        np.zeros(2), ToyLinearModel().steady_state(np.array([20.0, 20.0])), 30)
    assert np.allclose(plan.pressures_kpa[-1], [20.0, 20.0], atol=0.5)


def test_a_failed_solve_falls_back_to_the_shifted_previous_plan(monkeypatch) -> None:
    model = ToyLinearModel()
    mpc = make_mpc(model)
    real_solve = mpc.solver.solve
    seen: dict[int, np.ndarray] = {}

    def flaky(q, lower, upper, x0=None):
        call = len(seen)
        seen[call] = None if x0 is None else x0.copy()
        if call in (2, 3):
            return SolveResult(None, "primal infeasible", 3, 40, 1e-5)
        return real_solve(q, lower, upper, x0)

    monkeypatch.setattr(mpc.solver, "solve", flaky)
    plan = mpc.plan(np.zeros(2), model.steady_state(np.array([40.0, 30.0])), 8)
    assert [r.fallback for r in plan.log] == [False, False, True, True] + [False] * 4
    assert plan.log[2].status == "primal infeasible"
    # steps 2 and 3 apply entries 1 and 2 of the plan solved at step 1
    assert np.allclose(plan.pressures_kpa[2], seen[2][:2])
    assert np.allclose(plan.pressures_kpa[3], seen[2][2:4])
    assert np.all(plan.pressures_kpa[2:4] > 1.0)  # never zeros


def test_a_failure_before_any_plan_holds_the_previous_input(monkeypatch) -> None:
    mpc = make_mpc(ToyLinearModel())
    monkeypatch.setattr(mpc.solver, "solve",
                        lambda *a, **k: SolveResult(None, "maximum iterations reached", 2,
                                                    4000, 1e-3))
    plan = mpc.plan(np.zeros(2), np.ones(2), 3, u_prev_kpa=np.array([12.0, 7.0]))
    assert np.allclose(plan.pressures_kpa, [[12.0, 7.0]] * 3)
    assert plan.fallback_steps == 3


def test_the_solver_wrapper_reports_infeasible_and_invalid_data() -> None:
    P = sp.csc_matrix(np.eye(2))
    A = sp.csc_matrix(np.vstack([np.eye(2), np.eye(2)]))
    solver = QPSolver(P, A, np.zeros(4), np.ones(4))
    infeasible = solver.solve(np.zeros(2), np.array([0, 0, 2, 2.0]), np.array([1, 1, 3, 3.0]))
    assert not infeasible.ok and "infeasible" in infeasible.status
    invalid = solver.solve(np.zeros(2), np.array([1, 0, 0, 0.0]), np.zeros(4))
    assert not invalid.ok and invalid.status == "invalid data"
    nan = solver.solve(np.array([np.nan, 0.0]), np.zeros(4), np.ones(4))
    assert not nan.ok
    good = solver.solve(np.array([-1.0, 1.0]), np.zeros(4), np.ones(4))
    assert good.ok and np.allclose(good.x, [1.0, 0.0], atol=1e-3)


def test_nink_pressures_are_decoded_clipped_and_counted() -> None:
    model = ToyNonlinearInputModel()
    # far beyond what 60 kPa reaches: u_tilde runs to its box (1.6), which decodes to ~90 kPa
    target = np.linalg.solve(np.eye(2) - model.A, model.B @ np.array([1.5, 1.5]))
    plan = make_mpc(model).plan(np.zeros(2), target, 20)
    assert plan.clipped_steps > 0
    assert plan.clipped_steps == sum(r.clipped for r in plan.log)
    assert plan.pressures_kpa.min() >= 0.0 and plan.pressures_kpa.max() <= 60.0
    steps = np.diff(np.vstack([np.zeros(2), plan.pressures_kpa]), axis=0)
    assert np.abs(steps).max() <= 20.0 + 1e-9
    assert np.allclose(plan.pressures_kpa[-1], 60.0)
    # the prediction follows the clipped pressure actually applied, not the raw u_tilde
    assert np.allclose(model.predict(np.zeros(2), plan.pressures_kpa), plan.predicted_states)


def test_nink_reachable_target_needs_no_clipping() -> None:
    model = ToyNonlinearInputModel()
    u_star = np.array([24.0, 18.0])
    x = np.zeros(2)
    for _ in range(200):  # the fixed point of the nonlinear-input model at u_star
        x = model.A @ x + model.B @ model.encode_input(x, u_star)
    plan = make_mpc(model).plan(np.zeros(2), x, 30)
    assert np.linalg.norm(plan.predicted_states[-1] - x) < 0.1
    assert np.allclose(plan.pressures_kpa[-1], u_star, atol=0.5)


def test_a_monotone_plan_moves_each_chamber_one_way_only() -> None:
    model = ToyLinearModel()
    u_star = np.array([30.0, 20.0])
    target = model.steady_state(u_star)
    free = make_mpc(model).plan(np.zeros(2), target, 30)
    assert (free.pressures_kpa.max(axis=0) > u_star + 1.0).any()  # the free plan overshoots
    plan = make_mpc(model, monotone=True).plan(np.zeros(2), target, 30, u_des_kpa=u_star)
    steps = np.diff(np.vstack([np.zeros(2), plan.pressures_kpa]), axis=0)
    assert steps.min() >= -1e-6
    assert np.linalg.norm(plan.predicted_states[-1] - target) < 0.1
    # from a held higher pressure the same target is approached from above
    u0 = np.array([55.0, 50.0])
    down = make_mpc(model, monotone=True).plan(model.steady_state(u0), target, 30,
                                               u_prev_kpa=u0, u_des_kpa=u_star)
    steps = np.diff(np.vstack([u0, down.pressures_kpa]), axis=0)
    assert steps.max() <= 1e-6
    assert np.allclose(down.pressures_kpa[-1], u_star, atol=0.5)


def test_a_monotone_nink_plan_is_projected_after_decoding() -> None:
    model = ToyNonlinearInputModel()
    u_star = np.array([24.0, 18.0])
    x = np.zeros(2)
    for _ in range(200):
        x = model.A @ x + model.B @ model.encode_input(x, u_star)
    plan = make_mpc(model, monotone=True).plan(np.zeros(2), x, 30, u_des_kpa=u_star)
    steps = np.diff(np.vstack([np.zeros(2), plan.pressures_kpa]), axis=0)
    assert steps.min() >= -1e-9
    assert np.allclose(model.predict(np.zeros(2), plan.pressures_kpa), plan.predicted_states)


def test_a_monotone_plan_needs_the_target_pressure_and_rate_rows() -> None:
    with pytest.raises(ConfigError, match="rate-limited"):
        MPCSettings(monotone=True, rate_limited=False)
    with pytest.raises(ConfigError, match="u_des_kpa"):
        make_mpc(ToyLinearModel(), monotone=True, target="lift").plan(np.zeros(2), np.ones(2),
                                                                      3)


@pytest.mark.parametrize("model", [ToyLinearModel(), ToyNonlinearInputModel()])
def test_an_equilibrium_target_finds_the_pressure_that_holds_the_target(model) -> None:
    u_star = np.array([24.0, 18.0])
    x = np.zeros(2)
    for _ in range(300):  # the model's fixed point at u_star
        x = model.A @ x + model.B @ model.encode_input(x, u_star)
    mpc = make_mpc(model, target="equilibrium")
    z_des, u_des = mpc.lifted_target(x, u_star + np.array([5.0, -4.0]))  # a poor guess
    np.testing.assert_allclose(u_des, u_star, atol=1e-3)
    np.testing.assert_allclose(z_des, model.lift(x), atol=1e-3)
    plan = mpc.plan(np.zeros(2), x, 40, u_des_kpa=u_star + 3.0)
    np.testing.assert_allclose(plan.pressures_kpa[-1], u_star, atol=0.5)
    no_guess = mpc.plan(np.zeros(2), x, 40)  # the search starts mid-box instead
    np.testing.assert_allclose(no_guess.pressures_kpa[-1], u_star, atol=0.5)
    with pytest.raises(ConfigError, match="target"):
        MPCSettings(target="nowhere")


def test_the_equilibrium_target_weighs_millimetres_alike_on_every_axis() -> None:
    # The tip barely moves in x (spread 0.1 mm) and far in y (10 mm); the target lies 0.5 mm
    # off the model's reach in x. Scaled per state, being 0.5 mm off in x outweighed 13 mm
    # in y and the fixed point stayed at rest (MBKM did this on the bench).
    model = ToyLinearModel(A=np.zeros((2, 2)), B=np.array([[-0.05, 0.0], [0.7, 0.0]]))
    spread = np.array([0.1, 10.0])
    shared = shared_unit_spread(spread, ("x_mm", "y_mm"))
    np.testing.assert_allclose(shared, np.sqrt((0.1**2 + 10.0**2) / 2.0))
    x_des, guess, low, high = np.array([0.5, 13.0]), np.array([18.0, 0.0]), 0.0, 60.0
    _, u_per_state = equilibrium_target(model, x_des, guess, low, high, spread)
    _, u_shared = equilibrium_target(model, x_des, guess, low, high, shared)
    assert u_per_state[0] < 5.0
    assert abs(0.7 * u_shared[0] - 13.0) < 0.5


def test_shared_unit_spreads_keep_units_apart() -> None:
    spread = np.array([1.0, 7.0, 5.0])
    np.testing.assert_allclose(shared_unit_spread(spread, ("x_mm", "y_mm", "theta_deg")),
                               [5.0, 5.0, 5.0])
    np.testing.assert_allclose(shared_unit_spread(spread, ()), spread)  # no names: as given
