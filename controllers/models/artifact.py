"""One saved artifact per model: a folder with ``manifest.json`` and one weights file.

* NINK / LINK: ``weights.pt``, a torch state_dict of plain tensors (network, scalers,
  u_tilde box), read back with ``torch.load(weights_only=True)``: no pickle.
* MBKM / SSM / PCC: ``arrays.npz``, read with ``allow_pickle=False``.

The manifest (kind, dims, lifting details, dataset hash, seed, training config, software
version, metrics) also records the weights file's sha256, so a truncated or edited file is
refused with a ModelArtifactError naming the problem, as is any shape or kind mismatch.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from controllers.models.delay import DelayEmbedded, is_delay_manifest
from controllers.models.linear import LinearStateSpace
from controllers.models.monomial import MonomialKoopman
from controllers.models.pcc import PCCModel
from hardware.errors import ConsoleError, ModelArtifactError
from hardware.version import software_version

log = logging.getLogger(__name__)

ARTIFACT_FORMAT = 1
MANIFEST_NAME = "manifest.json"
NEURAL_KINDS = ("nink", "link")
ARRAY_CLASSES = {"mbkm": MonomialKoopman, "ssm": LinearStateSpace, "pcc": PCCModel}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_model(model: Any, folder: str | Path) -> Path:
    """Write `model` into `folder` (created); returns the folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    manifest = dict(model.manifest)
    if model.kind in NEURAL_KINDS:
        import torch

        weights = folder / "weights.pt"
        torch.save(model.state_dict_for_artifact(), weights)
    else:
        weights = folder / "arrays.npz"
        with weights.open("wb") as fh:
            np.savez(fh, **{k: np.asarray(v) for k, v in model.to_arrays().items()})
    manifest.setdefault("software_version", software_version())
    manifest["artifact"] = {"format": ARTIFACT_FORMAT, "weights_file": weights.name,
                            "weights_sha256": _sha256(weights)}
    (folder / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2, sort_keys=True))
    log.info("saved %s model to %s", model.kind, folder)
    return folder


def read_manifest(folder: str | Path) -> dict[str, Any]:
    """The artifact's manifest, checked for the keys every loader needs."""
    path = Path(folder) / MANIFEST_NAME
    if not path.is_file():
        raise ModelArtifactError(f"{path} is missing: {folder} is not a model artifact")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ModelArtifactError(f"{path} is not valid JSON: {e}") from e
    if not isinstance(manifest, dict):
        raise ModelArtifactError(f"{path} must hold a JSON object")
    missing = [k for k in ("kind", "dims", "lifting", "state_columns", "input_columns",
                           "artifact") if k not in manifest]
    if missing:
        raise ModelArtifactError(f"{path} lacks {missing}")
    fmt = manifest["artifact"].get("format")
    if fmt != ARTIFACT_FORMAT:
        raise ModelArtifactError(f"{path}: artifact format {fmt!r}, this version reads "
                                 f"{ARTIFACT_FORMAT}")
    return manifest


def load_model(folder: str | Path, expect_kind: str | None = None) -> Any:
    """Read an artifact written by :func:`save_model`; ModelArtifactError if anything is off."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    kind = manifest["kind"]
    if kind not in NEURAL_KINDS and kind not in ARRAY_CLASSES:
        raise ModelArtifactError(f"{folder}: unknown model kind {kind!r}")
    if expect_kind is not None and kind != expect_kind:
        raise ModelArtifactError(f"{folder} holds a {kind} model, not {expect_kind}")
    weights = folder / str(manifest["artifact"].get("weights_file", ""))
    if not weights.is_file():
        raise ModelArtifactError(f"{folder}: weights file {weights.name!r} is missing")
    if _sha256(weights) != manifest["artifact"].get("weights_sha256"):
        raise ModelArtifactError(f"{weights} does not match the sha256 in its manifest: "
                                 "the file is corrupt or was changed after saving")
    try:
        model = _rebuild(manifest, weights)
        _check_dims(model, manifest)
    except ModelArtifactError:
        raise
    except (ConsoleError, KeyError, ValueError, RuntimeError, TypeError, OSError) as e:
        raise ModelArtifactError(f"{folder}: cannot rebuild the {kind} model: {e}") from e
    return model


def _rebuild(manifest: dict[str, Any], weights: Path) -> Any:
    """The model a manifest describes; a delay-embedded one wraps the inner model it holds."""
    if is_delay_manifest(manifest):
        inner = _rebuild(manifest["lifting"]["inner"], weights)
        return DelayEmbedded.from_manifest(manifest, inner)
    if manifest["kind"] in NEURAL_KINDS:
        return _load_neural(manifest, weights)
    return _load_arrays(manifest, weights)


def _load_neural(manifest: dict[str, Any], weights: Path) -> Any:
    import torch

    from controllers.models.neural import NEURAL_CLASSES

    state = torch.load(weights, map_location="cpu", weights_only=True)
    if not isinstance(state, dict):
        raise ModelArtifactError(f"{weights} does not hold a state_dict")
    return NEURAL_CLASSES[manifest["kind"]].from_state_dict(manifest, state)


def _load_arrays(manifest: dict[str, Any], weights: Path) -> Any:
    with np.load(weights, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    return ARRAY_CLASSES[manifest["kind"]].from_arrays(manifest, arrays)


def _check_dims(model: Any, manifest: dict[str, Any]) -> None:
    """The rebuilt model's matrices must have the sizes the manifest states."""
    dims = manifest["dims"]
    n, m = int(dims["n_state"]), int(dims["n_input"])
    if len(manifest["state_columns"]) != n or len(manifest["input_columns"]) != m:
        raise ModelArtifactError(f"manifest dims n={n}, m={m} do not match its column lists")
    if model.kind == "pcc":
        return
    N = int(dims["n_lift"])
    expected = {"A": (N, N), "B": (N, m)}
    for name, shape in expected.items():
        got = getattr(model, name).shape
        if got != shape:
            raise ModelArtifactError(f"{name} has shape {got}, the manifest says {shape}")
    z = model.lift(np.zeros(n))
    if z.shape != (N,):
        raise ModelArtifactError(f"the lifting gives {z.shape[-1]} coordinates, the manifest "
                                 f"says {N}")
    C = model.linear_readout
    if C is not None and C.shape != (n, N):
        raise ModelArtifactError(f"C has shape {C.shape}, the manifest says {(n, N)}")
    low, high = model.input_tilde_bounds
    if low.shape != (m,) or high.shape != (m,):
        raise ModelArtifactError(f"input bounds have shapes {low.shape}, {high.shape}; "
                                 f"expected ({m},)")
