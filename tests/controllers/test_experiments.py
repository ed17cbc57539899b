"""A short Exp 1 (two targets, two methods) end to end on the simulated bench."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from controllers.control import build_controller
from controllers.experiments import Exp1Config, Exp2Config, run_exp1, run_exp2
from controllers.training import train_model
from hardware.collect import CollectionProtocol, collect_dataset
from hardware.errors import ConfigError
from hardware.session import RigConfig, open_session


@pytest.fixture(scope="module")
def bench_and_models():
    with open_session(RigConfig(seed=3)) as session, session.claim("test"):
        dataset = collect_dataset(session, CollectionProtocol(trial_sizes=(120, 120, 60)),
                                  seed=1)
        controllers = {}
        for method in ("ssm", "mbkm"):
            model, _ = train_model(method, dataset, state_columns=("x_mm", "y_mm"))
            controllers[method] = build_controller(method, model, session.limits,
                                                   session.config.control_period_s)
        pose_controllers = {}
        for method in ("ssm", "pcc"):
            model, _ = train_model(method, dataset)
            pose_controllers[method] = build_controller(method, model, session.limits,
                                                        session.config.control_period_s)
        yield session, controllers, pose_controllers, dataset


@pytest.mark.slow
def test_a_short_exp1_runs_and_writes_its_report(bench_and_models, tmp_path: Path) -> None:
    session, controllers, *_ = bench_and_models
    out = run_exp1(session, controllers, tmp_path, Exp1Config(n_targets=2, steps=15))
    assert len(out.targets) == 2 and len(out.attempts) == 4
    for a in out.attempts:
        assert a.status in ("ok", "retargeted")
        assert np.isfinite(a.result.error_mm) and a.result.error_mm < 15.0
        assert a.result.error_mm == pytest.approx(a.target.position_error_mm(a.result.final_pose))
        pressures = a.result.plan.pressures_kpa
        assert pressures.min() >= 0.0 and pressures.max() <= session.limits.max_pressure_kpa
    records = [json.loads(line) for line in (tmp_path / "trials.jsonl").read_text().splitlines()]
    assert [r["method"] for r in records] == ["ssm", "ssm", "mbkm", "mbkm"]
    assert all(r["initial_pose"] is not None and len(r["plan_pressures_kpa"]) == 15
               for r in records)
    with (tmp_path / "attempts.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and {r["method"] for r in rows} == {"ssm", "mbkm"}
    report = (tmp_path / "report.md").read_text()
    assert "## Table I, imaging budget k = 0" in report
    assert "| ssm | 2 |" in report and "| mbkm | 2 |" in report
    for png in ("errors.png", "positions.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_exp1_refuses_pose_models(bench_and_models, tmp_path: Path) -> None:
    session, controllers, *_ = bench_and_models
    pose_model = type("PoseController", (), {"n_state": 3})()
    with pytest.raises(ConfigError, match="2-D position models"):
        run_exp1(session, {"ssm": pose_model}, tmp_path, Exp1Config(n_targets=1))


@pytest.mark.slow
def test_a_short_exp2_uses_the_stage_to_reach_the_wall(bench_and_models, tmp_path: Path) -> None:
    session, _, pose_controllers, _ = bench_and_models
    home = session.stage_mm()
    out = run_exp2(session, pose_controllers, tmp_path,
                   Exp2Config(attempts=2, steps=15, target_ids=(3,)))
    assert [(a.method, a.target_id, a.attempt) for a in out.attempts] == [
        ("ssm", 3, 1), ("ssm", 3, 2), ("pcc", 3, 1), ("pcc", 3, 2)]
    for a in out.attempts:
        offset = a.extra["stage_offset_mm"]
        assert offset == pytest.approx(a.target.x_mm - a.aimed_at.x_mm)
        assert offset > 5.0  # the wall lies beyond the bending workspace
        assert a.result.final_pose.x_mm > a.aimed_at.x_mm + 0.5 * offset
        assert a.result.error_deg is not None and a.result.time_to_stable_s is not None
    assert session.stage_mm() == pytest.approx(home, abs=0.05)
    report = (tmp_path / "report.md").read_text()
    assert "## Table II" in report and "| ssm | 2 |" in report and "| pcc | 2 |" in report
    for png in ("position_errors.png", "orientation_errors.png", "positions.png"):
        assert (tmp_path / png).exists()


@pytest.mark.slow
def test_the_cli_runs_exp1_from_a_dataset(bench_and_models, tmp_path: Path, capsys) -> None:
    from server.cli import main

    dataset = bench_and_models[3]
    folder = dataset.save(tmp_path / "dataset")
    out = tmp_path / "exp1"
    code = main(["experiment", "exp1", "--dataset", str(folder), "--methods", "ssm",
                 "--targets", "1", "--steps", "8", "--out", str(out), "--seed", "2"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "trained ssm" in printed and "ssm target 1 attempt 1" in printed
    assert (out / "report.md").exists()
    assert len((out / "trials.jsonl").read_text().splitlines()) == 1
    assert main(["experiment", "exp1", "--dataset", str(folder), "--methods", "xyz"]) == 2
