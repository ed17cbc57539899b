"""The image guard against an open-loop replay on the simulated bench: MBKM, whose imaging
loop oscillates, at k = 8 with the guard never ends much worse than its open-loop twin (the
attempt's first plan replayed open loop from rest), and where it fired it ran that plan
again from rest itself."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.control import ImageGuard, build_controller
from controllers.experiments.common import attempt, replay_open_loop, settle
from controllers.experiments.exp1 import Exp1Config, draw_targets
from controllers.training import train_model
from hardware.collect import PROTOCOLS, CollectionProtocol, collect_dataset
from hardware.session import RigConfig, open_session

GUARD = ImageGuard(max_plan_miss_mm=2.0)
TWIN_BOUND_MM = 0.5
"""A guarded attempt may end at most this much worse than its open-loop twin: a fired guard
vents and runs the first plan again from rest, as the twin does, so what is left is the
rig's memory of the corrections after venting (creep, the plays the vent does not reset)
and its noise (docs/control.md)."""


@pytest.mark.slow
def test_the_guarded_loop_ends_near_its_open_loop_twin() -> None:
    protocol = CollectionProtocol(**{**PROTOCOLS["paper"].model_dump(),
                                     "trial_sizes": (200, 200, 100)})
    with open_session(RigConfig(seed=4)) as session, session.claim("test"):
        data = collect_dataset(session, protocol, seed=4)
        model, _ = train_model("mbkm", data, state_columns=("x_mm", "y_mm"))
        controller = build_controller("mbkm", model, session.limits, 0.5)
        targets = draw_targets(session, Exp1Config(n_targets=3, seed=4))
        fired = []
        for i, target in enumerate(targets, start=1):
            settle(session, np.zeros(2))
            guarded = attempt(session, controller, target, 40, experiment="exp1", target_id=i,
                              index=1, imaging_budget=8, guard=GUARD)
            twin = replay_open_loop(session, controller, guarded)
            np.testing.assert_allclose(twin.plan.pressures_kpa, guarded.result.plan.pressures_kpa)
            fired.append(guarded.result.guard_fired_at)
            assert guarded.result.error_mm <= twin.error_mm + TWIN_BOUND_MM
    assert any(f is not None for f in fired)  # the guard had something to do
