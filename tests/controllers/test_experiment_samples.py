"""Exp 1 and Exp 2 hand every sample to `on_sample` as it is taken, tagged with its attempt,
so the console can store an experiment's trials as they run (not after each attempt)."""

from __future__ import annotations

from pathlib import Path

import pytest

from controllers.control import build_controller
from controllers.experiments import (
    AttemptStart,
    Exp1Config,
    Exp2Config,
    run_exp1,
    run_exp2,
)
from controllers.training import train_model
from hardware.collect import CollectionProtocol, collect_dataset
from hardware.session import RigConfig, open_session


@pytest.fixture(scope="module")
def bench_and_ssm():
    """The bench and SSM controllers on x, y and on the full pose (seconds to train)."""
    with open_session(RigConfig(seed=5)) as session, session.claim("test"):
        dataset = collect_dataset(session, CollectionProtocol(trial_sizes=(120, 120, 60)),
                                  seed=2)
        period_s = session.config.control_period_s
        built = {}
        for states in (("x_mm", "y_mm"), None):
            model, _ = train_model("ssm", dataset, state_columns=states)
            built[states] = {"ssm": build_controller("ssm", model, session.limits, period_s)}
        yield session, built[("x_mm", "y_mm")], built[None]


def check_samples(seen: list[tuple[AttemptStart, object]], attempts, experiment: str,
                  steps: int) -> None:
    """Each attempt's samples arrived, in order, tagged with that attempt and nothing else."""
    for a in attempts:
        mine = [sample for start, sample in seen if (start.method, start.target_id,
                                                     start.attempt) == (a.method, a.target_id,
                                                                        a.attempt)]
        # A retargeted attempt reports its refused try's initial image first.
        assert mine[-len(a.result.samples):] == a.result.samples
        assert mine[0].phase == "initial"
    for start, _ in seen:
        assert start.experiment == experiment and start.steps == steps
    assert len({start for start, _ in seen}) == len(attempts)


def test_exp1_reports_each_sample_with_its_attempt(bench_and_ssm, tmp_path: Path) -> None:
    session, position, _ = bench_and_ssm
    seen: list[tuple[AttemptStart, object]] = []
    out = run_exp1(session, position, tmp_path, Exp1Config(n_targets=2, steps=8),
                   on_sample=lambda start, sample: seen.append((start, sample)))
    check_samples(seen, out.attempts, "exp1", 8)
    assert [s.target for s in dict.fromkeys(start for start, _ in seen)] == out.targets
    assert all(start.stage_offset_mm is None for start, _ in seen)


def test_exp2_reports_each_sample_with_its_attempt_and_stage_offset(bench_and_ssm,
                                                                    tmp_path: Path) -> None:
    session, _, pose = bench_and_ssm
    seen: list[tuple[AttemptStart, object]] = []
    out = run_exp2(session, pose, tmp_path, Exp2Config(attempts=2, steps=8, target_ids=(3,)),
                   on_sample=lambda start, sample: seen.append((start, sample)))
    check_samples(seen, out.attempts, "exp2", 8)
    offsets = [start.stage_offset_mm for start in dict.fromkeys(s for s, _ in seen)]
    assert offsets == [a.extra["stage_offset_mm"] for a in out.attempts]
    assert any(sample.phase == "stage" for _, sample in seen)
