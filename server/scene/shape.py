"""The catheter's drawn shape on the real rig, where only the tip pose is tracked.

The camera tracks the tip, not the backbone, so the scene draws an approximate
piecewise-constant curvature (PCC) shape consistent with it, for display only (the
controllers never read it): straight base h1, arc 1, straight h2, arc 2,
straight tip h3, from the base at (stage_mm, 0) pointing +x. The two arc angles are fitted
to the tracked pose by least squares (position in mm, angle weighted by a length), and the
small residual is spread linearly along the arc length so that the drawn tip lands exactly
on the tracked tip.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from hardware.pose import Pose

log = logging.getLogger(__name__)

# mm per radian of tip-angle error in the fit: a 1 deg miss counts like ~0.35 mm.
ANGLE_WEIGHT_MM_PER_RAD = 20.0


@dataclass(frozen=True, slots=True)
class CatheterGeometry:
    """Nominal section lengths in mm, base to tip (paper Fig. 3)."""

    base_mm: float = 10.0
    bend1_mm: float = 30.0
    middle_mm: float = 5.0
    bend2_mm: float = 30.0
    tip_mm: float = 5.0

    def sections(self) -> tuple[tuple[float, int], ...]:
        """(length, which arc angle bends it: 0 straight, 1 or 2)."""
        return (
            (self.base_mm, 0),
            (self.bend1_mm, 1),
            (self.middle_mm, 0),
            (self.bend2_mm, 2),
            (self.tip_mm, 0),
        )


def pcc_points_mm(
    geometry: CatheterGeometry, angles_rad: tuple[float, float], stage_mm: float, n: int = 60
) -> np.ndarray:
    """(n, 2) backbone points base -> tip for the two arc angles (CCW positive)."""
    lengths = [length for length, _ in geometry.sections()]
    total = float(sum(lengths))
    s_grid = np.linspace(0.0, total, n)
    points = np.empty((n, 2))
    pos = np.array([stage_mm, 0.0])
    heading = 0.0
    start = 0.0
    for length, which in geometry.sections():
        kappa = (angles_rad[which - 1] / length if which and length > 0 else 0.0)
        inside = (s_grid >= start) & (s_grid <= start + length)
        ds = s_grid[inside] - start
        points[inside] = _advance(pos, heading, kappa, ds)
        pos = _advance(pos, heading, kappa, np.array([length]))[0]
        heading += kappa * length
        start += length
    return points


def _advance(pos: np.ndarray, heading: float, kappa: float, ds: np.ndarray) -> np.ndarray:
    """Points ds along a constant-curvature piece starting at pos with the given heading."""
    if abs(kappa) < 1e-9:
        return pos + np.column_stack([np.cos(heading) * ds, np.sin(heading) * ds])
    dx = (np.sin(heading + kappa * ds) - math.sin(heading)) / kappa
    dy = (math.cos(heading) - np.cos(heading + kappa * ds)) / kappa
    return pos + np.column_stack([dx, dy])


def _tip(geometry: CatheterGeometry, angles: np.ndarray, stage_mm: float) -> np.ndarray:
    p = pcc_points_mm(geometry, (float(angles[0]), float(angles[1])), stage_mm, n=2)[-1]
    return np.array([p[0], p[1], angles[0] + angles[1]])


def pcc_backbone_mm(
    tip: Pose, stage_mm: float, geometry: CatheterGeometry | None = None, n: int = 60
) -> np.ndarray:
    """(n, 2) PCC backbone through the tracked tip pose, base at (stage_mm, 0)."""
    geo = geometry or CatheterGeometry()
    goal = np.array([tip.x_mm, tip.y_mm, math.radians(tip.theta_deg)])
    weights = np.array([1.0, 1.0, ANGLE_WEIGHT_MM_PER_RAD])

    def residual(a: np.ndarray) -> np.ndarray:
        return (_tip(geo, a, stage_mm) - goal) * weights

    th = goal[2]
    starts = ([th, 0.0], [0.0, th], [th / 2, th / 2], [2 * th + 0.5, -th - 0.5])
    best = min(
        (least_squares(residual, np.array(s), bounds=(-math.pi, math.pi)) for s in starts),
        key=lambda r: r.cost,
    )
    points = pcc_points_mm(geo, (float(best.x[0]), float(best.x[1])), stage_mm, n)
    miss = goal[:2] - points[-1]
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    points += (s / s[-1])[:, None] * miss
    if np.linalg.norm(miss) > 5.0:
        log.debug("PCC shape misses the tracked tip by %.1f mm before correction",
                  float(np.linalg.norm(miss)))
    return points
