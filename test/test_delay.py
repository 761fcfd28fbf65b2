"""The input-delay certificate, synthesis and simulator (delay.py), against independent checks."""

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sample_consensus.certificate import certify
from sample_consensus.cli import main
from sample_consensus.config import from_mapping
from sample_consensus.controller import agent_law, delayed_controller
from sample_consensus.delay import (
    DelayRegion,
    certify_delayed,
    certify_gain,
    delayed_closed_loop,
    delayed_step,
    largest_input_delay,
    synthesize_delayed,
)
from sample_consensus.design import Region, design_gain
from sample_consensus.dynamics import step_linear, zoh
from sample_consensus.errors import InputError
from sample_consensus.models import model_matrices
from sample_consensus.schedule import draw_schedule
from sample_consensus.simulate import simulate_linear

EXAMPLE_2 = Region(1.0, 5.0, 60.0)
PRINTED_2 = np.array([[0.0013, 0.032]])   # the paper's gain for Example 2, as printed
DOUBLE_INTEGRATOR = model_matrices("double_integrator")
VEHICLE = model_matrices("vehicle", time_constant=0.3)


def _config(**changes):
    values = dict(agents=5, dimensions=2, hmax=1.0, lambda_min=5.0, lambda_max=60.0,
                  switch_every=1, steps=120, seed=4)
    return from_mapping({**values, **changes})


def test_without_delay_the_certificate_is_todays():
    """tau_max = 0: the same verdict and rate as certificate.certify, with or without h_min."""
    design = design_gain(EXAMPLE_2)
    for h_min in (0.0, 0.3):
        today = certify(design.gain, design.transform, EXAMPLE_2, h_min=h_min)
        region = DelayRegion(EXAMPLE_2, 0.0, h_min)
        delayed = certify_delayed(design.gain, design.transform, region)
        assert delayed == today
    assert today.small_h_slope is None and today.grid_start == 0.3
    assert certify(design.gain, design.transform, EXAMPLE_2).small_h_slope < 0


def test_at_zero_delay_the_model_is_the_papers_and_u_previous_never_acts():
    """M(h, 0, lambda) = [[F - lambda G K, 0], [-lambda K, 0]] with F, G in closed form."""
    gain = PRINTED_2
    for h in (0.1, 0.7):
        for lam in (5.0, 60.0):
            closed = delayed_closed_loop(h, 0.0, lam, gain)[0, 0, 0]
            f = np.array([[1.0, h], [0.0, 1.0]])
            g = np.array([[h * h / 2], [h]])
            np.testing.assert_allclose(closed[:2, :2], f - lam * g @ gain, atol=1e-14)
            np.testing.assert_array_equal(closed[:, 2], 0.0)
            np.testing.assert_allclose(closed[2, :2], -lam * gain[0], atol=1e-15)


@pytest.mark.parametrize("system", [DOUBLE_INTEGRATOR, VEHICLE], ids=["double", "vehicle"])
def test_delayed_step_equals_an_independent_integration(system):
    """The exact step against solve_ivp of x' = A x + B u(t), u switching at tau (to 1e-9)."""
    a, b = system
    rng = np.random.default_rng(2)
    for _ in range(4):
        x0, u_old, u_new = rng.normal(size=a.shape[0]), rng.normal(size=1), rng.normal(size=1)
        h = rng.uniform(0.2, 1.5)
        tau = rng.uniform(0.0, h)

        def flow(u):
            return lambda t, x: a @ x + b @ u

        first = solve_ivp(flow(u_old), (0, tau), x0, rtol=1e-12, atol=1e-13).y[:, -1]
        second = solve_ivp(flow(u_new), (tau, h), first, rtol=1e-12, atol=1e-13).y[:, -1]
        np.testing.assert_allclose(delayed_step(x0, u_old, u_new, h, tau, a, b), second,
                                   atol=1e-9)


def test_the_certificates_matrix_is_the_simulators_step():
    """M z from the Gamma_- identity equals [delayed_step(x, u_prev, -lambda K x); -lambda K x]."""
    a, b = VEHICLE
    gain = np.array([[0.2, 0.9, 0.3]])
    rng = np.random.default_rng(5)
    for h, tau, lam in ((0.5, 0.1, 0.5), (0.3, 0.3, 4.0), (0.9, 0.0, 2.0)):
        x, u_prev = rng.normal(size=3), rng.normal(size=1)
        u = -lam * gain @ x
        expected = np.concatenate([delayed_step(x, u_prev, u, h, tau, a, b), u])
        closed = delayed_closed_loop(h, tau, lam, gain, a, b)[0, 0, 0]
        np.testing.assert_allclose(closed @ np.concatenate([x, u_prev]), expected, atol=1e-12)


def test_a_small_delay_costs_little_rate():
    """Continuity: tau_max = 1e-4 s certifies nearly today's rate on the same [h_min, hmax]."""
    h_min = 0.5
    today = certify(PRINTED_2, design_gain(EXAMPLE_2).transform, EXAMPLE_2, h_min=h_min)
    transform, delayed = certify_gain(PRINTED_2, DelayRegion(EXAMPLE_2, 1e-4, h_min))
    assert delayed.certified and transform.shape == (3, 3)
    assert delayed.certified_rate <= today.certified_rate * 1.05
    assert delayed.certified_rate >= today.certified_rate * 0.95
    transform, zero = certify_gain(PRINTED_2, DelayRegion(EXAMPLE_2, 0.0, h_min))
    assert transform.shape == (2, 2) and zero.certified and zero.input_delay == 0
    assert zero.certified_rate >= delayed.certified_rate * 0.99


@pytest.mark.filterwarnings("error")
def test_a_gain_whose_delayed_loop_overflows_float64_is_refused():
    """No quadratic V exists for a closed loop beyond float64: refused, with no SDP and no T."""
    huge = np.array([[1e308, 1e308]])
    transform, refused = certify_gain(huge, DelayRegion(EXAMPLE_2, 0.1, 0.5))
    assert not refused.certified and refused.sigma_max == np.inf and np.isnan(transform).all()
    given = certify_delayed(huge, np.eye(3), DelayRegion(EXAMPLE_2, 0.1, 0.5))
    assert not given.certified and given.sigma_max == np.inf


def test_a_certified_delay_keeps_v_decreasing_under_adversarial_switching():
    """
    At the worst (h, tau) found, lambda picked at every sample to make V(z) largest: still <= rho.

    And a team simulated with the delay at its bound, switching every sample, has V decreasing.
    """
    region = DelayRegion(EXAMPLE_2, 0.01, 0.2)
    transform, certificate = certify_gain(PRINTED_2, region)
    assert certificate.certified
    t_inv = np.linalg.inv(transform)
    ends = delayed_closed_loop(certificate.worst_h, certificate.worst_tau, [5.0, 60.0],
                               PRINTED_2)[0, 0]
    rng = np.random.default_rng(0)
    z = rng.normal(size=3)
    for _ in range(200):
        candidates = [m @ z for m in ends]
        norms = [np.linalg.norm(t_inv @ c) for c in candidates]
        assert max(norms) <= certificate.sigma_max * np.linalg.norm(t_inv @ z) * (1 + 1e-12)
        z = candidates[int(np.argmax(norms))]
    config = _config(h_min=0.2, input_delay=0.01, transform=transform.ravel().tolist(),
                     gain=PRINTED_2.ravel().tolist())
    result = simulate_linear(config, *DOUBLE_INTEGRATOR, PRINTED_2, transform, runs=3)
    assert np.all(result.lyapunov[:, 1:] < result.lyapunov[:, :-1])
    t = result.sample_times
    assert np.all(result.lyapunov <= result.lyapunov[:, :1]
                  * np.exp(-certificate.certified_rate * t) * (1 + 1e-9))


def test_refused_beyond_its_bound_where_a_periodic_sequence_grows():
    """
    Example 2's printed gain, h in [0.5, 1): certified to tau_max ~ 0.06 s, refused at 0.07 s.

    A search over period-2 sequences found (h, tau, lambda) = (0.5, 0.07, 5), (0.999, 0, 60):
    the product's spectral radius exceeds 1, so the state grows for every V, not just ours.
    """
    tau_max, _, certificate = largest_input_delay(PRINTED_2, EXAMPLE_2, h_min=0.5,
                                                  resolution=2e-3)
    assert certificate.certified and 0.05 < tau_max < 0.07
    _, refused = certify_gain(PRINTED_2, DelayRegion(EXAMPLE_2, 0.07, 0.5))
    assert not refused.certified
    first = delayed_closed_loop(0.5, 0.07, 5.0, PRINTED_2)[0, 0, 0]
    second = delayed_closed_loop(0.999, 0.0, 60.0, PRINTED_2)[0, 0, 0]
    assert np.abs(np.linalg.eigvals(second @ first)).max() > 1.008
    z = np.array([1.0, 0.0, 0.0])
    for _ in range(3000):
        z = second @ first @ z
    assert np.linalg.norm(z) > 10.0


def test_with_h_min_equal_to_the_delay_no_common_quadratic_v_exists():
    """
    Near h = tau = 0, M maps [x; u] to [x; -lambda K x]: no V(z) decreases for both endpoints.

    So the default h_min = tau_max certifies no delay for Example 2's gain (docs/delay.md says so).
    """
    tau_max, transform, certificate = largest_input_delay(PRINTED_2, EXAMPLE_2, resolution=0.05)
    assert tau_max == 0.0 and certificate is None


def test_synthesis_with_a_delay_certifies_and_beats_the_papers_gain():
    region = DelayRegion(EXAMPLE_2, 0.01, 0.1)
    result = synthesize_delayed(region)
    assert result.verification.certified
    _, again = certify_gain(result.gain, region, transform=result.transform)
    assert again.certified_rate == result.verification.certified_rate
    _, paper = certify_gain(design_gain(EXAMPLE_2).gain, region)
    assert result.verification.certified_rate > paper.certified_rate


def test_delays_come_from_their_own_stream_within_their_bounds():
    base = draw_schedule(_config())
    assert base.delay_ns is None
    ranged = draw_schedule(_config(h_min=0.2, input_delay=[0.05, 0.1]))
    assert ranged.delay_ns.min() >= 50_000_000 and ranged.delay_ns.max() <= 100_000_000
    assert len(np.unique(ranged.delay_ns)) > 100
    assert ranged.h_ns.min() >= 200_000_000 and ranged.h_ns.max() < 1_000_000_000
    constant = draw_schedule(_config(h_min=0.2, input_delay=0.05))
    np.testing.assert_array_equal(constant.h_ns, ranged.h_ns)
    np.testing.assert_array_equal(constant.delay_ns, 50_000_000)
    zero = draw_schedule(_config(input_delay=0.0))
    np.testing.assert_array_equal(zero.h_ns, base.h_ns)
    np.testing.assert_array_equal(zero.topology_index, base.topology_index)


def test_at_zero_delay_the_step_is_the_papers_whatever_u_previous():
    """delayed_step(x, u_prev, u, h, 0) = F(h) x + G(h) u for a team's states, to 1e-15."""
    a, b = VEHICLE
    rng = np.random.default_rng(9)
    state, u_prev, u = rng.normal(size=(3, 6, 2, 3)), rng.normal(size=(3, 6, 2, 1)) * 1e3, \
        rng.normal(size=(3, 6, 2, 1))
    h = rng.uniform(0.1, 1.0, size=3)
    f, g = zoh(a, b, h)
    expected = step_linear(state, u, f[:, None], g[:, None])
    np.testing.assert_allclose(delayed_step(state, u_prev, u, h, np.zeros(3), a, b), expected,
                               rtol=0, atol=1e-15)


@pytest.mark.parametrize("changes, message", [
    (dict(input_delay=0.1), "input_delay: at most h_min"),
    (dict(h_min=0.1, input_delay=[0.2, 0.1]), "low must be <= high"),
    (dict(h_min=0.1, input_delay=[0.0, 0.05, 0.1]), "a number of seconds or [low, high]"),
    (dict(h_min=0.1, input_delay=-0.01), "input_delay[0]: must be >= 0"),
    (dict(h_min=1.0), "h_min: must be below hmax"),
    (dict(h_min="fast"), "h_min: must be a number"),
])
def test_bad_delay_settings_are_refused(changes, message):
    with pytest.raises(InputError, match=message.replace("[", r"\[").replace("]", r"\]")):
        _config(**changes)


def test_agents_with_their_own_model_refuse_a_delay_they_do_not_model():
    with pytest.raises(InputError, match="input_delay: agents that integrate their own model"):
        agent_law(_config(h_min=0.2, input_delay=0.01))
    law, transform = agent_law(_config(h_min=0.2, input_delay=0.01), on_robots=True)
    assert transform is None and law.gain.shape == (1, 2)   # the robots have the delay


def test_certify_cli_prints_todays_keys_and_the_delay(capsys):
    flags = ["--gain", "0.0013", "0.032", "--hmax", "1", "--lambda-min", "5",
             "--lambda-max", "60", "--json"]
    assert main(["certify", *flags]) == 0
    today = json.loads(capsys.readouterr().out)
    assert main(["certify", *flags, "--input-delay", "0.01", "--h-min", "0.2"]) == 0
    delayed = json.loads(capsys.readouterr().out)
    assert set(today) - {"rigorous"} <= set(delayed)
    assert delayed["input_delay"] == 0.01 and delayed["h_min"] == 0.2
    assert np.array(delayed["T"]).shape == (3, 3) and "sampled" in delayed["checked"]
    assert main(["certify", *flags, "--input-delay", "0.07", "--h-min", "0.5"]) == 1
    assert main(["certify", *flags, "--input-delay", "0.2", "--h-min", "0.1"]) == 2


@pytest.mark.parametrize("delay", ["1.0", "2.0", "1e300"])
def test_a_delay_bound_of_hmax_or_more_is_refused_in_its_own_name(delay, capsys):
    """Not as an h_min the user never gave (h_min defaults to the delay bound)."""
    flags = ["--gain", "0.0013", "0.032", "--hmax", "1", "--lambda-min", "5", "--lambda-max", "60"]
    assert main(["certify", *flags, "--input-delay", delay]) == 2
    error = capsys.readouterr().err
    assert "--input-delay: must be < hmax = 1.0 s" in error and "h_min" not in error, error


def test_simulate_with_a_delay_checks_v_of_the_augmented_state(tmp_path, capsys):
    path = tmp_path / "delayed.yaml"
    path.write_text("/**:\n  ros__parameters:\n    agents: 6\n    dimensions: 1\n    hmax: 1.0\n"
                    "    lambda_min: 5.0\n    lambda_max: 60.0\n    switch_every: 5\n"
                    "    steps: 200\n    seed: 2\n    h_min: 0.2\n    input_delay: [0.0, 0.01]\n")
    assert main(["simulate", str(path), "--runs", "4", "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["certified"] and summary["certificate"]["input_delay"] == 0.01
    assert len(summary["T"]) == 3
    assert summary["lyapunov_decreased_every_sample"] and summary["rate_bound_held"]
    config = from_mapping({**summary["config"], "transform": [], "gain": []})
    assert delayed_controller(config)[4].certified


def test_max_input_delay_of_a_config_is_certified_by_certify_at_that_delay(tmp_path, capsys):
    """The single integrator x' = u: the bound --max-input-delay finds, certify confirms."""
    path = tmp_path / "single.yaml"
    path.write_text("/**:\n  ros__parameters:\n    agents: 3\n    dimensions: 1\n    hmax: 1.0\n"
                    "    lambda_min: 1.0\n    lambda_max: 3.0\n    switch_every: 1\n"
                    "    steps: 5\n    seed: 0\n    h_min: 0.4\n    model: single_integrator\n"
                    "    gain: [0.3]\n    transform: [1.0]\n")
    assert main(["certify", "--config", str(path), "--max-input-delay", "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    bound = found["max_input_delay"]
    assert 0 < bound <= 0.4 and found["h_min"] == 0.4 and found["certified"]
    flags = ["--gain", "0.3", "--model", "single_integrator", "--hmax", "1", "--lambda-min", "1",
             "--lambda-max", "3", "--h-min", "0.4", "--json"]
    assert main(["certify", *flags, "--input-delay", str(bound)]) == 0
    assert json.loads(capsys.readouterr().out)["certified"]
