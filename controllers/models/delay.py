"""Delay coordinates: memory for any lifted model, built around it rather than into it.

A model of the pose alone cannot know what the pumps, the creep or the last pressure
reversals are doing; the recent past can. Bruder et al.'s soft-robot Koopman MPC (2020)
lifts the delay-embedded vector

    zeta_k = [x_k, x_{k-1}, ..., x_{k-d}, u_{k-1}, ..., u_{k-d}]

instead of x_k. Here that is done without touching the model kinds:

* :func:`embed_dataset` turns a dataset into one whose states are zeta_k (trial by trial;
  each trial's first d samples have no full history and are dropped). Any kind (NINK,
  LINK, MBKM, SSM) trains on it unchanged, R-step windows and all.
* :class:`DelayEmbedded` wraps the trained model so that the MPC, the planner and the
  workspace still see the physical state x (n) and the pressures (m): it lifts a state
  held at rest (every delayed x equal to it, every delayed u equal to the held input),
  decodes the first n coordinates, and hands everything else to the inner model.
  NINK's input networks see only x_k (``input_state_dims``), so its input can be encoded
  and decoded from the physical state as the MPC needs.

Once lifted, the prediction runs in the lifted space, z <- A z + B u_tilde, as for every
lifted model; the delayed coordinates are predicted like the others, not shifted by hand.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from controllers.models.base import (
    LiftedLinearModel,
    as_features,
    model_manifest,
    provenance_of,
)
from hardware.dataset import Dataset
from hardware.errors import ConfigError, DatasetError


def embedded_columns(state_columns: Sequence[str], input_columns: Sequence[str],
                     delays: int) -> tuple[str, ...]:
    """Names of zeta_k's coordinates: x_k, then x_{k-1..k-d}, then u_{k-1..k-d}."""
    lagged = [f"{c}[k-{j}]" for j in range(1, delays + 1) for c in state_columns]
    lagged += [f"{c}[k-{j}]" for j in range(1, delays + 1) for c in input_columns]
    return (*state_columns, *lagged)


def embed_history(x_hist: np.ndarray, u_hist: np.ndarray) -> np.ndarray:
    """x_hist (.., d+1, n) newest first and u_hist (.., d, m) newest first -> zeta (.., n')."""
    flat_x = x_hist.reshape(x_hist.shape[:-2] + (-1,))
    flat_u = u_hist.reshape(u_hist.shape[:-2] + (-1,))
    return np.concatenate([flat_x, flat_u], axis=-1)


def embed_dataset(dataset: Dataset, delays: int) -> Dataset:
    """The same trials with zeta_k as the state (module docstring); inputs stay u_k."""
    if delays < 1:
        raise ConfigError(f"delay coordinates need delays >= 1, got {delays}")
    trials, states, inputs = [], [], []
    for trial_id, (x, u) in zip(dataset.trial_ids(), dataset.trial_arrays(), strict=True):
        rows = len(x)
        if rows <= delays + 1:
            continue
        x_hist = np.stack([x[delays - j: rows - j] for j in range(delays + 1)], axis=1)
        u_hist = np.stack([u[delays - j: rows - j] for j in range(1, delays + 1)], axis=1)
        states.append(embed_history(x_hist, u_hist))
        inputs.append(u[delays:])
        trials.append(np.full(rows - delays, trial_id))
    if not states:
        raise DatasetError(f"no trial is long enough for {delays} delays")
    columns = embedded_columns(dataset.state_columns, dataset.input_columns, delays)
    manifest = {**dataset.manifest,
                "delay_embedding": {"delays": delays, "of": dataset.content_hash(),
                                    "state_columns": list(dataset.state_columns)}}
    return Dataset.from_arrays(np.concatenate(trials), np.vstack(inputs), np.vstack(states),
                               dataset.input_columns, columns, manifest=manifest)


class DelayEmbedded(LiftedLinearModel):
    """A lifted model of zeta_k seen as a model of x_k (module docstring)."""

    def __init__(self, inner: LiftedLinearModel, delays: int,
                 state_columns: Sequence[str], input_columns: Sequence[str]) -> None:
        n, m = len(state_columns), len(input_columns)
        expected = n * (delays + 1) + m * delays
        if delays < 1 or inner.n_state != expected or inner.n_input != m:
            raise ConfigError(f"a {delays}-delay embedding of {n} states and {m} inputs has "
                              f"{expected} coordinates; the inner model has {inner.n_state} "
                              f"states and {inner.n_input} inputs")
        net = getattr(inner, "net", None)
        if not inner.input_is_linear and getattr(net, "input_state_dims", expected) != n:
            raise ConfigError("a delay-embedded NINK's input networks must see the current "
                              f"state only (input_state_dims={n})")
        self.inner = inner
        self.delays = int(delays)
        self.state_columns_ = tuple(state_columns)
        self.input_columns_ = tuple(input_columns)
        self.provenance: dict[str, Any] = {}

    # ------------------------------------------------------------------ what it is
    @property
    def kind(self) -> str:  # type: ignore[override]
        return self.inner.kind

    @property
    def input_is_linear(self) -> bool:  # type: ignore[override]
        return self.inner.input_is_linear

    @property
    def n_state(self) -> int:
        return len(self.state_columns_)

    @property
    def n_input(self) -> int:
        return len(self.input_columns_)

    @property
    def n_lift(self) -> int:
        return self.inner.n_lift

    @property
    def A(self) -> np.ndarray:  # noqa: N802
        return self.inner.A

    @property
    def B(self) -> np.ndarray:  # noqa: N802
        return self.inner.B

    @property
    def input_tilde_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.input_tilde_bounds

    @property
    def linear_readout(self) -> np.ndarray | None:
        C = self.inner.linear_readout
        return None if C is None else C[: self.n_state]

    # ------------------------------------------------------------------ maps
    def held_embedding(self, x: np.ndarray, u_held: np.ndarray | None = None) -> np.ndarray:
        """zeta of a catheter resting at x under u_held (default: vented)."""
        x = as_features(x, self.n_state, "x")
        u = (np.zeros(x.shape[:-1] + (self.n_input,)) if u_held is None
             else as_features(u_held, self.n_input, "u_held"))
        batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])  # n and m may differ
        x = np.broadcast_to(x, batch + x.shape[-1:])[..., None, :]
        u = np.broadcast_to(u, batch + u.shape[-1:])[..., None, :]
        return embed_history(np.repeat(x, self.delays + 1, axis=-2),
                             np.repeat(u, self.delays, axis=-2))

    def lift_held(self, x: np.ndarray, u_held: np.ndarray | None = None) -> np.ndarray:
        return self.inner.lift(self.held_embedding(x, u_held))

    def lift(self, x: np.ndarray) -> np.ndarray:
        return self.lift_held(x)

    def decode_state(self, z: np.ndarray) -> np.ndarray:
        return self.inner.decode_state(z)[..., : self.n_state]

    def encode_input(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        # The inner input networks see x_k only; the rest of the embedding is filler.
        return self.inner.encode_input(self.held_embedding(x), u)

    def decode_input(self, x: np.ndarray, u_tilde: np.ndarray) -> np.ndarray:
        return self.inner.decode_input(self.held_embedding(x), u_tilde)

    # ------------------------------------------------------------------ persistence
    @property
    def manifest(self) -> dict[str, Any]:
        lifting = {"delays": self.delays,
                   "embedded_columns": list(embedded_columns(self.state_columns_,
                                                             self.input_columns_,
                                                             self.delays)),
                   "inner": self.inner.manifest}
        return model_manifest(self, lifting)

    def state_dict_for_artifact(self) -> dict:
        return self.inner.state_dict_for_artifact()

    def to_arrays(self) -> dict[str, np.ndarray]:
        return self.inner.to_arrays()

    @classmethod
    def from_manifest(cls, manifest: dict[str, Any], inner: LiftedLinearModel
                      ) -> DelayEmbedded:
        model = cls(inner, int(manifest["lifting"]["delays"]), manifest["state_columns"],
                    manifest["input_columns"])
        model.provenance = provenance_of(manifest)
        return model


def delay_view(model: Any, dataset: Dataset) -> tuple[Any, Dataset]:
    """(predictor, data) to score `model` on `dataset`: a delay model's inner model on the
    delay-embedded data, so that every window starts from its true history (its first n
    predicted states are the physical ones); any other model as it is."""
    if isinstance(model, DelayEmbedded):
        return model.inner, embed_dataset(dataset, model.delays)
    return model, dataset


def is_delay_manifest(manifest: dict[str, Any]) -> bool:
    """Whether an artifact's manifest describes a delay-embedded model."""
    lifting = manifest.get("lifting")
    return isinstance(lifting, dict) and isinstance(lifting.get("inner"), dict)
