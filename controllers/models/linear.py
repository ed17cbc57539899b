"""Least-squares lifted linear models (EDMD) and the linear state-space baseline (SSM).

Both fit ``z[k+1] = A z[k] + B u[k]`` by linear least squares on snapshot pairs that never
cross a trial boundary, with ``np.linalg.lstsq`` (SVD) rather than the normal equations,
whose squared condition number loses half the digits on nearly collinear monomials.
The input enters linearly (``u_tilde = u`` in kPa) so the MPC stays a QP.
"""

from __future__ import annotations

import logging
from abc import abstractmethod
from typing import Any, ClassVar

import numpy as np

from controllers.models.base import (
    FittedDims,
    LiftedLinearModel,
    as_features,
    model_manifest,
    provenance_of,
)
from hardware.dataset import Dataset
from hardware.errors import ConfigError, DatasetError

log = logging.getLogger(__name__)


def fit_lifted_dynamics(
    Z: np.ndarray, U: np.ndarray, Z_next: np.ndarray, ridge: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """argmin ||[Z U] [A B]^T - Z_next||^2 + ridge ||[A B]||^2 by lstsq; returns (A, B)."""
    G = np.hstack([Z, U])
    H = Z_next
    if ridge > 0.0:
        G = np.vstack([G, np.sqrt(ridge) * np.eye(G.shape[1])])
        H = np.vstack([H, np.zeros((G.shape[1], H.shape[1]))])
    K, *_ = np.linalg.lstsq(G, H, rcond=None)
    N = Z.shape[1]
    return K[:N].T.copy(), K[N:].T.copy()


class EDMDModel(FittedDims, LiftedLinearModel):
    """A lifted linear model with a fixed (not learned) lifting and a linear readout C.

    Subclasses say how a state lifts (``_lift_states``) and what C is. Fitted attributes
    end in ``_``; using the model before :meth:`fit` raises NotFittedError. Memory (delay
    coordinates) comes from controllers.models.delay, around the model.
    """

    input_is_linear: ClassVar[bool] = True
    _fitted_attr: ClassVar[str] = "A_"

    def __init__(self, *, ridge: float = 0.0) -> None:
        if ridge < 0:
            raise ConfigError(f"ridge must be >= 0, got {ridge}")
        self.ridge = float(ridge)
        self.provenance: dict[str, Any] = {}

    # ------------------------------------------------------------------ subclass hooks
    @abstractmethod
    def _fit_lifting(self, states: np.ndarray) -> None:
        """Fit whatever the lifting needs from the training states (e.g. a scaler)."""

    @abstractmethod
    def _lift_states(self, X: np.ndarray) -> np.ndarray:
        """X (.., n) -> z (.., N)."""

    @abstractmethod
    def _constant_index(self) -> int:
        """Index of the lifted coordinate that is identically 1."""

    @abstractmethod
    def _readout(self) -> np.ndarray:
        """(n, N) matrix C with x = C z, exact on lifted states."""

    @abstractmethod
    def lifting_details(self) -> dict[str, Any]:
        """What the manifest records about the lifting."""

    @abstractmethod
    def lifting_arrays(self) -> dict[str, np.ndarray]:
        """Arrays (besides A, B, C) the lifting needs, for the artifact."""

    @abstractmethod
    def _restore_lifting(self, arrays: dict[str, np.ndarray]) -> None:
        """Inverse of :meth:`lifting_arrays`."""

    # ------------------------------------------------------------------ fitting
    def fit(self, dataset: Dataset) -> EDMDModel:
        """Least-squares fit on every within-trial snapshot pair; returns self."""
        X, U, X_next = dataset.snapshot_pairs()
        if len(X) == 0:
            raise DatasetError("no trial has the two samples a snapshot pair needs")
        self._dims_from_dataset(dataset)
        self._fit_lifting(dataset.states)
        Z, Z_next = self._lift_states(X), self._lift_states(X_next)
        # Scale the inputs for conditioning only; B is mapped back to kPa exactly.
        u_scale = np.where(np.abs(U).max(axis=0) > 0, np.abs(U).max(axis=0), 1.0)
        self.A_, B_scaled = fit_lifted_dynamics(Z, U / u_scale, Z_next, self.ridge)
        self.B_ = B_scaled / u_scale
        # The constant coordinate must stay exactly 1 whatever the input (ridge bends it).
        c = self._constant_index()
        self.A_[c, :] = 0.0
        self.A_[c, c] = 1.0
        self.B_[c, :] = 0.0
        self.C_ = self._readout()
        self.u_low_, self.u_high_ = U.min(axis=0), U.max(axis=0)
        radius = float(np.max(np.abs(np.linalg.eigvals(self.A_))))
        log.info("%s fitted on %d pairs: N=%d, spectral radius of A %.4f",
                 self.kind, len(Z), Z.shape[1], radius)
        return self

    # ------------------------------------------------------------------ interface
    @property
    def n_lift(self) -> int:
        self._check_fitted()
        return self.A_.shape[0]

    @property
    def A(self) -> np.ndarray:  # noqa: N802
        self._check_fitted()
        return self.A_

    @property
    def B(self) -> np.ndarray:  # noqa: N802
        self._check_fitted()
        return self.B_

    @property
    def linear_readout(self) -> np.ndarray:
        self._check_fitted()
        return self.C_

    def lift(self, x: np.ndarray) -> np.ndarray:
        return self._lift_states(as_features(x, self.n_state, "x"))

    def decode_state(self, z: np.ndarray) -> np.ndarray:
        return as_features(z, self.n_lift, "z") @ self.C_.T

    def encode_input(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return as_features(u, self.n_input, "u")

    def decode_input(self, x: np.ndarray, u_tilde: np.ndarray) -> np.ndarray:
        return as_features(u_tilde, self.n_input, "u_tilde")

    @property
    def input_tilde_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        self._check_fitted()
        return self.u_low_.copy(), self.u_high_.copy()

    @property
    def manifest(self) -> dict[str, Any]:
        self._check_fitted()
        return model_manifest(self, {"ridge": self.ridge, **self.lifting_details()})

    # ------------------------------------------------------------------ persistence
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Everything a reload needs, as plain arrays (saved as npz, no pickle)."""
        self._check_fitted()
        return {"A": self.A_, "B": self.B_, "C": self.C_, "u_low": self.u_low_,
                "u_high": self.u_high_, **self.lifting_arrays()}

    @classmethod
    def from_arrays(cls, manifest: dict[str, Any], arrays: dict[str, np.ndarray]) -> EDMDModel:
        """Rebuild from :meth:`to_arrays` and the manifest; the artifact checks shapes."""
        lifting = manifest["lifting"]
        model = cls(**cls.init_kwargs(lifting))
        model._dims_from_manifest(manifest)
        model._restore_lifting(arrays)
        model.A_, model.B_, model.C_ = arrays["A"], arrays["B"], arrays["C"]
        model.u_low_, model.u_high_ = arrays["u_low"], arrays["u_high"]
        model.provenance = provenance_of(manifest)
        return model

    @classmethod
    def init_kwargs(cls, lifting: dict[str, Any]) -> dict[str, Any]:
        """Constructor arguments recorded in the manifest's lifting section."""
        return {"ridge": float(lifting["ridge"])}


class LinearStateSpace(EDMDModel):
    """SSM: ``x[k+1] = A x[k] + B u[k] + c`` in raw units.

    The affine term rides on a constant lifted coordinate, z = [x, 1], so the model keeps
    the LiftedLinearModel form: A_lift = [[A, c], [0, 1]], C = [I, 0].
    """

    kind: ClassVar[str] = "ssm"

    def _fit_lifting(self, states: np.ndarray) -> None:
        return None

    def _lift_states(self, X: np.ndarray) -> np.ndarray:
        return np.concatenate([X, np.ones(X.shape[:-1] + (1,))], axis=-1)

    def _constant_index(self) -> int:
        return self.n_state_

    def _readout(self) -> np.ndarray:
        return np.hstack([np.eye(self.n_state_), np.zeros((self.n_state_, 1))])

    def lifting_details(self) -> dict[str, Any]:
        return {"basis": "state plus constant", "coordinates": [*self.state_columns_, "1"]}

    def lifting_arrays(self) -> dict[str, np.ndarray]:
        return {}

    def _restore_lifting(self, arrays: dict[str, np.ndarray]) -> None:
        return None
