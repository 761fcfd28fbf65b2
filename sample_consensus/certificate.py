"""
The contraction certificate of Theorem 2 for a gain K and a transformation T.

rho(h) = max over lambda in [lambda_min, lambda_max] of sigma_max(T^-1 S(h, lambda) T), with
S(h, lambda) = F(h) - lambda G(h) K. S is affine in lambda and the spectral norm is convex, so the
maximum over lambda is attained at an endpoint: rho(h) needs only the two endpoints, exactly.
The interval in h is open and S(0, lambda) = I, so rho(h) -> 1 as h -> 0 for every gain; near zero
sigma_max = 1 + h * mu + O(h^2), with mu the logarithmic norm of T^-1 (A - lambda B K) T, and the
certificate requires mu < 0 at both endpoints (the small-h limit, handled analytically).
Between grid points the check is sampled, not proven: the grid is refined around the local
maxima of rho, where it is most likely to reach 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .design import Region
from .dynamics import DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B, zoh


def transformed_closed_loop(h, lam, gain, transform, a=DOUBLE_INTEGRATOR_A, b=DOUBLE_INTEGRATOR_B):
    """T^-1 S(h, lambda) T for arrays h and lambda (broadcast against each other)."""
    h, lam = np.broadcast_arrays(np.asarray(h, float), np.asarray(lam, float))
    f, g = zoh(a, b, h)
    gain = np.atleast_2d(np.asarray(gain, float))
    s = f - lam[..., None, None] * (g @ gain)
    t_inv = np.linalg.inv(transform)
    return t_inv @ s @ transform


def spectral_norms(matrices: np.ndarray) -> np.ndarray:
    """
    sigma_max of each matrix of a stack; inf where float64 overflowed.

    An entry beyond float64 bounds sigma_max from below by more than any float: no certificate
    there, and the SVD of such a matrix would not converge.
    """
    finite = np.isfinite(matrices).all(axis=(-2, -1))
    norms = np.full(finite.shape, np.inf)
    norms[finite] = np.linalg.norm(matrices[finite], ord=2, axis=(-2, -1))
    return norms


def sigma_max(h, lam, gain, transform, a=DOUBLE_INTEGRATOR_A, b=DOUBLE_INTEGRATOR_B) -> np.ndarray:
    """Largest singular value of T^-1 S(h, lambda) T on a grid of (h, lambda)."""
    with np.errstate(over="ignore", invalid="ignore"):    # an overflow is a norm of inf
        return spectral_norms(transformed_closed_loop(h, lam, gain, transform, a, b))


def contraction_factor(
    h, region: Region, gain, transform, a=DOUBLE_INTEGRATOR_A, b=DOUBLE_INTEGRATOR_B
):
    """rho(h): the worst sigma_max over the lambda interval, from its two endpoints (convexity)."""
    h = np.asarray(h, float)
    ends = np.array([region.lambda_min, region.lambda_max])
    return sigma_max(h[..., None], ends, gain, transform, a, b).max(axis=-1)


def small_h_slope(
    region: Region, gain, transform, a=DOUBLE_INTEGRATOR_A, b=DOUBLE_INTEGRATOR_B
) -> float:
    """Return max over lambda of the log norm of T^-1 (A - lambda B K) T (d sigma/dh at 0+)."""
    t_inv = np.linalg.inv(transform)
    gain = np.atleast_2d(np.asarray(gain, float))
    slopes = []
    for lam in (region.lambda_min, region.lambda_max):
        with np.errstate(over="ignore", invalid="ignore"):
            m = t_inv @ (a - lam * b @ gain) @ transform
            symmetric = (m + m.T) / 2.0
        finite = np.isfinite(symmetric).all()
        slopes.append(np.linalg.eigvalsh(symmetric).max() if finite else np.inf)
    return float(max(slopes))


@dataclass(frozen=True)
class Certificate:
    """What the grid check found, and its verdict."""

    certified: bool
    sigma_max: float          # largest rho(h) found on the grid, which starts at h_min
    worst_h: float            # where it was found
    worst_lambda: float
    sigma_max_at_hmax: float
    small_h_slope: float | None  # must be < 0 if h reaches 0 (h_min = 0), else None
    certified_rate: float     # alpha: V(t_k) <= exp(-alpha t_k) V(0), per second
    grid_start: float         # the first h checked
    grid_points: int
    input_delay: float = 0.0  # tau_max of the region, s (delay.py)
    h_min: float = 0.0        # shortest sampling interval of the region, s
    worst_tau: float = 0.0    # the delay at the worst point found

    def as_dict(self) -> dict:
        return {key: getattr(self, key) for key in self.__dataclass_fields__}


def h_grid(hmax: float, points: int = 400) -> np.ndarray:
    """Geometric near 0, where rho approaches 1, and uniform up to hmax itself (the closure)."""
    geometric = np.geomspace(hmax * 1e-6, hmax, points // 2)
    uniform = np.linspace(hmax / points, hmax, points)
    return np.unique(np.concatenate([geometric, uniform]))


def refine_around_peaks(grid: np.ndarray, rho, rounds: int = 3, peaks: int = 8, points: int = 64):
    """Densify the grid around the largest local maxima of rho and at hmax (nearest to 1)."""
    values = rho(grid)
    for _ in range(rounds):
        interior = np.flatnonzero((values[1:-1] >= values[:-2]) & (values[1:-1] >= values[2:])) + 1
        candidates = np.concatenate([interior, [len(grid) - 1]])
        top = candidates[np.argsort(values[candidates])[::-1][:peaks]]
        dense = [
            np.linspace(grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)], points) for i in top
        ]
        grid = np.unique(np.concatenate([grid, *dense]))
        values = rho(grid)
    return grid, values


def certify(gain, transform, region: Region, a=DOUBLE_INTEGRATOR_A, b=DOUBLE_INTEGRATOR_B,
            points: int = 400, h_min: float = 0.0) -> Certificate:
    """
    Check sigma_max(T^-1 S(h, lambda) T) < 1 for h in (0, hmax], lambda in the region.

    With h_min > 0 the intervals are [h_min, hmax] instead, and the small-h limit is not needed.
    """
    def rho(grid):
        return contraction_factor(grid, region, gain, transform, a, b)

    grid = h_grid(region.hmax, points)
    if h_min > 0:
        grid = np.unique(np.concatenate([[h_min], grid[grid > h_min]]))
    grid, values = refine_around_peaks(grid, rho)
    worst = int(np.argmax(values))
    ends = np.array([region.lambda_min, region.lambda_max])
    worst_lambda = float(ends[np.argmax(sigma_max(grid[worst], ends, gain, transform, a, b))])
    slope = small_h_slope(region, gain, transform, a, b)
    with np.errstate(divide="ignore"):
        rates = -np.log(values) / grid
    slope_needed = h_min == 0
    rate = float(min(rates.min(), -slope) if slope_needed else rates.min())
    certified = bool(values.max() < 1.0 and (slope < 0.0 or not slope_needed))
    return Certificate(
        certified=certified,
        sigma_max=float(values[worst]),
        worst_h=float(grid[worst]),
        worst_lambda=worst_lambda,
        sigma_max_at_hmax=float(values[-1]),
        small_h_slope=slope if slope_needed else None,
        certified_rate=rate if certified else 0.0,
        grid_start=float(grid[0]),
        grid_points=int(grid.size),
        h_min=float(h_min),
    )


def heatmap(gain, transform, region: Region, h_points: int = 200, lambda_points: int = 200,
            a=DOUBLE_INTEGRATOR_A, b=DOUBLE_INTEGRATOR_B):
    """sigma_max on a (lambda, h) grid over the whole region, for the figure."""
    hs = np.linspace(region.hmax / h_points, region.hmax, h_points)
    lams = np.linspace(region.lambda_min, region.lambda_max, lambda_points)
    return hs, lams, sigma_max(hs[None, :], lams[:, None], gain, transform, a, b)
