"""The exact ZOH step and the sampled law, against independent computations."""

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

from sample_consensus.dynamics import (
    DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B, consensus_input, double_integrator_zoh,
    step_double_integrator, zoh,
)
from sample_consensus.topology import laplacian


def test_double_integrator_closed_form_matches_the_augmented_exponential():
    hs = np.array([1e-9, 0.1, 1.0, 2.999999999, 17.0])
    f, g = zoh(DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B, hs)
    f_closed, g_closed = double_integrator_zoh(hs)
    np.testing.assert_allclose(f, f_closed, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(g, g_closed, rtol=1e-12, atol=1e-15)


def test_zoh_matches_quadrature_for_a_general_system():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 3))
    b = rng.normal(size=(3, 2))
    h = 0.7
    f, g = zoh(a, b, h)
    integral, _ = quad_vec(lambda tau: expm(a * tau), 0.0, h, epsabs=1e-13)
    np.testing.assert_allclose(f, expm(a * h), rtol=1e-12)
    np.testing.assert_allclose(g, integral @ b, rtol=1e-10)


def test_step_is_f_x_plus_g_u_on_every_axis():
    rng = np.random.default_rng(4)
    position, velocity, u = rng.normal(size=(3, 5, 2))
    h = 0.37
    new_p, new_v = step_double_integrator(position, velocity, u, h)
    f, g = double_integrator_zoh(h)
    for agent in range(5):
        for axis in range(2):
            x = f @ [position[agent, axis], velocity[agent, axis]] + g[:, 0] * u[agent, axis]
            assert new_p[agent, axis] == pytest.approx(x[0], rel=1e-14)
            assert new_v[agent, axis] == pytest.approx(x[1], rel=1e-14)


def test_consensus_input_is_the_papers_sum_over_neighbours():
    rng = np.random.default_rng(5)
    n, dims = 6, 3
    w = np.triu(rng.random((n, n)) * (rng.random((n, n)) < 0.6), 1)
    w = w + w.T
    p, v = rng.normal(size=(2, n, dims))
    gain = (0.3, 1.7)
    expected = np.zeros((n, dims))
    for i in range(n):
        for j in range(n):
            expected[i] += w[i, j] * (gain[0] * (p[j] - p[i]) + gain[1] * (v[j] - v[i]))
    team = consensus_input(gain, laplacian(w), p, v)
    np.testing.assert_allclose(team, expected, rtol=1e-12, atol=1e-14)
    for i in range(n):  # an agent with only its own Laplacian row gets the same input
        np.testing.assert_allclose(
            consensus_input(gain, laplacian(w)[i:i + 1], p, v)[0],
            expected[i],
            rtol=1e-12,
            atol=1e-14,
        )
