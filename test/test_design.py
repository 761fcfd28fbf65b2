"""Algorithm 1 and the certificate, against the paper's printed numbers and independent checks."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import examples
from sample_consensus.certificate import (
    certify,
    contraction_factor,
    heatmap,
    sigma_max,
    small_h_slope,
)
from sample_consensus.design import Region, consistency_holds, design_gain, paper_inequalities
from sample_consensus.errors import InputError

EXAMPLE_1 = Region(3.0, 0.3, 6.0)
EXAMPLE_2 = Region(1.0, 5.0, 60.0)


@pytest.mark.parametrize("region, printed, digits", [
    (EXAMPLE_1, [0.0009, 0.1093], 4),
    (EXAMPLE_2, [0.0013, 0.032], 4),
])
def test_design_reproduces_the_paper_gains(region, printed, digits):
    gain = design_gain(region).gain
    assert [round(float(k), digits) for k in gain] == printed


def test_algorithm_1_steps_for_example_1_by_hand():
    design = design_gain(EXAMPLE_1)
    # mu1 = hmax/2, mu2 = -mu1 + 2 hmax lambda_N / lambda_2 + 1 = -1.5 + 120 + 1
    assert design.mu1 == 1.5
    assert design.mu2 == pytest.approx(119.5)
    # a..d from the proof of Corollary 2 with hmax=3, lambda in [0.3, 6], mu1+mu2 = 121
    assert design.bounds.a == pytest.approx(2 * 118 / (3 * 6 * 124))
    assert design.bounds.b == pytest.approx(4 / (6 * (3 + 3)))
    assert design.bounds.c == pytest.approx(4 / (0.3 * 121))
    assert design.bounds.d == pytest.approx(4 / (6 * 124))
    np.testing.assert_allclose(design.transform, [[118, -121], [0, 2]])
    np.testing.assert_allclose(design.gain @ design.transform, [design.k1, design.k2])
    assert design.k2 - design.k1 == pytest.approx(0.9 * design.bounds.d)


def test_paper_inequalities_are_exact_and_can_fail():
    design = design_gain(EXAMPLE_2)
    assert all(design.inequalities().values())
    too_large_k1 = paper_inequalities(
        EXAMPLE_2, design.mu1, design.mu2, design.bounds.a, design.k2
    )
    assert not too_large_k1["ineq:main1 (a > k1 > 0)"]
    spread_too_wide = paper_inequalities(
        EXAMPLE_2, design.mu1, design.mu2, design.k1, design.k1 + design.bounds.d
    )
    assert not spread_too_wide["ineq:main3 (d > k2 - k1 > 0)"]


def test_algorithm_1_can_leave_its_bounds_and_lemma_1_repairs_it():
    """Design for hmax = 6, lambda in [1, 3]: a + 0.9 d < c, so Algorithm 1's k1 exceeds a."""
    region = Region(6.0, 1.0, 3.0)
    design = design_gain(region)
    b = design.bounds
    assert b.a + 0.9 * b.d < b.c  # computed from the bounds, independent of the design's k1
    printed_k1 = (min(b.a, b.b - 0.9 * b.d) + max(0.0, b.c - 0.9 * b.d)) / 2
    assert not paper_inequalities(
        region, design.mu1, design.mu2, printed_k1, printed_k1 + 0.9 * b.d
    )["ineq:main1 (a > k1 > 0)"]
    assert design.method == "Lemma 1"
    assert all(design.inequalities().values())
    assert design_gain(EXAMPLE_1).method == design_gain(EXAMPLE_2).method == "Algorithm 1"


def test_corollary_2_consistency():
    assert consistency_holds(EXAMPLE_1, 1.5, 119.5)
    # (mu1 + mu2) / (2 hmax) must exceed lambda_N / lambda_2 = 20: mu2 = 100 gives 101.5 / 6 < 20.
    assert not consistency_holds(EXAMPLE_1, 1.5, 100.0)


@pytest.mark.parametrize("args, fragment", [
    ((0.0, 1.0, 2.0), "hmax must be > 0"),
    ((-1.0, 1.0, 2.0), "hmax must be > 0"),
    ((1.0, 0.0, 2.0), "lambda_min must be > 0"),
    ((1.0, 3.0, 2.0), "lambda_min must be <= lambda_max"),
    ((float("nan"), 1.0, 2.0), "hmax must be finite"),
    ((1.0, 1.0, float("inf")), "lambda_max must be finite"),
    ((1.0, "1", 2.0), "lambda_min must be a number"),
])
def test_impossible_regions_are_refused_with_the_condition(args, fragment):
    with pytest.raises(InputError, match=fragment):
        Region(*args)


regions = st.builds(
    lambda hmax, lmin, ratio: Region(hmax, lmin, lmin * ratio),
    st.floats(0.01, 10.0), st.floats(0.01, 100.0), st.floats(1.0, 100.0),
)


# A hang guard, not a speed target: 40 dense certificates took 270 s on a loaded machine.
@pytest.mark.timeout(900)
@settings(max_examples=examples(40))
@given(regions)
def test_designed_gain_is_certified_over_random_regions(region):
    design = design_gain(region)
    assert all(design.inequalities().values())
    certificate = certify(design.gain, design.transform, region)
    assert certificate.certified
    assert certificate.sigma_max < 1.0
    assert certificate.small_h_slope < 0.0
    assert certificate.certified_rate > 0.0


@settings(max_examples=examples(40))
@given(regions, st.floats(1e-6, 1.0), st.floats(0.0, 1.0))
def test_gershgorin_bound_of_the_proof_holds_pointwise(region, h_fraction, lambda_fraction):
    """The paper's route: the four row/column sums of T^-1 S T are < 1, and bound sigma_max."""
    design = design_gain(region)
    h = h_fraction * region.hmax
    lam = region.lambda_min + lambda_fraction * (region.lambda_max - region.lambda_min)
    s = (
        np.linalg.inv(design.transform)
        @ (np.array([[1, h], [0, 1]]) - lam * np.array([[h * h / 2], [h]]) @ design.gain[None, :])
        @ design.transform
    )
    sums = [
        abs(s[0, 0]) + abs(s[0, 1]),
        abs(s[0, 0]) + abs(s[1, 0]),
        abs(s[1, 1]) + abs(s[0, 1]),
        abs(s[1, 1]) + abs(s[1, 0]),
    ]
    assert max(sums) < 1.0
    assert sigma_max(h, lam, design.gain, design.transform) <= max(sums) + 1e-12


def test_lambda_endpoints_give_the_worst_case_on_a_dense_grid():
    """sigma_max is convex in lambda, so the two endpoints must dominate every interior lambda."""
    for region in (EXAMPLE_1, EXAMPLE_2):
        design = design_gain(region)
        hs, _, values = heatmap(design.gain, design.transform, region, 150, 150)
        endpoints = contraction_factor(hs, region, design.gain, design.transform)
        assert np.all(values.max(axis=0) <= endpoints + 1e-12)


def test_small_h_slope_matches_the_numerical_derivative():
    design = design_gain(EXAMPLE_1)
    h = 1e-7
    numerical = (contraction_factor(h, EXAMPLE_1, design.gain, design.transform) - 1.0) / h
    assert numerical == pytest.approx(
        small_h_slope(EXAMPLE_1, design.gain, design.transform), rel=1e-3
    )


def test_certificate_rejects_gains_that_do_not_contract():
    design = design_gain(EXAMPLE_2)
    aggressive = certify(np.array([0.1, 0.032]), design.transform, EXAMPLE_2)
    assert not aggressive.certified and aggressive.sigma_max > 1
    # Ten times the design contracts for small h but not up to hmax.
    tenfold = certify(10 * design.gain, design.transform, EXAMPLE_2)
    assert not tenfold.certified
    assert contraction_factor(EXAMPLE_2.hmax, EXAMPLE_2, 10 * design.gain, design.transform) > 1.0
    # A gain with no velocity feedback cannot make the double integrator contract near h = 0.
    assert not certify(np.array([design.gain[0], 0.0]), design.transform, EXAMPLE_2).certified


def test_certified_rate_bounds_the_per_sample_factor():
    design = design_gain(EXAMPLE_2)
    certificate = certify(design.gain, design.transform, EXAMPLE_2)
    hs = np.linspace(1e-4, 1.0, 997)
    rho = contraction_factor(hs, EXAMPLE_2, design.gain, design.transform)
    assert np.all(rho <= np.exp(-certificate.certified_rate * hs) * (1 + 1e-12))
    assert certificate.certified_rate > 0.0


@pytest.mark.filterwarnings("error")
def test_a_gain_whose_closed_loop_overflows_float64_is_not_certified():
    """S(h, lambda) = F - lambda G K beyond float64: sigma_max is more than any float, never 1."""
    design = design_gain(EXAMPLE_2)
    huge = certify(np.array([1e308, 1e308]), design.transform, EXAMPLE_2)
    assert not huge.certified and huge.sigma_max == np.inf and huge.certified_rate == 0.0
    assert small_h_slope(EXAMPLE_2, np.array([1e308, 1e308]), design.transform) > 0
