"""Model interface: shapes, round trips, fixed EDMD exponents, rollout = iterated steps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from controllers.models.base import BoxScaler, ModelInputError
from controllers.models.linear import LinearStateSpace
from controllers.models.monomial import MonomialKoopman, monomial_exponents
from controllers.models.neural import build_neural_model
from controllers.models.pcc import PCCModel
from hardware.dataset import Dataset
from hardware.errors import ConfigError, NotFittedError


def neural(kind: str, ds: Dataset, seed: int = 0):
    scaler = BoxScaler.fit(ds.inputs) if kind == "nink" else BoxScaler.scale_only(ds.inputs)
    model = build_neural_model(kind, BoxScaler.fit(ds.states), scaler, ds.state_columns,
                               ds.input_columns, generator=torch.Generator().manual_seed(seed))
    u_tilde = model.encode_input(ds.states, ds.inputs)
    model.tilde_bounds = (u_tilde.min(axis=0), u_tilde.max(axis=0))
    return model


def all_models(ds: Dataset) -> list:
    return [neural("nink", ds), neural("link", ds), MonomialKoopman().fit(ds),
            LinearStateSpace().fit(ds)]


def iterate_one_step(model, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
    """What predict must equal: z <- A z + B encode_input(decode(z), u), one step at a time."""
    z = model.lift(x0)
    xs = [model.decode_state(z)]
    for u in U:
        z = model.A @ z + model.B @ model.encode_input(xs[-1], u)
        xs.append(model.decode_state(z))
    return np.array(xs)


def test_monomial_exponents_have_a_fixed_documented_order() -> None:
    assert monomial_exponents(2, 2).tolist() == [[0, 0], [1, 0], [0, 1], [2, 0], [1, 1], [0, 2]]
    e = monomial_exponents(3, 4)
    assert len(e) == 35  # the paper's MBKM size for the pose
    assert e[0].tolist() == [0, 0, 0] and e[1:4].tolist() == np.eye(3, dtype=int).tolist()
    assert np.all(np.diff(e.sum(axis=1)) >= 0)
    assert np.array_equal(e, monomial_exponents(3, 4))


def test_mbkm_manifest_lists_exponents_and_decodes_its_own_lift(pose_dataset: Dataset) -> None:
    model = MonomialKoopman().fit(pose_dataset)
    lifting = model.manifest["lifting"]
    assert lifting["exponents"] == monomial_exponents(3, 4).tolist()
    assert lifting["variables"] == ["x_mm", "y_mm", "theta_deg"]
    x = pose_dataset.states[:50]
    assert np.allclose(model.decode_state(model.lift(x)), x)
    z = model.lift(x)
    assert np.allclose(z[:, 0], 1.0) and np.all(np.abs(z[:, 1:4]) <= 1 + 1e-9)


@pytest.mark.parametrize("fixture", ["pose_dataset", "position_dataset", "three_chamber_dataset"])
def test_every_model_has_the_dimensions_of_its_data(fixture: str, request) -> None:
    ds: Dataset = request.getfixturevalue(fixture)
    n, m = ds.n_state, ds.n_input
    for model in all_models(ds):
        N = model.n_lift
        assert (model.n_state, model.n_input) == (n, m)
        assert model.A.shape == (N, N) and model.B.shape == (N, m)
        x, u = ds.states[:7], ds.inputs[:7]
        assert model.lift(x).shape == (7, N) and model.lift(x[0]).shape == (N,)
        assert model.decode_state(model.lift(x)).shape == (7, n)
        assert model.encode_input(x, u).shape == (7, m)
        assert model.predict(x[0], u[:5]).shape == (6, n)
        low, high = model.input_tilde_bounds
        assert low.shape == high.shape == (m,) and np.all(low <= high)


def test_linear_input_models_keep_pressures_as_inputs(pose_dataset: Dataset) -> None:
    x, u = pose_dataset.states[:9], pose_dataset.inputs[:9]
    for model in all_models(pose_dataset)[1:]:
        assert model.input_is_linear
        assert np.array_equal(model.encode_input(x, u), u)
        assert np.array_equal(model.decode_input(x, u), u)


@pytest.mark.parametrize("index", range(4))
def test_predict_equals_iterated_one_step_prediction(pose_dataset: Dataset, index: int) -> None:
    model = all_models(pose_dataset)[index]
    x0, U = pose_dataset.states[10], pose_dataset.inputs[10:30]
    assert np.allclose(model.predict(x0, U), iterate_one_step(model, x0, U), atol=1e-9)
    # The batched rollout is the same computation, window by window.
    X0 = pose_dataset.states[[3, 40]]
    UU = np.stack([pose_dataset.inputs[3:23], pose_dataset.inputs[40:60]])
    batched = model.rollout(X0, UU)
    assert np.allclose(batched[1], model.predict(X0[1], UU[1]), atol=1e-9)


def test_ssm_recovers_an_exactly_affine_system() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(3))
    A = np.array([[0.9, 0.1], [-0.05, 0.8]])
    B = np.array([[0.02, 0.0], [0.01, -0.03]])
    c = np.array([0.5, -1.0])
    trials, xs, us = [], [], []
    for t in range(2):
        x = np.zeros(2)
        u = rng.uniform(0, 60, size=(100, 2))
        for k in range(100):
            trials.append(t)
            xs.append(x)
            us.append(u[k])
            x = A @ x + B @ u[k] + c
    ds = Dataset.from_arrays(np.array(trials), np.array(us), np.array(xs),
                             ["p1_cmd_kpa", "p2_cmd_kpa"], ["x_mm", "y_mm"])
    model = LinearStateSpace().fit(ds)
    assert np.allclose(model.A[:2, :2], A) and np.allclose(model.B[:2], B)
    assert np.allclose(model.A[:2, 2], c)


def test_bad_inputs_and_unfitted_models_raise(pose_dataset: Dataset) -> None:
    with pytest.raises(NotFittedError, match="before fit"):
        _ = MonomialKoopman().A
    with pytest.raises(NotFittedError, match="before fit"):
        PCCModel().tip_state(np.zeros(2))
    model = LinearStateSpace().fit(pose_dataset)
    with pytest.raises(ModelInputError, match="3 entries"):
        model.lift(np.zeros(2))
    with pytest.raises(ModelInputError,
                       match=r"NaN or inf: 1 of 3 entries, the first at index \(1,\)"):
        model.predict(np.array([0.0, np.nan, 0.0]), np.zeros((2, 2)))
    with pytest.raises(ConfigError, match="scale_only"):
        build_neural_model("link", BoxScaler.fit(pose_dataset.states),
                           BoxScaler.fit(pose_dataset.inputs), pose_dataset.state_columns,
                           pose_dataset.input_columns, generator=torch.Generator())


def test_pcc_jacobian_matches_finite_differences(pose_dataset: Dataset) -> None:
    model = PCCModel().fit(pose_dataset)
    assert model.tip_state(np.array([[10.0, 20.0]] * 4)).shape == (4, 3)
    for q in (np.array([5.0, 40.0]), np.array([30.0, 30.0]), np.array([0.0, 0.0])):
        eps = 1e-5
        numeric = np.column_stack([(model.tip_state(q + eps * e) - model.tip_state(q - eps * e))
                                   / (2 * eps) for e in np.eye(2)])
        assert np.allclose(model.jacobian(q), numeric, atol=1e-6)


def test_pcc_recovers_its_own_kinematics() -> None:
    """Data made by a PCC chain with quadratic pressure maps is fitted almost exactly."""
    from controllers.models.pcc import chain_forward

    rng = np.random.default_rng(np.random.SeedSequence(7))
    q = rng.uniform(0, 60, size=(120, 2))
    qs = q / 60.0
    theta = np.column_stack([0.8 * qs[:, 0] + 0.3 * qs[:, 0] ** 2, -1.0 * qs[:, 1]])
    length = 30.0 + 1.5 * qs
    tip, phi, _, _ = chain_forward(theta, length, np.array([10.0, 5.0, 5.0]))
    states = np.column_stack([tip, np.degrees(phi)])
    # Row k's input produces row k+1's state.
    ds = Dataset.from_arrays(np.zeros(121), np.vstack([q, q[-1:]]),
                             np.vstack([np.zeros((1, 3)), states]),
                             ["p1_cmd_kpa", "p2_cmd_kpa"], ["x_mm", "y_mm", "theta_deg"])
    model = PCCModel().fit(ds)
    assert np.abs(model.tip_state(q) - states).max() < 0.05
    pos = ds.with_states(("x_mm", "y_mm"))
    assert PCCModel().fit(pos).jacobian(q[0]).shape == (2, 2)
