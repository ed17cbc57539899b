"""Save/load round trips and clear errors for corrupt or mismatched artifacts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from controllers.models.artifact import load_model, save_model
from controllers.models.linear import LinearStateSpace
from controllers.models.monomial import MonomialKoopman
from controllers.models.pcc import PCCModel
from controllers.training import train_model
from hardware.dataset import Dataset
from hardware.errors import ModelArtifactError


def inner_lifting(manifest: dict) -> dict:
    """The lifting of the model itself, inside a delay wrapper's manifest if there is one."""
    lifting = manifest["lifting"]
    return lifting["inner"]["lifting"] if "inner" in lifting else lifting


@pytest.fixture(scope="module")
def trained(pose_dataset: Dataset) -> dict:
    """One small model of every kind, trained through train_model (provenance included)."""
    out = {}
    for kind in ("nink", "link", "mbkm", "ssm", "pcc"):
        out[kind], _ = train_model(kind, pose_dataset, preset="fast", max_epochs=2, horizon=5)
    return out


@pytest.mark.parametrize("kind", ["nink", "link", "mbkm", "ssm", "pcc"])
def test_round_trip_predicts_identically(trained: dict, kind: str, tmp_path,
                                         pose_dataset: Dataset) -> None:
    model = trained[kind]
    folder = save_model(model, tmp_path / kind)
    loaded = load_model(folder, expect_kind=kind)
    x0, U = pose_dataset.states[5], pose_dataset.inputs[5:25]
    assert np.allclose(loaded.predict(x0, U), model.predict(x0, U), atol=1e-12)
    manifest = json.loads((folder / "manifest.json").read_text())
    for key in ("kind", "dims", "lifting", "dataset", "seed", "training", "software_version",
                "metrics"):
        assert key in manifest, key
    assert manifest["dataset"]["content_hash"] == pose_dataset.content_hash()
    assert loaded.manifest["metrics"] == model.manifest["metrics"]
    if kind != "pcc":  # the fast preset's models carry delay coordinates
        assert manifest["lifting"]["delays"] == 2
    if kind == "nink":
        assert inner_lifting(manifest)["state_hidden"] == [128, 128]
        assert inner_lifting(manifest)["input_hidden"] == [32, 32]
        assert np.allclose(loaded.input_tilde_bounds[0], model.input_tilde_bounds[0])


def test_corrupt_weights_are_refused(trained: dict, tmp_path) -> None:
    folder = save_model(trained["nink"], tmp_path / "nink")
    weights = folder / "weights.pt"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(ModelArtifactError, match="sha256"):
        load_model(folder)
    weights.unlink()
    with pytest.raises(ModelArtifactError, match="missing"):
        load_model(folder)


def test_broken_or_mismatched_manifests_are_refused(trained: dict, tmp_path) -> None:
    folder = save_model(trained["mbkm"], tmp_path / "mbkm")
    with pytest.raises(ModelArtifactError, match="not ssm"):
        load_model(folder, expect_kind="ssm")
    manifest_path = folder / "manifest.json"
    good = json.loads(manifest_path.read_text())
    bad = dict(good, dims={**good["dims"], "n_lift": 10})
    manifest_path.write_text(json.dumps(bad))
    with pytest.raises(ModelArtifactError, match="shape"):
        load_model(folder)
    manifest_path.write_text(json.dumps(dict(good, kind="rbf")))
    with pytest.raises(ModelArtifactError, match="unknown model kind"):
        load_model(folder)
    manifest_path.write_text("{not json")
    with pytest.raises(ModelArtifactError, match="not valid JSON"):
        load_model(folder)
    with pytest.raises(ModelArtifactError, match="not a model artifact"):
        load_model(tmp_path / "nowhere")


def test_neural_artifact_with_wrong_layer_sizes_is_refused(trained: dict, tmp_path) -> None:
    folder = save_model(trained["link"], tmp_path / "link")
    manifest_path = folder / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    inner_lifting(manifest)["state_hidden"] = [64, 64]
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(ModelArtifactError, match="cannot rebuild the link model"):
        load_model(folder)


def test_unfitted_artifact_classes_round_trip_without_training(pose_dataset: Dataset,
                                                               tmp_path) -> None:
    for model in (MonomialKoopman(degree=2).fit(pose_dataset),
                  LinearStateSpace(ridge=1e-3).fit(pose_dataset),
                  PCCModel().fit(pose_dataset.with_states(("x_mm", "y_mm")))):
        loaded = load_model(save_model(model, tmp_path / model.kind))
        assert loaded.manifest["lifting"] == model.manifest["lifting"]
