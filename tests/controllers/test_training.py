"""Training: R-step loss, determinism, input-decoder inversion, beating SSM held out."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from controllers.models.neural import KoopmanNet
from controllers.training import MODEL_KINDS, TrainProgress, resolve_config, train_model
from controllers.training.loss import r_step_terms
from controllers.training.synthetic import simulate_catheter
from hardware.dataset import Dataset
from hardware.errors import ConfigError


@pytest.fixture(scope="module")
def bigger_dataset() -> Dataset:
    """Four trials: two to train, one to validate, one held out."""
    return simulate_catheter(n_trials=4, n_samples=250, seed=5)


@pytest.fixture(scope="module")
def nink_fast(bigger_dataset: Dataset):
    return train_model("nink", bigger_dataset, preset="fast", seed=0, max_epochs=40,
                       batch_size=32)


def test_r_step_loss_rolls_out_from_one_encoding() -> None:
    """The lifted term equals a hand-written loop that encodes x_0 only once."""
    torch.manual_seed(0)
    net = KoopmanNet(3, 2, nonlinear_input=True, n_lift=6, state_hidden=(8,),
                     input_hidden=(4,)).double()
    X, U = torch.randn(4, 6, 3, dtype=torch.float64), torch.randn(4, 5, 2, dtype=torch.float64)
    terms = r_step_terms(net, X, U)
    z = net.state_encoder(X[:, 0])
    lifted, decoded = [], [torch.mean((net.state_decoder(z) - X[:, 0]) ** 2)]
    for k in range(5):
        z = z @ net.A.T + net.encode_input(X[:, k], U[:, k]) @ net.B.T
        lifted.append(torch.mean((z - net.state_encoder(X[:, k + 1])) ** 2))
        decoded.append(torch.mean((net.state_decoder(z) - X[:, k + 1]) ** 2))
    assert torch.allclose(terms.lifted, torch.stack(lifted).mean())
    assert torch.allclose(terms.state, torch.stack(decoded).mean())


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
                                state_columns=("x_mm", "y_mm"))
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
