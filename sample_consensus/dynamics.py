"""
Exact zero-order-hold discretisation and the sampled consensus law.

Every agent moves along each axis as a double integrator (position in m, velocity in m/s,
input in m/s^2, REP 103 units). The input is held constant between samples, so stepping with
F(h) = e^{Ah} and G(h) = (int_0^h e^{A tau} d tau) B is exact, not an integration scheme.
The reference simulator and the agent nodes both step with the functions below; other linear
models (A, B) per axis step with ``zoh``, ``step_linear`` and ``linear_consensus_input``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Continuous-time double integrator (per axis): state (position, velocity), input acceleration.
DOUBLE_INTEGRATOR_A = np.array([[0.0, 1.0], [0.0, 0.0]])
DOUBLE_INTEGRATOR_B = np.array([[0.0], [1.0]])

NANOSECONDS_PER_SECOND = 1_000_000_000

#: The largest magnitude of a state value a reader takes. Any real state is far below it, and
#: from it every sum and product of the law and of V stays finite: a finite value near the float
#: limit (1.7e308) made k_p p + k_v v inf, and the 0 * inf of a non-neighbour's column NaN.
MAX_STATE_MAGNITUDE = 1e100


def plausible_values(values) -> bool:
    """Whether every value is finite and within MAX_STATE_MAGNITUDE: what a reader takes."""
    if not all(map(math.isfinite, values)):
        return False
    return max(map(abs, values), default=0.0) <= MAX_STATE_MAGNITUDE


def zoh(a: np.ndarray, b: np.ndarray, h) -> tuple[np.ndarray, np.ndarray]:
    """
    F(h), G(h) for any (A, B), from one matrix exponential of the augmented [[A, B], [0, 0]] h.

    ``h`` may be an array; the results then carry its shape in front: (..., n, n) and (..., n, m).
    """
    from scipy.linalg import expm   # here: an agent of the double integrator never loads scipy

    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n, m = b.shape
    h = np.asarray(h, dtype=float)
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = a
    augmented[:n, n:] = b
    exponential = expm(h[..., None, None] * augmented)
    return exponential[..., :n, :n], exponential[..., :n, n:]


def double_integrator_zoh(h) -> tuple[np.ndarray, np.ndarray]:
    """Return ``zoh`` for the double integrator: F = [[1, h], [0, 1]], G = [[h^2/2], [h]]."""
    h = np.asarray(h, dtype=float)
    one = np.ones_like(h)
    zero = np.zeros_like(h)
    f = np.stack([np.stack([one, h], -1), np.stack([zero, one], -1)], -2)
    g = np.stack([h * h / 2.0, h], -1)[..., None]
    return f, g


def step_double_integrator(position, velocity, acceleration, h):
    """
    Advance every axis by h seconds under a held acceleration (exact ZOH).

    Arrays broadcast: an agent steps its (dimensions,) state with a scalar h, the simulator steps
    (runs, agents, dimensions) with h shaped (runs, 1, 1).
    """
    new_position = position + h * velocity + (0.5 * h * h) * acceleration
    new_velocity = velocity + h * acceleration
    return new_position, new_velocity


def consensus_input(gain, laplacian_rows, position, velocity):
    """
    u_i = K sum_j w_ij (x_j(t_k) - x_i(t_k)) = -sum_j L_ij K x_j(t_k), per axis.

    K = (k_position, k_velocity) is the same for every agent, so the sum is taken once over
    z = k_position p + k_velocity v. The simulator passes the whole Laplacian (runs, N, N) and the
    team's samples (runs, N, dimensions); an agent process passes the whole Laplacian (N, N) and
    the samples (N, dimensions) it holds (zero where L_ij = 0) and takes its agents' rows: a row
    alone, (1, N), would be summed in another order than the simulator's, 1e-16 off.
    """
    z = float(gain[0]) * position + float(gain[1]) * velocity
    return -(laplacian_rows @ z)


def linear_consensus_input(gain, laplacian_rows, state):
    """
    Return u_i = -sum_j L_ij K x_j(t_k) for any model.

    K (m, n), state (..., N, dimensions, n), Laplacian rows (..., R, N); the inputs are (..., R,
    dimensions, m).
    """
    return -np.einsum("...ij,...jdm->...idm", laplacian_rows, state @ np.asarray(gain).T)


def step_linear(state, held_input, f, g):
    """Return x(t_k + h) = F(h) x(t_k) + G(h) u per axis: state (..., n), input (..., m)."""
    return state @ np.swapaxes(f, -1, -2) + held_input @ np.swapaxes(g, -1, -2)


@dataclass(frozen=True)
class AgentLaw:
    """
    What one agent applies: the exact step and the sampled law of its model, state (dimensions, n).

    The double integrator steps with the closed form, as the simulator's fast path does, so that a
    node and ``simulate`` agree to the last bit; other models with ``zoh`` as ``simulate_linear``.
    """

    a: np.ndarray
    b: np.ndarray
    gain: np.ndarray          # K, (m, n)
    double_integrator: bool

    def step(self, state: np.ndarray, held_input: np.ndarray, h: float) -> np.ndarray:
        if self.double_integrator:
            return np.stack(
                step_double_integrator(state[:, 0], state[:, 1], held_input[:, 0], h), axis=-1
            )
        f, g = zoh(self.a, self.b, h)
        return step_linear(state, held_input, f, g)

    def input(self, laplacian_rows: np.ndarray, states: np.ndarray) -> np.ndarray:
        """
        Compute the inputs (R, dimensions, m) of the rows' agents.

        From the team's samples (N, dimensions, n).
        """
        if self.double_integrator:
            return consensus_input(self.gain[0], laplacian_rows, states[..., 0], states[..., 1])[
                ..., None
            ]
        return linear_consensus_input(self.gain, laplacian_rows, states)


def seconds(nanoseconds) -> np.ndarray | float:
    """Convert whole nanoseconds, as intervals travel, to the seconds the dynamics take."""
    return np.asarray(nanoseconds, dtype=np.int64) / NANOSECONDS_PER_SECOND
