"""Quasi-static planar rod: a discrete Kirchhoff (elastica) chain solved by Newton.

The rod is a chain of N straight elements clamped at the base. The unknowns are the N joint
rotations ``phi_j``: joint 0 sits between the clamp and element 0, joint j between elements
j-1 and j. Each element has a length ``h_i``, a bending stiffness ``EI_i`` and a rest
(natural) curvature ``kappa_i``; a rigid element carries no bending. A joint's spring is the
two flexible half-elements next to it in series, so its stiffness and rest angle are

    1/k_j = f_{j-1}/EI_{j-1} + f_j/EI_j,      phi_rest_j = kappa_{j-1} f_{j-1} + kappa_j f_j

with ``f_i = h_i/2`` for a flexible element and 0 for a rigid one. This makes the chord
headings exact for piecewise-constant curvature, so the chain converges to the continuous
elastica at O(h^2). A uniform in-plane load ``w_i * g_hat`` (gravity from a tilted table)
acts at element centroids. Equilibrium is the stationary point of the elastic plus gravity
energy:

    G_j = k_j (phi_j - phi_rest_j) - tau_j = 0,   tau_j = sum_{i>=j} (r_i - p_j) x w_i g_hat

and its Hessian, derived by hand, is ``H_jk = k_j delta_jk - S_max(j,k)`` with
``S_j = -sum_{i>=j} w_i (r_i - p_j) . g_hat``. Everything is a suffix sum, so one Newton
iteration is a few vectorised numpy calls and one dense (N x N) LAPACK solve.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from hardware.errors import ConsoleError

log = logging.getLogger(__name__)

_dgesv = lapack.get_lapack_funcs("gesv", (np.zeros(1),))


class RodSolveError(ConsoleError, RuntimeError):
    """Newton's method did not find the rod's equilibrium (a load far outside the design)."""


@dataclass(frozen=True)
class RodProblem:
    """One steady-state problem; base at the origin, axes parallel to the world frame.

    Shapes are (N,) over elements. ``load_n_mm`` is the in-plane load per mm of length
    (N/mm, world-frame vector of shape (2,)), ``base_angle_rad`` the clamp heading.
    """

    length_mm: np.ndarray
    ei_n_mm2: np.ndarray
    rest_curvature_per_mm: np.ndarray
    rigid: np.ndarray
    load_n_mm: np.ndarray
    base_angle_rad: float = 0.0


@dataclass(frozen=True)
class RodSolution:
    """Node positions (N+1, 2) in mm base->tip, element headings (N,) in rad, iterations."""

    nodes_mm: np.ndarray
    heading_rad: np.ndarray
    iterations: int


class PlanarRodSolver:
    """Newton solver for :class:`RodProblem`, started from the unloaded rest shape.

    The rest shape is the exact solution without gravity, and gravity only sags the rod, so
    Newton needs 3 iterations from it at the default tilt: as few as from the previous
    solution after a typical pressure change. Starting there also makes every solution a
    pure function of its problem, so a trajectory is bit-identical however often its shapes
    are asked for. Newton stops once a step is below ``step_tolerance_rad``; convergence is
    quadratic, so the joint angles are then exact to about its square.
    """

    def __init__(self, step_tolerance_rad: float = 1e-7, max_iterations: int = 30) -> None:
        self.step_tolerance_rad = step_tolerance_rad
        self.max_iterations = max_iterations
        self._max_index: np.ndarray | None = None

    def solve(self, problem: RodProblem) -> RodSolution:
        """Equilibrium shape of ``problem``; raises :class:`RodSolveError` if Newton stalls."""
        h = np.asarray(problem.length_mm, dtype=float)
        n = h.size
        half = np.where(problem.rigid, 0.0, 0.5 * h)
        compliance_half = half / problem.ei_n_mm2
        compliance = compliance_half + np.concatenate(([0.0], compliance_half[:-1]))
        if np.any(compliance <= 0.0):
            raise RodSolveError("every joint needs a flexible element next to it")
        curv_half = problem.rest_curvature_per_mm * half
        phi_rest = curv_half + np.concatenate(([0.0], curv_half[:-1]))
        k = 1.0 / compliance
        load = float(np.hypot(*problem.load_n_mm))
        if load == 0.0:
            return RodSolution(*_shape(phi_rest, h, problem.base_angle_rad), 0)
        if self._max_index is None or self._max_index.shape[0] != n:
            idx = np.arange(n)
            self._max_index = np.maximum.outer(idx, idx)
        energy = _Energy(h, k, phi_rest, load * h, problem.load_n_mm / load,
                         problem.base_angle_rad, self._max_index)
        phi = phi_rest.copy()
        largest = np.inf
        for iteration in range(1, self.max_iterations + 1):
            grad, hess = energy.gradient_hessian(phi)
            _, _, step, info = _dgesv(hess, grad)
            if info != 0:
                raise RodSolveError(f"singular rod Hessian (LAPACK info {info})")
            largest = float(np.abs(step).max())
            if largest > 0.5:  # a heavy load far from the rest shape: stay in Newton's basin
                step *= 0.5 / largest
            phi -= step
            if largest < self.step_tolerance_rad:
                return RodSolution(*_shape(phi, h, problem.base_angle_rad), iteration)
        raise RodSolveError(
            f"rod equilibrium did not converge in {self.max_iterations} Newton iterations "
            f"(last step {largest:.3g} rad)"
        )


class _Energy:
    """Elastic plus gravity energy of one problem, as functions of the joint rotations.

    Points and vectors are complex numbers (x + iy): for a lever L and the load direction
    g, conj(L) g = L.g + i (L x g), which gives tau and S in one product and keeps the
    number of numpy calls per Newton iteration small.
    """

    def __init__(self, h: np.ndarray, k: np.ndarray, phi_rest: np.ndarray,
                 weight_n: np.ndarray, g_hat: np.ndarray, base_angle_rad: float,
                 max_index: np.ndarray) -> None:
        self.h = h
        self.k = k
        self.phi_rest = phi_rest
        self.weight_n = weight_n
        self.suffix_weight_n = weight_n[::-1].cumsum()[::-1]
        self.g_hat = complex(g_hat[0], g_hat[1])
        self.base_angle_rad = base_angle_rad
        self.max_index = max_index

    def gradient_hessian(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gradient (N,) and analytic Hessian (N, N) of the energy at ``phi``."""
        heading = phi.cumsum()
        heading += self.base_angle_rad
        d = self.h * np.exp(1j * heading)
        start = d.cumsum() - d  # element start points p_j
        # lever_j = sum_{i>=j} w_i (r_i - p_j), centres r_i = p_i + d_i / 2
        moment = (self.weight_n * (start + 0.5 * d))[::-1].cumsum()[::-1]
        product = (moment - self.suffix_weight_n * start).conj() * self.g_hat
        grad = self.k * (phi - self.phi_rest) - product.imag  # tau_j = lever_j x g
        hess = np.take(product.real, self.max_index)  # -S_j = lever_j . g
        hess.flat[:: phi.size + 1] += self.k
        return grad, hess


def _shape(phi: np.ndarray, h: np.ndarray,
           base_angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Node positions (N+1, 2) and element headings (N,) from the joint rotations."""
    heading = base_angle_rad + np.cumsum(phi)
    nodes = np.zeros((h.size + 1, 2))
    nodes[1:, 0] = np.cumsum(h * np.cos(heading))
    nodes[1:, 1] = np.cumsum(h * np.sin(heading))
    return nodes, heading
