"""
`topics`, `echo` and `watch`: inspecting a running system without the ros2 CLI.

Each opens a private rclpy context in the current ROS_DOMAIN_ID, so they see a system started in
another terminal with the same domain (and `ROS_AUTOMATIC_DISCOVERY_RANGE`).
"""

from __future__ import annotations

import importlib
import os
import sys
import time
from array import array
from collections import deque

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from . import protocol
from .config import from_published
from .errors import InputError
from .simulate import state_disagreement, state_lyapunov
from .state_layout import StateLayout


class Inspector:
    """A node in a context of its own, spun in short slices by the caller's loop."""

    def __init__(self):
        from rclpy.experimental import EventsExecutor

        from .launch import discovery_profile

        # the launcher's discovery profile: its processes announce faster, and so does this one
        os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(discovery_profile()))
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node(f"sample_consensus_inspector_{os.getpid()}", context=self.context,
                         start_parameter_services=False, enable_rosout=False)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while self.context.ok() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def topics(self, wait: float) -> list[tuple[str, list[str], int, int]]:
        """
        List (topic, types, publishers, subscribers) once discovery has settled.

        Settled: nothing changed for 1 s, or ``wait`` seconds have passed; our own endpoints are
        not counted.
        """
        deadline, last, stable_since = time.monotonic() + wait, None, time.monotonic()
        while time.monotonic() < deadline:
            self.spin(0.1)
            now = sorted(
                (
                    name,
                    tuple(types),
                    self.node.count_publishers(name),
                    self.node.count_subscribers(name),
                )
                for name, types in self.node.get_topic_names_and_types()
            )
            if now != last:
                last, stable_since = now, time.monotonic()
            elif now and time.monotonic() - stable_since > 1.0:
                break
        return [(name, list(types), pubs, subs) for name, types, pubs, subs in (last or [])]

    def types_of(self, topic: str, wait: float) -> list[str]:
        """
        Return the types of ``topic`` once a publisher of it is discovered, or [] after ``wait`` s.

        Waits for this topic, not for the graph to settle: a late participant may hold it.
        """
        deadline = time.monotonic() + wait
        while self.context.ok() and time.monotonic() < deadline:
            self.spin(0.1)
            types = dict(self.node.get_topic_names_and_types()).get(topic)
            if types and self.node.count_publishers(topic):
                return list(types)
        return []


def message_type(name: str):
    """Return the Python class of 'pkg/msg/Type'."""
    try:
        package, kind, type_name = name.split("/")
        return getattr(importlib.import_module(f"{package}.{kind}"), type_name)
    except (ValueError, ImportError, AttributeError):
        raise InputError(f"echo: message type {name!r} is not installed here") from None


def to_plain(value, limit: int | None):
    """Return a message as plain dicts and lists, long arrays cut to ``limit`` items."""
    if hasattr(value, "get_fields_and_field_types"):
        return {
            field: to_plain(getattr(value, field), limit)
            for field in value.get_fields_and_field_types()
        }
    if isinstance(value, (array, np.ndarray, bytes, list, tuple)):
        items = list(value)
        cut = limit is not None and len(items) > limit
        items = [to_plain(v, limit) for v in (items[:limit] if cut else items)]
        return items + [f"... {len(value) - limit} more"] if cut else items
    if isinstance(value, np.generic):
        return value.item()
    return value


def _reader_qos(inspector: Inspector, topic: str) -> QoSProfile:
    """Reliable if every publisher is, transient-local if every publisher is: matches them all."""
    infos = inspector.node.get_publishers_info_by_topic(topic)
    reliable = bool(infos) and all(
        i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos
    )
    latched = bool(infos) and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def list_topics(wait: float, out=sys.stdout) -> int:
    inspector = Inspector()
    try:
        topics = inspector.topics(wait)
        print(f"{'topic':<32} {'type':<36} {'publishers':>10} {'subscribers':>11}", file=out)
        for name, types, publishers, subscribers in topics:
            print(
                f"{name:<32} {', '.join(types):<36} {publishers:>10} {subscribers:>11}", file=out
            )
        return 0 if topics else 1
    finally:
        inspector.close()


def echo(topic: str, count: int | None, wait: float, limit: int | None, out=sys.stdout) -> int:
    import yaml

    topic = topic if topic.startswith("/") else "/" + topic
    inspector = Inspector()
    try:
        types = inspector.types_of(topic, wait)
        if not types:
            raise InputError(
                f"echo: no publisher of {topic} found within {wait:.0f} s in ROS_DOMAIN_ID "
                f"{os.environ.get('ROS_DOMAIN_ID', '0')}"
            )
        received = deque()
        inspector.node.create_subscription(
            message_type(types[0]),
            topic,
            lambda msg: received.append(msg),
            _reader_qos(inspector, topic),
        )
        shown = 0
        while inspector.context.ok() and (count is None or shown < count):
            inspector.spin(0.1)
            while received and (count is None or shown < count):
                print(
                    yaml.safe_dump(to_plain(received.popleft(), limit), sort_keys=False).rstrip(),
                    file=out,
                )
                print("---", file=out, flush=True)
                shown += 1
        return 0
    finally:
        inspector.close()


class _TeamView:
    """
    What `watch` shows, updated from the system's messages.

    It keeps the stamps of the newest KEPT_INSTANTS samples and the states of as many instants:
    a sender flooding distinct stamps cannot make it grow.
    """

    KEPT_INSTANTS = 64

    def __init__(self):
        self.config = None
        self.layout = None
        self.transform = None
        self.phase = "no supervisor seen"
        self.sample = None
        self.stamps: dict[int, int] = {}
        self.states: dict[int, dict[int, tuple]] = {}
        self.last_complete = None
        self.last_switch = None
        self.topology_id = None
        self.arrivals = {name: deque() for name in ("sample", "topology", "states")}

    def arrived(self, kind: str) -> None:
        now = time.monotonic()
        queue = self.arrivals[kind]
        queue.append(now)
        while queue and now - queue[0] > 1.0:
            queue.popleft()

    def on_run_status(self, msg) -> None:
        try:
            status = protocol.decode_run_status(msg)
        except InputError:
            return
        self.phase = status.phase.value
        if self.config is None:
            self.config = from_published(status.config)
            self.layout = StateLayout.of(self.config)
            self.transform = np.array(status.transform)

    def on_sample(self, msg) -> None:
        self.arrived("sample")
        try:
            k, stamp, topology_id = protocol.decode_sample(msg)
        except InputError:
            return
        if topology_id != self.topology_id:
            self.topology_id, self.last_switch = topology_id, k
        self.sample = k
        self.stamps[stamp] = k
        _keep_newest(self.stamps, self.KEPT_INSTANTS)

    def on_state(self, msg) -> None:
        self.arrived("states")
        if self.config is None:
            return
        try:
            stamp, decoded = protocol.decode_states(msg, self.config.agents, self.layout)
        except InputError:
            return
        states = self.states.setdefault(stamp, {})
        states.update(decoded)
        _keep_newest(self.states, self.KEPT_INSTANTS)
        if len(states) == self.config.agents:
            self.last_complete = (stamp, states)
            for old in [s for s in self.states if s < stamp]:
                del self.states[old]

    def render(self) -> str:
        rates = "  ".join(f"{kind} {len(queue)}/s" for kind, queue in self.arrivals.items())
        lines = [
            f"run: {self.phase}    sample: {self.sample}    last topology change: sample "
            f"{self.last_switch}",
            f"message rates: {rates}",
        ]
        if self.last_complete is not None and self.config is not None:
            stamp, states = self.last_complete
            n = self.config.agents
            # (agents, dimensions, n)
            team = np.array([self.layout.array(states[i]) for i in range(n)])
            lines.append(
                f"at t = {stamp * 1e-9:.6f} s (sample {self.stamps.get(stamp)}): "
                f"disagreement {state_disagreement(team):.3e}   V "
                f"{state_lyapunov(team, self.transform):.3e}"
            )
            columns = (
                ["position [m]", "velocity [m/s]"][: team.shape[2]]
                if self.layout.per_axis
                else ["state, axis by axis"]
            )
            lines.append(f"{'agent':>8}" + "".join(f" {column:>30}" for column in columns))
            for i in range(min(n, 20)):
                cells = (
                    [team[i, :, c] for c in range(len(columns))]
                    if self.layout.per_axis
                    else [team[i].ravel()]
                )
                lines.append(
                    f"{i:>8}"
                    + "".join(f" {np.array2string(cell, precision=4):>30}" for cell in cells)
                )
            if n > 20:
                lines.append(f"... {n - 20} more agents")
        return "\n".join(lines)


def _keep_newest(entries: dict, count: int) -> None:
    """Drop the entries first put in until ``count`` are left."""
    while len(entries) > count:
        del entries[next(iter(entries))]


def watch(duration: float | None, interval: float, plain: bool, out=sys.stdout) -> int:
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import UInt64MultiArray

    view = _TeamView()
    inspector = Inspector()
    node = inspector.node
    try:
        node.create_subscription(
            DiagnosticStatus, protocol.RUN_STATUS_TOPIC, view.on_run_status, protocol.LATCHED_QOS
        )
        node.create_subscription(
            UInt64MultiArray, protocol.SAMPLE_TOPIC, view.on_sample, protocol.STREAM_READER_QOS
        )
        node.create_subscription(
            JointState, protocol.STATES_TOPIC, view.on_state, protocol.STREAM_READER_QOS
        )
        node.create_subscription(
            Image,
            protocol.TOPOLOGY_TOPIC,
            lambda msg: view.arrived("topology"),
            protocol.TOPOLOGY_READER_QOS,
        )
        start = time.monotonic()
        while inspector.context.ok() and (duration is None or time.monotonic() - start < duration):
            inspector.spin(interval)
            frame = view.render()
            print(frame + "\n" if plain else "\033[H\033[2J" + frame, file=out, flush=True)
            if view.phase in ("finished", "aborted"):
                break
        return 0
    finally:
        inspector.close()
