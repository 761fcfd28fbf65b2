"""
How one agent's sampled state fills the arrays of a sensor_msgs/JointState. No ROS import.

Models with at most two states and one input per axis (the double integrator, the damped double
integrator, the single integrator) use one joint per axis, named x, y, z: ``position`` is the
first state (m), ``velocity`` the second (m/s, empty for one state) and ``effort`` the input held
over the interval that ended at the stamp. Any other model (the vehicle, a custom (A, B)) uses one
joint per axis and state, named "x/0", "x/1", ...: ``position`` carries the state's value and
``velocity`` and ``effort`` are empty. Decoded, a state is always the flat list of its values,
axis by axis: (x_0, x_1, ..., y_0, ...).

A process with several agents sends their states of one t_k in one message: its frame is the
process's name (agent_host_0), agent i's joints are named agent_<i>/x, agent_<i>/y, ... and fill
the same places of the arrays (``agent_parts`` splits both kinds).

The agents, the supervisor, the inspector and the bag analysis all read states through this.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .dynamics import MAX_STATE_MAGNITUDE, plausible_values
from .errors import InputError
from .lockstep import agent_index

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class StateLayout:
    dimensions: int
    states: int     # n, per axis
    inputs: int     # m, per axis

    @classmethod
    def of(cls, config) -> "StateLayout":
        a, b = config.system()
        return cls(config.dimensions, a.shape[0], b.shape[1])

    @property
    def per_axis(self) -> bool:
        """One joint per axis (position, velocity, effort); else one per axis and state."""
        return self.states <= 2 and self.inputs == 1

    @property
    def size(self) -> int:
        return self.dimensions * self.states

    def joint_names(self) -> list[str]:
        axes = AXES[: self.dimensions]
        return (
            list(axes)
            if self.per_axis
            else [f"{axis}/{c}" for axis in axes for c in range(self.states)]
        )

    def joint_names_of(self, agent: str) -> list[str]:
        """Name ``agent``'s joints in a process's message of several agents: agent_3/x, ..."""
        return [f"{agent}/{joint}" for joint in self.joint_names()]

    def encode(self, state: np.ndarray, held_input: np.ndarray) -> tuple[list, list, list]:
        """Return (position, velocity, effort) of a state (dims, n) and a held input (dims, m)."""
        if not self.per_axis:
            return [float(v) for v in np.ravel(state)], [], []
        velocity = [float(v) for v in state[:, 1]] if self.states == 2 else []
        return [float(v) for v in state[:, 0]], velocity, [float(v) for v in held_input[:, 0]]

    @property
    def values_per_joint(self) -> int:
        """How many values of a decoded state one joint carries."""
        return self.states if self.per_axis else 1

    def decode(self, position, velocity, joints: int | None = None) -> list[float]:
        """
        Return the flat state of ``joints`` joints in a row, or InputError saying what is wrong.

        One agent's joints by default; all the joints of a process's message at once, since each
        agent's joints are contiguous. Runs for every state message every process receives, so it
        works on plain floats.
        """
        position, velocity = list(position), list(velocity)
        if joints is None:
            joints = self.dimensions if self.per_axis else self.size
        if self.per_axis:
            expected = joints if self.states == 2 else 0
            if len(position) != joints or len(velocity) != expected:
                raise InputError(f"{len(position)} positions and {len(velocity)} velocities, "
                                 f"expected {joints} and {expected}")
            values = (
                position
                if self.states == 1
                else [v for pair in zip(position, velocity) for v in pair]
            )
        else:
            if len(position) != joints or velocity:
                raise InputError(f"{len(position)} state values and {len(velocity)} velocities, "
                                 f"expected {joints} and 0")
            values = position
        if not plausible_values(values):
            raise InputError(f"state values must be finite, of magnitude at most "
                             f"{MAX_STATE_MAGNITUDE:g}")
        return values

    def array(self, values) -> np.ndarray:
        """Return a decoded state as (dimensions, n)."""
        return np.asarray(values, dtype=float).reshape(self.dimensions, self.states)


def agent_parts(frame: str, names, position, velocity, effort, agents: int,
                layout: StateLayout) -> list[tuple[int, list, list, list]]:
    """
    Split a state message into [(agent index, position, velocity, effort)], or InputError.

    A lone agent's message (frame ``agent_<i>``) is one part; a batch (state_message,
    batch_message) one per agent its joints name, each agent at most once, in full.
    """
    index = agent_index(frame, agents)
    if index is not None:
        return [(index, list(position), list(velocity), list(effort))]
    return [(index, list(position[block]), list(velocity[block]), list(effort[block]))
            for index, block in batch_owners(frame, names, (position, velocity, effort), agents,
                                             layout)]


def batch_owners(frame: str, names, arrays, agents: int, layout: StateLayout) -> tuple:
    """
    Return ((agent index, slice of its joints), ...) of a process's message, or InputError.

    ``arrays`` are its position, velocity (and effort): each empty or one value per joint.
    """
    joints = layout.joint_names()
    count = len(names)
    if count == 0 or count % len(joints) or count > agents * len(joints):
        raise InputError(f"state: frame_id {frame[:40]!r} is not an agent of a team of {agents}, "
                         f"nor are its {count} joints {len(joints)} for each of some agents")
    for name, values in zip(("position", "velocity", "effort"), arrays):
        if len(values) not in (0, count):
            raise InputError(f"state from {frame[:40]}: {len(values)} values of {name} for "
                             f"{count} joints")
    return _owners(frame[:40], tuple(names), agents, layout)


@functools.lru_cache(maxsize=256)
def _owners(frame: str, names: tuple, agents: int, layout: StateLayout) -> tuple:
    """
    Return ((agent index, slice of its joints), ...) of a batch's names, or InputError.

    A process sends the same names every sample: checked once, then looked up.
    """
    joints = layout.joint_names()
    owners, seen = [], set()
    for start in range(0, len(names), len(joints)):
        owner = names[start].split("/", 1)[0]
        index = agent_index(owner, agents)
        if index is None or index in seen or list(
                names[start:start + len(joints)]) != layout.joint_names_of(owner):
            raise InputError(f"state from {frame}: joints {names[start][:40]!r}... are not "
                             f"{joints} of one agent of a team of {agents}, once")
        seen.add(index)
        owners.append((index, slice(start, start + len(joints))))
    return tuple(owners)
