"""
When agents on robots really sampled and commanded, against the schedule's instants (no ROS).

An agent on a robot samples its odometry when sample k reaches it and sends its command once
its neighbours' states are in. Both instants are read on the node's clock (ROS time), as is the
run's origin (t_0, in the run status), so on one host, or on hosts whose clocks are
synchronised, sampling jitter is sampled - (origin + t_k * time_scale) and the command delay is
command - sampled: the input delay tau_k of the delayed model (delay.py), not counting the
robot's own actuation latency.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .lockstep import agent_index

#: Records kept per run at most: (agent, k) pairs beyond it are counted, not stored.
MAX_RECORDS = 1_000_000


def _spread(values: np.ndarray) -> dict:
    """p50, p99 and max of ``values`` in seconds (None if empty)."""
    if values.size == 0:
        return {"p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(values.max())}


def timing_summary(records, origin_ns: int, stamps_ns, time_scale: float,
                   certified_delay: float = 0.0) -> dict:
    """
    Sum up ``records`` of (agent, k, sampled ns, command ns) against the run's origin.

    A command of None (the agent stopped before it) counts for the jitter only. The certified
    delay is the input_delay bound of the run's certificate (0 for the paper's, which assumes u_k
    applied at t_k).
    """
    rows = [(k, sampled, command) for _, k, sampled, command in records
            if 0 <= k < len(stamps_ns)]
    nominal = np.array([origin_ns + stamps_ns[k] * time_scale for k, _, _ in rows], float)
    sampled = np.array([s for _, s, _ in rows], float)
    delays = np.array([c - s for _, s, c in rows if c is not None], float) * 1e-9
    jitter = (sampled - nominal) * 1e-9
    longest = float(delays.max()) if delays.size else None
    return {
        "records": len(rows),
        "sampling_jitter_s": _spread(jitter),
        "command_delay_s": _spread(delays),
        "certified_input_delay_s": certified_delay,
        "delay_within_certificate": None if longest is None else longest <= certified_delay,
    }


def decode_timing(name: str, message: str, values: dict, agents: int) -> tuple:
    """
    Return (agent, k, sampled ns, command ns or None) of a timing status.

    ``values`` are the status's key/value pairs; InputError names why it is not an agent's timing.
    """
    index = agent_index(name, agents)
    try:
        k, sampled = int(values["sample"][:20]), int(values["sampled_ns"][:20])
        command = int(values["command_ns"][:20]) if "command_ns" in values else None
    except (KeyError, ValueError) as error:
        raise InputError(f"timing of {name[:40]!r}: {type(error).__name__}") from None
    if index is None or message != "timing" or k < 0:
        raise InputError(f"timing of {name[:40]!r}: not an agent's timing")
    return index, k, sampled, command
