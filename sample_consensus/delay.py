"""
Beyond the paper: the sampled consensus when each input starts tau_k after its sample.

A real agent needs its neighbours' states of t_k before it can apply u_k, so u_k acts from
t_k + tau_k and u_{k-1} is still held over [t_k, t_k + tau_k). Per modal component lambda of a
symmetric Laplacian, with z_k = [x_k; u_{k-1}] and Gamma(s) the ZOH input matrix,

    x_{k+1} = Phi(h) x_k + Phi(h - tau) Gamma(tau) u_{k-1} + Gamma(h - tau) u_k,
    u_k = -lambda K x_k,

and Phi(h - tau) Gamma(tau) = Gamma(h) - Gamma(h - tau). So z_{k+1} = M(h, tau, lambda) z_k with
M = [[Phi(h) - lambda Gamma(h - tau) K, Gamma(h) - Gamma(h - tau)], [-lambda K, 0]], affine in
lambda. The team's stacked z transforms to these components by the eigenvectors of L_k, whatever
L_{k-1} was (u_{k-1} is just part of the state), so V(z) = |T^-1 z| summed over components
contracts at every sample iff sigma_max(T^-1 M T) < 1 on the whole region, as in Theorem 2.
The region: h in [h_min, hmax], tau in [0, tau_max], h_min >= tau_max (an input is applied
before the next sample), lambda in [lambda_min, lambda_max]. tau_max = 0 is the paper's system:
u_{k-1} then never acts, and everything here hands over to certificate.py and synthesis.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .certificate import Certificate, certify, spectral_norms
from .design import Region
from .dynamics import DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B, zoh
from .errors import InputError, optional
from .synthesis import RateProgram, largest_rate


@dataclass(frozen=True)
class DelayRegion:
    """The paper's region with a bound on the input delay and the shortest sampling interval."""

    region: Region
    input_delay: float = 0.0   # tau_max, s
    h_min: float = 0.0         # s

    def __post_init__(self) -> None:
        for name in ("input_delay", "h_min"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value)):
                raise InputError(f"{name}: must be a finite number of seconds (got {value!r})")
            if value < 0:
                raise InputError(f"{name}: must be >= 0 s (got {value})")
        if self.h_min < self.input_delay:
            raise InputError(
                f"h_min: must be >= the input delay bound {self.input_delay} s, or a sample could "
                f"come before the previous input was applied (got {self.h_min})"
            )
        if self.h_min >= self.region.hmax:
            raise InputError(f"h_min: must be < hmax = {self.region.hmax} s (got {self.h_min})")

    @property
    def delayed(self) -> bool:
        return self.input_delay > 0

    @classmethod
    def of(cls, config) -> "DelayRegion":
        """Return the region of an ExperimentConfig: its delay bound and h_min."""
        return cls(config.region, config.delay_bounds[1], config.h_min)


def _grid_matrices(hs, taus, a, b):
    """
    Phi(h) (H, n, n) and the input matrices of u_(k-1) and u_k on hs x taus, (H, U, n, m) each.

    From H + U matrix exponentials, not H x U: Phi(h - tau) Gamma(tau) = Phi(h) Gamma_-(tau), with
    Gamma_-(tau) = int_0^tau e^{-A r} dr B the ZOH input matrix of (-A, B).
    """
    phi, gamma_h = zoh(a, b, hs)
    _, gamma_back = zoh(-a, b, taus)
    held = phi[:, None] @ gamma_back[None]             # acts with u_(k-1)
    return phi, held, gamma_h[:, None] - held          # Gamma(h - tau): acts with u_k


def delayed_closed_loop(hs, taus, lams, gain, a=DOUBLE_INTEGRATOR_A, b=DOUBLE_INTEGRATOR_B):
    """M(h, tau, lambda) on the grid hs x taus x lams (1-D each): (H, U, L, n + m, n + m)."""
    hs, taus, lams = (np.atleast_1d(np.asarray(v, float)) for v in (hs, taus, lams))
    a, b = np.asarray(a, float), np.asarray(b, float)
    gain = np.atleast_2d(np.asarray(gain, float))
    n, m = b.shape
    phi, held, gamma_rest = _grid_matrices(hs, taus, a, b)
    lam_k = lams[:, None, None] * gain                 # (L, m, n)
    closed = np.zeros((hs.size, taus.size, lams.size, n + m, n + m))
    closed[..., :n, :n] = phi[:, None, None] - gamma_rest[:, :, None] @ lam_k
    closed[..., :n, n:] = held[:, :, None]
    closed[..., n:, :n] = -lam_k
    return closed


def delayed_step(state, previous_input, new_input, h, tau, a, b):
    """
    Return x(t_k + h) from x(t_k) when u_{k-1} holds for tau and u_k for the rest: exact ZOH.

    state (..., n), inputs (..., m); h and tau (R,) for R runs, broadcast over the middle axes.
    """
    h, tau = np.asarray(h, float), np.asarray(tau, float)
    phi, gamma_h = zoh(a, b, h)
    _, gamma_rest = zoh(a, b, h - tau)
    extra = (slice(None),) + (None,) * (np.ndim(state) - 2)

    def apply(matrix, vector):
        return np.einsum("...ij,...j->...i", matrix[extra], vector)

    return (apply(phi, state) + apply(gamma_h - gamma_rest, previous_input)
            + apply(gamma_rest, new_input))


def delayed_factor(hs, taus, delay_region, gain, transform, a, b) -> np.ndarray:
    """rho(h, tau) on the grid hs x taus: sigma_max(T^-1 M T) at the worse lambda endpoint."""
    region = delay_region.region
    ends = np.array([region.lambda_min, region.lambda_max])
    with np.errstate(over="ignore", invalid="ignore"):    # an overflow is a norm of inf
        closed = delayed_closed_loop(hs, taus, ends, gain, a, b)
        return spectral_norms(np.linalg.inv(transform) @ closed @ transform).max(axis=-1)


def _axes(delay_region: DelayRegion, h_points: int, tau_points: int):
    """Return the (h, tau) grid's axes: [h_min, hmax] (the closure) and [0, tau_max]."""
    return (np.linspace(delay_region.h_min, delay_region.region.hmax, h_points),
            np.linspace(0.0, delay_region.input_delay, tau_points))


def _points(hs, taus, values):
    h, tau = np.meshgrid(hs, taus, indexing="ij")
    return h.ravel(), tau.ravel(), values.ravel()


def _refine(points, rho, delay_region, steps, rounds=3, peaks=8, size=9):
    """Add a size x size grid a cell around each largest value of rho, inside the region."""
    h, tau, values = points
    dh, dtau = steps
    for _ in range(rounds):
        blocks = [(h, tau, values)]
        for i in np.argsort(values)[::-1][:peaks]:
            hs = np.clip(h[i] + np.linspace(-dh, dh, size), delay_region.h_min,
                         delay_region.region.hmax)
            taus = np.clip(tau[i] + np.linspace(-dtau, dtau, size), 0.0,
                           delay_region.input_delay)
            blocks.append(_points(hs, taus, rho(hs, taus)))
        h, tau, values = (np.concatenate(column) for column in zip(*blocks))
        dh, dtau = 2 * dh / (size - 1), 2 * dtau / (size - 1)
    return h, tau, values


def certify_delayed(gain, transform, delay_region: DelayRegion, a=DOUBLE_INTEGRATOR_A,
                    b=DOUBLE_INTEGRATOR_B, h_points: int = 241, tau_points: int = 41
                    ) -> Certificate:
    """
    Check sigma_max(T^-1 M(h, tau, lambda) T) < 1 on the region; T is (n + m) square.

    Exact in lambda (the endpoints), sampled in (h, tau): a grid refined around its peaks. With
    tau_max = 0 this is ``certify`` of the paper's system, T n x n.
    """
    region = delay_region.region
    if not delay_region.delayed:
        return certify(gain, transform, region, a, b, h_min=delay_region.h_min)
    n, m = np.asarray(b).shape
    transform = np.asarray(transform, float)
    if transform.shape != (n + m, n + m):
        raise InputError(
            f"transform: with an input delay T is (n + m) square, {n + m} x {n + m} for z = "
            f"[x; u_(k-1)] (got {transform.shape[0]} x {transform.shape[-1]})"
        )

    def rho(hs, taus):
        return delayed_factor(hs, taus, delay_region, gain, transform, a, b)

    hs, taus = _axes(delay_region, h_points, tau_points)
    h, tau, values = _refine(_points(hs, taus, rho(hs, taus)), rho, delay_region,
                             (hs[1] - hs[0], taus[1] - taus[0]))
    worst = int(np.argmax(values))
    ends = np.array([region.lambda_min, region.lambda_max])
    with np.errstate(over="ignore", invalid="ignore"):
        per_end = delayed_closed_loop(h[worst], tau[worst], ends, gain, a, b)[0, 0]
        norms = spectral_norms(np.linalg.inv(transform) @ per_end @ transform)
    at_hmax = h == region.hmax
    certified = bool(values.max() < 1.0)
    rate = float((-np.log(values) / h).min()) if certified else 0.0
    return Certificate(
        certified=certified,
        sigma_max=float(values[worst]),
        worst_h=float(h[worst]),
        worst_lambda=float(ends[np.argmax(norms)]),
        sigma_max_at_hmax=float(values[at_hmax].max()),
        small_h_slope=None,
        certified_rate=rate,
        grid_start=float(delay_region.h_min),
        grid_points=int(h.size),
        input_delay=float(delay_region.input_delay),
        h_min=float(delay_region.h_min),
        worst_tau=float(tau[worst]),
    )


def _sdp_axes(delay_region: DelayRegion):
    """Return the SDP's coarse (h, tau) grid; the dense check judges what it misses."""
    return _axes(delay_region, 13, 5)


#: Lyapunov programs compiled once for reuse, per (n + m, grid, solver), with M(h, tau, lambda)
#: as parameters: a bisection on tau_max sets them anew at each step. Compiling one takes about
#: 11 s, one of constant matrices 2.7 s: worth it only for the many steps of a bisection.
_REUSED_PROGRAMS: dict[tuple, tuple] = {}


def _lyapunov_program(gain, delay_region, a, b, solver, reuse: bool = False
                      ) -> RateProgram | None:
    """
    For a fixed K: Q = T T^T with M Q M^T <= exp(-2 alpha h) Q, i.e. [[rho^2 Q, M Q], ...].

    ``reuse``: the process's program of this shape, compiled the first time, its M set.
    """
    cp = optional("cvxpy", "synthesis")

    n, m = np.asarray(b).shape
    region = delay_region.region
    hs, taus = _sdp_axes(delay_region)
    with np.errstate(over="ignore", invalid="ignore"):
        closed = delayed_closed_loop(hs, taus, [region.lambda_min, region.lambda_max], gain, a, b)
    if not np.isfinite(closed).all():
        return None     # beyond float64: no quadratic V to search for
    grid = [i for i, _, _ in np.ndindex(closed.shape[:3])]    # the h of each block
    matrices = closed.reshape(-1, n + m, n + m)

    def program_of(coefficients) -> RateProgram:
        """Build the program with M of each block as given: constant matrices or parameters."""
        q = cp.Variable((n + m, n + m), symmetric=True)
        blocks = [(i, coefficient @ q) for i, coefficient in zip(grid, coefficients)]
        return RateProgram([q], q, blocks, hs, lambda: 0.5 * (q.value + q.value.T), solver)

    if not reuse:
        return program_of(matrices)
    key = (n + m, hs.size, taus.size, solver)
    if key not in _REUSED_PROGRAMS:
        parameters = [cp.Parameter((n + m, n + m)) for _ in grid]
        _REUSED_PROGRAMS[key] = program_of(parameters), parameters
    program, parameters = _REUSED_PROGRAMS[key]
    for parameter, matrix in zip(parameters, matrices):
        parameter.value = matrix
    program.hs = hs
    return program


def _synthesis_program(delay_region, a, b, solver) -> RateProgram:
    """
    Q = blkdiag(Q1, Q2) and Y = K Q1 make M Q linear in (Q1, Q2, Y): an LMI; K = Y Q1^-1.

    The restriction is what makes the synthesis convex (K acts on x only, not on u_(k-1)).
    """
    cp = optional("cvxpy", "synthesis")

    n, m = b.shape
    q1 = cp.Variable((n, n), symmetric=True)
    q2 = cp.Variable((m, m), symmetric=True)
    y = cp.Variable((m, n))
    region = delay_region.region
    hs, taus = _sdp_axes(delay_region)
    phi, held, rest = _grid_matrices(hs, taus, a, b)
    q = cp.bmat([[q1, np.zeros((n, m))], [np.zeros((m, n)), q2]])
    blocks = []
    for i, j, lam in ((i, j, lam) for i in range(hs.size) for j in range(taus.size)
                      for lam in (region.lambda_min, region.lambda_max)):
        blocks.append((i, cp.bmat([[phi[i] @ q1 - lam * rest[i, j] @ y, held[i, j] @ q2],
                                   [-lam * y, np.zeros((m, m))]])))

    def gain():
        return y.value @ np.linalg.inv(0.5 * (q1.value + q1.value.T))

    return RateProgram([q1, q2], q, blocks, hs, gain, solver)


def lyapunov_transform(gain, delay_region: DelayRegion, a=DOUBLE_INTEGRATOR_A,
                       b=DOUBLE_INTEGRATOR_B, solver: str = "CLARABEL", iterations: int = 10,
                       reuse: bool = False):
    """
    Search T (through Q = T T^T) for a given K maximising the rate on the SDP's points.

    Return T, or None when no common quadratic V decreases even at rate 0 there. ``reuse``: on
    the process's compiled program of this shape (many searches: a bisection).
    """
    program = _lyapunov_program(gain, delay_region, a, b, solver, reuse)
    found = None if program is None else largest_rate(program, iterations)
    if found is None:
        return None
    alpha, q = found
    backed_off = program(0.98 * alpha)   # so that V decreases strictly between grid points
    return np.linalg.cholesky(q if backed_off is None else backed_off)


def certify_gain(gain, delay_region: DelayRegion, a=DOUBLE_INTEGRATOR_A, b=DOUBLE_INTEGRATOR_B,
                 transform=None, reuse: bool = False):
    """
    Return (T, certificate) for K: the given T, else one found by the SDP and checked densely.

    Without a delay T is n x n, the paper's certificate. The check does not trust the SDP: it
    samples (h, tau) far more densely, exact in lambda.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    n, m = b.shape
    if transform is None:
        transform = lyapunov_transform(gain, delay_region, a, b, reuse=reuse)
        if transform is not None and not delay_region.delayed:
            # M Q M^T <= rho^2 Q holds in its x-block, S Q11 S^T <= rho^2 Q11: the paper's T
            transform = np.linalg.cholesky((transform @ transform.T)[:n, :n])
    if transform is None:
        refused = Certificate(False, math.inf, math.nan, math.nan, math.inf, None, 0.0,
                              delay_region.h_min, 0, delay_region.input_delay,
                              delay_region.h_min, math.nan)
        return np.full((n + m, n + m), np.nan), refused
    return transform, certify_delayed(gain, transform, delay_region, a, b)


def largest_input_delay(gain, region: Region, h_min: float | None = None,
                        a=DOUBLE_INTEGRATOR_A, b=DOUBLE_INTEGRATOR_B, resolution: float = 1e-3):
    """
    Bisection on tau_max in (0, hmax): the largest delay bound for which K is certified.

    h_min = tau_max unless given. Return (tau_max, T, certificate at it); tau_max = 0 when even the
    smallest delay tried is refused. The bisection takes certifiability as monotone in tau_max;
    what it returns is certified, tau_max + resolution (relative to hmax) was not.
    """
    def attempt(tau):
        bound_h = tau if h_min is None else h_min
        if bound_h < tau:
            return None
        return certify_gain(gain, DelayRegion(region, tau, bound_h), a, b, reuse=True)

    # h_min < hmax, so the largest delay bound tried is just below hmax, or h_min itself
    low, high, best = 0.0, region.hmax * (1 - 1e-9) if h_min is None else h_min, None
    top = attempt(high)
    if top is not None and top[1].certified:
        return high, *top
    while high - low > resolution * region.hmax:
        mid = 0.5 * (low + high)
        found = attempt(mid)
        if found is not None and found[1].certified:
            low, best = mid, found
        else:
            high = mid
    if best is None:
        return 0.0, None, None
    return low, *best


@dataclass(frozen=True)
class DelayedSynthesis:
    gain: np.ndarray          # K (m x n)
    transform: np.ndarray     # T ((n + m) square)
    design_rate: float        # the block-diagonal SDP's alpha on its points
    verification: Certificate


def synthesize_delayed(delay_region: DelayRegion, a=DOUBLE_INTEGRATOR_A, b=DOUBLE_INTEGRATOR_B,
                       solver: str = "CLARABEL", iterations: int = 10) -> DelayedSynthesis:
    """
    K from the convex block-diagonal program, then the best full T for that K, checked densely.

    The second step drops the block-diagonal restriction for the K found, so it can only raise
    the rate the first one proved.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    found = largest_rate(_synthesis_program(delay_region, a, b, solver), iterations)
    if found is None:
        raise InputError(
            f"no gain found with a decreasing V(z) for {delay_region}: the region is too wide"
        )
    alpha, gain = found
    transform, verification = certify_gain(gain, delay_region, a, b)
    return DelayedSynthesis(gain, transform, alpha, verification)
