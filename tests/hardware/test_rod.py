"""The elastica chain: analytic Hessian, convergence, and agreement with a continuum reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from hardware.plant.rod import PlanarRodSolver, RodProblem, RodSolveError, _Energy

# (length mm, EI N mm^2, rest curvature 1/mm, rigid): base, bend 1, link, bend 2, tip
SECTIONS = [(5.0, 25.0, 0.0, False), (30.0, 15.0, 0.02, False), (10.0, 25.0, 0.0, False),
            (30.0, 15.0, -0.03, False), (8.0, 25.0, 0.0, True)]
LOAD_N_MM = 0.014e-3 * 9.81 * math.sin(math.radians(10.0)) * np.array([0.3, -1.0])


def chain(element_mm: float, load=LOAD_N_MM) -> RodProblem:
    """The SECTIONS rod with flexible sections cut into elements of about ``element_mm``."""
    h, ei, kappa, rigid = [], [], [], []
    for length, stiffness, curvature, is_rigid in SECTIONS:
        n = 1 if is_rigid else math.ceil(length / element_mm)
        h += [length / n] * n
        ei += [stiffness] * n
        kappa += [curvature] * n
        rigid += [is_rigid] * n
    return RodProblem(np.array(h), np.array(ei), np.array(kappa), np.array(rigid),
                      np.asarray(load, dtype=float), base_angle_rad=0.01)


def continuum_tip(load: np.ndarray) -> np.ndarray:
    """Tip of the continuous elastica, by shooting on the base moment with solve_ivp.

    EI (theta' - kappa) = M, M' = -t x F(s) with F(s) the load distal to s; M(L) = 0.
    """
    total = sum(s[0] for s in SECTIONS)

    def integrate(m0: float) -> np.ndarray:
        state = np.array([0.0, 0.0, 0.01, m0])
        start = 0.0
        for length, stiffness, curvature, is_rigid in SECTIONS:
            compliance = 0.0 if is_rigid else 1.0 / stiffness

            def rhs(s, y, compliance=compliance, curvature=curvature):
                t = np.array([math.cos(y[2]), math.sin(y[2])])
                f = load * (total - s)
                theta_dot = 0.0 if compliance == 0.0 else curvature + y[3] * compliance
                return [t[0], t[1], theta_dot, -(t[0] * f[1] - t[1] * f[0])]

            sol = solve_ivp(rhs, (start, start + length), state, rtol=1e-12, atol=1e-13,
                            method="DOP853")
            state = sol.y[:, -1]
            start += length
        return state

    m0 = brentq(lambda m: integrate(m)[3], -2.0, 2.0, xtol=1e-14)
    return integrate(m0)[:2]


def test_newton_matches_continuum_reference_within_microns() -> None:
    reference = continuum_tip(LOAD_N_MM)
    coarse = PlanarRodSolver().solve(chain(2.5)).nodes_mm[-1]
    fine = PlanarRodSolver().solve(chain(0.5)).nodes_mm[-1]
    assert np.linalg.norm(coarse - reference) < 0.02  # 20 um at the plant's 2.5 mm elements
    assert np.linalg.norm(fine - reference) < 0.002  # O(h^2): 2 um at 0.5 mm
    # the load matters here: the unloaded tip is far from the loaded one
    unloaded = PlanarRodSolver().solve(chain(0.5, load=np.zeros(2))).nodes_mm[-1]
    assert np.linalg.norm(unloaded - reference) > 1.0


def test_analytic_hessian_matches_finite_differences() -> None:
    problem = chain(2.5, load=20 * LOAD_N_MM)
    n = problem.length_mm.size
    rng = np.random.default_rng(0)
    load = np.linalg.norm(problem.load_n_mm)
    energy = _Energy(problem.length_mm, rng.uniform(1.0, 10.0, n), rng.normal(0.0, 0.05, n),
                     load * problem.length_mm, problem.load_n_mm / load, 0.01,
                     np.maximum.outer(np.arange(n), np.arange(n)))
    phi = rng.normal(0.0, 0.1, n)
    _, hess = energy.gradient_hessian(phi)
    eps = 1e-6
    numeric = np.empty_like(hess)
    for j in range(n):
        d = np.zeros(n)
        d[j] = eps
        numeric[:, j] = (energy.gradient_hessian(phi + d)[0]
                         - energy.gradient_hessian(phi - d)[0]) / (2 * eps)
    np.testing.assert_allclose(hess, numeric, atol=1e-7 * np.abs(hess).max())
    assert np.abs(hess - np.diag(np.diag(hess))).max() > 1e-3 * np.abs(hess).max()


def test_converges_in_few_iterations_and_ignores_solve_history() -> None:
    solver = PlanarRodSolver()
    base = chain(2.5)
    alone = PlanarRodSolver().solve(base)
    other = RodProblem(base.length_mm, base.ei_n_mm2, base.rest_curvature_per_mm * 1.5,
                       base.rigid, 3 * base.load_n_mm, base.base_angle_rad)
    solver.solve(other)
    after_other = solver.solve(base)
    assert alone.iterations <= 4
    assert np.array_equal(alone.nodes_mm, after_other.nodes_mm)  # bit-identical


@pytest.mark.parametrize("curvature", [0.0, 0.03])
def test_unloaded_constant_curvature_nodes_lie_on_the_arc(curvature: float) -> None:
    n, length = 30, 30.0
    problem = RodProblem(np.full(n, length / n), np.full(n, 15.0), np.full(n, curvature),
                         np.zeros(n, dtype=bool), np.zeros(2))
    nodes = PlanarRodSolver().solve(problem).nodes_mm
    if curvature == 0.0:
        np.testing.assert_allclose(nodes[-1], [length, 0.0], atol=1e-12)
    else:
        # chords of length h on a circle tangent to +x: radius (h/2)/sin(kappa h/2) = 1/kappa
        # to O(h^2)
        chord_radius = (length / n / 2) / math.sin(curvature * length / n / 2)
        radius = np.linalg.norm(nodes - [0.0, chord_radius], axis=1)
        np.testing.assert_allclose(radius, chord_radius, rtol=1e-12)
        assert abs(chord_radius - 1.0 / curvature) < 1e-4 / curvature


def test_failures_are_rod_solve_errors() -> None:
    rigid = RodProblem(np.array([5.0, 8.0]), np.array([10.0, 10.0]), np.zeros(2),
                       np.array([True, True]), LOAD_N_MM)
    with pytest.raises(RodSolveError, match="flexible element"):
        PlanarRodSolver().solve(rigid)
    with pytest.raises(RodSolveError, match="did not converge in 1 Newton"):
        PlanarRodSolver(max_iterations=1).solve(chain(2.5, load=50 * LOAD_N_MM))
