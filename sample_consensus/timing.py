"""
When agents on robots really sampled and commanded, against the schedule (no ROS).

An agent on a robot samples its odometry when sample k reaches it and sends its command once
its neighbours' states are in; both instants are read on its node's clock. The certificate is
about what the robots had, not what was scheduled: the intervals H_k between an agent's own
sampling instants (against h_k times the time scale: the sampling jitter) and the command delay
from its sampling to its command (the input delay tau_k of the delayed model, delay.py, not
counting the robot's own actuation latency). Neither needs clocks synchronised across hosts.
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


def timing_summary(records, stamps_ns, time_scale: float, config) -> dict:
    """
    Sum up ``records`` of (agent, k, sampled ns, command ns) against the schedule.

    A command of None (the agent stopped before it) counts for the jitter only; a second record
    of an agent and sample (a replay) changes nothing. The certificate
    holds for the run only if every command delay is within the config's input_delay bound (0
    for the paper's, which assumes u_k applied at t_k) and every interval an agent really had,
    in schedule seconds, within [h_min, hmax).
    """
    rows: dict = {}
    for agent, k, sampled, command in records:   # the first of each agent and sample counts
        if 0 <= k < len(stamps_ns):
            rows.setdefault((agent, k), (sampled, command))
    delays = np.array([c - s for s, c in rows.values() if c is not None], float) * 1e-9
    pairs = [(k, rows[agent, k + 1][0] - s) for (agent, k), (s, _) in rows.items()
             if (agent, k + 1) in rows]
    had = np.array([interval for _, interval in pairs], float) * 1e-9          # wall s
    scheduled = np.array([stamps_ns[k + 1] - stamps_ns[k] for k, _ in pairs], float) * 1e-9
    intervals = had / (time_scale or 1.0)                                     # schedule s
    bound = config.delay_bounds[1]
    return {
        "records": len(rows),
        "sampling_jitter_s": _spread(np.abs(had - scheduled * time_scale)),
        "command_delay_s": _spread(delays),
        "interval_s": {"min": float(intervals.min()) if intervals.size else None,
                       "max": float(intervals.max()) if intervals.size else None},
        "certified_input_delay_s": bound,
        "delay_within_certificate": bool(delays.max() <= bound) if delays.size else None,
        "intervals_within_region": (
            bool(intervals.min() >= config.h_min and intervals.max() < config.hmax)
            if intervals.size else None),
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
    instants = [sampled] + ([] if command is None else [command])
    if index is None or message != "timing" or k < 0 or not all(
            0 <= t < 2 ** 63 for t in instants):
        raise InputError(f"timing of {name[:40]!r}: not an agent's timing")
    return index, k, sampled, command
