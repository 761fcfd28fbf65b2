"""
Rebuild a run from its bag alone: provenance, samples, topologies, every agent's states.

Reads the MCAP file with the `mcap` package and decodes with `mcap-ros2-support`, so analysis
needs no ROS installation. The reader streams the file record by record, so a bag whose writer
was killed is read up to its last complete record. No ROS import.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import ExperimentConfig, from_published
from .dynamics import NANOSECONDS_PER_SECOND
from .errors import InputError, optional
from .lockstep import Phase, RunStatus
from .schedule import draw_schedule
from .simulate import (decreased_every_sample, lyapunov_floor, rounding_scale,
                       state_disagreement, state_lyapunov)
from .timing import decode_timing, timing_summary
from .state_layout import StateLayout, agent_parts
from .yamlfile import read_yaml


def bag_file(folder: str | Path) -> Path:
    folder = Path(folder)
    metadata = read_yaml(folder / "metadata.yaml", "bag")
    try:
        return folder / metadata["rosbag2_bagfile_information"]["relative_file_paths"][0]
    except (KeyError, IndexError, TypeError):
        raise InputError(f"bag: {folder}/metadata.yaml is not rosbag2 metadata") from None


def iter_messages(folder: str | Path):
    """
    (topic, log time ns, decoded message) in file order; stops at a truncated end.

    A file cut short (its writer killed mid-record) is read up to its last whole record; one
    that fails before its end (a chunk's CRC, a schema, a record that does not parse) is
    refused. The reader and its decoders raise many kinds of error, each taken here.
    """
    NonSeekingReader = optional("mcap.reader", "bags").NonSeekingReader
    DecoderFactory = optional("mcap_ros2.decoder", "bags").DecoderFactory

    path = bag_file(folder)
    with open(path, "rb") as stream:
        size = os.fstat(stream.fileno()).st_size
        reader = NonSeekingReader(stream, validate_crcs=True,
                                  decoder_factories=[DecoderFactory()])
        try:
            for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
                yield channel.topic, message.log_time, decoded
        except Exception as error:
            if stream.tell() >= size:
                return   # cut short: everything before the cut was yielded
            raise InputError(f"bag: {path} is corrupt before byte {stream.tell()} of {size} "
                             f"({type(error).__name__}: {error})") from None


@dataclass
class RecordedRun:
    """What a bag says about a run."""

    config: ExperimentConfig
    gain: np.ndarray
    transform: np.ndarray
    version: str
    file_topologies: np.ndarray | None
    samples: list[tuple[int, int, int]] = field(default_factory=list)  # (k, t_k ns, topology id)
    # id -> (effective ns, W)
    topologies: dict[int, tuple[int, np.ndarray]] = field(default_factory=dict)
    # (t ns, agent) -> (p, v, u)
    states: dict[tuple[int, int], tuple] = field(default_factory=dict)
    duplicates: int = 0
    malformed_states: int = 0    # recorded state messages that name no whole agent
    outcome: str = ""
    time_scale: float = 1.0
    timing: list = field(default_factory=list)   # robots': (agent, k, sampled ns, command ns)

    def trajectories(self):
        """
        Return the stamps and the states (samples, N, D, n).

        NaN where a state is missing or does not fit the model's layout.
        """
        layout = StateLayout.of(self.config)
        stamps = [t for _, t, _ in self.samples]
        state = np.full(
            (len(stamps), self.config.agents, layout.dimensions, layout.states), np.nan
        )
        rows = {t: row for row, t in enumerate(stamps)}
        for (t, agent), (position, velocity, _) in self.states.items():
            row = rows.get(t)
            if row is not None:
                try:
                    state[row, agent] = layout.array(layout.decode(position, velocity))
                except InputError:
                    pass
        return np.array(stamps, dtype=np.int64), state

    def per_sample(self):
        """
        Return the stamps, the states and which samples have every state.

        Also disagreement and V at those samples (NaN at the others).
        """
        stamps, state = self.trajectories()
        complete = ~np.isnan(state).any(axis=(1, 2, 3))
        d = np.full(len(stamps), np.nan)
        v = np.full(len(stamps), np.nan)
        if complete.any():
            d[complete] = state_disagreement(state[complete])
            v[complete] = state_lyapunov(state[complete], self.transform)
        return stamps, state, complete, d, v


def _nanoseconds(stamp) -> int:
    """Return a decoded builtin_interfaces/Time in ns (protocol.nanoseconds, without ROS)."""
    return stamp.sec * NANOSECONDS_PER_SECOND + stamp.nanosec


def read_run(folder: str | Path) -> RecordedRun:
    run = None
    pending = []
    for topic, _, msg in iter_messages(folder):
        if topic.endswith("run_status"):
            try:
                status = RunStatus.decode(msg.message, {kv.key: kv.value for kv in msg.values})
            except InputError:
                continue   # not the supervisor's payload
            if run is None:
                topologies = None if status.topologies is None else np.array(status.topologies)
                run = RecordedRun(
                    from_published(status.config),
                    np.array(status.gain),
                    np.array(status.transform),
                    status.version,
                    topologies,
                )
            if status.phase in (Phase.FINISHED, Phase.ABORTED):
                run.outcome = status.phase.value
            run.time_scale = status.time_scale
        else:
            pending.append((topic, msg))
    if run is None:
        raise InputError(f"bag: {folder} holds no run status with the run's configuration")
    for topic, msg in pending:
        if topic.endswith("/sample"):
            k, t, topology = (int(v) for v in msg.data)
            run.samples.append((k, t, topology))
        elif topic.endswith("/topology"):
            t = _nanoseconds(msg.header.stamp)
            topology_id = int(msg.header.frame_id.rsplit("/", 1)[1])
            weights = np.frombuffer(bytes(msg.data), dtype="<f8").reshape(msg.height, msg.width)
            run.topologies[topology_id] = (t, weights)
        elif topic.endswith("/states"):
            t = _nanoseconds(msg.header.stamp)
            try:
                parts = agent_parts(msg.header.frame_id, list(msg.name), msg.position,
                                    msg.velocity, msg.effort, run.config.agents,
                                    StateLayout.of(run.config))
            except InputError:
                run.malformed_states += 1   # recorded as it came: a foreign or broken sender
                continue
            for agent, *arrays in parts:
                if (t, agent) in run.states:
                    run.duplicates += 1
                run.states[(t, agent)] = tuple(arrays)
        elif topic.endswith("/timing"):
            try:
                run.timing.append(decode_timing(msg.name, msg.message,
                                                {kv.key: kv.value for kv in msg.values},
                                                run.config.agents))
            except InputError:
                pass   # not an agent's timing: recorded, says nothing
    run.samples = sorted(
        {(k, t): (k, t, topology) for k, t, topology in sorted(run.samples)}.values()
    )
    return run


def analyze(folder: str | Path, compare_with_simulator: bool = True) -> dict:
    """Disagreement and V per sample, the certificate's verdict, gaps, the re-run's agreement."""
    run = read_run(folder)
    stamps, state, complete, d, v = run.per_sample()
    missing = {
        int(run.samples[i][0]): [
            a for a in range(run.config.agents) if (int(stamps[i]), a) not in run.states
        ]
        for i in np.flatnonzero(~complete)
    }
    ks = [k for k, _, _ in run.samples]
    gaps = [k for k in range(ks[-1] + 1) if k not in set(ks)] if ks else []
    finite_v = v[complete]
    report = {
        "bag": str(folder),
        "outcome": run.outcome or "incomplete",
        "samples": len(stamps),
        "agents": run.config.agents,
        "K": run.gain.tolist(),
        "seed": run.config.seed,
        "version": run.version,
        "topology_switches": len(run.topologies),
        "lyapunov_decreased_every_sample": (
            decreased_every_sample(
                finite_v, lyapunov_floor(rounding_scale(state[complete]), run.transform))
            if finite_v.size > 1 else None
        ),
        "samples_with_missing_states": missing,
        "missing_sample_indices": gaps,
        "duplicate_states": run.duplicates,
        "malformed_states": run.malformed_states,
        "final_disagreement": float(d[complete][-1]) if complete.any() else None,
        "disagreement": d.tolist(),
        "lyapunov": v.tolist(),
    }
    if run.timing:
        stamps_ns = draw_schedule(run.config, file_topologies=run.file_topologies).stamps_ns
        report["timing"] = timing_summary(run.timing, stamps_ns, run.time_scale, run.config)
    if compare_with_simulator and complete.any():
        rows = np.flatnonzero(complete)
        expected = _simulated_states(run, len(stamps))[rows]
        report["simulator_max_abs_difference"] = float(np.abs(state[rows] - expected).max())
        report["simulator_agrees"] = bool(
            np.allclose(state[rows], expected, rtol=1e-9, atol=1e-12)
        )
    return report


def _simulated_states(run: RecordedRun, samples: int) -> np.ndarray:
    """Simulate the bag's config, seed and gain: the states (samples, N, D, n)."""
    from .simulate import simulate, simulate_linear

    config = run.config.replace(steps=max(samples - 1, 1))
    if config.double_integrator:
        result = simulate(config, run.gain, run.transform, runs=1, save_trajectories=True,
                          file_topologies=run.file_topologies)
        return np.stack([result.position[0], result.velocity[0]], axis=-1)[:samples]
    a, b = config.system()
    result = simulate_linear(config, a, b, run.gain, run.transform, runs=1, save_trajectories=True,
                             file_topologies=run.file_topologies)
    return result.state[0][:samples]
