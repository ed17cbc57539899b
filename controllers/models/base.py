"""The one interface every lifted linear model exposes (NINK, LINK, MBKM, SSM).

Shapes (row-wise, batch first): a state x is (n,) or (B, n) in the dataset's state units
(mm, deg); an input u is (m,) or (B, m) in kPa; a lifted state z is (N,) or (B, N).
The lifted dynamics are ``z[k+1] = A z[k] + B u_tilde[k]`` with
``u_tilde = encode_input(x, u)``. For models whose input enters linearly
(``input_is_linear``), ``u_tilde`` is the pressure itself.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from hardware.errors import ConsoleError, NotFittedError

if TYPE_CHECKING:
    from hardware.dataset import Dataset


class ModelInputError(ConsoleError, ValueError):
    """An array handed to a model has the wrong shape or holds NaN/inf."""


def as_features(a: np.ndarray, dim: int, name: str) -> np.ndarray:
    """`a` as a float array whose last axis has `dim` entries, or ModelInputError."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != dim:
        raise ModelInputError(f"{name} must have {dim} entries on its last axis, got {arr.shape}")
    finite = np.isfinite(arr)
    if not finite.all():
        first = tuple(int(i) for i in np.argwhere(~finite)[0])
        raise ModelInputError(f"{name} holds NaN or inf: {int((~finite).sum())} of "
                              f"{arr.size} entries, the first at index {first}")
    return arr


def rollout_arrays(X0: np.ndarray, U: np.ndarray, n_state: int,
                   n_input: int) -> tuple[np.ndarray, np.ndarray]:
    """X0 (B, n) and U (B, K, m) as float arrays for a batched rollout, or ModelInputError."""
    X0 = as_features(X0, n_state, "X0")
    U = as_features(U, n_input, "U")
    if X0.ndim != 2 or U.ndim != 3 or U.shape[0] != X0.shape[0]:
        raise ModelInputError(f"rollout needs X0 (B, n) and U (B, K, m); got "
                              f"{X0.shape} and {U.shape}")
    return X0, U


PROVENANCE_KEYS = ("dataset", "seed", "training", "software_version", "metrics")
"""Manifest sections written by training (controllers.training), kept through save/load."""


def model_manifest(model: Any, lifting: dict[str, Any]) -> dict[str, Any]:
    """The manifest every model kind shares: kind, dims, columns, lifting, provenance."""
    return {
        "kind": model.kind,
        "dims": {"n_state": model.n_state, "n_input": model.n_input,
                 "n_lift": getattr(model, "n_lift", None)},
        "state_columns": list(model.state_columns_),
        "input_columns": list(model.input_columns_),
        "lifting": lifting,
        **model.provenance,
    }


def provenance_of(manifest: dict[str, Any]) -> dict[str, Any]:
    """The provenance sections of a loaded manifest."""
    return {k: manifest[k] for k in PROVENANCE_KEYS if k in manifest}


@dataclass(frozen=True)
class BoxScaler:
    """Affine map of each feature's data box onto [-1, 1]: scaled = (raw - center) / half.

    Networks and monomials see scaled values so that mm, deg and kPa weigh alike.
    """

    center: np.ndarray
    half: np.ndarray

    @classmethod
    def fit(cls, data: np.ndarray) -> BoxScaler:
        data = np.asarray(data, dtype=float)
        low, high = data.min(axis=0), data.max(axis=0)
        half = (high - low) / 2.0
        # A constant feature keeps scale 1 so that it cannot blow up to inf.
        return cls(center=(high + low) / 2.0, half=np.where(half > 1e-12, half, 1.0))

    @classmethod
    def scale_only(cls, data: np.ndarray) -> BoxScaler:
        """Scale by the largest magnitude, no shift: keeps a linear input linear (LINK, B)."""
        peak = np.abs(np.asarray(data, dtype=float)).max(axis=0)
        return cls(center=np.zeros_like(peak), half=np.where(peak > 1e-12, peak, 1.0))

    def transform(self, raw: np.ndarray) -> np.ndarray:
        return (raw - self.center) / self.half

    def inverse(self, scaled: np.ndarray) -> np.ndarray:
        return scaled * self.half + self.center

    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        return {f"{prefix}_center": np.asarray(self.center), f"{prefix}_half": self.half}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], prefix: str) -> BoxScaler:
        return cls(center=np.asarray(arrays[f"{prefix}_center"], dtype=float),
                   half=np.asarray(arrays[f"{prefix}_half"], dtype=float))


class FittedDims:
    """Dims, columns and the before-fit guard of the kinds that learn them in ``fit()``.

    EDMD/SSM and PCC take these from the dataset when fitted and from the manifest when
    reloaded; ``_fitted_attr`` names the attribute whose presence means the model is fitted.
    """

    _fitted_attr: ClassVar[str]

    def _check_fitted(self) -> None:
        if not hasattr(self, self._fitted_attr):
            raise NotFittedError(f"{type(self).__name__} is used before fit()")

    def _set_dims(self, n_state: int, n_input: int, state_columns: Sequence[str],
                  input_columns: Sequence[str]) -> None:
        self.n_state_, self.n_input_ = int(n_state), int(n_input)
        self.state_columns_ = tuple(state_columns)
        self.input_columns_ = tuple(input_columns)

    def _dims_from_dataset(self, dataset: Dataset) -> None:
        self._set_dims(dataset.n_state, dataset.n_input, dataset.state_columns,
                       dataset.input_columns)

    def _dims_from_manifest(self, manifest: dict[str, Any]) -> None:
        self._set_dims(manifest["dims"]["n_state"], manifest["dims"]["n_input"],
                       manifest["state_columns"], manifest["input_columns"])

    @property
    def n_state(self) -> int:
        self._check_fitted()
        return self.n_state_

    @property
    def n_input(self) -> int:
        self._check_fitted()
        return self.n_input_


class LiftedLinearModel(ABC):
    """A model whose prediction is linear in a lifted space; what the MPC needs."""

    kind: ClassVar[str]
    input_is_linear: ClassVar[bool]

    @property
    @abstractmethod
    def n_state(self) -> int: ...

    @property
    @abstractmethod
    def n_input(self) -> int: ...

    @property
    @abstractmethod
    def n_lift(self) -> int: ...

    @property
    @abstractmethod
    def A(self) -> np.ndarray:  # noqa: N802 (the paper's name)
        """(N, N) lifted state matrix."""

    @property
    @abstractmethod
    def B(self) -> np.ndarray:  # noqa: N802
        """(N, m) lifted input matrix."""

    @abstractmethod
    def lift(self, x: np.ndarray) -> np.ndarray:
        """x (.., n) -> z (.., N)."""

    @abstractmethod
    def decode_state(self, z: np.ndarray) -> np.ndarray:
        """z (.., N) -> x (.., n)."""

    @abstractmethod
    def encode_input(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(x, u) -> u_tilde (.., m)."""

    @abstractmethod
    def decode_input(self, x: np.ndarray, u_tilde: np.ndarray) -> np.ndarray:
        """(x, u_tilde) -> u (.., m) in kPa; the inverse of encode_input over the data range."""

    @property
    @abstractmethod
    def input_tilde_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high), each (m,): the box of u_tilde the MPC may use.

        For linear-input models this is the pressure box of the training data; for NINK it
        is the box the input encoder produced over the training data.
        """

    @property
    def linear_readout(self) -> np.ndarray | None:
        """(n, N) matrix C with x ~= C z when the model has one (MBKM, SSM), else None."""
        return None

    @property
    @abstractmethod
    def manifest(self) -> dict[str, Any]:
        """JSON-serialisable description: kind, dims, lifting details, provenance, metrics."""

    def lift_held(self, x: np.ndarray, u_held: np.ndarray | None = None) -> np.ndarray:
        """Lift a state the catheter has rested at under the input `u_held` (kPa; None:
        vented). Only a model with memory (delay coordinates) looks at `u_held`."""
        return self.lift(x)

    def predict(self, x0: np.ndarray, U: np.ndarray,
                u_before: np.ndarray | None = None) -> np.ndarray:
        """Open-loop rollout in the lifted space: x0 (n,), U (K, m) -> X (K+1, n).

        x0 is encoded once (as a state held under `u_before`, see :meth:`lift_held`); each
        step's input is encoded with the decoded predicted state, as the MPC does (eq. 13).
        """
        x0 = as_features(np.ravel(x0), self.n_state, "x0")
        U = as_features(np.atleast_2d(U), self.n_input, "U")
        before = None if u_before is None else np.ravel(u_before)[None, :]
        return self.rollout(x0[None, :], U[None, :, :], before)[0]

    def rollout(self, X0: np.ndarray, U: np.ndarray,
                u_before: np.ndarray | None = None) -> np.ndarray:
        """Batched :meth:`predict`: X0 (B, n), U (B, K, m), u_before (B, m) or None
        -> X (B, K+1, n).

        Evaluation runs every R-step window of a trial at once through this.
        """
        X0, U = rollout_arrays(X0, U, self.n_state, self.n_input)
        A_T, B_T = self.A.T, self.B.T
        z = self.lift_held(X0, u_before)
        states = [self.decode_state(z)]
        for k in range(U.shape[1]):
            z = z @ A_T + self.encode_input(states[-1], U[:, k]) @ B_T
            states.append(self.decode_state(z))
        return np.stack(states, axis=1)
