"""Beyond the paper: certified rates, general linear agents, synthesis, the rigorous check."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import examples
from sample_consensus.certificate import certify, contraction_factor, sigma_max
from sample_consensus.config import from_mapping
from sample_consensus.controller import resolve_controller
from sample_consensus.design import Region, design_gain
from sample_consensus.models import model_matrices
from sample_consensus.rigorous import prove_contraction
from sample_consensus.simulate import simulate_linear
from sample_consensus.synthesis import synthesize

EXAMPLE_1 = Region(3.0, 0.3, 6.0)
EXAMPLE_2 = Region(1.0, 5.0, 60.0)


@pytest.mark.parametrize(
    "region, printed, rate",
    [(EXAMPLE_1, [0.0009, 0.1093], 0.0043), (EXAMPLE_2, [0.0013, 0.032], 0.041)],
)
def test_certified_rate_of_the_papers_printed_gains(region, printed, rate):
    """With the paper's T: about 0.0043 /s (Example 1) and 0.041 /s (Example 2), to 2 digits."""
    certificate = certify(np.array(printed), design_gain(region).transform, region)
    assert float(f"{certificate.certified_rate:.2g}") == rate


def test_single_integrator_certificate_matches_the_closed_form():
    """Certify x' = u, T = 1: sigma = |1 - lambda h k|, certified iff k < 2 / (lambda_max hmax)."""
    region = Region(0.5, 1.0, 4.0)
    a, b = model_matrices("single_integrator")
    bound = 2.0 / (region.lambda_max * region.hmax)
    assert certify(np.array([[0.99 * bound]]), np.eye(1), region, a, b).certified
    assert not certify(np.array([[1.01 * bound]]), np.eye(1), region, a, b).certified
    k = 0.5 * bound
    # rate = min over h of -ln(max |1 - lambda h k|) / h; here the limit h -> 0: lambda_min k
    assert certify(np.array([[k]]), np.eye(1), region, a, b).certified_rate == pytest.approx(
        region.lambda_min * k, rel=1e-6
    )


@pytest.mark.parametrize("region", [EXAMPLE_1, EXAMPLE_2])
def test_synthesis_beats_the_papers_design_by_half_again(region):
    result = synthesize(region)
    paper = design_gain(region)
    paper_rate = certify(paper.gain, paper.transform, region).certified_rate
    assert (
        result.verification.certified and result.verification.grid_points > 50 * result.grid_points
    )
    assert result.verification.certified_rate >= 1.5 * paper_rate
    assert prove_contraction(result.gain, result.transform, region).certified
    # independent: a fresh dense grid in h, both lambda endpoints, against exp(-alpha h)
    hs = np.linspace(1e-5, region.hmax, 5003)
    rho = contraction_factor(hs, region, result.gain, result.transform)
    assert np.all(rho < 1) and np.all(
        rho <= np.exp(-0.999 * result.verification.certified_rate * hs)
    )


def test_rigorous_check_catches_what_a_coarse_grid_misses():
    region = EXAMPLE_2
    gain = np.array([0.0005493413935484568, 0.022901166513204504])
    transform = np.array([[16.268636152694476, -10.764381541509065], [0.6185091077844418, 2.0]])
    coarse = np.linspace(0.1, 1.0, 10)
    # the coarse grid says yes
    assert contraction_factor(coarse, region, gain, transform).max() < 1
    # but between 0 and 0.1 it is > 1
    assert sigma_max(0.01, region.lambda_min, gain, transform) > 1
    assert not prove_contraction(gain, transform, region).certified
    assert not certify(gain, transform, region).certified  # the refined grid sees it too


@settings(max_examples=examples(30))
@given(st.floats(0.01, 10.0), st.floats(0.01, 100.0), st.floats(1.0, 100.0))
def test_rigorous_check_proves_algorithm_1_and_agrees_with_the_dense_grid(hmax, lambda_min, ratio):
    region = Region(hmax, lambda_min, lambda_min * ratio)
    design = design_gain(region)
    assert prove_contraction(design.gain, design.transform, region).certified
    too_strong = 20 * design.gain
    assert (
        prove_contraction(too_strong, design.transform, region).certified
        == certify(too_strong, design.transform, region).certified
    )


def test_vehicle_model_runs_in_the_simulator_with_a_synthesised_gain():
    config = from_mapping(
        dict(
            agents=5,
            dimensions=2,
            hmax=0.5,
            lambda_min=0.5,
            lambda_max=4.0,
            switch_every=5,
            steps=150,
            seed=3,
            model="vehicle",
            time_constant=0.3,
        )
    )
    a, b, gain, transform = resolve_controller(config)
    assert gain.shape == (1, 3) and transform.shape == (3, 3)
    certificate = certify(gain, transform, config.region, a, b)
    assert certificate.certified
    result = simulate_linear(config, a, b, gain, transform, runs=4)
    v = result.lyapunov
    assert np.all(v[:, 1:] < v[:, :-1])
    t = np.concatenate([np.zeros((4, 1)), np.cumsum(result.h, axis=1)], axis=1)
    assert np.all(v <= v[:, :1] * np.exp(-certificate.certified_rate * t) * (1 + 1e-9))


def cli(*args):
    return subprocess.run([sys.executable, "-m", "sample_consensus.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def test_certify_and_synthesize_commands_for_other_models(tmp_path):
    region = ["--hmax", 0.5, "--lambda-min", 1, "--lambda-max", 4]
    ok = cli(
        "certify",
        "--model",
        "single_integrator",
        "--gain",
        0.9,
        "--transform",
        1,
        *region,
        "--json",
    )
    assert ok.returncode == 0, ok.stderr
    # -ln rho(h) / h is smallest at hmax here: rho = max(|1 - 0.45|, |1 - 1.8|) = 0.8
    assert json.loads(ok.stdout)["certified_rate"] == pytest.approx(-np.log(0.8) / 0.5, rel=1e-6)
    assert (
        cli(
            "certify", "--model", "single_integrator", "--gain", 1.1, "--transform", 1, *region
        ).returncode
        == 1
    )
    assert (
        cli(
            "certify", "--model", "single_integrator", "--gain", 1, 2, "--transform", 1, *region
        ).returncode
        == 2
    )
    custom = cli(
        "certify",
        "--A",
        0,
        1,
        0,
        -1,
        "--B",
        0,
        1,
        "--gain",
        0.5,
        1.0,
        "--transform",
        1,
        0,
        0,
        1,
        *region,
        "--json",
    )
    assert custom.returncode in (0, 1) and "certified" in json.loads(custom.stdout)
    synthesized = cli("synthesize", "--model", "damped_double_integrator", *region, "--json")
    assert synthesized.returncode == 0, synthesized.stderr
    data = json.loads(synthesized.stdout)
    assert data["certified"] and data["certified_rate"] > 0 and np.array(data["T"]).shape == (2, 2)


def test_simulate_command_synthesises_the_gain_of_other_models(tmp_path):
    config = tmp_path / "vehicle.yaml"
    config.write_text(
        "/**:\n  ros__parameters:\n    agents: 3\n    dimensions: 1\n    hmax: 0.5\n    "
        "lambda_min: 0.5\n"
        "    lambda_max: 4.0\n    switch_every: 5\n    steps: 10\n    seed: 1\n    model: "
        "vehicle\n"
    )
    simulated = cli("simulate", config, "--runs", 2, "--out", tmp_path / "sim")
    assert simulated.returncode == 0, simulated.stderr
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert (
        summary["rate_bound_held"] is True and summary["lyapunov_decreased_every_sample"] is True
    )


def test_synthesize_compare_refuses_a_config_of_another_region_before_solving(tmp_path):
    out = cli("synthesize", "--hmax", 2, "--lambda-min", 0.3, "--lambda-max", 6, "--compare",
              Path(__file__).resolve().parents[1] / "config" / "example1.yaml")
    assert out.returncode == 2 and "another region" in out.stderr
