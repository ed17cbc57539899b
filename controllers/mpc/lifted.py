"""The lifted-space MPC of eq. 13 for one model and horizon, and Algorithm 1's plan loop.

Units: states in the model's state units (mm, deg), pressures in kPa. The decision variable
is the model's u_tilde: the pressure itself for linear-input models (LINK, MBKM, SSM), the
encoded input for NINK. Weights are given in normalised units so that one setting suits
every model kind (see :class:`MPCSettings`); the QP is condensed and set up once
(controllers.mpc.qp), and each step only updates q, l and u.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from controllers.models.base import LiftedLinearModel
from controllers.mpc.equilibrium import equilibrium_target, shared_unit_spread
from controllers.mpc.qp import CondensedQP, CostWeights, condense
from controllers.mpc.solver import QPSolver, SolveResult
from hardware.errors import ConfigError
from hardware.limits import SafetyLimits

log = logging.getLogger(__name__)

CLIP_TOL_KPA = 0.01
"""A projection onto the limits that moves a pressure by more than this counts as a clip."""
MONOTONE_DEADBAND_KPA = 0.5
"""A chamber this close to its target pressure may move either way in a monotone plan."""


@dataclass(frozen=True)
class MPCSettings:
    """Horizon, target and cost weights of eq. 13, in normalised units.

    Each weight is divided by the squared spread of what it weighs, so the defaults hold for
    mm-scale SSM states and tanh-scale neural lifts alike: the lifted error by the spread of
    each lifted coordinate over the model's workspace (``Q = lifted_weight diag(1/s_z^2)/N``),
    the decoded-state error likewise by the state spread, inputs and increments by the half
    width of the input box. ``input_weight`` is kept tiny because u'Ru pulls the plan toward
    zero pressure and biases the end point; ``increment_weight`` smooths the plan without
    moving its end point. ``readout_weight`` (the cost on C z) is off by default, as in the
    paper; it needs a model with a linear read-out (MBKM, SSM).
    """

    horizon: int = 20
    lifted_weight: float = 1.0
    terminal_weight: float = 1.0
    readout_weight: float = 0.0
    input_weight: float = 1e-6
    increment_weight: float = 1e-3
    rate_limited: bool = True
    monotone: bool = False
    target: Literal["lift", "equilibrium"] = "equilibrium"
    reference_weight: float = 100.0
    eps: float = 1e-4

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ConfigError(f"MPC horizon must be at least 1 step, got {self.horizon}")
        weights = ("lifted_weight", "terminal_weight", "readout_weight", "input_weight",
                   "increment_weight", "reference_weight")
        for name in weights:
            if not np.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise ConfigError(f"MPC {name} must be finite and >= 0, got {getattr(self, name)}")
        if self.input_weight + self.increment_weight <= 0:
            raise ConfigError("MPC input_weight or increment_weight must be positive so that "
                              "the QP is strictly convex")
        if self.target not in ("lift", "equilibrium"):
            raise ConfigError(f"MPC target must be 'lift' or 'equilibrium', got {self.target!r}")
        if self.monotone and not self.rate_limited:
            raise ConfigError("a monotone MPC plan constrains the increments, which only a "
                              "rate-limited plan has rows for")


PAPER_MPC = MPCSettings(target="lift", monotone=False)
"""The paper's MPC (eq. 13): the lifted target gamma(x_des), no input reference."""


@dataclass
class StepRecord:
    """What one MPC step did: the solver's report and whether the plan fell back or clipped."""

    step: int
    status: str
    iterations: int
    solve_time_s: float
    fallback: bool
    clipped: bool

    def as_dict(self) -> dict:
        return {"step": self.step, "status": self.status, "iterations": self.iterations,
                "solve_time_s": self.solve_time_s, "fallback": self.fallback,
                "clipped": self.clipped}


@dataclass(frozen=True)
class MPCPlan:
    """Algorithm 1's output: the pressures to apply and the model's own predicted states."""

    pressures_kpa: np.ndarray       # (K, m)
    predicted_states: np.ndarray    # (K+1, n), row 0 is the initial state
    log: list[StepRecord] = field(default_factory=list)

    @property
    def clipped_steps(self) -> int:
        return sum(r.clipped for r in self.log)

    @property
    def fallback_steps(self) -> int:
        return sum(r.fallback for r in self.log)


@dataclass(frozen=True)
class Monotone:
    """A monotone plan's constraint: chamber j moves only in ``direction[j]`` (+1 up, -1
    down, 0 either way) and never beyond ``stop_kpa[j]``, the target's pressure."""

    direction: np.ndarray
    stop_kpa: np.ndarray

    def box(self, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The input box narrowed so that no chamber passes its stop."""
        return (np.where(self.direction < 0, np.maximum(low, self.stop_kpa), low),
                np.where(self.direction > 0, np.minimum(high, self.stop_kpa), high))

    def window(self, u_prev: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
        """The pressures one step may reach from u_prev: the rate window, one way only."""
        low, high = self.box(u_prev - step, u_prev + step)
        return (np.where(self.direction > 0, u_prev, low),
                np.where(self.direction < 0, u_prev, high))


class LiftedMPC:
    """Eq. 13 on one model: condensed once per (model, horizon); per step q, l, u only."""

    def __init__(
        self,
        model: LiftedLinearModel,
        limits: SafetyLimits,
        control_period_s: float,
        settings: MPCSettings | None = None,
        state_samples: np.ndarray | None = None,
        input_samples: np.ndarray | None = None,
    ) -> None:
        """`state_samples` (S, n): states spanning the workspace, to scale the weights, and
        `input_samples` (S, m), the pressures each is held under (a model with memory lifts
        a state with its inputs; None: vented).

        Without them every lifted coordinate and state has spread 1.
        """
        self.model = model
        self.limits = limits
        self.settings = settings or MPCSettings()
        self.control_period_s = float(control_period_s)
        m, n, N = model.n_input, model.n_state, model.n_lift
        self.low, self.high = self._input_box()
        if model.input_is_linear and self.settings.rate_limited:
            self.max_step: np.ndarray | None = np.full(
                m, limits.max_pressure_rate_kpa_s * self.control_period_s)
        else:
            # NINK's u_tilde is no pressure: its rate is limited after decoding (_to_pressure).
            self.max_step = None
        z_spread, x_spread = self._spreads(state_samples, input_samples)
        self.target_scale = shared_unit_spread(x_spread, getattr(model, "state_columns_", ()))
        readout = model.linear_readout
        s = self.settings
        if s.readout_weight > 0 and readout is None:
            raise ConfigError(f"readout_weight needs a linear read-out; a {model.kind} model "
                              "has none")
        u_half = np.maximum((self.high - self.low) / 2.0, 1e-9)
        self.weights = CostWeights(
            Q=s.lifted_weight * np.diag(_inverse_square(z_spread)) / N,
            W=s.readout_weight * np.diag(_inverse_square(x_spread)) / n,
            C=np.zeros((n, N)) if readout is None else np.asarray(readout, dtype=float),
            c=np.zeros(n),
            Rw=s.input_weight * np.diag(1.0 / u_half**2) / m,
            S=s.increment_weight * np.diag(1.0 / u_half**2) / m,
            terminal=s.terminal_weight,
            Rref=(s.reference_weight * np.diag(1.0 / u_half**2) / m
                  if s.target == "equilibrium" else None),
        )
        self.qp: CondensedQP = condense(
            np.asarray(model.A, dtype=float), np.asarray(model.B, dtype=float), self.weights,
            s.horizon, rate_rows=self.max_step is not None)
        mid = (self.low + self.high) / 2.0
        l0, u0 = self.qp.bounds(mid, self.low, self.high, self.max_step)
        self.solver = QPSolver(self.qp.P, self.qp.A_c, l0, u0,
                               eps_abs=s.eps, eps_rel=s.eps)
        self._A_T = np.asarray(model.A, dtype=float).T
        self._B_T = np.asarray(model.B, dtype=float).T

    # ----------------------------------------------------------------- setup helpers
    def _input_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The u_tilde box: for pressures, the training box inside the safety limits."""
        low, high = (np.asarray(b, dtype=float).copy() for b in self.model.input_tilde_bounds)
        if self.model.input_is_linear:
            low = np.clip(low, self.limits.min_pressure_kpa, self.limits.max_pressure_kpa)
            high = np.clip(high, self.limits.min_pressure_kpa, self.limits.max_pressure_kpa)
        if np.any(high <= low):
            raise ConfigError(f"the {self.model.kind} model's input box {low}..{high} is empty "
                              "inside the safety limits")
        return low, high

    def _spreads(self, samples: np.ndarray | None, inputs: np.ndarray | None
                 ) -> tuple[np.ndarray, np.ndarray]:
        n, N = self.model.n_state, self.model.n_lift
        if samples is None:
            return np.ones(N), np.ones(n)
        X = np.asarray(samples, dtype=float).reshape(-1, n)
        U = None if inputs is None else np.asarray(inputs, dtype=float).reshape(len(X), -1)
        return self.model.lift_held(X, U).std(axis=0), X.std(axis=0)

    # ----------------------------------------------------------------- one step
    def target_term(self, x_des: np.ndarray, u_des: np.ndarray | None = None) -> np.ndarray:
        """The part of q fixed by the target state x_des (n,): gamma(x_des) and x_des.

        A model with memory lifts x_des as held under u_des, the pressure it holds there.
        """
        x_des = np.asarray(x_des, dtype=float).reshape(self.model.n_state)
        return self.qp.target_term(self.model.lift_held(x_des, u_des), x_des)

    def lifted_target(self, x_des: np.ndarray, u_des: np.ndarray | None
                      ) -> tuple[np.ndarray, np.ndarray | None]:
        """(z_des, the target's pressure): gamma(x_des) and u_des as given ("lift"), or the
        model's fixed point at x_des and its pressure ("equilibrium", refined from u_des, or
        from the middle of the input box without one)."""
        x_des = np.asarray(x_des, dtype=float).reshape(self.model.n_state)
        if self.settings.target == "lift":
            return self.model.lift_held(x_des, u_des), u_des
        if self.model.input_is_linear:
            low, high = self.low, self.high
        else:
            low = np.full(self.model.n_input, self.limits.min_pressure_kpa)
            high = np.full(self.model.n_input, self.limits.max_pressure_kpa)
        guess = (low + high) / 2.0 if u_des is None else u_des
        return equilibrium_target(self.model, x_des, guess, low, high, self.target_scale)

    def solve_step(
        self, q_target: np.ndarray, z: np.ndarray, v_prev: np.ndarray,
        warm: np.ndarray | None, monotone: Monotone | None = None,
    ) -> SolveResult:
        """Build q, l, u for the lifted state z and the previous input, and solve.

        A monotone plan of a pressure-input model gets its direction as increment bounds and
        its stop as the box (NINK's, whose u_tilde is no pressure, is projected after
        decoding instead, in _to_pressure).
        """
        q = self.qp.linear_term(q_target, z, v_prev)
        low, high, direction = self.low, self.high, None
        if monotone is not None and self.max_step is not None:
            (low, high), direction = monotone.box(low, high), monotone.direction
        lo, hi = self.qp.bounds(v_prev, low, high, self.max_step, direction)
        return self.solver.solve(q, lo, hi, warm)

    def _to_pressure(self, x: np.ndarray, v: np.ndarray, u_prev: np.ndarray,
                     monotone: Monotone | None = None
                     ) -> tuple[np.ndarray, np.ndarray, bool]:
        """(pressure to apply, the u_tilde that pressure really is, clipped?) for one step.

        The pressure (v itself, or NINK's decoded v) is projected onto the rate window around
        the previous pressure and then onto the safety box, so that nothing the plan holds can
        trip the session's limit check. A change above CLIP_TOL_KPA counts as a clip; below
        it is the QP's own tolerance on a linear-input model's constraints.
        """
        raw = v if self.model.input_is_linear else self.model.decode_input(x, v)
        u = raw
        if self.settings.rate_limited:
            step = self.limits.max_pressure_rate_kpa_s * self.control_period_s
            lo, hi = ((u_prev - step, u_prev + step) if monotone is None
                      else monotone.window(u_prev, step))
            u = np.clip(u, lo, hi)
        u = np.clip(u, self.limits.min_pressure_kpa, self.limits.max_pressure_kpa)
        moved = float(np.max(np.abs(u - raw)))
        if moved == 0.0:
            return u, v, False
        applied = u if self.model.input_is_linear else self.model.encode_input(x, u)
        if moved > CLIP_TOL_KPA:
            log.debug("pressure %s clipped to %s", raw, u)
        return u, applied, moved > CLIP_TOL_KPA

    # ----------------------------------------------------------------- Algorithm 1
    def plan(self, x0: np.ndarray, x_des: np.ndarray, steps: int,
             u_prev_kpa: np.ndarray | None = None,
             u_des_kpa: np.ndarray | None = None) -> MPCPlan:
        """Run the MPC for `steps` steps on the model's own predictions (Algorithm 1).

        x0 is lifted once and the prediction runs in the lifted space, z <- A z + B u_tilde,
        exactly as the QP and ``model.predict`` assume; the decoded state serves NINK's
        input decoder and the returned predictions. (Re-lifting each decoded state, a literal
        reading of Algorithm 1, compounds the decoder's error; it made monomial plans
        diverge in our tests.) `u_prev_kpa` is the pressure already applied (zeros:
        vented); it anchors the rate limit and the first increment. A failed or inaccurate
        solve falls back to the shifted previous plan (before any plan exists: holding the
        previous input). `u_des_kpa` is the pressure the model holds at the target: it sets
        each chamber's direction when the settings ask for a monotone plan, and a model with
        memory lifts the target as held under it (x0 as held under `u_prev_kpa`).
        """
        if steps < 1:
            raise ConfigError(f"a plan needs at least one step, got {steps}")
        m, n = self.model.n_input, self.model.n_state
        x = np.asarray(x0, dtype=float).reshape(n)
        u_prev = (np.zeros(m) if u_prev_kpa is None
                  else np.asarray(u_prev_kpa, dtype=float).reshape(m))
        v_prev = (u_prev if self.model.input_is_linear
                  else np.clip(self.model.encode_input(x, u_prev), self.low, self.high))
        z_des, u_des = self.lifted_target(x_des, u_des_kpa)
        q_target = self.qp.target_term(z_des, np.asarray(x_des, dtype=float).reshape(n))
        if self.settings.target == "equilibrium":
            v_des = u_des if self.model.input_is_linear else np.clip(
                self.model.encode_input(np.asarray(x_des, dtype=float), u_des), self.low,
                self.high)
            q_target = q_target + self.qp.reference_term(v_des)
        monotone = self._monotone(u_prev, u_des)
        warm: np.ndarray | None = None
        pressures = np.empty((steps, m))
        states = np.empty((steps + 1, n))
        states[0] = x
        records: list[StepRecord] = []
        z = self.model.lift_held(x, u_prev)
        for k in range(steps):
            result = self.solve_step(q_target, z, v_prev, warm, monotone)
            if result.ok:
                V = result.x
            else:
                V = warm if warm is not None else np.tile(np.clip(v_prev, self.low, self.high),
                                                          self.settings.horizon)
                log.warning("MPC step %d: solver %s after %d iterations; using the shifted "
                            "previous plan", k, result.status, result.iterations)
            u, v, clipped = self._to_pressure(x, V[:m], u_prev, monotone)
            records.append(StepRecord(k, result.status, result.iterations,
                                      result.solve_time_s, not result.ok, clipped))
            pressures[k] = u
            z = z @ self._A_T + v @ self._B_T
            x = self.model.decode_state(z)
            states[k + 1] = x
            u_prev, v_prev = u, v
            warm = np.concatenate([V[m:], V[-m:]])
        return MPCPlan(pressures, states, records)

    def _monotone(self, u_prev: np.ndarray, u_des: np.ndarray | None) -> Monotone | None:
        """Each chamber's way toward u_des (either way within MONOTONE_DEADBAND_KPA), or None
        when the plan is free."""
        if not self.settings.monotone:
            return None
        if u_des is None:
            raise ConfigError("a monotone plan needs the target's pressure (u_des_kpa)")
        stop = np.asarray(u_des, dtype=float).reshape(u_prev.shape)
        gap = stop - u_prev
        return Monotone(np.where(np.abs(gap) <= MONOTONE_DEADBAND_KPA, 0.0, np.sign(gap)), stop)


def _inverse_square(spread: np.ndarray) -> np.ndarray:
    """1/s^2, and 0 for a coordinate that does not vary (a constant lift)."""
    spread = np.asarray(spread, dtype=float)
    out = np.zeros_like(spread)
    varies = spread > 1e-9
    out[varies] = 1.0 / spread[varies] ** 2
    return out
