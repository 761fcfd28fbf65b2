"""
A proof, not a sample: sigma_max(T^-1 S(h, lambda) T) < 1 on all of (0, hmax].

For the double integrator.

For the double integrator S(h, lambda) = [[1 - lambda kp h^2/2, h - lambda kv h^2/2],
[-lambda kp h, 1 - lambda kv h]] is polynomial in h, so with M = T^-1 S T and N = I - M^T M,
sigma_max(M) < 1  <=>  N > 0  <=>  trace N > 0 and det N > 0 (N is 2 x 2 symmetric).
Both are polynomials in h that vanish at h = 0 (M(0) = I); divided by the power of h they share,
each must be positive on [0, hmax]: positive at 0, and without a real root in (0, hmax], which a
Sturm sequence counts exactly. Every float given (K, T, the region) is taken as the rational
number it stores and all arithmetic is in fractions, so the verdict has no rounding error.
The maximum over lambda is at an endpoint (sigma_max is convex in lambda), so the two endpoints
prove the whole interval. What is proven: the statement for these exact parameter values; what
is not: anything about gains rounded differently, or about dynamics other than the double
integrator.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from itertools import pairwise

import numpy as np

from .design import Region

Poly = list  # coefficients, lowest degree first, Fractions


def _trim(p: Poly) -> Poly:
    p = list(p)
    while p and p[-1] == 0:
        p.pop()
    return p


def _add(p: Poly, q: Poly) -> Poly:
    n = max(len(p), len(q))
    return _trim([(p[i] if i < len(p) else 0) + (q[i] if i < len(q) else 0) for i in range(n)])


def _scale(p: Poly, c) -> Poly:
    return _trim([c * v for v in p])


def _mul(p: Poly, q: Poly) -> Poly:
    if not p or not q:
        return []
    out = [Fraction(0)] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for j, b in enumerate(q):
            out[i + j] += a * b
    return _trim(out)


def _eval(p: Poly, x) -> Fraction:
    value = Fraction(0)
    for c in reversed(p):
        value = value * x + c
    return value


def _remainder(p: Poly, q: Poly) -> Poly:
    p = list(p)
    while len(p) >= len(q) and p:
        factor = p[-1] / q[-1]
        shift = len(p) - len(q)
        for i, c in enumerate(q):
            p[shift + i] -= factor * c
        p = _trim(p)
    return p


def _derivative(p: Poly) -> Poly:
    return _trim([i * c for i, c in enumerate(p)][1:])


def _sign_changes(values) -> int:
    signs = [v > 0 for v in values if v != 0]
    return sum(1 for a, b in pairwise(signs) if a != b)


def roots_in(p: Poly, low: Fraction, high: Fraction) -> int:
    """Distinct real roots of p in (low, high], by Sturm's theorem."""
    sequence = [p, _derivative(p)]
    while sequence[-1] and len(sequence[-1]) > 1:
        remainder = _remainder(sequence[-2], sequence[-1])
        if not remainder:
            break
        sequence.append(_scale(remainder, -1))
    return _sign_changes(_eval(s, low) for s in sequence) - _sign_changes(
        _eval(s, high) for s in sequence
    )


def _positive_on(p: Poly, hmax: Fraction) -> bool:
    """Prove p > 0 on (0, hmax] given p(h) = h^r q(h): q(0) > 0 and no root of q in (0, hmax]."""
    p = _trim(p)
    if not p:
        return False
    while p[0] == 0:
        p = p[1:]
    return p[0] > 0 and roots_in(p, Fraction(0), hmax) == 0


def _matmul(left, right):
    """Product of 2 x 2 matrices of polynomials."""
    return [
        [_add(_mul(left[i][0], right[0][j]), _mul(left[i][1], right[1][j])) for j in range(2)]
        for i in range(2)
    ]


def _constant(matrix):
    return [[[matrix[i][j]] if matrix[i][j] else [] for j in range(2)] for i in range(2)]


@dataclass(frozen=True)
class RigorousResult:
    certified: bool
    failures: tuple  # (lambda, "trace" | "det") that are not positive on (0, hmax]


def prove_contraction(gain, transform, region: Region) -> RigorousResult:
    """Check exactly sigma_max(T^-1 S(h, lambda) T) < 1 for h in (0, hmax], lambda in region."""
    kp, kv = (Fraction(float(v)) for v in np.ravel(gain))
    t = [[Fraction(float(transform[i][j])) for j in range(2)] for i in range(2)]
    det_t = t[0][0] * t[1][1] - t[0][1] * t[1][0]
    if det_t == 0:
        return RigorousResult(False, (("T", "singular"),))
    t_inv = [[t[1][1] / det_t, -t[0][1] / det_t], [-t[1][0] / det_t, t[0][0] / det_t]]
    hmax = Fraction(region.hmax)
    failures = []
    for lam in (Fraction(region.lambda_min), Fraction(region.lambda_max)):
        s = [[[Fraction(1), 0, -lam * kp / 2], [0, Fraction(1), -lam * kv / 2]],
             [[0, -lam * kp], [Fraction(1), -lam * kv]]]
        s = [[_trim(entry) for entry in row] for row in s]

        m = _matmul(_matmul(_constant(t_inv), s), _constant(t))
        mt_m = [
            [_add(_mul(m[0][i], m[0][j]), _mul(m[1][i], m[1][j])) for j in range(2)]
            for i in range(2)
        ]
        n = [
            [_add([Fraction(int(i == j))], _scale(mt_m[i][j], -1)) for j in range(2)]
            for i in range(2)
        ]
        trace = _add(n[0][0], n[1][1])
        det = _add(_mul(n[0][0], n[1][1]), _scale(_mul(n[0][1], n[1][0]), -1))
        for name, poly in (("trace", trace), ("det", det)):
            if not _positive_on(poly, hmax):
                failures.append((float(lam), name))
    return RigorousResult(not failures, tuple(failures))
