"""The linear stage: homing, soft limits, speed limit, microsteps and backlash."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from hardware.errors import SafetyLimitError, StageBusyError, StageNotHomedError
from hardware.stage import LinearStage, StageConfig


def run(stage: LinearStage, duration_s: float, dt_s: float = 0.01) -> None:
    for _ in range(round(duration_s / dt_s)):
        stage.step(dt_s)


def homed_stage(**config: float) -> LinearStage:
    stage = LinearStage(StageConfig(**config))
    stage.home()
    run(stage, 5.0)
    assert stage.homed and not stage.moving
    return stage


def test_absolute_moves_are_refused_before_homing() -> None:
    stage = LinearStage(StageConfig(power_on_mm=12.0))
    assert not stage.homed
    with pytest.raises(StageNotHomedError, match="send HOME"):
        stage.move_to_mm(5.0)


def test_homing_from_off_the_switch_zeroes_the_counter_at_the_switch() -> None:
    stage = LinearStage(StageConfig(power_on_mm=12.0, home_speed_mm_s=4.0))
    assert stage.position_mm == 0.0  # the counter starts wherever the carriage powered up
    stage.home()
    assert stage.homing
    run(stage, 2.0)
    assert stage.homing and stage.carriage_mm == pytest.approx(4.0)  # home speed, not max
    run(stage, 1.5)
    assert stage.homed and not stage.moving
    assert stage.position_mm == 0.0 and stage.carriage_mm == 0.0


def test_homing_on_the_switch_backs_off_first() -> None:
    config = StageConfig(power_on_mm=0.0, home_backoff_mm=1.0, backlash_mm=0.2)
    stage = LinearStage(config)
    stage.home()
    max_carriage_mm = 0.0
    for _ in range(300):
        stage.step(0.01)
        max_carriage_mm = max(max_carriage_mm, stage.carriage_mm)
    assert max_carriage_mm == pytest.approx(config.home_backoff_mm)
    assert stage.homed and stage.carriage_mm == 0.0


def test_a_second_home_or_a_move_while_homing_is_busy() -> None:
    stage = LinearStage(StageConfig(power_on_mm=20.0))
    stage.home()
    with pytest.raises(StageBusyError):
        stage.home()
    with pytest.raises(StageBusyError):
        stage.move_to_mm(3.0)


def test_stopping_a_homing_leaves_the_stage_unhomed() -> None:
    stage = homed_stage()
    stage.move_to_mm(20.0)
    run(stage, 3.0)
    stage.home()
    run(stage, 0.5)
    assert stage.homing
    stage.stop()
    assert not stage.moving and not stage.homed
    with pytest.raises(StageNotHomedError):
        stage.move_to_mm(1.0)


@pytest.mark.parametrize("x_mm", [-5.01, 40.01, float("nan"), float("inf")])
def test_targets_beyond_the_soft_limits_are_refused(x_mm: float) -> None:
    stage = homed_stage()
    with pytest.raises(SafetyLimitError, match="soft limits"):
        stage.move_to_mm(x_mm)
    assert not stage.moving


def test_the_soft_limits_themselves_are_reachable() -> None:
    stage = homed_stage(backlash_mm=0.0)
    for x_mm in (40.0, -5.0):
        stage.move_to_mm(x_mm)
        run(stage, 5.0)
        assert stage.position_mm == pytest.approx(x_mm)


def test_moves_never_exceed_the_speed_limit() -> None:
    stage = homed_stage(max_speed_mm_s=8.0)
    stage.move_to_mm(30.0)
    previous_mm = stage.position_mm
    for _ in range(100):
        stage.step(0.02)
        assert stage.position_mm - previous_mm <= 8.0 * 0.02 + 1e-12
        previous_mm = stage.position_mm
    assert stage.moving
    run(stage, 3.0)
    assert not stage.moving and stage.position_mm == pytest.approx(30.0)


def test_one_large_step_finishes_the_move_exactly() -> None:
    stage = homed_stage()
    stage.move_to_mm(12.0)
    stage.step(100.0)
    assert stage.position_mm == pytest.approx(12.0) and not stage.moving


def test_targets_round_to_the_nearest_microstep() -> None:
    stage = homed_stage(steps_per_mm=400.0)
    stage.move_to_mm(10.0013)
    assert stage.commanded_mm == pytest.approx(4001 / 400)


def test_backlash_makes_plus_x_moves_land_short_and_minus_x_moves_exact() -> None:
    stage = homed_stage(backlash_mm=0.15)
    stage.move_to_mm(20.0)
    run(stage, 3.0)
    assert stage.position_mm == pytest.approx(20.0)
    assert stage.carriage_mm == pytest.approx(20.0 - 0.15)
    stage.move_to_mm(10.0)
    run(stage, 2.0)
    assert stage.carriage_mm == pytest.approx(10.0)
    # a reversal smaller than the backlash does not move the carriage at all
    stage.move_to_mm(10.1)
    run(stage, 1.0)
    assert stage.carriage_mm == pytest.approx(10.0)


def test_a_negative_time_step_is_refused() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        LinearStage(StageConfig()).step(-0.1)


@pytest.mark.parametrize(
    "config",
    [
        {"soft_min_mm": 10.0, "soft_max_mm": 5.0},
        {"home_speed_mm_s": 20.0, "max_speed_mm_s": 10.0},
        {"steps_per_mm": 0.0},
        {"backlash_mm": -0.1},
        {"power_on_mm": float("nan")},
        {"unknown_key": 1.0},
    ],
)
def test_invalid_stage_configs_are_refused(config: dict) -> None:
    with pytest.raises(ValidationError):
        StageConfig(**config)
