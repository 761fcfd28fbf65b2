"""
Vectorised reference simulator: many Monte Carlo runs of the sampled consensus at once.

State arrays are (runs, agents, dimensions). Each step applies the sampled law with the weights in
force and advances with the exact ZOH step, the same functions the agent nodes call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .config import ExperimentConfig
from .dynamics import consensus_input, seconds, step_double_integrator
from .topology import laplacian
from .schedule import Schedule, draw_schedule, initial_model_state, initial_state


def disagreement(position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """
    max_ij |x_i - x_j|_inf over agents (axis -2), for every leading index.

    With the infinity norm the pairwise maximum is the largest range of any state component, so
    it costs O(N) instead of O(N^2).
    """
    spread_p = position.max(axis=-2) - position.min(axis=-2)
    spread_v = velocity.max(axis=-2) - velocity.min(axis=-2)
    return np.maximum(spread_p.max(axis=-1), spread_v.max(axis=-1))


def lyapunov(position: np.ndarray, velocity: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """V(x) = sqrt(sum_i |T^-1 (x_i - mean(x))|^2), summed over agents and axes."""
    t_inv = np.linalg.inv(transform)
    dp = position - position.mean(axis=-2, keepdims=True)
    dv = velocity - velocity.mean(axis=-2, keepdims=True)
    y0 = t_inv[0, 0] * dp + t_inv[0, 1] * dv
    y1 = t_inv[1, 0] * dp + t_inv[1, 1] * dv
    return np.sqrt((y0 * y0 + y1 * y1).sum(axis=(-2, -1)))


#: Rounding units (eps times the largest state entry, through |T^-1|, over sqrt(entries)) within
#: which a computed V is noise: once the team agrees to rounding, V levels off there instead of
#: shrinking (Examples 1 and 2 over 3000 samples level off under 256 units). Below it V is not
#: judged.
ROUNDING_UNITS = 4096


def rounding_scale(state: np.ndarray) -> np.ndarray:
    """|x|max sqrt(entries) of states (..., agents, dimensions, n): what V's rounding scales by."""
    return np.abs(state).max(axis=(-3, -2, -1)) * np.sqrt(np.prod(state.shape[-3:]))


def lyapunov_floor(scale, transform: np.ndarray) -> np.ndarray:
    """
    Return the V under which a computed V is rounding noise, for ``rounding_scale`` values.

    Kept apart from the scale so that a run records one number a sample and inverts T once.
    """
    unit = np.finfo(float).eps * np.linalg.norm(np.linalg.inv(transform), 2)
    return ROUNDING_UNITS * unit * np.asarray(scale, dtype=float)


def decreased_every_sample(v, floor) -> bool | None:
    """
    Whether V fell from every sample to the next, unless it had come within its rounding floor.

    The certificate says V shrinks at every sample; the arithmetic cannot show it below the
    floor, so a step there is not judged. None with fewer than two samples.
    """
    v, floor = np.asarray(v, dtype=float), np.asarray(floor, dtype=float)
    if v.shape[-1] < 2:
        return None
    return bool(np.all((v[..., 1:] < v[..., :-1]) | (v[..., 1:] <= floor[..., 1:])))


def state_disagreement(state: np.ndarray) -> np.ndarray:
    """``disagreement`` for states of any model, (..., agents, dimensions, n)."""
    spread = state.max(axis=-3) - state.min(axis=-3)
    return spread.reshape(*spread.shape[:-2], -1).max(axis=-1)


def state_lyapunov(state: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """``lyapunov`` for states of any model, (..., agents, dimensions, n)."""
    e = (state - state.mean(axis=-3, keepdims=True)) @ np.linalg.inv(transform).T
    return np.sqrt((e * e).sum(axis=(-3, -2, -1)))


@dataclass
class SimulationResult:
    """Per-sample records of every run; trajectories only when asked for."""

    h: np.ndarray                 # (runs, steps) s
    disagreement: np.ndarray      # (runs, steps + 1)
    lyapunov: np.ndarray          # (runs, steps + 1)
    topology_index: np.ndarray    # (runs, steps)
    weights: np.ndarray | None = None    # (runs, topologies, agents, agents)
    position: np.ndarray | None = None   # (runs, steps + 1, agents, dimensions) m
    velocity: np.ndarray | None = None   # m/s
    #: (runs, steps + 1, agents, dimensions, n), models other than the double integrator
    state: np.ndarray | None = None
    input_delay: np.ndarray | None = None  # (runs, steps) s, with an input delay
    lyapunov_floor: np.ndarray | None = None   # (runs, steps + 1): V's rounding floor

    @property
    def sample_times(self) -> np.ndarray:
        """t_0 = 0, t_1, ..., t_steps of every run (runs, steps + 1), s."""
        return np.concatenate([np.zeros((len(self.h), 1)), np.cumsum(self.h, axis=1)], axis=1)

    def trajectories(self) -> dict[str, np.ndarray]:
        arrays = {
            "h": self.h, "input_delay": self.input_delay, "position": self.position,
            "velocity": self.velocity, "state": self.state,
            "weights": self.weights, "topology_index": self.topology_index,
            "disagreement": self.disagreement, "lyapunov": self.lyapunov,
        }
        return {key: value for key, value in arrays.items() if value is not None}


def simulate_linear(
    config: ExperimentConfig,
    a,
    b,
    gain,
    transform,
    runs: int = 1,
    save_trajectories: bool = False,
    file_topologies: np.ndarray | None = None,
) -> SimulationResult:
    """
    Any linear model (A, B) per axis: state (runs, agents, dimensions, n), u = -L (x K^T).

    Each step takes F(h), G(h) from one batched matrix exponential (``zoh``). The double
    integrator has its own faster path, ``simulate``, which this one reproduces (a test).
    With an input delay in the config u_k acts from t_k + tau_k (u_(-1) = 0 before), and
    ``lyapunov`` is V of z = [x; u_(k-1)] in the (n + m) square T of delay.py.
    """
    from .delay import delayed_step
    from .dynamics import linear_consensus_input, step_linear, zoh

    a, b, gain = np.asarray(a, float), np.asarray(b, float), np.atleast_2d(gain)
    n, m = b.shape
    schedules = draw_runs(config, runs, file_topologies)
    h = seconds(np.stack([s.h_ns for s in schedules]))
    delayed = config.delayed
    tau = seconds(np.stack([s.delay_ns for s in schedules])) if delayed else None
    topology_index = np.stack([s.topology_index for s in schedules])
    state = np.stack([initial_model_state(config, n, run) for run in range(runs)])
    held = np.zeros(state.shape[:-1] + (m,))

    def records(x, u):
        z = np.concatenate([x, u], axis=-1) if delayed else x
        return state_disagreement(x), state_lyapunov(z, transform), rounding_scale(z)

    shape = (runs, config.steps + 1)
    record_d, record_v, record_f = np.empty(shape), np.empty(shape), np.empty(shape)
    record_d[:, 0], record_v[:, 0], record_f[:, 0] = records(state, held)
    trajectory = [state] if save_trajectories else None
    in_force = None
    for k in range(config.steps):
        if in_force is None or np.any(topology_index[:, k] != topology_index[:, k - 1]):
            in_force = laplacian(np.stack([s.weights[s.topology_index[k]] for s in schedules]))
        u = linear_consensus_input(gain, in_force, state)             # (runs, agents, dims, m)
        if delayed:
            state = delayed_step(state, held, u, h[:, k], tau[:, k], a, b)
        else:
            f, g = zoh(a, b, h[:, k])                                 # (runs, n, n), (runs, n, m)
            state = step_linear(state, u, f[:, None], g[:, None])
        held = u
        record_d[:, k + 1], record_v[:, k + 1], record_f[:, k + 1] = records(state, held)
        if save_trajectories:
            trajectory.append(state)
    result = SimulationResult(h, record_d, record_v, topology_index, input_delay=tau,
                              lyapunov_floor=lyapunov_floor(record_f, transform))
    if save_trajectories:
        result.weights = np.stack([s.weights for s in schedules])
        result.state = np.stack(trajectory, axis=1)
        result.position = result.state[..., 0]
        result.velocity = result.state[..., 1] if n > 1 else None
    return result


def draw_runs(
    config: ExperimentConfig, runs: int, file_topologies: np.ndarray | None = None
) -> list[Schedule]:
    """Schedules of runs 0..runs-1; a topology file is read and validated once (or given)."""
    if file_topologies is None:
        file_topologies = config.topologies_from_file()
    return [draw_schedule(config, run, file_topologies) for run in range(runs)]


def simulate(
    config: ExperimentConfig,
    gain,
    transform,
    runs: int = 1,
    save_trajectories: bool = False,
    progress: Callable[[int], None] | None = None,
    file_topologies: np.ndarray | None = None,
) -> SimulationResult:
    """
    Simulate ``runs`` runs of ``config`` (run r uses the schedule and initial state of (seed, r)).

    ``file_topologies`` stands in for the config's topology file (a bag carries its content).
    """
    schedules = draw_runs(config, runs, file_topologies)
    steps = config.steps
    h_ns = np.stack([s.h_ns for s in schedules])
    topology_index = np.stack([s.topology_index for s in schedules])
    states = [initial_state(config, run) for run in range(runs)]
    position = np.stack([p for p, _ in states])
    velocity = np.stack([v for _, v in states])
    h = seconds(h_ns)

    shape = (runs, steps + 1)
    record_d, record_v, record_f = np.empty(shape), np.empty(shape), np.empty(shape)
    entries = 2 * config.agents * config.dimensions

    def largest(position, velocity):
        return np.maximum(np.abs(position).max(axis=(-2, -1)), np.abs(velocity).max(axis=(-2, -1)))

    record_d[:, 0] = disagreement(position, velocity)
    record_v[:, 0] = lyapunov(position, velocity, transform)
    record_f[:, 0] = largest(position, velocity)
    if save_trajectories:
        traj_p = np.empty((runs, steps + 1, config.agents, config.dimensions))
        traj_v = np.empty_like(traj_p)
        traj_p[:, 0], traj_v[:, 0] = position, velocity
    in_force = None
    for k in range(steps):
        if in_force is None or np.any(topology_index[:, k] != topology_index[:, k - 1]):
            in_force = laplacian(np.stack([s.weights[s.topology_index[k]] for s in schedules]))
        u = consensus_input(gain, in_force, position, velocity)
        position, velocity = step_double_integrator(position, velocity, u, h[:, k, None, None])
        record_d[:, k + 1] = disagreement(position, velocity)
        record_v[:, k + 1] = lyapunov(position, velocity, transform)
        record_f[:, k + 1] = largest(position, velocity)
        if save_trajectories:
            traj_p[:, k + 1], traj_v[:, k + 1] = position, velocity
        if progress is not None:
            progress(k + 1)
    result = SimulationResult(h, record_d, record_v, topology_index,
                              lyapunov_floor=lyapunov_floor(np.sqrt(entries) * record_f,
                                                            transform))
    if save_trajectories:
        result.weights = np.stack([s.weights for s in schedules])
        result.position, result.velocity = traj_p, traj_v
    return result
