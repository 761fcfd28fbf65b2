"""The reference simulator against an independent per-agent loop, and the certificate's promise."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from sample_consensus.certificate import contraction_factor
from sample_consensus.config import from_mapping
from sample_consensus.design import controller
from sample_consensus.schedule import draw_schedule, initial_state
from sample_consensus.config import load_config
from sample_consensus.simulate import (
    decreased_every_sample,
    disagreement,
    lyapunov,
    lyapunov_floor,
    rounding_scale,
    simulate,
)

from conftest import CONFIG_DIR, examples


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


@settings(max_examples=examples(25))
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


def test_a_decrease_is_judged_only_above_the_rounding_floor():
    floor = np.full(5, 1e-12)
    assert decreased_every_sample([4.0, 2.0, 1.0, 0.5, 0.25], floor) is True
    assert decreased_every_sample([4.0, 2.0, 2.0, 0.5, 0.25], floor) is False     # level above
    assert decreased_every_sample([4.0, 2.0, 3.0, 0.5, 0.25], floor) is False     # a rise
    assert decreased_every_sample([4.0, 1e-13, 5e-13, 2e-13, 9e-13], floor) is True
    assert decreased_every_sample([4.0, 1e-13, 2e-12, 1e-13, 1e-13], floor) is False
    assert decreased_every_sample([4.0], floor[:1]) is None


def test_the_floor_is_eps_of_the_largest_entry_through_t_inverse():
    """4096 eps |x|max |T^-1|_2 sqrt(entries), computed here from its definition."""
    t = np.array([[3.0, -5.0], [0.0, 2.0]])
    expected = 4096 * 2.0 ** -52 * 12.0 * np.linalg.svd(np.linalg.inv(t))[1][0] * np.sqrt(8)
    state = np.zeros((4, 1, 2))
    state[2, 0, 1] = -12.0
    assert np.isclose(rounding_scale(state), 12.0 * np.sqrt(8), rtol=1e-15)
    assert np.isclose(lyapunov_floor(rounding_scale(state), t), expected, rtol=1e-12)


def test_long_runs_level_off_at_rounding_and_still_pass_the_check():
    """
    Run Examples 1 and 2 (ten agents) for 3000 samples: V falls wherever it is judged.

    V stops shrinking once the team agrees to rounding (a plain "V fell at every sample" says
    no), under 256 units where it levels off, and nowhere above the floor; the floor lies nine
    decades under V_0, so almost all of the run is judged.
    """
    for name, agents in (("example1.yaml", None), ("example2.yaml", 10)):
        overrides = {"steps": 3000, **({"agents": agents} if agents else {})}
        config = load_config(CONFIG_DIR / name, **overrides)
        gain, transform = controller(config.region)
        result = simulate(config, gain, transform, runs=1)
        v, floor = result.lyapunov[0], result.lyapunov_floor[0]
        assert not np.all(np.diff(v) < 0), name          # the arithmetic levels off
        assert decreased_every_sample(v, floor) is True, name
        assert floor.max() < 1e-9 * v[0], name
        assert v[-1] < floor[-1] / 16, name               # levelled off with room to spare


def test_a_gain_outside_the_certificate_fails_the_check():
    """Ten times the designed gain at hmax = 1: V grows, far above any rounding floor."""
    config = load_config(CONFIG_DIR / "example1.yaml", steps=50)
    gain, transform = controller(config.region)
    result = simulate(config, 10 * gain, transform, runs=1)
    assert decreased_every_sample(result.lyapunov, result.lyapunov_floor) is False
    assert result.lyapunov[0, -1] > result.lyapunov[0, 0]
