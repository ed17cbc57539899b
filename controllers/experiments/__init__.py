"""The paper's experiments, run through a rig session: Exp 1 (Table I), Exp 2 (Table II)."""

from controllers.experiments.common import Attempt, AttemptStart, SampleCallback
from controllers.experiments.exp1 import Exp1Config, Exp1Outcome, run_exp1
from controllers.experiments.exp2 import Exp2Config, Exp2Outcome, intermediate_pose, run_exp2

__all__ = ["Attempt", "AttemptStart", "Exp1Config", "Exp1Outcome", "Exp2Config", "Exp2Outcome",
           "SampleCallback", "intermediate_pose", "run_exp1", "run_exp2"]
