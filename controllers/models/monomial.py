"""MBKM: the Koopman model of Bruder et al. (2020) on a monomial basis, fitted by EDMD.

The state is scaled onto [-1, 1] with the training data's box, then lifted to every
monomial up to total degree ``degree``. The input enters linearly. No torch here: the MPC
can run MBKM without it. (Delay coordinates, as Bruder et al. use, wrap the model:
controllers.models.delay.)

Exponent order (fixed; tests pin it): by total degree 0, 1, ..., degree; within one degree,
the order of ``itertools.combinations_with_replacement(range(n_vars), d)``, the same as
scikit-learn's ``PolynomialFeatures``. For variables (a, b) and degree 2 that is
1, a, b, a^2, a b, b^2. So the constant is coordinate 0 and x are coordinates 1..n.
"""

from __future__ import annotations

import itertools
from math import comb
from typing import Any, ClassVar

import numpy as np

from controllers.models.base import BoxScaler
from controllers.models.linear import EDMDModel
from hardware.errors import ConfigError

DEFAULT_DEGREE = 4
"""Degree 4 on the pose (n=3) gives C(7, 4) = 35 monomials: the paper's MBKM size."""


def monomial_exponents(n_vars: int, degree: int) -> np.ndarray:
    """(N, n_vars) integer exponents in the documented order; N = C(n_vars + degree, degree)."""
    rows = []
    for d in range(degree + 1):
        for combo in itertools.combinations_with_replacement(range(n_vars), d):
            row = [0] * n_vars
            for var in combo:
                row[var] += 1
            rows.append(row)
    exps = np.array(rows, dtype=np.int64).reshape(-1, n_vars)
    if len(exps) != comb(n_vars + degree, degree):
        raise ConfigError("internal error: monomial count does not match the binomial")
    return exps


def evaluate_monomials(v: np.ndarray, exponents: np.ndarray) -> np.ndarray:
    """v (.., n_vars) -> (.., N): prod_j v_j ** e_ij for every exponent row i."""
    # Tabulate v_j ** p once, then gather and multiply: faster than v ** E for small degree.
    max_deg = int(exponents.max(initial=0))
    table = np.stack([v ** p for p in range(max_deg + 1)], axis=-1)  # (.., n_vars, deg+1)
    out = np.ones(v.shape[:-1] + (len(exponents),))
    for j in range(v.shape[-1]):
        out *= table[..., j, :][..., exponents[:, j]]
    return out


class MonomialKoopman(EDMDModel):
    """MBKM: monomials of the scaled state up to ``degree``."""

    kind: ClassVar[str] = "mbkm"

    def __init__(self, *, degree: int = DEFAULT_DEGREE, ridge: float = 0.0) -> None:
        if degree < 1:
            raise ConfigError(f"monomial degree must be >= 1, got {degree}")
        super().__init__(ridge=ridge)
        self.degree = int(degree)

    @classmethod
    def init_kwargs(cls, lifting: dict[str, Any]) -> dict[str, Any]:
        return {**super().init_kwargs(lifting), "degree": int(lifting["degree"])}

    def _fit_lifting(self, states: np.ndarray) -> None:
        self.scaler_ = BoxScaler.fit(states)
        self.exponents_ = monomial_exponents(self.n_state_, self.degree)

    def _lift_states(self, X: np.ndarray) -> np.ndarray:
        return evaluate_monomials(self.scaler_.transform(X), self.exponents_)

    def _constant_index(self) -> int:
        return 0

    def _readout(self) -> np.ndarray:
        n = self.n_state_
        C = np.zeros((n, len(self.exponents_)))
        C[:, 0] = self.scaler_.center
        C[np.arange(n), 1 + np.arange(n)] = self.scaler_.half
        return C

    def variable_names(self) -> list[str]:
        return list(self.state_columns_)

    def lifting_details(self) -> dict[str, Any]:
        return {
            "basis": "monomials of the state scaled to [-1, 1]",
            "degree": self.degree,
            "order": "graded; combinations_with_replacement within a degree",
            "variables": self.variable_names(),
            "exponents": self.exponents_.tolist(),
        }

    def lifting_arrays(self) -> dict[str, np.ndarray]:
        return {**self.scaler_.to_arrays("state"), "exponents": self.exponents_}

    def _restore_lifting(self, arrays: dict[str, np.ndarray]) -> None:
        self.scaler_ = BoxScaler.from_arrays(arrays, "state")
        self.exponents_ = np.asarray(arrays["exponents"], dtype=np.int64)
