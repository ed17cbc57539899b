"""The controllers-side functions jobs call, bundled so tests can swap in fakes.

Each field of :class:`Toolkit` is imported on first use, so a build without torch (or
without the experiments) still starts and answers with a clear ConfigError only when a job
needs the missing part.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hardware.errors import ConfigError
from hardware.pose import STATE_NAMES


def _lazy(module: str, name: str) -> Callable[..., Any]:
    """`module.name`, imported on first call; a missing module is a clear ConfigError."""

    def call(*args: Any, **kwargs: Any) -> Any:
        try:
            target = getattr(importlib.import_module(module), name)
        except (ModuleNotFoundError, AttributeError) as e:
            raise ConfigError(f"{module}.{name} is not available in this build: {e}") from e
        return target(*args, **kwargs)

    call.__name__ = name
    return call


@dataclass(frozen=True)
class ExperimentSpec:
    """How the console runs one of the paper's experiments.

    ``run(session, controllers, out_dir, seed, on_attempt, on_sample)`` drives the rig; it
    calls ``on_sample(start, sample)`` with each TrialSample as it is taken (``start``: the
    AttemptStart it belongs to: experiment, method, target_id, attempt, target,
    imaging_budget, steps, stage_offset_mm) and ``on_attempt`` with each finished Attempt
    (method, target_id, attempt, status, result: TrialResult, extra); ``state_columns`` are
    the states its models use.
    """

    state_columns: tuple[str, ...]
    attempts_per_method: int
    run: Callable[..., Any]


def paper_experiments() -> dict[str, ExperimentSpec]:
    """Exp 1 / Exp 2 from controllers.experiments, as far as this build has them."""
    try:
        module = importlib.import_module("controllers.experiments")
    except ModuleNotFoundError:
        return {}
    specs: dict[str, ExperimentSpec] = {}
    if hasattr(module, "run_exp1"):
        def exp1(session, controllers, out_dir, seed, on_attempt, on_sample):
            config = module.Exp1Config(seed=seed)
            return module.run_exp1(session, controllers, out_dir, config, progress=on_attempt,
                                    on_sample=on_sample)

        default = module.Exp1Config()
        specs["exp1"] = ExperimentSpec(("x_mm", "y_mm"),
                                       default.n_targets * len(default.imaging_budgets), exp1)
    if hasattr(module, "run_exp2"):
        def exp2(session, controllers, out_dir, seed, on_attempt, on_sample):
            config = module.Exp2Config(seed=seed)
            return module.run_exp2(session, controllers, out_dir, config, progress=on_attempt,
                                    on_sample=on_sample)

        from controllers.phantom import load_phantom

        specs["exp2"] = ExperimentSpec(
            STATE_NAMES, len(load_phantom().targets) * module.Exp2Config().attempts, exp2)
    return specs


@dataclass(frozen=True)
class Toolkit:
    """The controllers-side functions jobs call (see docs/console.md for their contracts)."""

    collect_dataset: Callable[..., Any] = field(
        default_factory=lambda: _lazy("hardware.collect", "collect_dataset"))
    collection_protocol: Callable[..., Any] = field(
        default_factory=lambda: _lazy("hardware.collect", "CollectionProtocol"))
    train_model: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.training", "train_model"))
    save_model: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.models.artifact", "save_model"))
    load_model: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.models.artifact", "load_model"))
    build_controller: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.control", "build_controller"))
    make_target: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.control", "Target"))
    run_trial: Callable[..., Any] = field(
        default_factory=lambda: _lazy("controllers.control", "run_open_loop_trial"))
    experiments: dict[str, ExperimentSpec] = field(
        default_factory=lambda: paper_experiments())
