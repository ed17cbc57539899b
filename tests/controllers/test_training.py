"""Training: R-step loss, determinism, input-decoder inversion, beating SSM held out."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from controllers.evaluation.regimes import trial_windows
from controllers.models.base import BoxScaler
from controllers.models.neural import KoopmanNet, build_neural_model
from controllers.training import MODEL_KINDS, TrainProgress, resolve_config, train_model
from controllers.training import loss as loss_module
from controllers.training.loss import WindowBatch, predicted_input_rollout, r_step_terms
from controllers.training.neural import _WeightAverage, _Windows
from controllers.training.synthetic import simulate_catheter
from hardware.dataset import Dataset
from hardware.errors import ConfigError, TrainingDivergedError


@pytest.fixture(scope="module")
def bigger_dataset() -> Dataset:
    """Four trials: two to train, one to validate, one held out."""
    return simulate_catheter(n_trials=4, n_samples=250, seed=5)


@pytest.fixture(scope="module")
def nink_fast(bigger_dataset: Dataset):
    return train_model("nink", bigger_dataset, preset="fast", seed=0, max_epochs=40,
                       batch_size=32)


def unshared(X: torch.Tensor, U: torch.Tensor) -> WindowBatch:
    """Windows that share nothing: every step its own sample (the last input unused)."""
    B, steps, n = X.shape
    last = torch.zeros_like(U[:, :1])
    return WindowBatch(X, U, X.reshape(-1, n), torch.cat([U, last], dim=1).reshape(B * steps, -1),
                       torch.arange(B * steps).reshape(B, steps))


def _tiny_net() -> KoopmanNet:
    net = KoopmanNet(3, 2, nonlinear_input=True, n_lift=6, state_hidden=(8,), input_hidden=(4,))
    net.reset_parameters(torch.Generator().manual_seed(0))
    return net.double()


def test_r_step_loss_rolls_out_from_one_encoding() -> None:
    """The lifted term equals a hand-written loop that encodes x_0 only once, for both the
    recorded and the predicted state in the input encoder."""
    net = _tiny_net()
    X, U = torch.randn(4, 6, 3, dtype=torch.float64), torch.randn(4, 5, 2, dtype=torch.float64)
    for input_state in ("recorded", "predicted"):
        terms = r_step_terms(net, unshared(X, U), input_state)
        z = net.state_encoder(X[:, 0])
        lifted, decoded = [], [torch.mean((net.state_decoder(z) - X[:, 0]) ** 2)]
        for k in range(5):
            x_in = X[:, k] if input_state == "recorded" else net.state_decoder(z)
            z = z @ net.A.T + net.encode_input(x_in, U[:, k]) @ net.B.T
            lifted.append(torch.mean((z - net.state_encoder(X[:, k + 1])) ** 2))
            decoded.append(torch.mean((net.state_decoder(z) - X[:, k + 1]) ** 2))
        assert torch.allclose(terms.lifted, torch.stack(lifted).mean()), input_state
        assert torch.allclose(terms.state, torch.stack(decoded).mean()), input_state
        u_back = net.decode_input(X[:, :-1], net.encode_input(X[:, :-1], U))
        assert torch.allclose(terms.inverse, torch.mean((u_back - U) ** 2)), input_state
        skipped = r_step_terms(net, unshared(X, U), input_state, with_inverse=False)
        assert float(skipped.inverse) == 0.0 and float(terms.inverse.detach()) > 0.0
        assert torch.equal(skipped.lifted, terms.lifted), input_state
        assert torch.equal(skipped.state, terms.state), input_state
    recorded, predicted = (r_step_terms(net, unshared(X, U), s).state
                           for s in ("recorded", "predicted"))
    assert abs(float(recorded.detach() - predicted.detach())) > 1e-9  # the rollouts differ


def test_shared_samples_give_the_same_loss_and_gradient(pose_dataset: Dataset) -> None:
    """Overlapping windows encode each sample once; the windows, the loss and its gradient
    are those of the windows taken one by one, across trial boundaries too."""
    net = _tiny_net()
    state_scaler, input_scaler = (BoxScaler.fit(pose_dataset.states),
                                  BoxScaler.fit(pose_dataset.inputs))
    windows = _Windows(pose_dataset, 5, state_scaler, input_scaler, torch.float64)
    X_all, U_all = trial_windows(pose_dataset, 5)
    idx = torch.tensor([0, 1, 2, 7, len(windows) // 2, len(windows) // 2 + 1, len(windows) - 1])
    shared = windows.batch(idx)
    assert torch.allclose(shared.X, torch.as_tensor(state_scaler.transform(X_all[idx])))
    assert torch.allclose(shared.U, torch.as_tensor(input_scaler.transform(U_all[idx])))
    assert len(shared.samples_x) < shared.X.shape[0] * shared.X.shape[1]
    separate = unshared(shared.X, shared.U)
    for input_state in ("recorded", "predicted"):
        grads = []
        for batch in (shared, separate):
            net.zero_grad()
            loss = r_step_terms(net, batch, input_state).weighted(1.0, 1.0, 1.0)
            loss.backward()
            grads.append((loss.detach(), [p.grad.clone() for p in net.parameters()]))
        (la, ga), (lb, gb) = grads
        assert torch.allclose(la, lb)
        assert all(torch.allclose(a, b) for a, b in zip(ga, gb, strict=True))


def test_weight_average_is_a_debiased_exponential_average_swapped_in_on_request() -> None:
    net = _tiny_net()
    params = list(net.parameters())
    start = [p.detach().clone() for p in params]
    average = _WeightAverage(params, decay=0.75)
    for _ in range(2):                # iterates start + 1 and start + 2
        with torch.no_grad():
            for p in params:
                p.add_(1.0)
        average.update()
    # weights 0.25 * 0.75 and 0.25, renormalised: the initial weights drop out
    expected_shift = (0.1875 * 1 + 0.25 * 2) / (0.1875 + 0.25)
    live = [p.detach().clone() for p in params]
    with average.applied():
        assert all(torch.allclose(p, s + expected_shift) for p, s in zip(params, start,
                                                                          strict=True))
    assert all(torch.equal(p, q) for p, q in zip(params, live, strict=True))
    average.apply()
    assert all(torch.allclose(p, s + expected_shift) for p, s in zip(params, start, strict=True))


def test_predicted_rollout_is_the_models_prediction(pose_dataset: Dataset) -> None:
    """The training rollout of input_state='predicted' is exactly what predict() computes."""
    scale_x, scale_u = BoxScaler.fit(pose_dataset.states), BoxScaler.fit(pose_dataset.inputs)
    model = build_neural_model("nink", scale_x, scale_u, pose_dataset.state_columns,
                               pose_dataset.input_columns,
                               generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    X, U = trial_windows(pose_dataset, 5)
    with torch.no_grad():
        z0 = model.net.state_encoder(torch.as_tensor(scale_x.transform(X[:, 0])))
        _, x_hat = predicted_input_rollout(model.net, z0, torch.as_tensor(scale_u.transform(U)))
    assert np.allclose(scale_x.inverse(x_hat.numpy()), model.rollout(X[:, 0], U), atol=1e-9)


def test_the_config_reaches_the_training_loop(pose_dataset: Dataset) -> None:
    """input_state and ema_decay change what is trained; without a decoder phase the paper
    schedule trains the input decoder in phase 1 (it used to stay at its initial weights)."""
    def run(**overrides):
        return train_model("nink", pose_dataset, preset="paper", max_epochs=2, horizon=5,
                           batch_size=64, decoder_epochs=0, **overrides)

    recorded, rec_report = run()
    predicted, pred_report = run(input_state="predicted")
    assert rec_report.history[0]["train_loss"] != pred_report.history[0]["train_loss"]
    averaged, _ = run(ema_decay=0.5)
    assert not np.array_equal(averaged.A, recorded.A)
    untrained, _ = run(lr=1e-12)
    decoder = [k for k in recorded.net.state_dict() if k.startswith("input_decoder")]
    assert decoder and all(
        not torch.equal(recorded.net.state_dict()[k], untrained.net.state_dict()[k])
        for k in decoder)


def test_nink_beats_the_ssm_baseline_on_the_held_out_trial(nink_fast, bigger_dataset) -> None:
    model, report = nink_fast
    _, ssm_report = train_model("ssm", bigger_dataset)
    assert report.held_out_trials == [3] and report.validation_trials == [2]
    for regime in ("r_step", "open_loop"):
        nink, ssm = report.held_out_rmse(regime), ssm_report.held_out_rmse(regime)
        for state in ("x_mm", "y_mm", "theta_deg"):
            assert nink[state] < 0.8 * ssm[state], (regime, state, nink, ssm)


def test_input_decoder_inverts_the_input_encoder(nink_fast, bigger_dataset) -> None:
    model, _ = nink_fast
    x, u = bigger_dataset.states, bigger_dataset.inputs
    u_back = model.decode_input(x, model.encode_input(x, u))
    assert np.sqrt(np.mean((u_back - u) ** 2)) < 1.5  # kPa, over a 0..60 kPa range
    low, high = model.input_tilde_bounds
    u_tilde = model.encode_input(x[:250], u[:250])  # the training trials' encoder image
    assert np.all(u_tilde >= low - 1e-9) and np.all(u_tilde <= high + 1e-9)


def test_training_is_deterministic_and_reports_progress(pose_dataset: Dataset) -> None:
    seen: list[TrainProgress] = []
    a, rep = train_model("link", pose_dataset, preset="paper", max_epochs=2,
                         decoder_epochs=1, horizon=5, batch_size=64, progress=seen.append)
    b, _ = train_model("link", pose_dataset, preset="paper", max_epochs=2, decoder_epochs=1,
                       horizon=5, batch_size=64)
    c, _ = train_model("link", pose_dataset, preset="paper", max_epochs=2, decoder_epochs=1,
                       horizon=5, batch_size=64, seed=1)
    assert np.array_equal(a.A, b.A) and np.array_equal(a.B, b.B)
    assert not np.array_equal(a.A, c.A)
    assert [(p.phase, p.epoch) for p in seen] == [("encode", 0), ("encode", 1), ("decode", 0)]
    assert [h["phase"] for h in rep.history] == ["encode", "encode", "decode"]


def test_float64_training_and_position_only_states(pose_dataset: Dataset, tmp_path) -> None:
    model, report = train_model("nink", pose_dataset, max_epochs=2, horizon=5, dtype="float64",
                                state_columns=("x_mm", "y_mm"), delays=0)
    assert model.n_state == 2 and model.net.A.dtype == torch.float64
    assert set(report.held_out_rmse()) == {"x_mm", "y_mm"}
    png = report.plot_curve(tmp_path / "curve.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_every_kind_trains_on_three_chambers(three_chamber_dataset: Dataset) -> None:
    for kind in MODEL_KINDS:
        model, report = train_model(kind, three_chamber_dataset, max_epochs=1, horizon=5)
        assert model.n_input == 3
        assert model.manifest["training"]["preset"] == "fast"
        assert all(np.isfinite(v) for v in report.held_out_rmse().values())


def test_bad_configuration_is_refused(pose_dataset: Dataset) -> None:
    with pytest.raises(ConfigError, match="unknown model kind"):
        train_model("rbf", pose_dataset)
    with pytest.raises(ConfigError, match="unknown training preset"):
        resolve_config("slow")
    with pytest.raises(ValueError, match="batch_size"):
        resolve_config("fast", batch_size=0)
    with pytest.raises(ValueError, match="input_state='recorded'"):
        resolve_config("fast", decoder_epochs=5)


def test_a_diverging_run_says_so(pose_dataset: Dataset) -> None:
    """A learning rate far too large ends in NaN; the error names the epoch and the cure
    instead of surfacing later in the evaluation, also when the only update (one batch, one
    epoch) broke the model after a finite training loss."""
    with pytest.raises(TrainingDivergedError, match=r"joint phase, epoch \d+ of 5 diverged.*"
                       r"lower the learning rate \(now 1e\+06\)"):
        train_model("nink", pose_dataset, preset="fast", seed=0, lr=1e6, max_epochs=5,
                    ema_decay=None)
    for preset in ("fast", "paper"):
        with pytest.raises(TrainingDivergedError, match=r"epoch 1 of 1 diverged: the training "
                           r"loss is [\d.]+, the validation loss (nan|inf)"):
            train_model("nink", pose_dataset, preset=preset, seed=0, lr=1e6, max_epochs=1,
                        ema_decay=None, batch_size=100_000, decoder_epochs=0)


def test_a_phase_without_inverse_weight_skips_the_inversion_term(
        pose_dataset: Dataset, monkeypatch: pytest.MonkeyPatch) -> None:
    """The inversion term is only computed by phases that weigh it."""
    calls = []
    real = loss_module.inversion_error
    monkeypatch.setattr(loss_module, "inversion_error",
                        lambda *args: calls.append(1) or real(*args))
    train_model("nink", pose_dataset, preset="fast", seed=0, max_epochs=1, input_weight=0.0)
    assert not calls
    train_model("nink", pose_dataset, preset="fast", seed=0, max_epochs=1)
    assert calls
