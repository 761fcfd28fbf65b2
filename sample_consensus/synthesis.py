"""
Gain synthesis: K and T (through Q = T T^T) that maximise the certified rate.

sigma_max(T^-1 S T) <= rho  <=>  (S Q)^T Q^-1 (S Q) <= rho^2 Q  <=>
    [[rho^2 Q, (F Q - lambda G Y)^T], [F Q - lambda G Y, Q]] >= 0      with Y = K Q,
an LMI in (Q, Y) for fixed rho. Affine in lambda, so the two endpoints of [lambda_min,
lambda_max] are exact; h runs over a grid of (0, hmax] with rho = exp(-alpha h), and the
h -> 0 limit is the Lyapunov LMI (A - lambda B K) Q + Q (A - lambda B K)^T <= -2 alpha Q.
The largest feasible alpha is found by bisection (each step one SDP, solved by Clarabel), and
the result is then verified independently by the certificate on a much denser grid.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .certificate import Certificate, certify, h_grid
from .design import Region
from .dynamics import DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B, zoh
from .errors import InputError, optional


def largest_rate(feasible, iterations: int):
    """
    Bisection on the rate: None if even alpha = 0 fails, else the largest feasible alpha found.

    Rates span decades (0.002 /s for the paper's Example 1), so the bracket is found by factors
    of 4 from 1 /s before the bisection refines it: relative, not absolute, resolution.
    """
    best = feasible(0.0)
    if best is None:
        return None
    low, high = 0.0, 1.0
    found = feasible(high)
    while found is not None and high < 1e6:
        low, best = high, found
        high *= 4.0
        found = feasible(high)
    while low == 0.0 and high > 1e-9:
        found = feasible(high / 4.0)
        if found is not None:
            low, best = high / 4.0, found
        else:
            high /= 4.0
    for _ in range(iterations):
        mid = 0.5 * (low + high)
        found = feasible(mid)
        if found is None:
            high = mid
        else:
            low, best = mid, found
    return low, best


@dataclass(frozen=True)
class Synthesis:
    gain: np.ndarray          # K (m x n)
    transform: np.ndarray     # T (n x n), Q = T T^T
    design_rate: float        # the alpha the SDP certified on its grid
    verification: Certificate  # the independent dense-grid check
    grid_points: int

    @property
    def margin(self) -> float:
        """How far the dense check stays below 1 in the contraction factor, relative to rate."""
        return self.verification.certified_rate - self.design_rate


class RateProgram:
    """
    One SDP compiled once, solved for many rates alpha: rho^2 = exp(-2 alpha h) is a parameter.

    Each block (i, X) is the LMI [[rho_i^2 Q, X], [X^T, Q]] >= 0 at grid point h_i (with X = M Q
    it says M Q M^T <= rho_i^2 Q). ``limit(alpha)`` gives constraints in the rate itself (the
    h -> 0 limit); ``decision`` maps the solved variables to what the caller keeps. cvxpy
    compiles the problem once (DPP): compiling anew for each step of the bisection took over
    nine tenths of a synthesis.
    """

    def __init__(self, variables, q, blocks, hs, decision, solver: str, limit=None):
        import cvxpy as cp

        self._cp, self._decision, self._solver = cp, decision, solver
        self.hs = hs      # the grid of h: a program of parametrised blocks may be given another
        self._rho2 = cp.Parameter(hs.size, nonneg=True)
        self._alpha = cp.Parameter(nonneg=True)
        constraints = [v >> np.eye(v.shape[0]) for v in variables]
        for i, mq in blocks:
            block = cp.bmat([[self._rho2[i] * q, mq], [mq.T, q]])
            constraints.append(0.5 * (block + block.T) >> 0)
        if limit is not None:
            constraints += limit(self._alpha)
        self._problem = cp.Problem(cp.Minimize(sum(cp.trace(v) for v in variables)), constraints)

    def __call__(self, alpha: float):
        """Solve at rate alpha: the decision, or None if infeasible on the grid."""
        self._alpha.value = alpha
        self._rho2.value = np.exp(-2.0 * alpha * self.hs)
        try:
            with warnings.catch_warnings():
                # 'optimal_inaccurate' is judged by the dense check
                warnings.simplefilter("ignore")
                self._problem.solve(solver=self._solver)
        except self._cp.error.SolverError:
            return None
        if self._problem.status not in ("optimal", "optimal_inaccurate"):
            return None
        return self._decision()


def _synthesis_program(hs, region: Region, a, b, solver: str, small_h: bool) -> RateProgram:
    """sigma_max(T^-1 S T) <= exp(-alpha h) at both ends of lambda, in (Q, Y); and as h -> 0."""
    cp = optional("cvxpy", "synthesis")

    n, m = b.shape
    q = cp.Variable((n, n), symmetric=True)
    y = cp.Variable((m, n))
    f, g = zoh(a, b, hs)
    lams = (region.lambda_min, region.lambda_max)
    blocks = [(k, (f[k] @ q - lam * g[k] @ y).T) for lam in lams for k in range(hs.size)]

    def limit(alpha):
        """Return (A - lambda B K) Q + Q (A - lambda B K)^T <= -2 alpha Q at both lambdas."""
        if not small_h:
            return []
        constraints = []
        for lam in lams:
            closed = a @ q - lam * b @ y
            lyapunov = closed + closed.T + 2.0 * alpha * q
            constraints.append(0.5 * (lyapunov + lyapunov.T) << 0)
        return constraints

    return RateProgram([q], q, blocks, hs, lambda: (q.value, y.value), solver, limit)


def synthesize(region: Region, a=DOUBLE_INTEGRATOR_A, b=DOUBLE_INTEGRATOR_B, grid_points: int = 40,
               iterations: int = 14, solver: str = "CLARABEL", h_min: float = 0.0) -> Synthesis:
    """
    Bisection on alpha over SDPs in (Q, Y); K = Y Q^-1, T = chol(Q).

    With h_min > 0 the intervals are [h_min, hmax]: no small-h limit to impose.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    hs = h_grid(region.hmax, grid_points)
    hs = hs[hs >= region.hmax * 1e-3]
    if h_min > 0:
        hs = np.unique(np.concatenate([[h_min], hs[hs > h_min]]))
    feasible = _synthesis_program(hs, region, a, b, solver, small_h=h_min == 0)
    found = largest_rate(feasible, iterations)
    if found is None:
        raise InputError(
            f"no gain makes sigma_max(T^-1 S T) <= 1 on the grid for {region}: the region is too "
            "wide"
        )
    low, best = found
    # back off a little so the certificate holds strictly between the SDP's grid points
    alpha = 0.98 * low
    solution = feasible(alpha) or best
    q, y = solution
    q = 0.5 * (q + q.T)
    gain = y @ np.linalg.inv(q)
    transform = np.linalg.cholesky(q)
    verification = certify(gain, transform, region, a, b, points=4000, h_min=h_min)
    return Synthesis(gain, transform, alpha, verification, len(hs))
