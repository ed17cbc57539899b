"""The paper's experiments, run through a rig session: Exp 1 (Table I), Exp 2 (Table II),
and Exp 1's error budget."""

from controllers.experiments.budget import BudgetEntry, measure_budget, run_error_budget
from controllers.experiments.common import Attempt, AttemptStart, SampleCallback
from controllers.experiments.exp1 import Exp1Config, Exp1Outcome, run_exp1
from controllers.experiments.exp2 import Exp2Config, Exp2Outcome, intermediate_pose, run_exp2
from controllers.experiments.provenance import (
    RigMismatchError,
    check_same_rig,
    dataset_bench_seed,
)

__all__ = ["Attempt", "AttemptStart", "BudgetEntry", "Exp1Config", "Exp1Outcome", "Exp2Config",
           "Exp2Outcome", "RigMismatchError", "SampleCallback", "check_same_rig",
           "dataset_bench_seed", "intermediate_pose", "measure_budget", "run_error_budget",
           "run_exp1", "run_exp2"]
