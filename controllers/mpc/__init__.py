"""Condensed lifted-space MPC (eq. 13) on OSQP: set up once, update q, l, u per step."""

from controllers.mpc.lifted import PAPER_MPC, LiftedMPC, MPCPlan, MPCSettings, StepRecord
from controllers.mpc.qp import CondensedQP, CostWeights, condense
from controllers.mpc.solver import QPSolver, SolveResult

__all__ = [
    "CondensedQP",
    "CostWeights",
    "LiftedMPC",
    "MPCPlan",
    "MPCSettings",
    "PAPER_MPC",
    "QPSolver",
    "SolveResult",
    "StepRecord",
    "condense",
]
