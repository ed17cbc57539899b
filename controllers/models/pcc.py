"""The PCC kinematic baseline (paper eq. 17-20), fitted to recorded data.

Planar chain from the base (at ``(stage_mm, 0)``, heading +x, the world-frame convention): a
straight of
h_0 mm, then per chamber i a constant-curvature arc (bend theta_i, length l_i) followed by
a straight of h_{i+1} mm. One arc maps to ``(l/theta) [sin theta, 1 - cos theta]`` in its
own frame (eq. 17 with its y corrected to (l/theta)(1 - cos theta)) and turns the frame by
theta. Chamber i drives arc i only: ``theta_i = f(q_i)`` and ``l_i = g(q_i)`` are
second-order polynomials of the pressure, fitted with every straight length by
``scipy.optimize.least_squares`` on the pairs (u_k, x_{k+1}). The base pose is not fitted:
a free base offset trades off exactly against h_0 and leaves the fit degenerate.

It is a static model: the pose after a command depends only on that command, so
``rollout`` ignores the state except for x0. ``jacobian(q)`` is d(tip state)/dq in units
per kPa, for the DLS controller (eq. 21-23).
"""

from __future__ import annotations

import logging
from typing import Any, ClassVar

import numpy as np
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

from controllers.models.base import (
    FittedDims,
    ModelInputError,
    as_features,
    model_manifest,
    provenance_of,
    rollout_arrays,
)
from hardware.dataset import Dataset
from hardware.errors import ConfigError, DatasetError

log = logging.getLogger(__name__)

POSE_COLUMNS = ("x_mm", "y_mm", "theta_deg")
STAGE_COLUMN = "stage_mm"
PRESSURE_SCALE_KPA = 60.0
"""Pressures enter the polynomials as q / 60 kPa so the coefficients are of one size."""
_SMALL = 1e-4
MAX_NFEV = 200
"""Function evaluations per least-squares run (one per bending-sign guess, one refinement)."""
SEARCH_PAIRS = 1000
"""Pairs, evenly spaced over the data, on which the bending signs are searched: a larger
dataset is then refined once, from the best guess, on all its pairs (the search on all
45,000 pairs of a lab's recording took minutes)."""


def _arc_terms(theta: np.ndarray) -> tuple[np.ndarray, ...]:
    """s = sin(t)/t, c = (1 - cos t)/t and their derivatives, stable at t = 0."""
    small = np.abs(theta) < _SMALL
    t = np.where(small, 1.0, theta)
    sin, cos, inv = np.sin(t), np.cos(t), 1.0 / t
    s = sin * inv
    c = (1.0 - cos) * inv
    ds = (cos - s) * inv  # (t cos t - sin t) / t^2
    dc = (sin - c) * inv  # (t sin t - (1 - cos t)) / t^2
    if small.any():
        th = theta[small]
        th2 = th * th
        s[small], c[small] = 1.0 - th2 / 6.0, th / 2.0 - th * th2 / 24.0
        ds[small], dc[small] = -th / 3.0, 0.5 - th2 / 8.0
    return s, c, ds, dc


def _rot(phi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate v (.., 2) by phi (..)."""
    cp, sp = np.cos(phi), np.sin(phi)
    return np.stack([cp * v[..., 0] - sp * v[..., 1], sp * v[..., 0] + cp * v[..., 1]], axis=-1)


def chain_forward(theta: np.ndarray, length: np.ndarray,
                  straights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Tip of the chain for joint values theta, length (.., m).

    Returns (tip (.., 2) mm, heading (..) rad, arc_ends (.., m, 2), arc_frames (.., m)):
    arc_ends[i] is the point where arc i ends, arc_frames[i] the heading where it starts.
    The base sits at the origin heading +x; ``straights`` = (h_0 .. h_m).
    """
    batch = theta.shape[:-1]
    m = theta.shape[-1]
    p = np.stack([np.full(batch, straights[0]), np.zeros(batch)], axis=-1)
    phi = np.zeros(batch)
    s, c, _, _ = _arc_terms(theta)
    ends, frames = np.empty(batch + (m, 2)), np.empty(batch + (m,))
    for i in range(m):
        frames[..., i] = phi
        p = p + _rot(phi, length[..., i, None] * np.stack([s[..., i], c[..., i]], axis=-1))
        ends[..., i, :] = p
        phi = phi + theta[..., i]
        p = p + _rot(phi, np.stack([np.full(batch, straights[i + 1]), np.zeros(batch)], axis=-1))
    return p, phi, ends, frames


def joint_jacobian(theta: np.ndarray, length: np.ndarray,
                   straights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """d(x_mm, y_mm, theta_deg) w.r.t. theta_i, l_i and h_j: (.., 3, m), (.., 3, m), (.., 3, m+1).

    Turning arc i swings everything beyond its end about that end point and reshapes the
    arc; lengthening it or a straight moves the tip along the local direction.
    """
    tip, _, ends, frames = chain_forward(theta, length, straights)
    s, c, ds, dc = _arc_terms(theta)
    beyond = tip[..., None, :] - ends  # (.., m, 2)
    d_pos_theta = (_rot(frames, length[..., None] * np.stack([ds, dc], axis=-1))
                   + np.stack([-beyond[..., 1], beyond[..., 0]], axis=-1))
    d_pos_length = _rot(frames, np.stack([s, c], axis=-1))
    headings = np.concatenate([np.zeros(theta.shape[:-1] + (1,)), frames + theta], axis=-1)
    d_pos_straight = np.stack([np.cos(headings), np.sin(headings)], axis=-1)
    deg = np.full(theta.shape, np.degrees(1.0))
    d_theta = np.concatenate([np.swapaxes(d_pos_theta, -1, -2), deg[..., None, :]], axis=-2)
    d_length = np.concatenate([np.swapaxes(d_pos_length, -1, -2),
                               np.zeros_like(deg)[..., None, :]], axis=-2)
    d_straight = np.concatenate([np.swapaxes(d_pos_straight, -1, -2),
                                 np.zeros(headings.shape)[..., None, :]], axis=-2)
    return d_theta, d_length, d_straight


class PCCModel(FittedDims):
    """Dual- (or m-) segment PCC model with polynomial pressure maps; see the module doc."""

    kind: ClassVar[str] = "pcc"
    input_is_linear: ClassVar[bool] = False
    _fitted_attr: ClassVar[str] = "params_"

    def __init__(self, *, arc_length_mm: float = 30.0, straight_mm: float = 10.0) -> None:
        if arc_length_mm <= 0 or straight_mm < 0:
            raise ConfigError("arc_length_mm must be > 0 and straight_mm >= 0")
        self.arc_length_mm = float(arc_length_mm)
        self.straight_mm = float(straight_mm)
        self.provenance: dict[str, Any] = {}

    # ------------------------------------------------------------------ parameters
    def _unpack(self, params: np.ndarray) -> tuple[np.ndarray, ...]:
        m = self.n_input_
        theta_c = params[: 3 * m].reshape(m, 3)
        length_c = params[3 * m: 6 * m].reshape(m, 3)
        straights = params[6 * m:]
        return theta_c, length_c, straights

    def _joints(self, q_kpa: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        theta_c, length_c, _ = self._unpack(params)
        qs = q_kpa / PRESSURE_SCALE_KPA
        powers = np.stack([np.ones_like(qs), qs, qs**2], axis=-1)  # (.., m, 3)
        return np.sum(powers * theta_c, axis=-1), np.sum(powers * length_c, axis=-1)

    def _state(self, q_kpa: np.ndarray, stage_mm: np.ndarray | float,
               params: np.ndarray) -> np.ndarray:
        theta, length = self._joints(q_kpa, params)
        tip, phi, _, _ = chain_forward(theta, length, self._unpack(params)[2])
        tip = tip + np.stack([np.asarray(stage_mm) + np.zeros(tip.shape[:-1]),
                              np.zeros(tip.shape[:-1])], axis=-1)
        full = np.concatenate([tip, np.degrees(phi)[..., None]], axis=-1)
        return full[..., self._state_index]

    # ------------------------------------------------------------------ fitting
    def fit(self, dataset: Dataset) -> PCCModel:
        """Nonlinear least squares on (u_k, x_{k+1}) pairs inside trials; returns self."""
        unknown = [c for c in dataset.state_columns if c not in POSE_COLUMNS]
        if unknown:
            raise DatasetError(f"the PCC model predicts {POSE_COLUMNS} only, not {unknown}")
        self._dims_from_dataset(dataset)
        self._state_index = [POSE_COLUMNS.index(c) for c in self.state_columns_]
        has_stage = STAGE_COLUMN in dataset.columns
        _, q, x_next = dataset.snapshot_pairs()
        stages = dataset.column(STAGE_COLUMN) if has_stage else np.zeros(dataset.n_samples)
        trials = dataset.trials
        stage = np.concatenate([stages[trials == t][1:] for t in dataset.trial_ids()])
        if len(q) < 7 * self.n_input_ + 1:
            raise DatasetError(f"{len(q)} pairs are too few to fit the PCC model")
        # Residuals in units of each state's spread, so mm and deg weigh alike.
        spread = np.where(x_next.std(axis=0) > 1e-9, x_next.std(axis=0), 1.0)
        self.stage_mm_ = float(np.median(stage))
        m = self.n_input_
        search = np.unique(np.linspace(0, len(q) - 1, min(len(q), SEARCH_PAIRS)).round()
                           .astype(int))
        subsampled = len(search) < len(q)
        # Measured: on a subsample and in the refinement the exact trust-region steps take
        # a third of lsmr's time (the lsmr runs stopped at MAX_NFEV unconverged); on a few
        # hundred pairs lsmr takes a third of theirs.
        solver = "exact" if subsampled else "lsmr"
        best = None
        # The bending direction of each chamber is unknown: start from both signs of each.
        for signs in np.array(np.meshgrid(*[[-1.0, 1.0]] * m)).reshape(m, -1).T:
            theta0 = np.column_stack([np.zeros(m), 0.5 * signs, np.zeros(m)])
            length0 = np.column_stack([np.full(m, self.arc_length_mm), np.zeros((m, 2))])
            straights0 = np.full(m + 1, self.straight_mm)
            p0 = np.concatenate([theta0.ravel(), length0.ravel(), straights0])
            sol = self._least_squares(q[search], stage[search], x_next[search], spread, p0,
                                      solver)
            if best is None or sol.cost < best.cost:
                best = sol
        if subsampled:
            best = self._least_squares(q, stage, x_next, spread, best.x, solver)
        self.params_ = best.x
        self.u_low_, self.u_high_ = q.min(axis=0), q.max(axis=0)
        log.info("PCC fitted on %d pairs: rms normalised residual %.4f", len(q),
                 np.sqrt(2 * best.cost / best.fun.size))
        return self

    def _least_squares(self, q: np.ndarray, stage: np.ndarray, x_next: np.ndarray,
                       spread: np.ndarray, p0: np.ndarray, solver: str) -> Any:
        """scipy's least_squares from p0 on the pairs (q, x_next), analytic Jacobian, with
        the trust-region `solver` ("lsmr" or "exact")."""
        def residual(params: np.ndarray) -> np.ndarray:
            return ((self._state(q, stage, params) - x_next) / spread).ravel()

        qs = q / PRESSURE_SCALE_KPA
        powers = np.stack([np.ones_like(qs), qs, qs**2], axis=-1)  # (S, m, 3)

        def jac(params: np.ndarray) -> np.ndarray:
            theta, length = self._joints(q, params)
            d_theta, d_length, d_straight = joint_jacobian(theta, length, self._unpack(params)[2])
            idx = self._state_index
            # d state / d coefficient j of chamber i = d state / d joint_i * qs_i^j.
            blocks = [(d_theta[:, idx, :, None] * powers[:, None]).reshape(len(q), len(idx), -1),
                      (d_length[:, idx, :, None] * powers[:, None]).reshape(len(q), len(idx), -1),
                      d_straight[:, idx]]
            full = np.concatenate(blocks, axis=-1) / spread[None, :, None]
            return full.reshape(-1, full.shape[-1])

        m = self.n_input_
        # Straights and the arcs' rest lengths stay physical (0 .. 10 arc lengths).
        lower = np.full(p0.shape, -np.inf)
        upper = np.full(p0.shape, np.inf)
        lower[6 * m:] = 0.0
        upper[6 * m:] = 10 * self.arc_length_mm
        lower[3 * m: 6 * m: 3] = 0.1 * self.arc_length_mm
        upper[3 * m: 6 * m: 3] = 10 * self.arc_length_mm
        # One BLAS thread: the steps' small dense products and SVDs gain nothing from more,
        # and on a loaded 2-core machine two threads made the default dataset's fit 19x
        # slower (7.6 s against 0.3 s of CPU, measured); a worker process runs one anyway.
        with threadpool_limits(limits=1, user_api="blas"):
            return least_squares(residual, p0, jac=jac, bounds=(lower, upper), x_scale="jac",
                                 tr_solver=solver, max_nfev=MAX_NFEV)

    # ------------------------------------------------------------------ interface
    def tip_state(self, q_kpa: np.ndarray, stage_mm: float | None = None) -> np.ndarray:
        """Tip state (.., n) for pressures (.., m) with the stage at `stage_mm`."""
        self._check_fitted()
        q = as_features(q_kpa, self.n_input_, "q_kpa")
        return self._state(q, self.stage_mm_ if stage_mm is None else stage_mm, self.params_)

    def jacobian(self, q_kpa: np.ndarray) -> np.ndarray:
        """(n, m) d(tip state)/dq at pressures q (m,), in mm/kPa and deg/kPa (eq. 20)."""
        self._check_fitted()
        q = as_features(np.ravel(q_kpa), self.n_input_, "q_kpa")
        theta_c, length_c, straights = self._unpack(self.params_)
        theta, length = self._joints(q, self.params_)
        d_theta, d_length, _ = joint_jacobian(theta, length, straights)
        qs = q / PRESSURE_SCALE_KPA
        dtheta_dq = (theta_c[:, 1] + 2 * theta_c[:, 2] * qs) / PRESSURE_SCALE_KPA
        dlength_dq = (length_c[:, 1] + 2 * length_c[:, 2] * qs) / PRESSURE_SCALE_KPA
        J = d_theta * dtheta_dq + d_length * dlength_dq
        return J[self._state_index]

    def rollout(self, X0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """X0 (B, n), U (B, K, m) -> (B, K+1, n): x0, then the static pose of each command."""
        X0, U = rollout_arrays(X0, U, self.n_state, self.n_input)
        return np.concatenate([X0[:, None, :], self.tip_state(U)], axis=1)

    def predict(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """x0 (n,), U (K, m) -> (K+1, n), like LiftedLinearModel.predict."""
        return self.rollout(np.atleast_2d(x0), np.atleast_2d(U)[None])[0]

    # ------------------------------------------------------------------ persistence
    @property
    def manifest(self) -> dict[str, Any]:
        self._check_fitted()
        theta_c, length_c, straights = self._unpack(self.params_)
        return model_manifest(self, {
            "basis": "piecewise constant curvature, eq. 17-20",
            "theta_rad_poly": theta_c.tolist(), "length_mm_poly": length_c.tolist(),
            "polynomial_variable": f"q_kpa / {PRESSURE_SCALE_KPA}",
            "straights_mm": straights.tolist(),
            "stage_mm": self.stage_mm_,
            "arc_length_mm": self.arc_length_mm, "straight_mm": self.straight_mm,
        })

    @property
    def n_lift(self) -> None:
        """No lifted space: recorded as null in the manifest."""
        return None

    def to_arrays(self) -> dict[str, np.ndarray]:
        self._check_fitted()
        return {"params": self.params_, "u_low": self.u_low_, "u_high": self.u_high_,
                "stage_mm": np.array(self.stage_mm_)}

    @classmethod
    def from_arrays(cls, manifest: dict[str, Any], arrays: dict[str, np.ndarray]) -> PCCModel:
        lifting = manifest["lifting"]
        model = cls(arc_length_mm=float(lifting["arc_length_mm"]),
                    straight_mm=float(lifting["straight_mm"]))
        model._dims_from_manifest(manifest)
        model._state_index = [POSE_COLUMNS.index(c) for c in model.state_columns_]
        params = np.asarray(arrays["params"], dtype=float)
        if params.shape != (7 * model.n_input_ + 1,):
            raise ModelInputError(f"PCC params have shape {params.shape}, expected "
                                  f"({7 * model.n_input_ + 1},)")
        model.params_ = params
        model.u_low_, model.u_high_ = arrays["u_low"], arrays["u_high"]
        model.stage_mm_ = float(arrays["stage_mm"])
        model.provenance = provenance_of(manifest)
        return model
