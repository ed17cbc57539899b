"""The shared stage-offset rule, the model frame, the workspace outline and ModelReach."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.control import Target, Workspace, build_controller
from controllers.control.frame import StageFrame, training_stage_mm
from controllers.control.reach import ModelReach, rest_state_of
from controllers.control.stage_offset import intermediate_pose, stage_offset_for
from controllers.training import train_model
from hardware.dataset import Dataset
from hardware.errors import UnreachableTargetError
from hardware.limits import SafetyLimits
from hardware.pose import Pose


def bent_map(p_kpa: np.ndarray) -> np.ndarray:
    """A bent, non-convex workspace: the tip swings on an arc as p1 - p2 grows and pulls
    back as both rise; heading follows the swing."""
    d, s = (p_kpa[:, 0] - p_kpa[:, 1]) / 60.0, (p_kpa[:, 0] + p_kpa[:, 1]) / 120.0
    angle = 1.1 * d
    radius = 70.0 - 12.0 * s
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle),
                            np.degrees(0.8 * angle)])


@pytest.fixture(scope="module")
def workspace() -> Workspace:
    return Workspace.from_steady_state_map(bent_map, np.zeros(2), np.full(2, 60.0))


def test_the_outline_is_the_image_of_the_pressure_box_edge(workspace):
    outline = workspace.outline()
    assert outline.shape == (4 * 21 - 3, 2) and np.allclose(outline[0], outline[-1])
    corners = bent_map(np.array([[0.0, 0.0], [60.0, 0.0], [60.0, 60.0], [0.0, 60.0]]))
    for corner in corners[:, :2]:
        assert np.min(np.linalg.norm(outline - corner, axis=1)) < 1e-9


def test_points_inside_the_outline_are_accepted_and_outside_are_not(workspace):
    from matplotlib.path import Path

    rng = np.random.default_rng(np.random.SeedSequence(7))
    outline = workspace.outline()
    low, high = outline.min(axis=0) - 5.0, outline.max(axis=0) + 5.0
    inside = outside = 0
    for xy in rng.uniform(low, high, size=(400, 2)):
        where = workspace.locate(xy)
        if Path(outline).contains_point(xy):
            inside += 1
            assert where.distance == 0.0
        else:
            outside += 1
            assert where.distance >= 0.0
    assert inside > 50 and outside > 50


def test_x_intervals_match_a_dense_scan(workspace):
    for y in (-30.0, 0.0, 12.5, 40.0):
        spans = workspace.x_intervals_at(y)
        for x in np.linspace(20.0, 80.0, 241):
            covered = bool(np.any((spans[:, 0] - 1e-9 <= x) & (x <= spans[:, 1] + 1e-9)))
            assert covered == (workspace.locate(np.array([x, y])).distance < 1e-9), (x, y)
    assert workspace.x_intervals_at(500.0).shape == (0, 2)


def test_a_position_target_inside_needs_no_offset(workspace):
    target = Target(65.0, 0.0)
    found = stage_offset_for(target, workspace, (-5.0, 40.0))
    assert found.offset_mm == 0.0 and found.aim == target and not found.retargeted


def test_a_position_target_beyond_reach_gets_the_smallest_move(workspace):
    target = Target(90.0, 10.0)
    found = stage_offset_for(target, workspace, (-5.0, 40.0))
    spans = workspace.x_intervals_at(10.0)
    assert found.offset_mm == pytest.approx(90.0 - spans[:, 1].max())
    assert found.aim == Target(90.0 - found.offset_mm, 10.0)
    workspace.check(found.aim)  # the aim is reachable
    # a hair less of a move is not enough
    assert workspace.locate(np.array([found.aim.x_mm + 0.2, 10.0])).distance > 0.0


def test_a_target_behind_the_workspace_retracts_within_the_limits(workspace):
    found = stage_offset_for(Target(55.0, 0.0), workspace, (-5.0, 40.0))
    assert found.offset_mm == pytest.approx(55.0 - workspace.x_intervals_at(0.0)[:, 0].min())
    assert -5.0 < found.offset_mm < 0
    with pytest.raises(UnreachableTargetError, match="every stage move") as info:
        stage_offset_for(Target(40.0, 0.0), workspace, (-5.0, 40.0))
    assert workspace.locate(np.array(info.value.nearest) - [-5.0, 0.0]).distance < 0.6


def test_a_target_far_to_the_side_is_refused_with_the_nearest_point(workspace):
    with pytest.raises(UnreachableTargetError) as info:
        stage_offset_for(Target(60.0, 80.0), workspace, (-5.0, 40.0))
    assert info.value.nearest[1] < 80.0


def test_a_pose_target_uses_the_intermediate_pose_rule(workspace):
    reachable = bent_map(np.array([[45.0, 10.0]]))[0]
    target = Target(reachable[0] + 12.0, reachable[1], reachable[2])
    aim, moved = intermediate_pose(workspace, target)
    assert not moved and aim.x_mm == pytest.approx(reachable[0], abs=0.05)
    found = stage_offset_for(target, workspace, (-5.0, 40.0))
    assert found.offset_mm == pytest.approx(12.0, abs=0.05) and not found.retargeted
    assert found.aim == aim
    with pytest.raises(UnreachableTargetError, match="stage move of"):
        stage_offset_for(target, workspace, (-5.0, 5.0))
    twisted = Target(target.x_mm, target.y_mm, target.theta_deg + 40.0)
    assert stage_offset_for(twisted, workspace, (-5.0, 40.0)).retargeted


def test_the_model_frame_shifts_x_by_the_stage_from_where_the_data_were_recorded():
    frame = StageFrame(training_stage_mm=2.0)
    assert frame.shift_mm(12.0) == 10.0
    world = Target(90.0, 5.0, -14.0)
    model = frame.target_to_model(world, 12.0)
    assert model == Target(80.0, 5.0, -14.0) and frame.target_to_world(model, 12.0) == world
    assert frame.pose_to_model(Pose(90.0, 5.0, 3.0), 12.0) == Pose(80.0, 5.0, 3.0)
    assert np.allclose(frame.points_to_world(np.array([[1.0, 2.0]]), 12.0), [[11.0, 2.0]])


def test_rest_state_and_training_stage_come_from_the_dataset(pose_dataset):
    stage = np.full(pose_dataset.n_samples, 3.0)
    data = Dataset.from_arrays(pose_dataset.trials, pose_dataset.inputs,
                               pose_dataset.states + np.array([3.0, 0.0, 0.0]),
                               pose_dataset.input_columns, pose_dataset.state_columns,
                               extra={"stage_mm": stage})
    assert training_stage_mm(data) == 3.0 and training_stage_mm(pose_dataset) == 0.0
    first = [np.flatnonzero(pose_dataset.trials == t)[0] for t in pose_dataset.trial_ids()]
    expected = np.median(pose_dataset.states[first], axis=0) + [3.0, 0.0, 0.0]
    assert np.allclose(rest_state_of(data, data.state_columns, StageFrame(3.0)), expected)
    # had the stage sat 3 mm further out for one trial, that trial's x is shifted back
    moved = data.table.copy()
    in_first = data.trials == data.trial_ids()[0]
    moved[in_first, data.columns.index("stage_mm")] += 3.0
    moved[in_first, data.columns.index("x_mm")] += 3.0
    shifted = Dataset(data.columns, moved, data.input_columns, data.state_columns)
    assert np.allclose(rest_state_of(shifted, data.state_columns, StageFrame(3.0)), expected)


@pytest.mark.parametrize("method,kind", [("ssm", "ssm"), ("pcc", "pcc")])
def test_a_models_reach_is_its_controllers_workspace(pose_dataset, method, kind):
    model, _ = train_model(kind, pose_dataset, seed=0)
    controller = build_controller(method, model, SafetyLimits())
    reach = ModelReach.of(controller, pose_dataset, pose_dataset.state_columns)
    assert controller.workspace(np.zeros(3) + 99.0) is reach.workspace
    outline = reach.outline_mm(stage_mm=10.0)
    assert np.allclose(outline - [10.0, 0.0], reach.workspace.outline())
    centre = reach.workspace.samples[len(reach.workspace.samples) // 2, :2]
    reach.check(Target(centre[0] + 10.0, centre[1]), stage_mm=10.0)
    with pytest.raises(UnreachableTargetError, match="stage at 10.0 mm") as info:
        reach.check(Target(centre[0] + 200.0, centre[1]), stage_mm=10.0)
    reach.check(Target(*info.value.nearest), stage_mm=10.0)
    far = Target(reach.workspace.samples[:, 0].max() + 25.0, centre[1])
    found = reach.propose_offset(far, stage_mm=10.0, stage_limits_mm=(-5.0, 40.0))
    edge = reach.workspace.x_intervals_at(far.y_mm)[:, 1].max()
    assert found.offset_mm == pytest.approx(far.x_mm - 10.0 - edge)
    assert found.aim == Target(edge + 10.0, far.y_mm)
    reach.check(far, 10.0, found.offset_mm)
