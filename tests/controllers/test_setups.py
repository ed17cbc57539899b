"""The named setups: the console's defaults are the `default` setup, `paper` is eq. 13."""

from __future__ import annotations

import pytest

from controllers.control import (
    DEFAULT_APPROACH,
    DEFAULT_GUARD,
    NO_GUARD,
    PLAN_MISS_GUARD,
    REST_GUARD,
)
from controllers.experiments.exp1 import Exp1Config
from controllers.experiments.setups import SETUPS, setup_named
from controllers.mpc import PAPER_MPC, MPCSettings
from controllers.training.config import resolve_config
from hardware.collect import DEFAULT_PROTOCOL, PROTOCOLS, CollectionProtocol
from hardware.errors import ConfigError
from server.bootstrap import TRAINING_PRESET


def test_the_console_runs_the_default_setup() -> None:
    default = SETUPS["default"]
    # the console trains with the bootstrap preset and no overrides, plans with the MPC's
    # own defaults, and runs trials and experiments with the planner's defaults
    assert default.preset == TRAINING_PRESET and default.train_overrides == {}
    assert default.mpc == MPCSettings()
    assert default.approach == DEFAULT_APPROACH == Exp1Config().approach
    assert default.guard == DEFAULT_GUARD == Exp1Config().guard
    assert CollectionProtocol() == PROTOCOLS[DEFAULT_PROTOCOL]
    # what measured best on the selection seeds (docs/results.md)
    assert resolve_config(default.preset).delays == 2
    assert MPCSettings().target == "equilibrium" and not MPCSettings().monotone
    assert DEFAULT_GUARD == REST_GUARD and PLAN_MISS_GUARD.max_plan_miss_mm == 2.0


def test_the_paper_setup_is_the_paper_faithful_one() -> None:
    paper = setup_named("paper")
    assert resolve_config(paper.preset, **paper.train_overrides).delays == 0
    assert resolve_config(paper.preset, **paper.train_overrides).monomial_degree == 4
    assert paper.mpc == PAPER_MPC and paper.mpc.target == "lift"
    assert paper.guard == NO_GUARD and not paper.approach.active
    with pytest.raises(ConfigError, match="unknown setup"):
        setup_named("best")


def test_an_ensemble_trains_several_models_for_the_neural_methods_only() -> None:
    from dataclasses import replace

    setup = replace(SETUPS["default"], ensemble=3)
    assert [setup.members_of(m) for m in ("nnkm", "lnkm", "mbkm", "ssm", "pcc")] == [
        3, 3, 1, 1, 1]
    assert SETUPS["default"].members_of("nnkm") == 1
    with pytest.raises(ConfigError, match="at least 1"):
        replace(SETUPS["default"], ensemble=0)


def test_the_experiment_command_line_picks_the_ensemble_and_the_guard() -> None:
    import argparse

    from server.commands.experiment import chosen_setup, register

    parser = argparse.ArgumentParser()
    register(parser)
    plain = chosen_setup(parser.parse_args(["exp1", "--dataset", "d"]))
    assert plain.ensemble == 1 and plain.guard == REST_GUARD
    chosen = chosen_setup(parser.parse_args(["exp1", "--dataset", "d", "--ensemble", "3",
                                             "--guard"]))
    assert chosen.ensemble == 3 and chosen.guard == PLAN_MISS_GUARD
    moving = chosen_setup(parser.parse_args(["exp1", "--dataset", "d", "--images", "moving"]))
    assert moving.guard == NO_GUARD
    with pytest.raises(ConfigError, match="--guard belongs"):
        chosen_setup(parser.parse_args(["exp1", "--dataset", "d", "--images", "rest",
                                        "--guard"]))
