"""The one interface every lifted linear model exposes (NINK, LINK, MBKM, SSM).

Shapes (row-wise, batch first): a state x is (n,) or (B, n) in the dataset's state units
(mm, deg); an input u is (m,) or (B, m) in kPa; a lifted state z is (N,) or (B, N).
The lifted dynamics are ``z[k+1] = A z[k] + B u_tilde[k]`` with
``u_tilde = encode_input(x, u)``. For models whose input enters linearly
(``input_is_linear``), ``u_tilde`` is the pressure itself.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np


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
    def A(self) -> np.ndarray:
        """(N, N) lifted state matrix."""

    @property
    @abstractmethod
    def B(self) -> np.ndarray:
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

    def predict(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Open-loop rollout in the lifted space: x0 (n,), U (K, m) -> X (K+1, n).

        x0 is encoded once; each step's input is encoded with the decoded predicted state,
        as the MPC does (eq. 13 of the paper).
        """
        x0 = np.asarray(x0, dtype=float).ravel()
        U = np.atleast_2d(np.asarray(U, dtype=float))
        z = self.lift(x0)
        states = [self.decode_state(z)]
        for u in U:
            u_tilde = self.encode_input(states[-1], u)
            z = self.A @ z + self.B @ u_tilde
            states.append(self.decode_state(z))
        return np.vstack(states)
