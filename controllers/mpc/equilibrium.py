"""The model's own steady state at a target: the lifted state the MPC should aim at.

Eq. 13 aims the lifted state at gamma(x_des), the lift of the target. That is a state the
lifted linear dynamics need not be able to hold: a learned encoder's image of x_des is not,
in general, a fixed point z = A z + B u_tilde for any pressure, so the plan that minimises
the distance to it can end elsewhere, and once the plan ends the model (and the catheter)
settles where the final pressure says. The error budget measured this "planning" part at
0.3 to 2.4 mm for the neural models (docs/results.md).

The alternative aims at a fixed point of the model instead: the pressure u whose settled
state decodes to the target, found by Gauss-Newton from the workspace's interpolated
pressure, and the lifted state the model settles in under u (``settle_steps`` steps in the
lifted space from the target held under u, as every prediction runs).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controllers.models.base import LiftedLinearModel

SETTLE_STEPS = 200
NEWTON_STEPS = 4
FD_STEP_KPA = 0.5
MAX_STEP_KPA = 8.0
HALVINGS = 5


def settled_lift(model: LiftedLinearModel, x_start: np.ndarray, u_kpa: np.ndarray,
                 steps: int = SETTLE_STEPS) -> np.ndarray:
    """Lifted states (B, N) after holding u_kpa (B, m) for `steps` from x_start (n,) held
    under it."""
    u = np.atleast_2d(u_kpa)
    x = np.tile(np.ravel(x_start), (len(u), 1))
    z = model.lift_held(x, u)
    A_T, B_T = model.A.T, model.B.T
    if model.input_is_linear:
        forced = u @ B_T
        for _ in range(steps):
            z = z @ A_T + forced
        return z
    for _ in range(steps):
        z = z @ A_T + model.encode_input(model.decode_state(z), u) @ B_T
    return z


def shared_unit_spread(spread: np.ndarray, columns: Sequence[str]) -> np.ndarray:
    """Each state's spread replaced by the root-mean-square spread of the states that share
    its unit (the column name's suffix: ``x_mm`` and ``y_mm`` share mm).

    The fixed point is the one nearest the target; with a spread per state, an axis the tip
    barely moves along (x: about a tenth of y's spread) weighed ten times as much, and the
    nearest fixed point of a target just off the model's workspace in x was the rest
    pressure, 13 mm short in y (MBKM, docs/results.md). A shared scale per unit keeps
    millimetres comparable with millimetres, as the error in mm is scored, and still
    relates mm to degrees. Columns missing or not one per state: the spread as given.
    """
    spread = np.asarray(spread, dtype=float)
    if len(columns) != len(spread):
        return spread
    units = [name.rpartition("_")[2] for name in columns]
    shared = spread.copy()
    for unit in set(units):
        mine = [i for i, u in enumerate(units) if u == unit]
        shared[mine] = float(np.sqrt(np.mean(spread[mine] ** 2)))
    return shared


def equilibrium_target(model: LiftedLinearModel, x_des: np.ndarray, u_guess_kpa: np.ndarray,
                       low_kpa: np.ndarray, high_kpa: np.ndarray,
                       scale: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(z_des (N,), u_des (m,)): the settled lifted state of the pressure (inside low..high)
    whose settled state is nearest to x_des, in units of `scale` per state (default 1).

    Gauss-Newton on the model's settled map with central finite differences, each step
    limited to ``MAX_STEP_KPA`` and halved until the residual falls (the map is flat in the
    dead band, where a plain step would leap to a corner); each step is one batched settle
    of 2 m + 1 pressures. Starts from the workspace's guess and never ends worse than it.
    """
    x_des = np.ravel(x_des).astype(float)
    w = np.ones_like(x_des) if scale is None else 1.0 / np.asarray(scale, dtype=float)
    m = len(u_guess_kpa)

    def residual(u: np.ndarray) -> np.ndarray:
        return (model.decode_state(settled_lift(model, x_des, u[None]))[0] - x_des) * w

    u = np.clip(np.asarray(u_guess_kpa, dtype=float), low_kpa, high_kpa)
    r = residual(u)
    for _ in range(NEWTON_STEPS):
        probes = np.vstack([u + FD_STEP_KPA * np.eye(m), u - FD_STEP_KPA * np.eye(m)])
        x = model.decode_state(settled_lift(model, x_des, probes)) * w
        J = ((x[:m] - x[m:]) / (2 * FD_STEP_KPA)).T                  # (n, m)
        du, *_ = np.linalg.lstsq(J, -r, rcond=None)
        du *= min(1.0, MAX_STEP_KPA / max(float(np.abs(du).max()), 1e-12))
        for _ in range(HALVINGS):
            trial = np.clip(u + du, low_kpa, high_kpa)
            r_trial = residual(trial)
            if r_trial @ r_trial < r @ r:
                u, r = trial, r_trial
                break
            du = du / 2.0
    return settled_lift(model, x_des, u[None])[0], u
