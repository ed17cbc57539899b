"""Delay coordinates around every lifted kind: the embedding, shapes, save/load, the MPC."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.control import Target, build_controller
from controllers.models.artifact import load_model, save_model
from controllers.models.delay import DelayEmbedded, embed_dataset, embedded_columns
from controllers.training import train_model
from hardware.dataset import Dataset
from hardware.errors import ConfigError
from hardware.limits import SafetyLimits

DELAYS = 2
FEW_EPOCHS = {"max_epochs": 2, "patience": None}


def test_the_embedding_stacks_past_states_and_inputs(position_dataset: Dataset) -> None:
    emb = embed_dataset(position_dataset, DELAYS)
    assert emb.state_columns == embedded_columns(("x_mm", "y_mm"), position_dataset.input_columns,
                                                 DELAYS)
    assert emb.n_state == 2 * (DELAYS + 1) + 2 * DELAYS
    assert emb.n_samples == position_dataset.n_samples - DELAYS * 3  # three trials
    x, u = position_dataset.trial_arrays()[1]
    ex, eu = emb.trial_arrays()[1]
    k = 10  # row k of the embedded trial is sample k + DELAYS of the original
    assert np.array_equal(ex[k, :2], x[k + DELAYS])
    assert np.array_equal(ex[k, 2:4], x[k + DELAYS - 1])
    assert np.array_equal(ex[k, 4:6], x[k + DELAYS - 2])
    assert np.array_equal(ex[k, 6:8], u[k + DELAYS - 1])
    assert np.array_equal(ex[k, 8:10], u[k + DELAYS - 2])
    assert np.array_equal(eu[k], u[k + DELAYS])
    assert emb.manifest["delay_embedding"]["delays"] == DELAYS


def test_no_delays_is_refused(position_dataset: Dataset) -> None:
    with pytest.raises(ConfigError, match="delays >= 1"):
        embed_dataset(position_dataset, 0)


@pytest.fixture(scope="module")
def delay_models(position_dataset: Dataset) -> dict:
    return {kind: train_model(kind, position_dataset, delays=DELAYS, monomial_degree=2,
                              **(FEW_EPOCHS if kind in ("nink", "link") else {}))[0]
            for kind in ("nink", "link", "mbkm", "ssm")}


@pytest.mark.parametrize("kind", ["nink", "link", "mbkm", "ssm"])
def test_a_delay_model_has_the_physical_shapes(delay_models, kind) -> None:
    model = delay_models[kind]
    assert isinstance(model, DelayEmbedded) and model.kind == kind
    n, m, N = 2, 2, model.n_lift
    assert (model.n_state, model.n_input) == (n, m)
    assert model.inner.n_state == n * (DELAYS + 1) + m * DELAYS
    assert model.A.shape == (N, N) and model.B.shape == (N, m)
    assert model.lift(np.zeros(n)).shape == (N,)
    assert model.lift_held(np.zeros((4, n)), np.ones((4, m))).shape == (4, N)
    assert model.decode_state(model.lift(np.zeros((3, n)))).shape == (3, n)
    X = model.rollout(np.zeros((5, n)) + [80.0, 0.0], np.full((5, 7, m), 20.0))
    assert X.shape == (5, 8, n) and np.isfinite(X).all()
    C = model.linear_readout
    assert C is None if kind in ("nink", "link") else C.shape == (n, N)
    # the held input matters: a model with memory lifts the same pose differently
    assert not np.allclose(model.lift_held(np.array([80.0, 0.0]), np.array([30.0, 10.0])),
                           model.lift(np.array([80.0, 0.0])))
    assert set(model.provenance["metrics"]["r_step"]) == {"x_mm", "y_mm"}


@pytest.mark.parametrize("kind", ["nink", "link", "mbkm", "ssm"])
def test_a_delay_model_survives_save_and_load(delay_models, kind, tmp_path) -> None:
    model = delay_models[kind]
    loaded = load_model(save_model(model, tmp_path / kind), expect_kind=kind)
    assert isinstance(loaded, DelayEmbedded) and loaded.delays == DELAYS
    x0, U = np.array([81.0, 2.0]), np.full((9, 2), 25.0)
    u_before = np.array([10.0, 5.0])
    assert np.allclose(loaded.predict(x0, U, u_before), model.predict(x0, U, u_before))
    assert loaded.manifest["lifting"]["delays"] == DELAYS
    assert loaded.manifest["lifting"]["inner"]["dims"]["n_state"] == 10


def test_a_delay_nink_encodes_its_input_from_the_pose_alone(delay_models) -> None:
    model = delay_models["nink"]
    assert model.inner.net.input_state_dims == 2
    x, u = np.array([[80.0, 3.0]]), np.array([[20.0, 30.0]])
    back = model.decode_input(x, model.encode_input(x, u))
    assert back.shape == (1, 2) and np.isfinite(back).all()


def test_a_delay_model_plans_through_the_mpc(delay_models) -> None:
    model = delay_models["ssm"]
    controller = build_controller("ssm", model, SafetyLimits(), 0.5)
    x0 = model.predict(np.array([80.0, 0.0]), np.zeros((60, 2)))[-1]
    target_state = model.predict(x0, np.full((60, 2), 25.0))[-1]
    plan = controller.plan(x0, Target(*target_state), 30)
    assert plan.pressures_kpa.shape == (30, 2)
    assert np.linalg.norm(plan.predicted_states[-1] - target_state) < 1.0


def test_a_wrapper_refuses_an_inner_model_of_the_wrong_size(delay_models) -> None:
    with pytest.raises(ConfigError, match="coordinates"):
        DelayEmbedded(delay_models["ssm"].inner, 1, ("x_mm", "y_mm"), ("p1", "p2"))


def test_a_delay_model_is_scored_on_its_true_histories(delay_models, position_dataset) -> None:
    from controllers.evaluation.report import evaluate_models

    model = delay_models["ssm"]
    _, test = position_dataset.split_by_trial()
    metrics = evaluate_models({"ssm": model}, test, 20).metrics_of("ssm")
    assert metrics == {k: v for k, v in model.provenance["metrics"].items() if k != "horizon"}
    assert set(metrics["r_step"]) == {"x_mm", "y_mm"}


def test_a_pose_delay_model_holds_three_states_against_two_inputs(pose_dataset: Dataset
                                                                  ) -> None:
    model, _ = train_model("ssm", pose_dataset, delays=DELAYS)
    assert (model.n_state, model.n_input) == (3, 2)
    assert model.lift_held(np.zeros(3), np.ones(2)).shape == (model.n_lift,)
    assert model.lift_held(np.zeros((4, 3)), np.ones(2)).shape == (4, model.n_lift)
    assert model.predict(np.zeros(3), np.ones((5, 2))).shape == (6, 3)
