"""Speed of the lifted MPC: one warm-started step, a whole plan, and a cvxpy baseline.

Problem: N=30 lifted states, m=2 inputs, horizon R=20, pressure box and rate limits (the
rig's SafetyLimits at 2 Hz), eps 1e-4. A step is what a re-plan from an image costs: lift
the state (a 2-128-128-30 tanh encoder in numpy, like LINK's), build q, l and u, and solve,
warm-started from the shifted previous solution. The baseline builds and solves the same
problem from scratch each step with cvxpy and OSQP at the same eps.

The model is an EDMD fit (dense A, B by least squares) on 28 random tanh features plus the
state itself, of a small lagged nonlinear plant in this file: no trained model need exist to
measure speed, yet the plans are real plans (a model with a random A and a random encoder
gives a degenerate QP whose answer is all zeros). Goals (issue 4): median step <= 150 us,
p99 <= 1 ms, plan <= 20 ms, >= 30x faster than the baseline.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np

from controllers.models.base import LiftedLinearModel
from controllers.models.linear import fit_lifted_dynamics
from controllers.mpc import LiftedMPC, MPCSettings
from hardware.limits import SafetyLimits

N_LIFT, N_INPUT, HORIZON, PLAN_STEPS = 30, 2, 20, 40
REST_MM = np.array([70.0, 0.0])
PERIOD_S = 0.5
STEP_SAMPLES, PLAN_SAMPLES, BASELINE_SAMPLES = 2000, 40, 40


def bench_plant_mm(x_mm: np.ndarray, u_kpa: np.ndarray) -> np.ndarray:
    """A lagged, nonlinear two-chamber tip: each step halves the gap to a saturating map."""
    bend = np.tanh((u_kpa[..., 0] - u_kpa[..., 1]) / 40.0)
    settled = np.stack([70.0 - 8.0 * bend**2 - 0.05 * u_kpa.sum(axis=-1), 40.0 * bend], axis=-1)
    return x_mm + 0.5 * (settled - x_mm)


class RandomLiftedModel(LiftedLinearModel):
    """A LINK-shaped model: z = [x/30, 28 random tanh features of x (2-128-128-28)].

    A and B are fitted by least squares (EDMD) on random-walk data of bench_plant_mm, so
    the plans are real plans; the decoder reads x back from the first two coordinates.
    """

    kind: ClassVar[str] = "link"
    input_is_linear: ClassVar[bool] = True

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        sizes = (2, 128, 128, N_LIFT - 2)
        self._layers = [(rng.normal(size=(a, b)) / np.sqrt(a), rng.normal(size=b) * 0.1)
                        for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
        U = np.clip(np.cumsum(rng.normal(0.0, 6.0, size=(4000, N_INPUT)), axis=0) % 120.0,
                    0.0, 60.0)
        X = np.empty((len(U) + 1, 2))
        X[0] = REST_MM
        for k, u in enumerate(U):
            X[k + 1] = bench_plant_mm(X[k], u)
        Z = self.lift(X)
        self._A, self._B = fit_lifted_dynamics(Z[:-1], U, Z[1:])

    n_state = property(lambda self: 2)
    n_input = property(lambda self: N_INPUT)
    n_lift = property(lambda self: N_LIFT)
    A = property(lambda self: self._A)
    B = property(lambda self: self._B)

    def lift(self, x: np.ndarray) -> np.ndarray:
        scaled = (np.asarray(x, dtype=float) - [65.0, 0.0]) / 30.0
        h = scaled
        for W, b in self._layers:
            h = np.tanh(h @ W + b)
        return np.concatenate([scaled, h], axis=-1)

    def decode_state(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z)[..., :2] * 30.0 + [65.0, 0.0]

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


def _targets(count: int, seed: int) -> list[np.ndarray]:
    """Reachable targets: the plant's settled tips under random pressures."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    targets = []
    for u in rng.uniform(0.0, 60.0, size=(count, N_INPUT)):
        x = REST_MM.copy()
        for _ in range(40):
            x = bench_plant_mm(x, u)
        targets.append(x)
    return targets


def time_steps(mpc: LiftedMPC, targets: list[np.ndarray]
               ) -> tuple[list[float], list[float], list[int]]:
    """Per-step wall and thread-CPU time of lift + q, l, u + warm-started solve along each
    target's plan, and OSQP's iteration counts (CPU time leaves out the time the OS gave
    other processes, which dominates the wall-time p99 on a shared machine).

    The state sequence is the plan's own (z <- A z + B v, warm start from the shifted
    previous solution). Each timed step also lifts the decoded state, as a re-plan from an
    image would; a random encoder is not consistent with a random A, so that lift is paid
    for but the QP is fed the propagated z, which keeps the sequence a real plan.
    """
    model, m = mpc.model, N_INPUT
    times: list[float] = []
    cpu_times: list[float] = []
    iterations: list[int] = []
    per_target = STEP_SAMPLES // len(targets)
    for x_des in targets:
        q_target = mpc.target_term(x_des)
        z, v_prev, warm = model.lift(REST_MM), np.zeros(m), None
        for _ in range(per_target):
            x = model.decode_state(z)
            started, cpu_started = time.perf_counter(), time.thread_time()
            model.lift(x)
            result = mpc.solve_step(q_target, z, v_prev, warm)
            times.append(time.perf_counter() - started)
            cpu_times.append(time.thread_time() - cpu_started)
            iterations.append(result.iterations)
            V = result.x if result.ok else warm
            v_prev = V[:m]
            warm = np.concatenate([V[m:], V[-m:]])
            z = z @ model.A.T + v_prev @ model.B.T
    return times, cpu_times, iterations


def time_plans(mpc: LiftedMPC, targets: list[np.ndarray]) -> list[float]:
    times = []
    for x_des in targets:
        started = time.perf_counter()
        mpc.plan(REST_MM, x_des, PLAN_STEPS)
        times.append(time.perf_counter() - started)
    return times


def cvxpy_step(mpc: LiftedMPC, x: np.ndarray, x_des: np.ndarray, v_prev: np.ndarray
               ) -> tuple[float, np.ndarray, str]:
    """Build eq. 13 with cvxpy from scratch and solve it with OSQP: (s, first input, status).

    It is the same condensed QP (same P, q, constraint rows) written as a cvxpy problem,
    so the ratio measures building and setting up each step, not a different formulation.
    (The state-as-variable form, Z and V both variables, ran into OSQP's 4000-iteration
    limit at eps 1e-4 on this model and took over a second a step.)
    """
    import cvxpy as cp

    started = time.perf_counter()
    qp, m = mpc.qp, N_INPUT
    P_upper = qp.P.toarray()
    P = P_upper + np.triu(P_upper, 1).T
    q = qp.linear_term(mpc.target_term(x_des), mpc.model.lift(x), v_prev)
    lower, upper = qp.bounds(v_prev, mpc.low, mpc.high, mpc.max_step)
    A_c = qp.A_c.toarray()
    V = cp.Variable(qp.n_variables)
    problem = cp.Problem(cp.Minimize(0.5 * cp.quad_form(V, cp.psd_wrap(P)) + q @ V),
                         [A_c @ V >= lower, A_c @ V <= upper])
    problem.solve(solver=cp.OSQP, eps_abs=mpc.settings.eps, eps_rel=mpc.settings.eps,
                  polishing=False, max_iter=4000)
    return time.perf_counter() - started, np.asarray(V.value[:m]), str(problem.status)


def main() -> None:
    model = RandomLiftedModel(seed=0)
    mpc = LiftedMPC(model, SafetyLimits(), PERIOD_S, MPCSettings(horizon=HORIZON),
                    state_samples=np.vstack(_targets(200, seed=1)))
    targets = _targets(20, seed=2)
    radius = float(np.max(np.abs(np.linalg.eigvals(model.A))))
    print(f"model: EDMD on random 2-128-128-{N_LIFT - 2} tanh features + x (N={N_LIFT}, "
          f"m={N_INPUT}, dense A, spectral radius {radius:.3f}); not a trained NINK/LINK")
    print(f"QP: {mpc.qp.n_variables} variables, {mpc.qp.A_c.shape[0]} constraint rows "
          f"(box + rate), R={HORIZON}, eps {mpc.settings.eps}")
    time_steps(mpc, targets[:2])  # warm the caches
    step_times, cpu_times, iterations = time_steps(mpc, targets)
    step_med, step_p99 = _percentiles_us(step_times)
    cpu_med, cpu_p99 = _percentiles_us(cpu_times)
    plan_med, plan_p99 = _percentiles_us(time_plans(mpc, targets * 2))
    base_times, first_gap, statuses = [], [], []
    rng = np.random.default_rng(np.random.SeedSequence(3))
    for k in range(BASELINE_SAMPLES):
        x_des = targets[k % len(targets)]
        x, v_prev = REST_MM + rng.uniform(-5, 5, size=2), rng.uniform(10.0, 50.0, size=2)
        seconds, v0, status = cvxpy_step(mpc, x, x_des, v_prev)
        base_times.append(seconds)
        statuses.append(status)
        ours = mpc.solve_step(mpc.target_term(x_des), model.lift(x), v_prev, None)
        first_gap.append(float(np.max(np.abs(ours.x[:N_INPUT] - v0))))
    base_med, base_p99 = _percentiles_us(base_times)
    print(f"MPC step (lift + q,l,u + warm solve): median {step_med:.0f} us, p99 {step_p99:.0f} "
          f"us (goals 150 us, 1000 us); OSQP iterations median {np.median(iterations):.0f}")
    print(f"MPC step, thread CPU time: median {cpu_med:.0f} us, p99 {cpu_p99:.0f} us")
    print(f"whole plan of K={PLAN_STEPS} steps: median {plan_med / 1e3:.2f} ms, p99 "
          f"{plan_p99 / 1e3:.2f} ms (goal 20 ms)")
    print(f"cvxpy+OSQP rebuilt each step: median {base_med / 1e3:.2f} ms, p99 "
          f"{base_p99 / 1e3:.2f} ms; first input agrees with ours within "
          f"{max(first_gap):.3f} kPa; statuses {sorted(set(statuses))}")
    print(f"ratio baseline / ours (median step): {base_med / step_med:.0f}x (goal >= 30x)")
    print(f"ratio plan goal / plan median: {20e3 / plan_med:.2f}; step goal / step median: "
          f"{150.0 / step_med:.2f} (above 1 meets the goal)")


if __name__ == "__main__":
    main()
