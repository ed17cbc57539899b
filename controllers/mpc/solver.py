"""A thin OSQP wrapper that sets up once, updates q/l/u per step and always reads the status.

osqp's ``solve()`` returns an unsolved result silently, and ``update()`` with ``l > u`` or
non-finite data prints an error from C and keeps the old vectors. This wrapper checks the
data first and turns every outcome into a :class:`SolveResult` whose ``ok`` is true only for
a fully solved problem, so callers never act on an inaccurate or stale solution.

The hot path talks to the compiled solver object that ``osqp.OSQP`` itself wraps (its
``_solver``; osqp is pinned to 1.1.x): the Python-level ``solve()`` copies every info field
into a new namespace on each call, which took about 60 us here, longer than a warm-started
solve of the MPC's QP. Setup and settings still go through the public interface.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

log = logging.getLogger(__name__)

# Measured (docs/control.md): eps 1e-3 leaves the first move several kPa off; checking for
# termination every 25 iterations (the default) hides most of the warm-start benefit;
# polishing prints to stdout even with verbose=False.
DEFAULT_SETTINGS: dict[str, Any] = {
    "eps_abs": 1e-4,
    "eps_rel": 1e-4,
    "check_termination": 5,
    "polishing": False,
    "verbose": False,
    "warm_starting": True,
    "max_iter": 4000,
}

INVALID_DATA = "invalid data"
_SOLVED = osqp.SolverStatus.OSQP_SOLVED


@dataclass(frozen=True)
class SolveResult:
    """One solve: the primal solution (None unless solved) and what the solver reported."""

    x: np.ndarray | None
    status: str
    status_val: int
    iterations: int
    solve_time_s: float

    @property
    def ok(self) -> bool:
        return self.x is not None


class QPSolver:
    """``min 1/2 x'Px + q'x  s.t.  lower <= A x <= upper``, fixed P and A (set up once)."""

    def __init__(
        self,
        P: sp.csc_matrix,
        A: sp.csc_matrix,
        lower: np.ndarray,
        upper: np.ndarray,
        **settings: Any,
    ) -> None:
        self.settings = {**DEFAULT_SETTINGS, **settings}
        self.n_variables = P.shape[0]
        self._solver = osqp.OSQP()
        self._solver.setup(P, np.zeros(self.n_variables), A, lower, upper, **self.settings)
        self._ext = self._solver._solver  # the compiled solver (see the module docstring)

    def solve(
        self,
        q: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        x0: np.ndarray | None = None,
    ) -> SolveResult:
        """Update the vectors, warm-start from x0 when given, solve, and report."""
        problem = _check_data(q, lower, upper, x0)
        if problem:
            log.warning("QP not solved: %s", problem)
            return SolveResult(None, INVALID_DATA, 0, 0, 0.0)
        self._ext.update_data_vec(q=q, l=lower, u=upper)
        if x0 is not None:
            self._ext.warm_start(x0, None)
        self._ext.solve()
        info = self._ext.info
        solved = info.status_val == _SOLVED
        return SolveResult(
            x=np.array(self._ext.solution.x) if solved else None,
            status=str(info.status),
            status_val=int(info.status_val),
            iterations=int(info.iter),
            solve_time_s=float(info.solve_time),
        )


def _check_data(
    q: np.ndarray, lower: np.ndarray, upper: np.ndarray, x0: np.ndarray | None
) -> str:
    """Why the data cannot go to OSQP, or '' when it can."""
    for name, vec in (("q", q), ("l", lower), ("u", upper), ("warm start", x0)):
        if vec is not None and not np.isfinite(vec).all():
            return f"{name} has non-finite entries"
    if (lower > upper).any():
        row = int(np.flatnonzero(lower > upper)[0])
        return f"lower bound above upper bound in row {row}"
    return ""
