"""One rule for the stage offset, shared by the console and Exp 2.

The catheter bends within its workspace; the linear stage moves the whole workspace along
x. A target beyond the bending workspace is reached in two moves: the tip is planned to an
aim inside the workspace, then the stage moves by ``offset_mm = x_target - x_aim``.

- A pose target (x, y, theta) uses Exp 2's intermediate-pose rule: the pose with the
  target's y and heading that the model reaches, at some x_w (located in the (y, theta)
  plane of the workspace). When the model cannot reach that (y, theta) at all, the nearest
  (y, theta) it can is used and the result says ``retargeted``.
- A position target (x, y) takes the smallest move, either way, that brings the point into
  the workspace: 0 when it is inside already.

Everything is in the model frame (controllers.control.frame); the offset is a stage move
relative to where the stage is when the trial plans.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.control.target import Target
from controllers.control.workspace import Workspace
from hardware.errors import UnreachableTargetError


@dataclass(frozen=True)
class StageOffset:
    """Where to plan the tip (``aim``) and how far the stage then moves (``offset_mm``)."""

    offset_mm: float
    aim: Target
    retargeted: bool = False


def intermediate_pose(workspace: Workspace, target: Target) -> tuple[Target, bool]:
    """(the pose at x_w with the target's y and heading, whether it had to be moved)."""
    where = workspace.locate(np.array([target.y_mm, target.theta_deg]), (1, 2))
    moved = where.distance > 0.0
    return Target(float(where.state[0]), float(where.point[0]), float(where.point[1])), moved


def stage_offset_for(target: Target, workspace: Workspace,
                     offset_limits_mm: tuple[float, float]) -> StageOffset:
    """The stage move (within ``offset_limits_mm``, low and high) and aim for `target`.

    Raises UnreachableTargetError, with the nearest point reachable with an allowed move,
    when no allowed move brings the target into the workspace.
    """
    low, high = (float(v) for v in offset_limits_mm)
    if target.is_pose and workspace.states.shape[-1] > 2:
        aim, moved = intermediate_pose(workspace, target)
        offset = target.x_mm - aim.x_mm
        if not low <= offset <= high:
            nearest = (aim.x_mm + min(max(offset, low), high), aim.y_mm)
            raise UnreachableTargetError(
                f"target ({target.x_mm:.2f}, {target.y_mm:.2f}) mm at {target.theta_deg:.1f} "
                f"deg needs a stage move of {offset:.1f} mm, outside [{low:.1f}, {high:.1f}] "
                f"mm; the nearest reachable point is ({nearest[0]:.2f}, {nearest[1]:.2f}) mm",
                nearest=nearest)
        return StageOffset(offset, aim, moved)
    return _position_offset(target, workspace, low, high)


def _position_offset(target: Target, workspace: Workspace, low: float,
                     high: float) -> StageOffset:
    """The smallest |dx| in [low, high] with (x - dx, y) on the workspace."""
    if low <= 0.0 <= high and workspace.locate(target.position_mm).distance \
            <= workspace.tolerance_mm:
        return StageOffset(0.0, target)
    spans = workspace.x_intervals_at(target.y_mm)
    # the aim x = target x - dx must lie in a span and in [x - high, x - low]
    allowed = spans.copy()
    allowed[:, 0] = np.maximum(allowed[:, 0], target.x_mm - high)
    allowed[:, 1] = np.minimum(allowed[:, 1], target.x_mm - low)
    allowed = allowed[allowed[:, 0] <= allowed[:, 1]]
    if allowed.size:
        candidates = np.clip(target.x_mm, allowed[:, 0], allowed[:, 1])
        aim_x = float(candidates[np.argmin(np.abs(candidates - target.x_mm))])
        return StageOffset(target.x_mm - aim_x, Target(aim_x, target.y_mm, target.theta_deg))
    # No allowed move reaches it: the nearest point over allowed moves (every 0.5 mm).
    best = None
    for dx in np.linspace(low, high, max(2, int(2 * (high - low)) + 1)):
        where = workspace.locate(target.position_mm - np.array([dx, 0.0]))
        if best is None or where.distance < best[0]:
            best = (where.distance, where.point + np.array([dx, 0.0]))
    nearest = (round(float(best[1][0]), 2), round(float(best[1][1]), 2))
    raise UnreachableTargetError(
        f"target ({target.x_mm:.2f}, {target.y_mm:.2f}) mm is outside the model's reachable "
        f"workspace for every stage move in [{low:.1f}, {high:.1f}] mm; the nearest "
        f"reachable point is ({nearest[0]:.2f}, {nearest[1]:.2f}) mm", nearest=nearest)
