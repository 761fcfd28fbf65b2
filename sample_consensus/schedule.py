"""
The one seeded source of sampling instants, topology sequences and initial states.

The reference simulator and the supervisor node both call ``draw_schedule``; agents and the
simulator both call ``initial_state``. Run r of seed s is the same wherever it is drawn, so a
distributed run can be compared with the simulator sample by sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import ExperimentConfig
from .dynamics import NANOSECONDS_PER_SECOND
from .topology import random_topologies

#: Independent random streams of one (seed, run).
_SCHEDULE_STREAM = 0
_INITIAL_STATE_STREAM = 1
_DELAY_STREAM = 2


def _rng(seed: int, run: int, stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, run, stream]))


@dataclass(frozen=True)
class Schedule:
    """
    Sampling intervals and the topology in force at each sample.

    ``h_ns[k]`` = t_{k+1} - t_k in whole nanoseconds, drawn from the open interval (0, hmax);
    during [t_k, t_{k+1}) the weights in force are ``weights[topology_index[k]]``.
    """

    h_ns: np.ndarray            # (steps,) int64
    topology_index: np.ndarray  # (steps,) int64
    weights: np.ndarray         # (topologies, agents, agents)
    #: (steps,) int64: u_k acts from t_k + delay_ns[k]; None without an input delay
    delay_ns: np.ndarray | None = None

    @property
    def stamps_ns(self) -> np.ndarray:
        """t_0 = 0, t_1, ..., t_steps in nanoseconds."""
        return np.concatenate([[0], np.cumsum(self.h_ns)])

    def switches_at(self, k: int) -> bool:
        """Whether a new topology takes effect at sample k."""
        return k == 0 or (
            k < self.topology_index.size and self.topology_index[k] != self.topology_index[k - 1]
        )


def hmax_ns(config: ExperimentConfig) -> int:
    return int(round(config.hmax * NANOSECONDS_PER_SECOND))


def draw_schedule(
    config: ExperimentConfig, run: int = 0, file_topologies: np.ndarray | None = None
) -> Schedule:
    """
    Draw intervals uniform on the nanoseconds of (0, hmax), a topology every switch_every samples.

    With h_min > 0 the intervals are drawn from [h_min, hmax) instead; an input delay is drawn
    from a stream of its own, so that it leaves the intervals and topologies as they were.
    With topologies from a file, each switch picks one of them uniformly (the paper's Example 1);
    otherwise each switch draws a fresh random topology inside the region (Example 2).
    Pass ``file_topologies`` to reuse an already loaded and validated file.
    """
    rng = _rng(config.seed, run, _SCHEDULE_STREAM)
    h_min_ns = max(1, int(round(config.h_min * NANOSECONDS_PER_SECOND)))
    h_ns = rng.integers(h_min_ns, hmax_ns(config), size=config.steps, dtype=np.int64)
    delay_ns = draw_delays(config, run) if config.input_delay else None
    switches = -(-config.steps // config.switch_every)
    segment = np.arange(config.steps) // config.switch_every
    if file_topologies is None:
        file_topologies = config.topologies_from_file()
    if file_topologies is not None:
        choice = rng.integers(0, len(file_topologies), size=switches)
        return Schedule(h_ns, choice[segment], file_topologies, delay_ns)
    weights = random_topologies(rng, switches, config.agents, config.region)
    return Schedule(h_ns, segment.astype(np.int64), weights, delay_ns)


def draw_delays(config: ExperimentConfig, run: int = 0) -> np.ndarray:
    """Draw the input delay of every sample, ns: the constant, or uniform on [low, high]."""
    low, high = (int(round(v * NANOSECONDS_PER_SECOND)) for v in config.delay_bounds)
    rng = _rng(config.seed, run, _DELAY_STREAM)
    return rng.integers(low, high + 1, size=config.steps, dtype=np.int64)


def initial_state(config: ExperimentConfig, run: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (agents, dimensions), uniform within the configured spreads."""
    rng = _rng(config.seed, run, _INITIAL_STATE_STREAM)
    shape = (config.agents, config.dimensions)
    position = rng.uniform(-config.initial_position_spread, config.initial_position_spread, shape)
    velocity = rng.uniform(-config.initial_velocity_spread, config.initial_velocity_spread, shape)
    return position, velocity


def initial_model_state(config: ExperimentConfig, states: int, run: int = 0) -> np.ndarray:
    """
    Draw ``initial_state`` for a model of ``states`` per axis, (agents, dimensions, n).

    The position is the first state, the velocity the second, any further state starts at 0.
    """
    position, velocity = initial_state(config, run)
    state = np.zeros((config.agents, config.dimensions, states))
    state[..., 0] = position
    if states > 1:
        state[..., 1] = velocity
    return state
