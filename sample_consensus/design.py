"""
Algorithm 1 of the paper: explicit gain design for double integrators.

Given the longest sampling interval hmax and the interval [lambda_min, lambda_max] holding every
nonzero Laplacian eigenvalue, the paper picks the transformation T (through mu1 < mu2) and the
transformed gains k1, k2 inside the bounds a, b, c, d of inequalities (ineq:main1)-(ineq:main3);
the gain is K = [k1 k2] T^-1.  Nothing here imports ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from .errors import InputError


@dataclass(frozen=True)
class Region:
    """The certified region: h in (0, hmax) and lambda in [lambda_min, lambda_max]."""

    hmax: float
    lambda_min: float
    lambda_max: float

    def __post_init__(self) -> None:
        for name in ("hmax", "lambda_min", "lambda_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.floating, np.integer)
            ):
                raise InputError(f"{name} must be a number (got {value!r})")
            if not math.isfinite(value):
                raise InputError(f"{name} must be finite (got {value})")
        if self.hmax <= 0:
            raise InputError(f"hmax must be > 0 s (got {self.hmax})")
        if self.lambda_min <= 0:
            raise InputError(
                "lambda_min must be > 0: a connected graph has a positive lambda_2 (got "
                f"{self.lambda_min})"
            )
        if self.lambda_min > self.lambda_max:
            raise InputError(
                f"lambda_min must be <= lambda_max (got lambda_min={self.lambda_min} > "
                f"lambda_max={self.lambda_max})"
            )


def transformation(mu1: float, mu2: float) -> np.ndarray:
    """Return the paper's T = [[mu2 - mu1, -(mu2 + mu1)], [0, 2]], invertible for mu1 < mu2."""
    return np.array([[mu2 - mu1, -(mu2 + mu1)], [0.0, 2.0]])


@dataclass(frozen=True)
class Bounds:
    """Limits a, b, c, d of (ineq:main1)-(ineq:main3) as named in the proof of Corollary 2."""

    a: float
    b: float
    c: float
    d: float


def paper_bounds(region: Region, mu1: float, mu2: float) -> Bounds:
    """Return the bounds: a > k1 > 0,  b > k2 > c,  d > k2 - k1 > 0."""
    h, l2, ln = region.hmax, region.lambda_min, region.lambda_max
    return Bounds(
        a=2.0 * (mu2 - mu1) / (h * ln * (mu1 + mu2 + h)),
        b=4.0 / (ln * (h + max(h, 2.0 * mu1))),
        c=4.0 / (l2 * (mu1 + mu2)),
        d=4.0 / (ln * (mu1 + mu2 + h)),
    )


def consistency_holds(region: Region, mu1: float, mu2: float) -> bool:
    """
    Tell whether the inequalities have a solution (Corollary 2).

    They have iff (mu1+mu2)/(hmax+max(hmax,2 mu1)) > lambda_N/lambda_2.
    """
    h = region.hmax
    return (mu1 + mu2) / (h + max(h, 2.0 * mu1)) > region.lambda_max / region.lambda_min


def paper_inequalities(
    region: Region, mu1: float, mu2: float, k1: float, k2: float
) -> dict[str, bool]:
    """
    (ineq:main1)-(ineq:main3) evaluated in exact rational arithmetic on the given floats.

    Every float is converted to the rational number it stores, so the verdict has no rounding:
    it says whether these exact parameter values satisfy the paper's sufficient conditions.
    """
    h, l2, ln = (Fraction(v) for v in (region.hmax, region.lambda_min, region.lambda_max))
    m1, m2, q1, q2 = (Fraction(v) for v in (mu1, mu2, k1, k2))
    a = 2 * (m2 - m1) / (h * ln * (m1 + m2 + h))
    b = min(2 / (h * ln), 4 / (ln * (2 * m1 + h)))
    c = 4 / (l2 * (m1 + m2))
    d = 4 / (ln * (m1 + m2 + h))
    return {
        "0 < mu1 < mu2": 0 < m1 < m2,
        "ineq:main1 (a > k1 > 0)": a > q1 > 0,
        "ineq:main2 (b > k2 > c)": b > q2 > c,
        "ineq:main3 (d > k2 - k1 > 0)": d > q2 - q1 > 0,
    }


@dataclass(frozen=True)
class PaperDesign:
    """Every quantity Algorithm 1 computes, and the gain K = [k1 k2] T^-1."""

    region: Region
    mu1: float
    mu2: float
    bounds: Bounds
    k1: float
    k2: float
    transform: np.ndarray
    gain: np.ndarray
    method: str  # "Algorithm 1", or "Lemma 1" where Algorithm 1's k1 leaves the bounds

    def inequalities(self) -> dict[str, bool]:
        return paper_inequalities(self.region, self.mu1, self.mu2, self.k1, self.k2)


def design_gain(region: Region) -> PaperDesign:
    """
    Algorithm 1, step by step as printed in the paper.

    With Delta k = 0.9 d, Algorithm 1's k1 lies inside its bounds only if a + 0.9 d > c; some
    regions (hmax = 6, lambda in [1, 3], for one) break that although Corollary 2 holds. There the
    construction of Lemma 1's proof is used instead: Delta k and then k1 at the middle of their
    feasible intervals, so the design always satisfies (ineq:main1)-(ineq:main3).
    """
    mu1 = region.hmax / 2.0
    mu2 = -mu1 + 2.0 * region.hmax * region.lambda_max / region.lambda_min + 1.0
    if not consistency_holds(region, mu1, mu2):
        raise InputError(
            "Corollary 2 fails for Algorithm 1's mu1, mu2: "
            f"(mu1+mu2)/(hmax+max(hmax,2 mu1)) <= lambda_max/lambda_min for {region}"
        )
    bounds = paper_bounds(region, mu1, mu2)
    method = "Algorithm 1"
    delta_k = 0.9 * bounds.d
    k1 = (min(bounds.a, bounds.b - delta_k) + max(0.0, bounds.c - delta_k)) / 2.0
    if not all(paper_inequalities(region, mu1, mu2, k1, k1 + delta_k).values()):
        method = "Lemma 1"
        delta_k = (max(0.0, bounds.c - bounds.a) + min(bounds.d, bounds.b)) / 2.0
        k1 = (max(0.0, bounds.c - delta_k) + min(bounds.a, bounds.b - delta_k)) / 2.0
    k2 = k1 + delta_k
    transform = transformation(mu1, mu2)
    gain = np.array([k1, k2]) @ np.linalg.inv(transform)
    return PaperDesign(region, mu1, mu2, bounds, k1, k2, transform, gain, method)


def controller(region: Region, gain=()) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the gain in use and the transformation its certificate is taken in.

    With no gain given this is Algorithm 1's design; a given gain keeps Algorithm 1's T for the
    region, the coordinates the paper's certificate is stated in.
    """
    design = design_gain(region)
    if len(gain) == 0:
        return design.gain, design.transform
    return np.asarray(gain, dtype=float), design.transform
