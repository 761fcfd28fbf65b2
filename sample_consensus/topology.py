"""
Balanced (symmetric) topologies: validation against the region, random generation, files.

A topology is its weighted adjacency matrix W (agents x agents). The paper's guarantee needs W
symmetric, nonnegative, without self-loops, connected, and every nonzero Laplacian eigenvalue
in [lambda_min, lambda_max].
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from .design import Region
from .errors import InputError
from .yamlfile import read_yaml

#: Relative slack for eigenvalues computed in floating point against the closed region.
SPECTRUM_TOLERANCE = 1e-9


def laplacian(weights: np.ndarray) -> np.ndarray:
    """L = D - W, for one matrix or a stack (..., N, N)."""
    n = weights.shape[-1]
    result = -weights
    result.reshape(*weights.shape[:-2], n * n)[..., :: n + 1] += weights.sum(axis=-1)
    return result


def nonzero_spectrum(weights: np.ndarray) -> np.ndarray:
    """Laplacian eigenvalues lambda_2 <= ... <= lambda_N (the zero eigenvalue dropped)."""
    return np.linalg.eigvalsh(laplacian(weights))[..., 1:]


def _matrix(weights, name: str) -> np.ndarray:
    try:
        return np.asarray(weights, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: weights must be a matrix of numbers") from None


def validate_topology(weights, region: Region, name: str = "topology") -> np.ndarray:
    """Return the nonzero spectrum of a valid topology, or raise InputError naming the check."""
    w = _matrix(weights, name)
    if w.ndim != 2 or w.shape[0] != w.shape[1]:
        raise InputError(f"{name}: weights must be a square matrix (got shape {w.shape})")
    if w.shape[0] < 2:
        raise InputError(f"{name}: a team needs at least 2 agents (got {w.shape[0]})")
    if not np.all(np.isfinite(w)):
        raise InputError(f"{name}: weights must be finite (found {w[~np.isfinite(w)][0]})")
    if w.min() < 0:   # first: between nonnegative weights w - w.T cannot overflow
        i, j = np.unravel_index(np.argmin(w), w.shape)
        raise InputError(f"{name}: weights must be nonnegative; w[{i}][{j}]={w[i, j]}")
    asymmetry = np.abs(w - w.T).max()
    if asymmetry > 1e-12 * max(1.0, w.max()):
        i, j = np.unravel_index(np.argmax(np.abs(w - w.T)), w.shape)
        raise InputError(
            f"{name}: weights must be symmetric (balanced graph); w[{i}][{j}]={w[i, j]} but "
            f"w[{j}][{i}]={w[j, i]}"
        )
    if np.any(np.diag(w) != 0):
        i = int(np.flatnonzero(np.diag(w))[0])
        raise InputError(
            f"{name}: weights must have a zero diagonal (no self-loops); w[{i}][{i}]={w[i, i]}"
        )
    _check_degrees(w, region, name)
    spectrum = nonzero_spectrum(w)
    scale = max(1.0, region.lambda_max)
    if spectrum[0] <= SPECTRUM_TOLERANCE * scale:
        raise InputError(f"{name}: graph must be connected (lambda_2 = {spectrum[0]:.3g})")
    if spectrum[0] < region.lambda_min * (1 - SPECTRUM_TOLERANCE):
        raise InputError(
            f"{name}: lambda_2 = {spectrum[0]:.6g} is below lambda_min = {region.lambda_min} "
            f"by {region.lambda_min - spectrum[0]:.3g}"
        )
    if spectrum[-1] > region.lambda_max * (1 + SPECTRUM_TOLERANCE):
        raise InputError(
            f"{name}: lambda_N = {spectrum[-1]:.6g} is above lambda_max = {region.lambda_max} "
            f"by {spectrum[-1] - region.lambda_max:.3g}"
        )
    return spectrum


def _check_degrees(w: np.ndarray, region: Region, name: str) -> None:
    """
    Refuse a degree above lambda_max before any eigenvalue is computed.

    lambda_N is at least every degree (the Rayleigh quotient of e_i is L_ii), and a degree at
    least each of its weights: a weight this large would make the Laplacian overflow, and
    eigvalsh then fails to converge instead of naming the check.
    """
    limit = region.lambda_max * (1 + SPECTRUM_TOLERANCE)
    if w.max() > limit:
        i, j = np.unravel_index(np.argmax(w), w.shape)
        raise InputError(f"{name}: weight w[{i}][{j}] = {w[i, j]:.6g} is above lambda_max = "
                         f"{region.lambda_max}, and lambda_N is at least every weight")
    degrees = w.sum(axis=1)
    if degrees.max() > limit:
        i = int(np.argmax(degrees))
        raise InputError(f"{name}: agent {i}'s degree {degrees[i]:.6g} is above lambda_max = "
                         f"{region.lambda_max}, and lambda_N is at least every degree")


def active_agents(weights: np.ndarray) -> np.ndarray:
    """Return the agents with at least one edge; an agent dropped from the team has none."""
    return np.flatnonzero((np.asarray(weights) > 0).any(axis=1))


def validate_team_topology(weights, region: Region, name: str = "topology") -> np.ndarray:
    """Validate a topology on the agents still in the team (a dropped one's row and column: 0)."""
    w = _matrix(weights, name)
    if w.ndim == 2 and w.shape[0] == w.shape[1] and np.all(np.isfinite(w)) and w.min() >= 0:
        active = active_agents(w)
        if 2 <= active.size < w.shape[0]:
            return validate_topology(w[np.ix_(active, active)], region, name)
    return validate_topology(w, region, name)


def random_topologies(rng: np.random.Generator, count: int, agents: int, region: Region,
                      max_attempts: int = 50) -> np.ndarray:
    """
    ``count`` random balanced topologies whose nonzero spectrum lies in the region.

    Each is an Erdos-Renyi graph with weights uniform in [0.5, 1.5], scaled by a factor drawn
    log-uniformly from the interval that puts its spectrum inside [lambda_min, lambda_max].
    Graphs whose eigenvalue spread exceeds the region's are redrawn denser; the loop is bounded.
    """
    ratio_allowed = region.lambda_max / region.lambda_min
    spread = 0.5 if ratio_allowed > 3.0 else 0.1 * min(1.0, ratio_allowed - 1.0)
    rows, cols = np.triu_indices(agents, 1)
    out = np.zeros((count, agents, agents))
    pending = np.arange(count)
    density = np.full(count, 0.5 if agents > 4 else 1.0)
    for _ in range(max_attempts):
        if pending.size == 0:
            return out
        # One uniform draw per edge decides both presence (u < p) and weight (u / p is uniform).
        u = rng.random((pending.size, rows.size)) / density[pending, None]
        edge_weights = np.where(u < 1.0, (1.0 - spread) + (2.0 * spread) * u, 0.0)
        w = np.zeros((pending.size, agents, agents))
        w[:, rows, cols] = edge_weights
        w[:, cols, rows] = edge_weights
        spectrum = nonzero_spectrum(w)
        low, high = spectrum[:, 0], spectrum[:, -1]
        with np.errstate(divide="ignore", invalid="ignore"):
            scale_min = region.lambda_min / low
            scale_max = region.lambda_max / high
        fits = (low > 1e-9) & (scale_min <= scale_max)
        log_min, log_max = np.log(scale_min[fits]), np.log(scale_max[fits])
        scale = np.exp(log_min + (log_max - log_min) * rng.random(log_min.size))
        out[pending[fits]] = (w if fits.all() else w[fits]) * scale[:, None, None]
        density[pending[~fits]] = np.minimum(1.0, density[pending[~fits]] + 0.15)
        pending = pending[~fits]
    if pending.size:
        raise InputError(
            f"could not draw a connected {agents}-agent topology with lambda_max/lambda_min <= "
            f"{ratio_allowed:.3g} "
            f"in {max_attempts} attempts; widen the lambda range or give topologies in a file"
        )
    return out


def load_topology_file(path: str | Path, agents: int, region: Region) -> np.ndarray:
    """Read ``topologies: [matrix, ...]`` from a YAML file and validate each one."""
    path = Path(path)
    document = read_yaml(path, "topology_file")
    if (
        not isinstance(document, dict)
        or not isinstance(document.get("topologies"), list)
        or not document["topologies"]
    ):
        raise InputError(
            f"topology_file: {path} must hold a non-empty list under the key 'topologies'"
        )
    matrices = []
    for index, matrix in enumerate(document["topologies"]):
        name = f"topology_file {path.name}, topology {index}"
        if not isinstance(matrix, list) or not all(isinstance(row, list) for row in matrix):
            raise InputError(f"{name}: must be a list of rows")
        if len(matrix) != agents or any(len(row) != agents for row in matrix):
            raise InputError(f"{name}: must be {agents}x{agents} for {agents} agents")
        if not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for row in matrix for v in row
        ):
            raise InputError(f"{name}: every weight must be a number")
        validate_topology(matrix, region, name)
        matrices.append(np.asarray(matrix, dtype=float))
    return np.stack(matrices)
