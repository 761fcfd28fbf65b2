"""Balanced topology validation, generation and files."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import examples
from sample_consensus.design import Region
from sample_consensus.errors import InputError
from sample_consensus.topology import (
    load_topology_file,
    nonzero_spectrum,
    random_topologies,
    validate_team_topology,
    validate_topology,
)

REGION = Region(1.0, 0.3, 6.0)
# lambda = 2, 2, 4
RING = np.array([[0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]], dtype=float)


def test_valid_ring_returns_its_spectrum():
    np.testing.assert_allclose(validate_topology(RING, REGION), [2, 2, 4])


def _with(matrix, i, j, value, symmetric=True):
    m = matrix.copy()
    m[i, j] = value
    if symmetric:
        m[j, i] = value
    return m


@pytest.mark.parametrize("matrix, fragment", [
    (np.ones((2, 3)), "square"),
    (np.zeros((1, 1)), "at least 2 agents"),
    (_with(RING, 0, 1, 2.0, symmetric=False), "symmetric"),
    (_with(RING, 0, 2, -0.5), "nonnegative"),
    (_with(RING, 1, 1, 1.0), "zero diagonal"),
    (_with(RING, 0, 1, np.nan), "finite"),
    (np.array([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]], float), "connected"),
    (0.1 * RING, "below lambda_min"),
    (2.0 * RING, "above lambda_max"),
    ([["a", 1], [1, 0]], "matrix of numbers"),
])
def test_each_failed_check_is_named(matrix, fragment):
    with pytest.raises(InputError, match=fragment):
        validate_topology(matrix, REGION)


def test_out_of_region_error_says_by_how_much():
    with pytest.raises(InputError, match=r"lambda_N = 8 is above lambda_max = 6.0 by 2"):
        validate_topology(2.0 * RING, REGION)


LARGEST = np.finfo(float).max


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("validate", [validate_topology, validate_team_topology])
@pytest.mark.parametrize("matrix", [
    1e308 * RING,                              # degree 2e308: the Laplacian overflows
    LARGEST * (np.ones((3, 3)) - np.eye(3)),   # eigvalsh did not converge here
    _with(np.ones((3, 3)) - np.eye(3), 0, 1, LARGEST),
])
def test_weights_whose_laplacian_overflows_are_outside_the_region(matrix, validate):
    """lambda_N is at least every degree, and each degree at least each of its weights."""
    with pytest.raises(InputError, match="above lambda_max"):
        validate(matrix, REGION)


@pytest.mark.filterwarnings("error")
def test_a_huge_asymmetric_weight_is_named_without_overflow():
    with pytest.raises(InputError, match="nonnegative|symmetric"):
        validate_topology([[0.0, LARGEST], [-LARGEST, 0.0]], REGION)


@settings(max_examples=examples(30))
@given(st.integers(2, 40), st.floats(0.05, 20.0), st.floats(1.5, 50.0), st.integers(0, 2**32))
def test_random_topologies_lie_in_the_region(agents, lambda_min, ratio, seed):
    region = Region(0.5, lambda_min, lambda_min * ratio)
    stack = random_topologies(np.random.default_rng(seed), 5, agents, region)
    for w in stack:
        validate_topology(w, region)  # raises if any property is violated
    spectrum = nonzero_spectrum(stack)
    assert np.all(spectrum >= region.lambda_min * (1 - 1e-9))
    assert np.all(spectrum <= region.lambda_max * (1 + 1e-9))


def test_impossible_spread_is_refused_not_looped_forever():
    # Equal lambda bounds need a complete graph with equal weights, which ER with jitter never is.
    with pytest.raises(InputError, match="could not draw"):
        random_topologies(np.random.default_rng(0), 1, 30, Region(1.0, 2.0, 2.0), max_attempts=5)


def test_topology_file_is_loaded_and_checked(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text("topologies:\n  - [[0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]]\n")
    np.testing.assert_array_equal(load_topology_file(good, 4, REGION)[0], RING)
    with pytest.raises(InputError, match="must be 3x3"):
        load_topology_file(good, 3, REGION)
    asym = tmp_path / "asym.yaml"
    asym.write_text("topologies:\n  - [[0, 1], [2, 0]]\n")
    with pytest.raises(InputError, match="topology 0: weights must be symmetric"):
        load_topology_file(asym, 2, REGION)
    with pytest.raises(InputError, match="cannot read"):
        load_topology_file(tmp_path / "missing.yaml", 2, REGION)
    empty = tmp_path / "empty.yaml"
    empty.write_text("other: 1\n")
    with pytest.raises(InputError, match="non-empty list under the key 'topologies'"):
        load_topology_file(empty, 2, REGION)
