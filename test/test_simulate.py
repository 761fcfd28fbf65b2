"""The reference simulator against an independent per-agent loop, and the certificate's promise."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from sample_consensus.certificate import contraction_factor
from sample_consensus.config import from_mapping
from sample_consensus.design import controller
from sample_consensus.schedule import draw_schedule, initial_state
from sample_consensus.simulate import disagreement, lyapunov, simulate


def _reference_run(config, gain, run):
    """Plain loops over agents and axes, stepping with expm of the augmented matrix."""
    schedule = draw_schedule(config, run)
    p, v = initial_state(config, run)
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    states = [np.stack([p, v], -1)]
    for k, h_ns in enumerate(schedule.h_ns):
        x = states[-1]
        w = schedule.weights[schedule.topology_index[k]]
        phi = expm(a * (h_ns * 1e-9))
        new = np.empty_like(x)
        for i in range(config.agents):
            for axis in range(config.dimensions):
                u = sum(
                    w[i, j]
                    * (
                        gain[0] * (x[j, axis, 0] - x[i, axis, 0])
                        + gain[1] * (x[j, axis, 1] - x[i, axis, 1])
                    )
                    for j in range(config.agents)
                )
                new[i, axis] = (phi @ [x[i, axis, 0], x[i, axis, 1], u])[:2]
        states.append(new)
    return np.stack(states)


def test_vectorised_simulator_matches_the_plain_loop(small_config):
    gain, transform = controller(small_config.region)
    result = simulate(small_config, gain, transform, runs=3, save_trajectories=True)
    for run in range(3):
        expected = _reference_run(small_config, gain, run)
        np.testing.assert_allclose(result.position[run], expected[..., 0], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(result.velocity[run], expected[..., 1], rtol=1e-10, atol=1e-12)


def test_disagreement_is_the_pairwise_maximum_in_the_infinity_norm():
    rng = np.random.default_rng(1)
    p, v = rng.normal(size=(2, 7, 3))
    x = np.concatenate([p, v], axis=1)
    brute = max(np.abs(x[i] - x[j]).max() for i in range(7) for j in range(7))
    assert disagreement(p, v) == brute


def test_lyapunov_is_the_transformed_norm_of_the_disagreement():
    rng = np.random.default_rng(2)
    p, v = rng.normal(size=(2, 4, 2))
    t = np.array([[3.0, -5.0], [0.0, 2.0]])
    t_inv = np.linalg.inv(t)
    total = 0.0
    for i in range(4):
        for axis in range(2):
            e = np.array([p[i, axis] - p[:, axis].mean(), v[i, axis] - v[:, axis].mean()])
            total += np.sum((t_inv @ e) ** 2)
    assert np.isclose(lyapunov(p, v, t), np.sqrt(total), rtol=1e-13)


@settings(max_examples=25, deadline=None)
@given(st.floats(0.05, 5.0), st.floats(0.1, 10.0), st.floats(1.5, 30.0), st.integers(2, 12),
       st.integers(1, 3), st.integers(1, 5), st.integers(0, 2**31))
def test_lyapunov_contracts_by_rho_at_every_sample(
    hmax, lambda_min, ratio, agents, dims, switch_every, seed
):
    """Whatever the switching and h_k: V_{k+1} < V_k and V_k <= V_0 * prod rho(h_j)."""
    config = from_mapping(
        dict(
            agents=agents,
            dimensions=dims,
            hmax=hmax,
            lambda_min=lambda_min,
            lambda_max=lambda_min * ratio,
            switch_every=switch_every,
            steps=60,
            seed=seed,
        )
    )
    gain, transform = controller(config.region)
    result = simulate(config, gain, transform, runs=4)
    rho = contraction_factor(result.h, config.region, gain, transform)
    v = result.lyapunov
    assert np.all(v[:, 1:] < v[:, :-1])
    bound = v[:, :1] * np.concatenate([np.ones((4, 1)), np.cumprod(rho, axis=1)], axis=1)
    assert np.all(v <= bound * (1 + 1e-9))
