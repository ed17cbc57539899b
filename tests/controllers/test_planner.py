"""Algorithm 1 through a session: open loop, imaging budget, stage offset, stable detector,
and the workspace check, on a fake rig whose plant is a known linear system."""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np
import pytest
from test_mpc import ToyLinearModel

from controllers.control import (
    NO_GUARD,
    REST_GUARD,
    Approach,
    ImageGuard,
    Plan,
    StableDetector,
    Target,
    TrialCancelledError,
    TrialResult,
    Workspace,
    build_controller,
    imaging_steps,
    run_open_loop_trial,
)
from hardware.errors import ConfigError, UnreachableTargetError
from hardware.limits import SafetyLimits
from hardware.pose import Pose

PERIOD_S = 0.5


class FakeRig:
    """The slice of RigSession the planner uses, over a linear plant stepped per period."""

    def __init__(self, plant: ToyLinearModel, stage_speed_mm_s: float = 10.0) -> None:
        self.config = SimpleNamespace(control_period_s=PERIOD_S)
        self.limits = SafetyLimits()
        self.plant = plant
        self.x = np.zeros(2)
        self.p = np.zeros(2)
        self.t = 0.0
        self.stage = 0.0
        self.stage_goal = 0.0
        self.stage_speed = stage_speed_mm_s
        self.images = 0
        self.commands: list[np.ndarray] = []

    def measure_pose(self) -> Pose:
        self.images += 1
        return Pose(self.x[0] + self.stage, self.x[1], 0.0)

    def set_pressures_kpa(self, p: np.ndarray) -> None:
        self.p = self.limits.check_pressures(p)
        self.commands.append(self.p.copy())

    def read_pressures_kpa(self) -> np.ndarray:
        return self.p.copy()

    def wait_s(self, dt_s: float) -> None:
        for _ in range(int(round(dt_s / PERIOD_S))):
            self.x = self.plant.A @ self.x + self.plant.B @ self.p
        move = self.stage_speed * dt_s
        self.stage += float(np.clip(self.stage_goal - self.stage, -move, move))
        self.t += dt_s

    def now_s(self) -> float:
        return self.t

    def stage_mm(self) -> float:
        return self.stage

    def move_stage_mm(self, x_mm: float) -> None:
        self.stage_goal = self.limits.check_stage(x_mm)

    def stage_moving(self) -> bool:
        return abs(self.stage - self.stage_goal) > 1e-9


def controller_for(model: ToyLinearModel):
    return build_controller("ssm", model, SafetyLimits(), PERIOD_S)


def test_an_exact_model_reaches_the_target_open_loop() -> None:
    model = ToyLinearModel()
    rig = FakeRig(model)
    target = Target(20.0, 15.0)
    result = run_open_loop_trial(rig, controller_for(model), target, steps=30)
    assert result.error_mm < 0.05
    assert result.error_deg is None and result.stable
    assert 0.0 < result.time_to_stable_s < 30 * PERIOD_S + 5.0
    assert len(rig.commands) == 30 and result.images_used == 0
    phases = [s.phase for s in result.samples]
    assert phases[0] == "initial" and phases.count("move") == 30 and phases[-1] == "settle"
    assert "image" not in phases
    assert np.abs(np.diff(rig.commands, axis=0)).max() <= 20.0 + 1e-9
    moves = [s for s in result.samples if s.phase == "move"]
    assert moves[-1].predicted[2] is None  # a position model predicts no heading
    assert np.allclose(moves[-1].predicted[:2], target.position_mm, atol=0.05)


def test_images_during_the_motion_shrink_a_model_error() -> None:
    model = ToyLinearModel()
    plant = ToyLinearModel(B=model.B * 1.25)  # the real catheter bends 25 % more
    target = Target(20.0, 15.0)
    errors = {}
    for budget in (0, 2, 8):
        result = run_open_loop_trial(FakeRig(plant), controller_for(model), target, 30,
                                     imaging_budget=budget, guard=NO_GUARD)  # while moving
        assert result.images_used == budget
        assert sum(s.phase == "image" for s in result.samples) == budget
        errors[budget] = result.error_mm
    assert errors[0] > 3.0  # open loop keeps the model's error
    assert errors[8] < errors[2] < errors[0]
    assert errors[8] < 0.2 * errors[0]


def test_unlimited_images_run_closed_loop_every_step() -> None:
    model = ToyLinearModel()
    result = run_open_loop_trial(FakeRig(ToyLinearModel(B=model.B * 0.8)),
                                 controller_for(model), Target(20.0, 15.0), 12,
                                 imaging_budget=100, guard=NO_GUARD)
    assert result.images_used == 11
    assert result.error_mm < 0.3


def test_imaging_steps_are_evenly_spaced() -> None:
    assert imaging_steps(10, 0) == []
    assert imaging_steps(10, 1) == [5]
    assert imaging_steps(12, 3) == [3, 6, 9]
    assert imaging_steps(10, 9) == list(range(1, 10))
    assert imaging_steps(10, 50) == list(range(1, 10))
    with pytest.raises(Exception, match="imaging budget"):
        imaging_steps(10, -1)


def test_an_unreachable_target_is_refused_with_the_nearest_point_before_moving() -> None:
    model = ToyLinearModel()
    rig = FakeRig(model)
    with pytest.raises(UnreachableTargetError, match="nearest reachable point") as info:
        run_open_loop_trial(rig, controller_for(model), Target(-10.0, 0.0), 20)
    # the pressure box 0..60 kPa maps onto a parallelogram with a corner at the origin
    assert np.allclose(info.value.nearest, (0.0, 0.0), atol=0.05)
    assert rig.commands == []


def test_the_workspace_reports_the_nearest_point_on_an_edge() -> None:
    model = ToyLinearModel()
    ws = Workspace.of_lifted_model(model, np.zeros(2), SafetyLimits())
    corner_a, corner_b = model.steady_state(np.array([60.0, 0.0])), model.steady_state(
        np.array([60.0, 60.0]))
    mid = (corner_a + corner_b) / 2
    normal = np.array([corner_b[1] - corner_a[1], corner_a[0] - corner_b[0]])
    normal /= np.linalg.norm(normal)
    outside = mid + 5.0 * normal
    where = ws.locate(outside)
    assert where.distance == pytest.approx(5.0, abs=1e-3)
    assert np.allclose(where.point, mid, atol=1e-3)
    assert np.allclose(where.pressures_kpa, [60.0, 30.0], atol=1e-3)
    inside = ws.locate(model.steady_state(np.array([12.0, 33.0])))
    assert inside.distance == 0.0 and np.allclose(inside.pressures_kpa, [12.0, 33.0])
    with pytest.raises(UnreachableTargetError):
        ws.check(Target(*outside))
    assert np.allclose(ws.check(Target(*mid + 0.3 * normal)), mid + 0.3 * normal)


def test_the_stage_offset_moves_the_tip_after_the_plan() -> None:
    model = ToyLinearModel()
    rig = FakeRig(model)
    result = run_open_loop_trial(rig, controller_for(model), Target(20.0, 15.0), 30,
                                 stage_offset_mm=5.0)
    assert rig.stage == pytest.approx(5.0)
    assert result.final_pose.x_mm == pytest.approx(25.0, abs=0.05)
    assert any(s.phase == "stage" for s in result.samples)


def test_a_cancelled_trial_stops_commanding() -> None:
    model = ToyLinearModel()
    rig = FakeRig(model)
    stop = threading.Event()

    def on_sample(sample) -> None:
        if sample.phase == "move" and len(rig.commands) == 3:
            stop.set()

    with pytest.raises(TrialCancelledError):
        run_open_loop_trial(rig, controller_for(model), Target(20.0, 15.0), 30,
                            on_sample=on_sample, cancel=stop)
    assert len(rig.commands) == 3


def test_a_controller_for_another_period_is_refused() -> None:
    model = ToyLinearModel()
    controller = build_controller("ssm", model, SafetyLimits(), control_period_s=1.0)
    with pytest.raises(ConfigError, match="period"):
        run_open_loop_trial(FakeRig(model), controller, Target(20.0, 15.0), 5)


def test_the_stable_detector_waits_for_a_full_still_window() -> None:
    det = StableDetector(window_s=2.0, position_tol_mm=0.3, orientation_tol_deg=1.0)
    assert not det.add(0.0, Pose(10.0, 0.0, 0.0))
    assert not det.add(1.0, Pose(10.1, 0.0, 0.0))
    assert det.add(2.0, Pose(10.2, 0.0, 0.5))
    assert det.stable_since_s == 0.0
    assert not det.add(3.0, Pose(11.0, 0.0, 0.0))  # a jump breaks it
    assert not det.add(4.0, Pose(11.0, 0.0, 0.0))
    assert det.add(5.0, Pose(11.0, 0.1, 0.0)) and det.stable_since_s == 3.0


def test_the_stable_detector_rejects_creep_and_turning() -> None:
    creeping = StableDetector(window_s=2.0)
    assert not any(creeping.add(0.5 * i, Pose(10.0 + 0.1 * i, 0.0, 0.0)) for i in range(20))
    turning = StableDetector(window_s=2.0)
    assert not any(turning.add(0.5 * i, Pose(10.0, 0.0, 0.6 * i)) for i in range(20))
    with pytest.raises(ConfigError, match="time order"):
        turning.add(1.0, Pose(0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match="window_s"):
        StableDetector(window_s=0.0)


class AimBlindController:
    """An SSM controller whose re-plans miss their aims: every re-plan repeats the last
    command, as a planner that cannot reach what it is asked for would."""

    def __init__(self, model: ToyLinearModel) -> None:
        self.inner = controller_for(model)
        self.method, self.n_state = "ssm", 2
        self.control_period_s = PERIOD_S
        self.plans = 0

    def simulate(self, x0, pressures_kpa, u_start_kpa):
        return self.inner.simulate(x0, pressures_kpa, u_start_kpa)

    def workspace(self, x):
        return self.inner.workspace(x)

    def plan(self, x0, target, steps, *, u_prev_kpa=None):
        self.plans += 1
        if self.plans == 1:
            return self.inner.plan(x0, target, steps, u_prev_kpa=u_prev_kpa)
        pressures = self.replan_pressures(np.asarray(u_prev_kpa, float), steps)
        return Plan(pressures, self.simulate(x0, pressures, u_prev_kpa))

    def replan_pressures(self, u_prev_kpa: np.ndarray, steps: int) -> np.ndarray:
        return np.repeat(u_prev_kpa[None], steps, axis=0)


def gain_error_case() -> tuple[ToyLinearModel, ToyLinearModel, Target, TrialResult]:
    """A model, a plant that bends 25 % more, a target, and the open loop's result there."""
    model = ToyLinearModel()
    plant = ToyLinearModel(B=model.B * 1.25)
    target = Target(20.0, 15.0)
    return model, plant, target, run_open_loop_trial(FakeRig(plant), controller_for(model),
                                                     target, 30)


def test_a_fired_guard_vents_and_runs_the_open_loop_plan_again_from_rest() -> None:
    model, plant, target, open_loop = gain_error_case()
    rig = FakeRig(plant)
    guarded = run_open_loop_trial(rig, AimBlindController(model), target, 30, imaging_budget=8,
                                  guard=ImageGuard(max_plan_miss_mm=2.0))
    fired_at = imaging_steps(30, 8)[0]
    assert guarded.guard_fired_at == fired_at
    assert guarded.images_used == 1 and len(guarded.disturbances) == 1
    assert sum(s.phase == "image" for s in guarded.samples) == 1  # no more images
    # the first plan's steps up to the image, the vent, then the whole first plan again
    plan = open_loop.plan.pressures_kpa
    np.testing.assert_allclose(rig.commands[:fired_at], plan[:fired_at])
    np.testing.assert_array_equal(rig.commands[fired_at], np.zeros(2))
    np.testing.assert_allclose(rig.commands[fired_at + 1:], plan)
    rest = [s for s in guarded.samples if s.phase == "restore"]
    assert rest and all(s.p_cmd_kpa == (0.0, 0.0) for s in rest)
    assert np.linalg.norm(rest[-1].measured.as_array(2)) < 0.1  # at rest before the replay
    rises = np.diff(np.vstack([np.zeros(2), rig.commands]), axis=0)
    assert rises.max() <= 20 + 1e-9  # every rise inside the rate window; only vents drop
    assert guarded.error_mm == pytest.approx(open_loop.error_mm, abs=0.05)
    unguarded = run_open_loop_trial(FakeRig(plant), AimBlindController(model), target, 30,
                                    imaging_budget=8, guard=NO_GUARD)
    assert unguarded.guard_fired_at is None and unguarded.images_used == 8


def test_the_guard_fires_when_the_estimates_grow_and_leaves_a_good_loop_alone() -> None:
    model = ToyLinearModel()
    good = run_open_loop_trial(FakeRig(ToyLinearModel(B=model.B * 1.25)), controller_for(model),
                               Target(20.0, 15.0), 30, imaging_budget=8,
                               guard=ImageGuard(max_plan_miss_mm=2.0))
    assert good.guard_fired_at is None and good.error_mm < 0.2
    guard = ImageGuard(growth=1.0, floor_mm=0.5)
    assert not guard.estimates_grew([np.array([3.0, 0.0])])
    assert not guard.estimates_grew([np.array([3.0, 0.0]), np.array([0.0, -3.4])])
    assert guard.estimates_grew([np.array([3.0, 0.0]), np.array([0.0, -3.6])])
    with pytest.raises(ConfigError, match="max_plan_miss_mm"):
        ImageGuard(max_plan_miss_mm=0.0)


class WrongWayController(AimBlindController):
    """Re-plans that vent: corrections that make every attempt worse."""

    def replan_pressures(self, u_prev_kpa: np.ndarray, steps: int) -> np.ndarray:
        return np.zeros((steps, 2))


def test_images_at_rest_cancel_a_gain_error_and_are_kept() -> None:
    model, plant, target, open_loop = gain_error_case()
    rig = FakeRig(plant)
    result = run_open_loop_trial(rig, controller_for(model), target, 30, imaging_budget=3,
                                 guard=REST_GUARD)
    assert open_loop.error_mm > 2.0
    assert result.images_used == 3 and len(result.replans) == 3 and not result.restored
    images = [s for s in result.samples if s.phase == "image"]
    assert len(images) == 3
    assert target.position_error_mm(images[0].measured) == pytest.approx(open_loop.error_mm,
                                                                        abs=0.05)
    assert result.error_mm < 0.1 * open_loop.error_mm
    assert any(s.phase == "hold" for s in result.samples)
    # aimed at a point short of the target (a retargeted attempt): the images correct toward
    # the goal, the target itself
    short = run_open_loop_trial(FakeRig(plant), controller_for(model), Target(16.0, 12.0), 30,
                                imaging_budget=3, guard=REST_GUARD, goal=target)
    assert target.position_error_mm(short.final_pose) < 0.1 * open_loop.error_mm


def test_images_at_rest_that_made_it_worse_end_on_the_open_loop_plan_again() -> None:
    model, plant, target, open_loop = gain_error_case()
    rig = FakeRig(plant)
    result = run_open_loop_trial(rig, WrongWayController(model), target, 30, imaging_budget=2,
                                 guard=REST_GUARD)
    assert result.restored and result.guard_fired_at is None
    np.testing.assert_allclose(rig.commands[-30:], open_loop.plan.pressures_kpa)
    assert any(s.phase == "restore" for s in result.samples)
    assert result.error_mm == pytest.approx(open_loop.error_mm, abs=0.05)
    staged = run_open_loop_trial(FakeRig(plant), controller_for(model), target, 30,
                                 imaging_budget=2, stage_offset_mm=5.0, guard=REST_GUARD)
    stage_moves = [i for i, s in enumerate(staged.samples) if s.phase == "stage"]
    last_image = max(i for i, s in enumerate(staged.samples) if s.phase == "image")
    assert stage_moves and min(stage_moves) > last_image  # images before the stage moves
    assert staged.final_pose.x_mm == pytest.approx(target.x_mm + 5.0, abs=0.5)
    with pytest.raises(ConfigError, match="outcome"):
        ImageGuard(at_rest=True, max_plan_miss_mm=2.0)


def test_a_dither_approach_ends_on_the_plans_final_pressure_within_the_rate() -> None:
    model = ToyLinearModel()
    rig = FakeRig(model)
    approach = Approach(dither_kpa=10.0, swings=6)
    result = run_open_loop_trial(rig, controller_for(model), Target(20.0, 15.0), 30,
                                 approach=approach)
    dither = [s.p_cmd_kpa for s in result.samples if s.phase == "approach"]
    assert len(dither) == 6 and len(rig.commands) == 36
    np.testing.assert_allclose(dither[-1], result.plan.pressures_kpa[-1])
    offsets = np.array(dither) - result.plan.pressures_kpa[-1]
    assert np.all(np.sign(offsets[:-1:2]) >= 0) and np.all(np.sign(offsets[1:-1:2]) <= 0)
    assert np.abs(np.diff(np.array(rig.commands), axis=0)).max() <= 20.0 + 1e-9
    assert result.error_mm < 0.05  # a linear plant forgets the dither
    assert len(Approach().pressures(np.ones(2), SafetyLimits(), PERIOD_S)) == 0
