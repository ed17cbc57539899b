"""Named experiment setups: how models are trained and plans are made, besides the data.

``paper`` is the configuration the first tables of docs/results.md were measured with (the
paper's protocol and control: open loop, the MPC cost of eq. 13, no memory, no guard; the
``fast`` training preset). ``default`` is the configuration that measured best on the
selection seeds (docs/results.md says how it was chosen); the console uses the same
defaults. The data is not part of a setup: the experiments' tables use three times the
paper's samples (``catheter collect --trials paper3x``), which measured best, while the
console's first start collects the paper's 2,586 (docs/results.md says what that costs).
Command-line options override single parts of a setup.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from controllers.control import (
    DEFAULT_APPROACH,
    DEFAULT_GUARD,
    NO_APPROACH,
    NO_GUARD,
    Approach,
    ImageGuard,
)
from controllers.mpc import PAPER_MPC, MPCSettings
from hardware.errors import ConfigError


@dataclass(frozen=True)
class Setup:
    """Training preset and overrides, MPC settings, the final approach, the image guard and
    the ensemble size."""

    preset: str = "fast"
    train_overrides: dict[str, Any] = field(default_factory=dict)
    mpc: MPCSettings = field(default_factory=MPCSettings)
    approach: Approach = DEFAULT_APPROACH
    guard: ImageGuard = DEFAULT_GUARD
    ensemble: int = 1
    """Models per neural method (NNKM, LNKM), trained with seeds s, s + 1, ...; the plan is
    their mean (controllers/control/ensemble.py). The linear fits and PCC are deterministic
    in the data, so they get one."""

    def __post_init__(self) -> None:
        if self.ensemble < 1:
            raise ConfigError(f"an ensemble has at least 1 model, got {self.ensemble}")

    def members_of(self, method: str) -> int:
        """How many models `method` trains: the ensemble for NNKM and LNKM, else 1."""
        return self.ensemble if method in ("nnkm", "lnkm") else 1

    def with_overrides(self, *, train: dict[str, Any] | None = None,
                       mpc: dict[str, Any] | None = None, approach: Approach | None = None,
                       guard: ImageGuard | None = None) -> Setup:
        """A copy with single parts replaced (None keeps the setup's own)."""
        return replace(
            self,
            train_overrides={**self.train_overrides, **(train or {})},
            mpc=replace(self.mpc, **(mpc or {})),
            approach=self.approach if approach is None else approach,
            guard=self.guard if guard is None else guard)


SETUPS: dict[str, Setup] = {
    "paper": Setup(preset="fast", train_overrides={"delays": 0, "monomial_degree": 4},
                   mpc=PAPER_MPC, approach=NO_APPROACH, guard=NO_GUARD),
    "default": Setup(),
}


def setup_named(name: str) -> Setup:
    if name not in SETUPS:
        raise ConfigError(f"unknown setup {name!r}; choose one of {sorted(SETUPS)}")
    return SETUPS[name]
