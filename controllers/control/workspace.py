"""The reachable workspace of a model, and the check that refuses targets outside it.

Choice (docs/control.md): the workspace is what the model itself predicts the catheter
reaches, not the training data's box or hull. The safety-limit pressure box is sampled on a
G x G grid; each grid pressure is held from a rest state until the model settles, and the
settled states form a surface over the grid. Splitting every grid cell into two triangles
gives a piecewise-linear image of the pressure box in any two state coordinates, which,
unlike a convex hull, keeps the workspace's bent, non-convex shape. A target is reachable
when its position lies inside (or within ``tolerance_mm`` of) one of those triangles; the
nearest point on the surface is what the refusal reports. The MPC can only ever plan to
where its own model says it can go, so this is the set that matters for refusing targets.
Needs exactly two inputs (the rig's two chambers).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controllers.control.target import Target
from hardware.errors import ConfigError, UnreachableTargetError
from hardware.limits import SafetyLimits

log = logging.getLogger(__name__)

DEFAULT_RESOLUTION = 21
DEFAULT_SETTLE_STEPS = 40
DEFAULT_TOLERANCE_MM = 0.5


@dataclass(frozen=True)
class Location:
    """Where a 2-D point falls on the workspace surface."""

    distance: float            # 0 inside, else the distance to the surface's outline
    point: np.ndarray          # (2,) nearest point on the surface, in the chosen coordinates
    state: np.ndarray          # (n,) the settled state there (interpolated over the grid)
    pressures_kpa: np.ndarray  # (m,) the grid pressure there (interpolated)


@dataclass(frozen=True)
class Workspace:
    """Settled states over a pressure grid: pressures (G, G, 2) kPa and states (G, G, n)."""

    pressures_kpa: np.ndarray
    states: np.ndarray
    tolerance_mm: float = DEFAULT_TOLERANCE_MM

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_steady_state_map(
        cls,
        steady_states: Callable[[np.ndarray], np.ndarray],
        low_kpa: np.ndarray,
        high_kpa: np.ndarray,
        resolution: int = DEFAULT_RESOLUTION,
        tolerance_mm: float = DEFAULT_TOLERANCE_MM,
    ) -> Workspace:
        """Sample `steady_states` ((P, 2) kPa -> (P, n)) on a grid over the box low..high."""
        low, high = np.ravel(low_kpa).astype(float), np.ravel(high_kpa).astype(float)
        if low.size != 2 or high.size != 2:
            raise ConfigError(f"the workspace check needs two inputs, got {low.size}")
        if resolution < 2:
            raise ConfigError(f"workspace resolution must be at least 2, got {resolution}")
        g1, g2 = (np.linspace(low[i], high[i], resolution) for i in range(2))
        grid = np.stack(np.meshgrid(g1, g2, indexing="ij"), axis=-1)
        states = np.asarray(steady_states(grid.reshape(-1, 2)), dtype=float)
        if not np.all(np.isfinite(states)):
            raise ConfigError("the model's settled states hold NaN or inf; the workspace "
                              "cannot be sampled")
        return cls(grid, states.reshape(resolution, resolution, -1), tolerance_mm)

    @classmethod
    def of_lifted_model(
        cls,
        model,
        rest_state: np.ndarray,
        limits: SafetyLimits,
        resolution: int = DEFAULT_RESOLUTION,
        settle_steps: int = DEFAULT_SETTLE_STEPS,
    ) -> Workspace:
        """Hold each grid pressure for settle_steps from rest_state (one batched rollout)."""
        low, high = _pressure_box(model, limits)
        x0 = np.asarray(rest_state, dtype=float).reshape(model.n_state)

        def settle(p_kpa: np.ndarray) -> np.ndarray:
            U = np.repeat(p_kpa[:, None, :], settle_steps, axis=1)
            return model.rollout(np.tile(x0, (len(p_kpa), 1)), U)[:, -1]

        return cls.from_steady_state_map(settle, low, high, resolution)

    # ----------------------------------------------------------------- queries
    @property
    def samples(self) -> np.ndarray:
        """(G*G, n) the settled states, e.g. to scale MPC weights."""
        return self.states.reshape(-1, self.states.shape[-1])

    def locate(self, point: np.ndarray, dims: tuple[int, int] = (0, 1)) -> Location:
        """Where `point` (2,) falls in state coordinates `dims` (default x, y)."""
        p = np.asarray(point, dtype=float).reshape(2)
        tri_xy, tri_state, tri_p = self.triangles(dims)
        a, b, c = tri_xy[:, 0], tri_xy[:, 1], tri_xy[:, 2]
        v0, v1, v2 = b - a, c - a, p - a
        det = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
        ok = np.abs(det) > 1e-12
        safe = np.where(ok, det, 1.0)
        w1 = (v2[:, 0] * v1[:, 1] - v2[:, 1] * v1[:, 0]) / safe
        w2 = (v0[:, 0] * v2[:, 1] - v0[:, 1] * v2[:, 0]) / safe
        inside = ok & (w1 >= -1e-9) & (w2 >= -1e-9) & (w1 + w2 <= 1 + 1e-9)
        if np.any(inside):
            k = int(np.flatnonzero(inside)[0])
            w = np.array([1.0 - w1[k] - w2[k], w1[k], w2[k]])
            return Location(0.0, p, w @ tri_state[k], w @ tri_p[k])
        # outside every triangle: the nearest point on any triangle edge
        starts = tri_xy.reshape(-1, 2)
        ends = np.roll(tri_xy, -1, axis=1).reshape(-1, 2)
        d = ends - starts
        length2 = np.einsum("ij,ij->i", d, d)
        s = np.clip(np.einsum("ij,ij->i", p - starts, d) / np.where(length2 > 0, length2, 1.0),
                    0.0, 1.0)
        feet = starts + s[:, None] * d
        dist = np.linalg.norm(feet - p, axis=1)
        e = int(np.argmin(dist))
        t, corner = divmod(e, 3)
        nxt = (corner + 1) % 3
        state = (1 - s[e]) * tri_state[t, corner] + s[e] * tri_state[t, nxt]
        press = (1 - s[e]) * tri_p[t, corner] + s[e] * tri_p[t, nxt]
        return Location(float(dist[e]), feet[e], state, press)

    def outline(self, dims: tuple[int, int] = (0, 1)) -> np.ndarray:
        """The image of the pressure box's edge, a closed (4G - 3, 2) polygon in `dims`.

        Any point inside it (even-odd rule) is covered by the surface (a continuous map of
        a square covers every point its edge winds around), so a point drawn inside this
        outline is accepted by :meth:`check`.
        """
        S = self.states[..., list(dims)]
        loop = [S[:, 0], S[-1, 1:], S[-2::-1, -1], S[0, -2::-1]]
        return np.vstack(loop)

    def x_intervals_at(self, y: float) -> np.ndarray:
        """(I, 2) sorted, merged [x_low, x_high] where the line at state y crosses the
        surface in (x, y) coordinates (empty when it misses it)."""
        tri, _, _ = self._triangles((0, 1))
        ya, yb = tri[..., 1], np.roll(tri[..., 1], -1, axis=1)
        xa, xb = tri[..., 0], np.roll(tri[..., 0], -1, axis=1)
        lo, hi = np.minimum(ya, yb), np.maximum(ya, yb)
        crosses = (lo <= y) & (y <= hi) & (hi > lo)
        hit = crosses.any(axis=1)
        if not hit.any():
            return np.empty((0, 2))
        crosses, xa, xb, ya, yb = crosses[hit], xa[hit], xb[hit], ya[hit], yb[hit]
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = np.where(crosses, xa + (y - ya) * (xb - xa) / (yb - ya), np.nan)
        spans = np.column_stack([np.nanmin(x_at, axis=1), np.nanmax(x_at, axis=1)])
        spans = spans[np.argsort(spans[:, 0])]
        merged = [spans[0].copy()]
        for low, high in spans[1:]:
            if low <= merged[-1][1]:
                merged[-1][1] = max(merged[-1][1], high)
            else:
                merged.append(np.array([low, high]))
        return np.array(merged)

    def check(self, target: Target) -> np.ndarray:
        """The desired state for `target`, or UnreachableTargetError with the nearest point.

        Reachability is judged on position. A position target on a pose model takes the
        heading the model settles to there; a pose target keeps its own heading.
        """
        where = self.locate(target.position_mm)
        if where.distance > self.tolerance_mm:
            nearest = (round(float(where.point[0]), 2), round(float(where.point[1]), 2))
            raise UnreachableTargetError(
                f"target ({target.x_mm:.2f}, {target.y_mm:.2f}) mm is {where.distance:.1f} mm "
                f"outside the model's reachable workspace; the nearest reachable point is "
                f"({nearest[0]:.2f}, {nearest[1]:.2f}) mm", nearest=nearest)
        state = where.state.copy()
        state[:2] = target.position_mm
        if target.theta_deg is not None and state.size > 2:
            state[2] = target.theta_deg
        return state

    def triangles(self, dims: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Two triangles per grid cell: coordinates (T, 3, 2), states (T, 3, n), kPa (T, 3, 2)."""
        S, P = self.states, self.pressures_kpa
        corners = [(slice(None, -1), slice(None, -1)), (slice(1, None), slice(None, -1)),
                   (slice(1, None), slice(1, None)), (slice(None, -1), slice(1, None))]

        def split(a: np.ndarray) -> np.ndarray:
            c = [a[i, j].reshape(-1, a.shape[-1]) for i, j in corners]
            return np.concatenate([np.stack([c[0], c[1], c[2]], axis=1),
                                   np.stack([c[0], c[2], c[3]], axis=1)])

        tri_state = split(S)
        return tri_state[..., list(dims)], tri_state, split(P)


def _pressure_box(model, limits: SafetyLimits) -> tuple[np.ndarray, np.ndarray]:
    """The safety box, narrowed to the training pressure box for linear-input models."""
    m = model.n_input
    low = np.full(m, limits.min_pressure_kpa)
    high = np.full(m, limits.max_pressure_kpa)
    if model.input_is_linear:
        b_low, b_high = model.input_tilde_bounds
        low, high = np.maximum(low, b_low), np.minimum(high, b_high)
    return low, high
