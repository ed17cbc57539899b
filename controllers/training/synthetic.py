"""A small synthetic catheter: nonlinear, lagged and cheap (model tests, training benchmark).

Each of m chambers bends one constant-curvature segment; the bend angle relaxes toward a
saturating, dead-banded static map of the chamber pressure (first-order lag, faster when
inflating than when deflating), and each segment elongates with pressure. The tip pose is
observed with a little noise. Pressures follow the paper's random-walk protocol
(q[k+1] = q[k] + d dq, d in {-1, 1}, dq in {0..10} kPa, kept in 0..60 kPa).
It is not the simulated bench (hardware.plant); it only has to be nonlinear and lagged.
Anything measured on it must be labelled synthetic (its manifest's source says so).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hardware.dataset import Dataset

POSE = ("x_mm", "y_mm", "theta_deg")
MAX_KPA = 60.0


def random_walk_kpa(rng: np.random.Generator, steps: int, m: int) -> np.ndarray:
    """(steps, m) pressure targets by the paper's random walk, clipped to 0..60 kPa."""
    q = np.zeros((steps, m))
    for k in range(1, steps):
        d = rng.choice([-1.0, 1.0], size=m)
        dq = rng.integers(0, 11, size=m)
        q[k] = np.clip(q[k - 1] + d * dq, 0.0, MAX_KPA)
    return q


def bend_target_rad(q_kpa: np.ndarray, m: int) -> np.ndarray:
    """Static bend angle each chamber drives its segment toward; alternating directions."""
    sign = np.where(np.arange(m) % 2 == 0, 1.0, -1.0)
    dead = np.logaddexp(0.0, (q_kpa - 8.0) / 3.0) * 3.0  # smooth dead band near 0 kPa
    return sign * 1.2 * np.tanh(dead / 40.0)


def tip_pose(theta_rad: np.ndarray, q_kpa: np.ndarray) -> np.ndarray:
    """Planar PCC chain: straight 10 mm, then per segment a 30 mm arc and a 5 mm straight."""
    m = theta_rad.shape[-1]
    p = np.zeros(theta_rad.shape[:-1] + (2,))
    phi = np.zeros(theta_rad.shape[:-1])
    p[..., 0] += 10.0
    for i in range(m):
        th = theta_rad[..., i]
        arc = 30.0 * (1.0 + 0.04 * q_kpa[..., i] / MAX_KPA)
        safe = np.where(np.abs(th) < 1e-9, 1e-9, th)
        dx, dy = arc * np.sin(safe) / safe, arc * (1.0 - np.cos(safe)) / safe
        p[..., 0] += np.cos(phi) * dx - np.sin(phi) * dy
        p[..., 1] += np.sin(phi) * dx + np.cos(phi) * dy
        phi = phi + th
        p[..., 0] += 5.0 * np.cos(phi)
        p[..., 1] += 5.0 * np.sin(phi)
    return np.concatenate([p, np.degrees(phi)[..., None]], axis=-1)


def simulate_catheter(
    n_trials: int = 3,
    n_samples: int | Sequence[int] = 200,
    n_chambers: int = 2,
    state_columns: Sequence[str] = POSE,
    seed: int = 0,
) -> Dataset:
    """A Dataset in the recorded layout: row k = state at k, then the input commanded."""
    sizes = [n_samples] * n_trials if isinstance(n_samples, int) else list(n_samples)
    streams = np.random.SeedSequence(seed).spawn(len(sizes))
    m = n_chambers
    trials, inputs, states = [], [], []
    for t, (size, ss) in enumerate(zip(sizes, streams, strict=True)):
        rng = np.random.default_rng(ss)
        q = random_walk_kpa(rng, size, m)
        theta = np.zeros(m)
        q_now = np.zeros(m)
        poses = np.empty((size, 3))
        for k in range(size):
            poses[k] = tip_pose(theta, q_now)
            target = bend_target_rad(q[k], m)
            rate = np.where(np.abs(target) > np.abs(theta), 0.6, 0.35)
            theta = theta + rate * (target - theta)
            q_now = q[k]
        poses += rng.normal(0.0, [0.05, 0.05, 0.2], size=poses.shape)
        trials.append(np.full(size, t))
        inputs.append(q)
        states.append(poses)
    cols = list(POSE)
    idx = [cols.index(c) for c in state_columns]
    return Dataset.from_arrays(
        np.concatenate(trials),
        np.vstack(inputs),
        np.vstack(states)[:, idx],
        input_columns=[f"p{i + 1}_cmd_kpa" for i in range(m)],
        state_columns=list(state_columns),
        manifest={"source": "synthetic catheter (controllers.training.synthetic)", "seed": seed},
    )
