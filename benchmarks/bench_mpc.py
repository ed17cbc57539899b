"""Speed of the lifted MPC: one warm-started step, a whole plan, and a cvxpy baseline.

Problem: N=30 lifted states, m=2 inputs, horizon R=20, pressure box and rate limits (the
rig's SafetyLimits at 2 Hz), eps 1e-4. A step is what a re-plan from an image costs: lift
the state (a 2-128-128-30 tanh encoder in numpy, like LINK's), build q, l and u, and solve,
warm-started from the shifted previous solution. The baseline builds and solves the same
problem from scratch each step with cvxpy (state-as-variable form) and OSQP at the same eps.

The model is a random stable dense A (spectral radius 0.95), random B and a random encoder:
speed does not depend on what the weights mean, and trained models need not exist to
measure it. Goals (issue 4): median step <= 150 us, p99 <= 1 ms, plan <= 20 ms, >= 30x
faster than the baseline.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np

from controllers.models.base import LiftedLinearModel
from controllers.mpc import LiftedMPC, MPCSettings
from hardware.limits import SafetyLimits

N_LIFT, N_INPUT, HORIZON, PLAN_STEPS = 30, 2, 20, 40
PERIOD_S = 0.5
STEP_SAMPLES, PLAN_SAMPLES, BASELINE_SAMPLES = 2000, 40, 40


class RandomLiftedModel(LiftedLinearModel):
    """A LINK-shaped model with random weights: tanh encoder 2-128-128-N, linear decoder."""

    kind: ClassVar[str] = "link"
    input_is_linear: ClassVar[bool] = True

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        A = rng.normal(size=(N_LIFT, N_LIFT))
        self._A = 0.95 * A / np.max(np.abs(np.linalg.eigvals(A)))
        self._B = rng.normal(size=(N_LIFT, N_INPUT)) / 60.0
        sizes = (2, 128, 128, N_LIFT)
        self._layers = [(rng.normal(size=(a, b)) / np.sqrt(a), np.zeros(b))
                        for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
        self._C = rng.normal(size=(2, N_LIFT)) * 5.0

    n_state = property(lambda self: 2)
    n_input = property(lambda self: N_INPUT)
    n_lift = property(lambda self: N_LIFT)
    A = property(lambda self: self._A)
    B = property(lambda self: self._B)

    def lift(self, x: np.ndarray) -> np.ndarray:
        h = np.asarray(x, dtype=float) / 30.0
        for W, b in self._layers:
            h = np.tanh(h @ W + b)
        return h

    def decode_state(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z) @ self._C.T

    def encode_input(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(u, dtype=float)

    def decode_input(self, x: np.ndarray, u_tilde: np.ndarray) -> np.ndarray:
        return np.asarray(u_tilde, dtype=float)

    @property
    def input_tilde_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(N_INPUT), np.full(N_INPUT, 60.0)

    @property
    def manifest(self) -> dict[str, Any]:
        return {"kind": self.kind, "note": "random weights, benchmark only"}


def _percentiles_us(samples_s: list[float]) -> tuple[float, float]:
    arr = 1e6 * np.asarray(samples_s)
    return float(np.median(arr)), float(np.percentile(arr, 99))


def _targets(model: RandomLiftedModel, count: int, seed: int) -> list[np.ndarray]:
    """Reachable targets: the model's settled states under random pressures."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    U = np.repeat(rng.uniform(0.0, 60.0, size=(count, 1, N_INPUT)), 60, axis=1)
    return list(model.rollout(np.zeros((count, 2)), U)[:, -1])


def time_steps(mpc: LiftedMPC, targets: list[np.ndarray]) -> tuple[list[float], list[int]]:
    """Per-step wall time of lift + q, l, u + warm-started solve along each target's plan,
    and OSQP's iteration counts.

    The state sequence is the plan's own (z <- A z + B v, warm start from the shifted
    previous solution). Each timed step also lifts the decoded state, as a re-plan from an
    image would; a random encoder is not consistent with a random A, so that lift is paid
    for but the QP is fed the propagated z, which keeps the sequence a real plan.
    """
    model, m = mpc.model, N_INPUT
    times: list[float] = []
    iterations: list[int] = []
    per_target = STEP_SAMPLES // len(targets)
    for x_des in targets:
        q_target = mpc.target_term(x_des)
        z, v_prev, warm = model.lift(np.zeros(2)), np.zeros(m), None
        for _ in range(per_target):
            x = model.decode_state(z)
            started = time.perf_counter()
            model.lift(x)
            result = mpc.solve_step(q_target, z, v_prev, warm)
            times.append(time.perf_counter() - started)
            iterations.append(result.iterations)
            V = result.x if result.ok else warm
            v_prev = V[:m]
            warm = np.concatenate([V[m:], V[-m:]])
            z = z @ model.A.T + v_prev @ model.B.T
    return times, iterations


def time_plans(mpc: LiftedMPC, targets: list[np.ndarray]) -> list[float]:
    times = []
    for x_des in targets:
        started = time.perf_counter()
        mpc.plan(np.zeros(2), x_des, PLAN_STEPS)
        times.append(time.perf_counter() - started)
    return times


def cvxpy_step(mpc: LiftedMPC, x: np.ndarray, x_des: np.ndarray, v_prev: np.ndarray
               ) -> tuple[float, np.ndarray]:
    """Build eq. 13 with cvxpy from scratch and solve it with OSQP: (seconds, first input)."""
    import cvxpy as cp

    started = time.perf_counter()
    model, s, m = mpc.model, mpc.settings, N_INPUT
    stage = np.ones((HORIZON, 1))
    stage[-1] = s.terminal_weight
    root_q = np.sqrt(stage * np.diag(mpc.weights.Q))        # Q is diagonal: (R, N)
    root_r = np.sqrt(np.diag(mpc.weights.Rw))
    root_s = np.sqrt(np.diag(mpc.weights.S))
    z0, z_des = model.lift(x), model.lift(x_des)
    Z = cp.Variable((HORIZON + 1, N_LIFT))
    V = cp.Variable((HORIZON, m))
    increments = cp.vstack([V[:1] - v_prev[None, :], V[1:] - V[:-1]])
    cost = (cp.sum_squares(cp.multiply(root_q, Z[1:] - z_des[None, :]))
            + cp.sum_squares(V @ np.diag(root_r)) + cp.sum_squares(increments @ np.diag(root_s)))
    constraints = [Z[0] == z0, Z[1:] == Z[:-1] @ model.A.T + V @ model.B.T,
                   mpc.low <= V, mpc.high >= V, cp.abs(increments) <= mpc.max_step]
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(solver=cp.OSQP, eps_abs=s.eps, eps_rel=s.eps, polishing=False,
                  max_iter=4000)
    return time.perf_counter() - started, np.asarray(V.value[0])


def main() -> None:
    model = RandomLiftedModel(seed=0)
    mpc = LiftedMPC(model, SafetyLimits(), PERIOD_S, MPCSettings(horizon=HORIZON),
                    state_samples=np.vstack(_targets(model, 200, seed=1)))
    targets = _targets(model, 20, seed=2)
    print(f"model: random stable dense A (N={N_LIFT}, m={N_INPUT}), random 2-128-128-{N_LIFT} "
          "tanh encoder; no trained model needed")
    print(f"QP: {mpc.qp.n_variables} variables, {mpc.qp.A_c.shape[0]} constraint rows "
          f"(box + rate), R={HORIZON}, eps {mpc.settings.eps}")
    time_steps(mpc, targets[:2])  # warm the caches
    step_times, iterations = time_steps(mpc, targets)
    step_med, step_p99 = _percentiles_us(step_times)
    plan_med, plan_p99 = _percentiles_us(time_plans(mpc, targets * 2))
    base_times, first_gap = [], []
    rng = np.random.default_rng(np.random.SeedSequence(3))
    for k in range(BASELINE_SAMPLES):
        x_des = targets[k % len(targets)]
        x, v_prev = rng.uniform(-5, 5, size=2), rng.uniform(10.0, 50.0, size=2)
        seconds, v0 = cvxpy_step(mpc, x, x_des, v_prev)
        base_times.append(seconds)
        ours = mpc.solve_step(mpc.target_term(x_des), model.lift(x), v_prev, None)
        first_gap.append(float(np.max(np.abs(ours.x[:N_INPUT] - v0))))
    base_med, base_p99 = _percentiles_us(base_times)
    print(f"MPC step (lift + q,l,u + warm solve): median {step_med:.0f} us, p99 {step_p99:.0f} "
          f"us (goals 150 us, 1000 us); OSQP iterations median {np.median(iterations):.0f}")
    print(f"whole plan of K={PLAN_STEPS} steps: median {plan_med / 1e3:.2f} ms, p99 "
          f"{plan_p99 / 1e3:.2f} ms (goal 20 ms)")
    print(f"cvxpy+OSQP rebuilt each step: median {base_med / 1e3:.2f} ms, p99 "
          f"{base_p99 / 1e3:.2f} ms; first input agrees with ours within "
          f"{max(first_gap):.3f} kPa")
    print(f"ratio baseline / ours (median step): {base_med / step_med:.0f}x (goal >= 30x)")
    print(f"ratio plan goal / plan median: {20e3 / plan_med:.2f}; step goal / step median: "
          f"{150.0 / step_med:.2f} (above 1 meets the goal)")


if __name__ == "__main__":
    main()
