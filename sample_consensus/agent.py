"""AgentNode: one agent's state and the sampled consensus law (the double integrator by default).

At sample k the agent advances its own state from t_{k-1} to t_k under the input it held
(the exact ZOH step of the core), publishes x_i(t_k) stamped t_k, and, once it has the topology
the sample names and every neighbour's state stamped t_k, computes u_i(t_k) and holds it.
Messages are matched by stamp and topology id, never by arrival order: a sample that arrives
early waits in a queue, states of later instants wait in a buffer, and nothing waits inside a
callback. A sample re-issued (same k and t_k, another topology) makes the agent recompute u_k:
that is how the supervisor drops a lost agent; an agent left with no edge has been dropped.
"""

from __future__ import annotations

import sys
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import UInt64MultiArray

from . import protocol
from .config import parse_agent_ids
from .controller import agent_law
from .dynamics import seconds
from .errors import InputError
from .schedule import initial_model_state
from .spin import node_main
from .state_layout import StateLayout
from .topology import laplacian, validate_team_topology

#: Instants whose states may wait for their sample; the lockstep needs at most two.
MAX_BUFFERED_INSTANTS = 8


class AgentNode(Node):
    """Agent ``agent_id``: its state, its held input, its publishers and the sampled law.

    Its messages come through the AgentHost of its process, which subscribes once for all the
    agents it hosts (a process of ten agents then converts each message once, not ten times).
    """

    def __init__(self, agent_id: int, *, context=None, parameter_overrides=()):
        overrides = [*parameter_overrides, Parameter("agent_id", value=agent_id)]
        super().__init__(protocol.agent_name(agent_id), context=context, parameter_overrides=overrides)
        self.agent_id = self.declare_parameter("agent_id", agent_id).value
        self.config = protocol.declare_experiment(self)
        if not 0 <= self.agent_id < self.config.agents:
            raise InputError(f"agent_id: must be in 0..{self.config.agents - 1} (got {self.agent_id})")
        self.start_timeout = protocol.declare_checked(self, "start_timeout", 120.0, float, minimum=0.0)
        self.supervisor_timeout = protocol.declare_checked(self, "supervisor_timeout", 3.0, float, minimum=0.0)
        self.law, _ = agent_law(self.config)
        self.layout = StateLayout.of(self.config)
        self.state = initial_model_state(self.config, self.layout.states)[self.agent_id]   # (dimensions, n)
        self.held_input = np.zeros((self.config.dimensions, self.layout.inputs))
        self.last_stamp_ns: int | None = None

        self.pending_samples: deque[tuple[int, int, int]] = deque()
        self.current: tuple[int, int, int] | None = None     # sample whose input is not computed yet
        self.taken: tuple[int, int, int] | None = None       # the last sample whose input was computed
        self.rows: dict[int, tuple] = {}                     # topology id -> (own row, neighbours)
        self.refused_topologies: set[int] = set()
        self.neighbour_states: dict[int, dict[int, list]] = {}   # t ns -> agent -> flat state
        self.recent_stamps: deque[int] = deque(maxlen=4)     # instants of the latest samples
        self.dropped = protocol.DropCounter()
        self.finished = False
        self.failure: str | None = None

        self.state_publisher = self.create_publisher(JointState, protocol.STATES_TOPIC, protocol.STREAM_QOS)
        self.status_publisher = self.create_publisher(DiagnosticStatus, protocol.AGENT_STATUS_TOPIC, protocol.LATCHED_QOS)
        self.publish_status("waiting for discovery")

    def publish_status(self, message: str, level=DiagnosticStatus.OK, **values) -> None:
        dropped = ",".join(f"{cause}={count}" for cause, count in sorted(self.dropped.items()))
        self.status_publisher.publish(protocol.status_message(
            self.get_name(), message, level, agent_id=self.agent_id, dropped=dropped, **values))

    def fail(self, reason: str) -> None:
        self.failure = reason
        self.finished = True
        self.get_logger().error(reason)
        self.publish_status(reason, DiagnosticStatus.ERROR)

    def drop(self, cause: str, detail: str, level: str = "warning") -> None:
        """Count a dropped message; log it at most once a second per cause."""
        if self.dropped.count(cause):
            getattr(self.get_logger(), level)(f"dropped ({cause}, {self.dropped[cause]} so far): {detail}")
            self.publish_status("running", DiagnosticStatus.WARN)

    # --- inputs, already decoded by the host ----------------------------------------------------

    def take_sample(self, sample: tuple[int, int, int]) -> None:
        self.pending_samples.append(sample)
        self._advance()

    def take_topology(self, topology_id: int, weights: np.ndarray | None, error: str = "") -> None:
        """A validated topology, or (weights None) one refused for leaving the certified region."""
        if weights is None:
            self.refused_topologies.add(topology_id)
            self.drop("refused topology", error, level="error")
        else:
            row = laplacian(weights)[self.agent_id]
            self.rows[topology_id] = (row[None, :], [int(j) for j in np.flatnonzero(row)])
        self._advance()

    def take_state(self, index: int, stamp_ns: int, values: list, frame: str) -> None:
        if index == self.agent_id:
            if stamp_ns != self.last_stamp_ns or values != self.state.ravel().tolist():
                self.drop("impostor", f"a state claiming to be {frame} at t={stamp_ns} ns")
            return  # our own sample, echoed back by the shared topic
        if self.last_stamp_ns is not None and stamp_ns < self.last_stamp_ns:
            if stamp_ns not in self.recent_stamps:
                self.drop("stamp not a sample", f"{frame} at t={stamp_ns} ns")
            return  # a neighbour of others, not ours, at a sample already taken
        states = self.neighbour_states.get(stamp_ns)
        if states is None:
            if len(self.neighbour_states) >= MAX_BUFFERED_INSTANTS:
                self.drop("unexpected stamp", f"{frame} at t={stamp_ns} ns")
                return
            states = self.neighbour_states[stamp_ns] = {}
        if index in states:
            same = states[index] == values
            self.drop("duplicate state" if same else "conflicting duplicate",
                      f"{frame} at t={stamp_ns} ns" + ("" if same else ": a second sender claims this agent"))
            return
        states[index] = values
        if self.current is not None and self.current[1] == stamp_ns:
            self._advance()  # a state of another instant changes nothing until its sample starts

    # --- the sampled law ------------------------------------------------------------------------

    def _row_in_force(self, topology_id: int):
        """(Laplacian row, neighbours incl. self) of the topology the sample names; for a refused
        one, the last valid topology before it."""
        if topology_id in self.rows:
            return self.rows[topology_id]
        if topology_id in self.refused_topologies:
            earlier = [t for t in self.rows if t < topology_id]
            if earlier:
                return self.rows[max(earlier)]
        return None

    def _next_sample(self) -> None:
        """Start the next queued sample: step to its instant and publish, or recompute a re-issue."""
        k, stamp_ns, topology_id = self.pending_samples.popleft()
        if self.last_stamp_ns is not None and stamp_ns == self.last_stamp_ns:
            if self.taken is not None and self.taken[:2] == (k, stamp_ns) and self.taken[2] != topology_id:
                self.current = (k, stamp_ns, topology_id)  # re-issued with a new topology: recompute u_k
            else:
                self.drop("duplicate sample", f"sample {k} at t={stamp_ns} ns")
            return
        if self.last_stamp_ns is not None and stamp_ns < self.last_stamp_ns:
            self.drop("stale sample", f"sample {k} at t={stamp_ns} ns")
            return
        if self.last_stamp_ns is not None:
            h = seconds(stamp_ns - self.last_stamp_ns)
            self.state = self.law.step(self.state, self.held_input, h)
        self.last_stamp_ns = stamp_ns
        self.recent_stamps.append(stamp_ns)
        for old in [s for s in self.neighbour_states if s < stamp_ns]:
            if old not in self.recent_stamps:
                self.drop("stamp not a sample", f"{len(self.neighbour_states[old])} state(s) at t={old} ns")
            del self.neighbour_states[old]
        self.state_publisher.publish(protocol.state_message(
            self.agent_id, stamp_ns, self.state, self.held_input, self.layout))
        self.neighbour_states.setdefault(stamp_ns, {})[self.agent_id] = self.state.ravel().tolist()
        self.current = (k, stamp_ns, topology_id)

    def _route_around(self, missing: list[int]) -> bool:
        """Blocked on neighbours that a newer topology (a later sample re-issued after a drop) has
        removed from the team: compute this input with that topology instead. True if so.

        Only a re-issue (a sample queued twice) says that an agent left: a scheduled switch at the
        next sample does not, and the neighbours' states of this instant may still be on their way.
        """
        k, stamp_ns, topology_id = self.current
        queued = set()
        for later, _, newer in self.pending_samples:
            reissued = later in queued
            queued.add(later)
            if reissued and newer > topology_id and newer in self.rows:
                row = self.rows[newer][0][0]
                if all(row[j] == 0 for j in missing) and row.any():
                    self.current = (k, stamp_ns, newer)
                    return True
        return False

    def _advance(self) -> None:
        """Take every step the messages received so far allow."""
        while not self.finished:
            if self.current is not None and self.pending_samples and self.pending_samples[0][:2] == self.current[:2]:
                self.current = self.pending_samples.popleft()  # re-issued while we wait: its topology applies
                continue
            if self.current is None:
                if not self.pending_samples:
                    return
                self._next_sample()
                continue
            k, stamp_ns, topology_id = self.current
            in_force = self._row_in_force(topology_id)
            if in_force is None:
                return
            row, neighbours = in_force
            if not row.any():
                self.finished = True
                self.held_input[:] = 0.0
                self.get_logger().warning(f"dropped from the team at sample {k}; stopping")
                self.publish_status("dropped from the team", sample=k)
                return
            states = self.neighbour_states[stamp_ns]   # our own state is in since the sample started
            missing = [j for j in neighbours if j not in states]
            if missing:
                if not self._route_around(missing):
                    return
                continue
            team = np.zeros((self.config.agents, self.layout.size))
            for j in neighbours:
                team[j] = states[j]
            self.held_input = self.law.input(row, team.reshape(-1, *self.state.shape))[0]
            self.taken, self.current = self.current, None
            for old in [t for t in self.rows if t < topology_id]:
                del self.rows[old]


class AgentHost(Node):
    """The subscriptions of one process's agents: each message is decoded and checked once.

    Before the start it reports, for each agent, that its host's readers have matched every
    publisher they need and how many readers its own state publisher has matched; the supervisor
    starts once every match exists on both sides (a reliable volatile writer sends nothing to a
    reader it has not matched yet). After the start it says every 0.2 s that its agents are alive,
    and watches the supervisor: nothing from it
    (samples, or the run status it repeats every 0.5 s) for ``supervisor_timeout`` seconds, and
    every agent holds zero input, reports it and stops; no first sample within ``start_timeout``
    seconds stops them too.
    """

    def __init__(self, agents: list[AgentNode], *, context=None):
        super().__init__(f"agent_host_{agents[0].agent_id}", context=context)
        self.agents = agents
        self.config = agents[0].config
        self.start_timeout = agents[0].start_timeout
        self.supervisor_timeout = agents[0].supervisor_timeout
        self._created = time.monotonic()
        self._heard_supervisor = time.monotonic()
        self.started = False
        self._reported: dict[int, int] = {}
        self.sample_subscription = self.create_subscription(
            UInt64MultiArray, protocol.SAMPLE_TOPIC, self._on_sample, protocol.STREAM_READER_QOS)
        self.topology_subscription = self.create_subscription(
            Image, protocol.TOPOLOGY_TOPIC, self._on_topology, protocol.TOPOLOGY_READER_QOS)
        self.state_subscription = self.create_subscription(
            JointState, protocol.STATES_TOPIC, self._on_state, protocol.STREAM_READER_QOS, raw=True)
        self.run_subscription = self.create_subscription(
            DiagnosticStatus, protocol.RUN_STATUS_TOPIC, self._on_run_status, protocol.LATCHED_QOS)
        self.status_publisher = self.create_publisher(DiagnosticStatus, protocol.AGENT_STATUS_TOPIC, protocol.LATCHED_QOS)
        self.watch_timer = self.create_timer(0.02, self._watch)
        self.heartbeat_timer = self.create_timer(protocol.HEARTBEAT_PERIOD, self._heartbeat)

    @property
    def done(self) -> bool:
        return all(agent.finished for agent in self.agents)

    def _heartbeat(self) -> None:
        """After the start, the process says its agents are alive: an agent blocked on a lost
        neighbour is then not taken for lost itself (a process dies with all its agents)."""
        if self.started and not self.done:
            alive = ",".join(str(agent.agent_id) for agent in self.agents if not agent.finished)
            self.status_publisher.publish(protocol.status_message(self.get_name(), "alive", agents=alive))

    def _watch(self) -> None:
        now = time.monotonic()
        if not self.started:
            self._report_matches()
            if now - self._created > self.start_timeout and not self.done:
                for agent in self.agents:
                    agent.fail(f"no sample from a supervisor within {self.start_timeout:.0f} s")
            return
        if now - self._heard_supervisor > self.supervisor_timeout and not self.done:
            for agent in self.agents:
                if not agent.finished:
                    agent.held_input[:] = 0.0
                    agent.fail(f"supervisor silent for {self.supervisor_timeout:.1f} s; holding zero input")

    def _report_matches(self) -> None:
        """Say 'ready' once the readers are matched, and again whenever a writer's count changes."""
        if not (self.state_subscription.get_publisher_count() >= self.config.agents
                and self.sample_subscription.get_publisher_count() >= 1
                and self.topology_subscription.get_publisher_count() >= 1
                and self.run_subscription.get_publisher_count() >= 1):
            return
        for agent in self.agents:
            readers = agent.state_publisher.get_subscription_count()
            if self._reported.get(agent.agent_id) != readers:
                self._reported[agent.agent_id] = readers
                agent.publish_status("ready", host=self.get_name(), state_readers=readers)

    def _drop_all(self, cause: str, detail: str) -> None:
        for agent in self.agents:
            agent.drop(cause, detail)

    def _on_run_status(self, msg: DiagnosticStatus) -> None:
        self._heard_supervisor = time.monotonic()
        if msg.message == "running":
            self.started = True  # from now on a silent supervisor is noticed, first sample or not
        if msg.message in ("finished", "aborted"):
            for agent in self.agents:
                if not agent.finished:
                    agent.finished = True
                    agent.publish_status("finished")

    def _on_sample(self, msg: UInt64MultiArray) -> None:
        self._heard_supervisor = time.monotonic()
        try:
            sample = protocol.decode_sample(msg)
        except InputError as error:
            self._drop_all("malformed sample", str(error))
            return
        self.started = True
        for agent in self.agents:
            agent.take_sample(sample)

    def _on_topology(self, msg: Image) -> None:
        try:
            topology_id, effective_ns, weights = protocol.decode_topology(msg, self.config.agents)
        except InputError as error:
            self._drop_all("malformed topology", str(error))
            return
        try:
            validate_team_topology(weights, self.config.region, f"topology {topology_id}")
        except InputError as error:
            for agent in self.agents:
                agent.take_topology(topology_id, None, str(error))
            return
        for agent in self.agents:
            agent.take_topology(topology_id, weights)

    def _on_state(self, data: bytes) -> None:
        try:
            index, stamp_ns, values = protocol.decode_serialized_state(data, self.config.agents, self.agents[0].layout)
        except InputError as error:
            self._drop_all("malformed state", str(error))
            return
        frame = protocol.agent_name(index)
        for agent in self.agents:
            agent.take_state(index, stamp_ns, values, frame)


def host_agents(ids, context, parameter_overrides=()) -> tuple[AgentHost, list[AgentNode]]:
    """The agent nodes of ``ids`` and the host that feeds them, in one context."""
    agents = [AgentNode(agent_id, context=context, parameter_overrides=parameter_overrides) for agent_id in ids]
    return AgentHost(agents, context=context), agents


def _agent_id_parameter(context) -> int:
    """Read agent_id from the command line's parameters before the node, named after it, exists."""
    probe = Node("agent", context=context, start_parameter_services=False, enable_rosout=False)
    try:
        value = probe.declare_parameter("agent_id", descriptor=ParameterDescriptor(dynamic_typing=True)).value
    finally:
        probe.destroy_node()
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"agent_id: must be an integer, e.g. --ros-args -p agent_id:=3 (got {value!r})")
    return value


def main(argv=None) -> int:
    """`agent --ros-args -p agent_id:=3 --params-file config/example1.yaml`; several agents in one
    process with `agent --ids 0,1,2 --ros-args --params-file ...`."""
    import argparse

    from rclpy.utilities import remove_ros_args

    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(prog="agent", description="sample_consensus agent node(s)")
    parser.add_argument("--ids", help="comma-separated agent ids hosted by this process")
    args = parser.parse_args(remove_ros_args(argv)[1:])

    def build(context):
        ids = parse_agent_ids(args.ids, "--ids") if args.ids else [_agent_id_parameter(context)]
        host, agents = host_agents(ids, context)

        def outcome() -> int:
            failures = [f"{agent.get_name()}: {agent.failure}" for agent in agents if agent.failure]
            for failure in failures:
                print(f"agent: {failure}", file=sys.stderr)
            return 1 if failures else 0

        return [host, *agents], lambda: host.done, outcome

    return node_main("agent", argv, build)

if __name__ == "__main__":
    sys.exit(main())
