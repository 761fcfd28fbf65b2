"""
Agent nodes: one ROS node per agent, and one per process holding their subscriptions.

The protocol itself (what a sample, a topology or a state does to an agent) is
``lockstep.agent``'s: these nodes decode each message once per process, hand it to the
process's HostMachine and publish the actions it returns.
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import UInt64MultiArray

from . import protocol
from .config import parse_agent_ids
from .errors import InputError
from .lockstep import (AGENT_START_TIMEOUT, RUN_STATUS_PERIOD, RUNNING, SUPERVISOR_TIMEOUT, Drop,
                       HoldInput, Level, Phase, PublishState, Report)
from .lockstep.agent import SUPERVISOR_TOPICS, HostMachine
from .robot_io import RobotIO
from .spin import node_arguments, node_main


def own_name(name: str) -> list[str]:
    """
    Name one node ``name`` whatever the process's ``__node`` remap says.

    A node's own remap wins over the process's, and one name cannot name several nodes of a
    process.
    """
    return ["--ros-args", "-r", f"__node:={name}"]


class AgentNode(Node):
    """
    Agent ``agent_id``'s node: its parameters and publishers; its machine is ``machine``.

    Its identity on the team's topics is ``agent_<id>`` whatever the node is called: alone in its
    process it takes the process's ``__node`` name (``ros2 run ... name:=``) and namespace; among
    several (``shared``) it keeps ``agent_<id>`` and takes the namespace only, and starts no
    parameter or type description services: seven services, fourteen DDS endpoints a node, that
    a process of hundreds of agents spends most of its start and end on.
    """

    def __init__(
        self, agent_id: int, *, context=None, parameter_overrides=(), shared: bool = False,
        namespace: str | None = None,
    ):
        overrides = [*parameter_overrides, Parameter("agent_id", value=agent_id)]
        if shared:
            overrides.append(Parameter("start_type_description_service", value=False))
        name = protocol.agent_name(agent_id)
        super().__init__(name, context=context, parameter_overrides=overrides,
                         cli_args=own_name(name) if shared else None, namespace=namespace,
                         start_parameter_services=not shared)
        self.agent_id = self.declare_parameter("agent_id", agent_id).value
        self.config = protocol.declare_experiment(self)
        if not 0 <= self.agent_id < self.config.agents:
            raise InputError(
                f"agent_id: must be in 0..{self.config.agents - 1} (got {self.agent_id})"
            )
        self.options = dict(
            start_timeout=protocol.declare_checked(
                self, "start_timeout", AGENT_START_TIMEOUT, float, minimum=0.0
            ),
            supervisor_timeout=protocol.declare_checked(
                self, "supervisor_timeout", SUPERVISOR_TIMEOUT, float, minimum=0.0
            ),
            external=_plant(protocol.declare_checked(self, "plant", "internal", str)),
        )
        self.machine = None                              # set by the host that feeds this agent
        self.publish_states = None                       # the host's: alone, by state_publisher
        self.log_limiter = protocol.LogLimiter()
        self.state_publisher = None if shared else self.create_publisher(
            JointState, protocol.STATES_TOPIC, protocol.STREAM_QOS
        )
        self.status_publisher = self.create_publisher(
            DiagnosticStatus, protocol.AGENT_STATUS_TOPIC, protocol.LATCHED_QOS
        )
        self.robot = None
        if self.options["external"]:
            if not self.config.double_integrator:
                raise InputError(f"plant external: robots follow the double integrator, not the "
                                 f"{self.config.model} model")
            self.robot = RobotIO(self, self.config.dimensions)

    @property
    def finished(self) -> bool:
        return self.machine.finished

    @property
    def failure(self) -> str | None:
        return self.machine.failure

    @property
    def dropped(self) -> dict[str, int]:
        return self.machine.dropped

    def apply_all(self, actions) -> None:
        for action in actions:
            self.apply(action)

    def apply(self, action) -> None:
        if isinstance(action, HoldInput) and self.robot is not None:
            self.robot.hold(action, self.machine.state)
        elif isinstance(action, PublishState):
            self.publish_states([action])
        elif isinstance(action, Report):
            self.status_publisher.publish(protocol.report_message(
                self.machine.name, action, self.get_fully_qualified_name()))
            if action.level == Level.ERROR:
                self.get_logger().error(action.message)
            elif action.message.startswith("dropped from the team"):
                self.get_logger().warning(f"{action.message}; stopping")
        elif isinstance(action, Drop):
            if log_drop(self, self.log_limiter, action, self.dropped) and action.report:
                self.apply(self.machine.report(RUNNING, Level.WARN))

    def destroy_node(self):
        if self.robot is not None:
            self.robot.stop()
        return super().destroy_node()


def log_drop(node: Node, limiter: protocol.LogLimiter, action: Drop, counts: dict) -> bool:
    """Log a refused message, at most once a second per cause; whether it was logged."""
    if not limiter.due(action.cause):
        return False
    protocol.log(node.get_logger(), action.level,
                 f"dropped ({action.cause}, {counts[action.cause]} so far): {action.detail}")
    return True


def _plant(value: str) -> bool:
    """Whether the ``plant`` parameter says the agent drives a robot (external)."""
    if value not in ("internal", "external"):
        raise InputError(f"plant: internal (the exact model) or external (a robot on odom and "
                         f"cmd topics), got {value!r}")
    return value == "external"


class AgentHost(Node):
    """
    The subscriptions of one process's agents: each message is decoded and checked once.

    It publishes their states: a lone agent's as its own message, several agents' of one t_k in
    one message (protocol.batch_message), so a sample costs a delivery per process and reader.
    Before the start it tells the machines whether its readers have matched every publisher they
    need and how many readers each agent's state publisher has matched (a reliable volatile
    writer sends nothing to a reader it has not matched yet); the supervisor starts once every
    match exists on both sides. Its tick drives the machines' watch of the supervisor and the
    process's heartbeat.
    """

    def __init__(self, agents: list[AgentNode], *, context=None):
        self.agents = {agent.agent_id: agent for agent in agents}
        self.config = agents[0].config
        self.seconds = protocol.seconds_of(agents[0])
        self.machine = HostMachine(
            self.config, list(self.agents), now=self.seconds(), **agents[0].options
        )
        super().__init__(self.machine.name, context=context, cli_args=own_name(self.machine.name))
        for agent, machine in zip(agents, self.machine.agents):
            agent.machine = machine
            agent.publish_states = self.publish_states
        self.layout = self.machine.agents[0].layout
        self.batched = len(agents) > 1
        if self.batched:
            self.state_publisher = self.create_publisher(
                JointState, protocol.STATES_TOPIC, protocol.STREAM_QOS)
        self.writer = self if self.batched else agents[0]   # the node that writes the states
        self.sample_subscription = self.create_subscription(
            UInt64MultiArray, protocol.SAMPLE_TOPIC, self._on_sample, protocol.STREAM_READER_QOS,
            raw=True)
        self.topology_subscription = self.create_subscription(
            Image, protocol.TOPOLOGY_TOPIC, self._on_topology, protocol.TOPOLOGY_READER_QOS)
        self.state_subscription = self.create_subscription(
            JointState, protocol.STATES_TOPIC, self._on_state, protocol.STREAM_READER_QOS, raw=True
        )
        self.run_subscription = self.create_subscription(
            DiagnosticStatus, protocol.RUN_STATUS_TOPIC, self._on_run_status, protocol.LATCHED_QOS)
        self.status_publisher = self.create_publisher(
            DiagnosticStatus, protocol.AGENT_STATUS_TOPIC, protocol.LATCHED_QOS
        )
        self.log_limiter = protocol.LogLimiter()
        self._apply([machine.report("waiting for discovery") for machine in self.machine.agents])
        self.watch_timer = self.create_timer(0.02, self._tick)
        self.graph_timer = self.create_timer(RUN_STATUS_PERIOD, self._check_graph)

    @property
    def done(self) -> bool:
        return self.machine.done

    def publish_states(self, actions) -> None:
        """Publish PublishState ``actions``: one message per t_k, each agent's newest state."""
        by_stamp: dict[int, dict] = {}
        for action in actions:
            by_stamp.setdefault(action.stamp_ns, {})[action.agent_id] = action
        host = self.machine.name if self.batched else None
        for stamp_ns, newest in by_stamp.items():
            self.writer.state_publisher.publish(protocol.serialized_states(
                host, stamp_ns, [(a.agent_id, a.state, a.held_input) for a in newest.values()],
                self.layout))

    def _apply(self, actions) -> None:
        states = []
        for action in actions:
            if isinstance(action, PublishState):
                states.append(action)
            elif action.agent_id is None and isinstance(action, Drop):   # a state refused
                if (log_drop(self, self.log_limiter, action, self.machine.dropped)
                        and action.report):
                    self._publish_status(self.machine.report(RUNNING, Level.WARN))
            elif action.agent_id is None:   # the process's own: its heartbeat, an intruder
                self._publish_status(action)
                if action.level != Level.OK:
                    self.get_logger().warning(f"{action.message}: {dict(action.values)}")
            else:
                self.agents[action.agent_id].apply(action)
        if states:
            self.publish_states(states)

    def _publish_status(self, report: Report) -> None:
        self.status_publisher.publish(protocol.report_message(
            self.machine.name, report, self.get_fully_qualified_name()))

    def _tick(self) -> None:
        actions = self.machine.on_tick(self.seconds())
        if not any(machine.started for machine in self.machine.agents):
            # how many state writers there are (one per process) only the supervisor can tell
            matched = (self.state_subscription.get_publisher_count() >= 1
                       and self.sample_subscription.get_publisher_count() >= 1
                       and self.topology_subscription.get_publisher_count() >= 1
                       and self.run_subscription.get_publisher_count() >= 1
                       and all(agent.robot.ready() for agent in self.agents.values()
                               if agent.robot is not None))
            actions += self.machine.on_discovery(
                matched, [self.writer.state_publisher.get_subscription_count()] * len(self.agents),
                self.state_subscription.get_publisher_count(),
                self.writer.get_fully_qualified_name())
        self._apply(actions)

    def _check_graph(self) -> None:
        self._apply(self.machine.on_graph(protocol.publishers_by_topic(self, SUPERVISOR_TOPICS)))

    def _on_run_status(self, msg: DiagnosticStatus) -> None:
        try:
            phase = Phase(msg.message)
        except ValueError:
            self._apply(
                self.machine.each("on_malformed", "malformed run status", repr(msg.message[:40]))
            )
            return
        run_id = protocol.status_values(msg).get("run_id", "")[:64]
        self._apply(self.machine.each("on_run_status", phase, run_id))

    def _on_sample(self, data: bytes) -> None:
        try:
            sample = protocol.decode_serialized_sample(data)
        except InputError as error:
            self._apply(self.machine.each("on_malformed", "malformed sample", str(error)))
            return
        measured = {i: agent.robot.measure(sample[1]) for i, agent in self.agents.items()
                    if agent.robot is not None and sample[1] in agent.machine.sample_of}
        self._apply(self.machine.on_sample(*sample, measured))

    def _on_topology(self, msg: Image) -> None:
        try:
            topology_id, effective_ns, weights = protocol.decode_topology(msg, self.config.agents)
        except InputError as error:
            self._apply(self.machine.each("on_malformed", "malformed topology", str(error)))
            return
        self._apply(self.machine.on_topology(topology_id, weights))

    def _on_state(self, data: bytes) -> None:
        try:
            stamp_ns, states = protocol.decode_serialized_states(
                data, self.config.agents, self.layout
            )
        except InputError as error:
            self._apply(self.machine.on_malformed_state(str(error)))
            return
        self._apply(self.machine.on_states(stamp_ns, states))


def host_agents(ids, context, parameter_overrides=(),
                namespace: str | None = None) -> tuple[AgentHost, list[AgentNode]]:
    """Make the agent nodes of ``ids`` and the host that feeds them, in one context."""
    agents = [
        AgentNode(agent_id, context=context, parameter_overrides=parameter_overrides,
                  shared=len(ids) > 1, namespace=namespace)
        for agent_id in ids
    ]
    return AgentHost(agents, context=context), agents


def _agent_id_parameter(context) -> int:
    """Read agent_id from the command line's parameters before the node, named after it, exists."""
    probe = Node("agent", context=context, start_parameter_services=False, enable_rosout=False)
    try:
        value = probe.declare_parameter(
            "agent_id", descriptor=ParameterDescriptor(dynamic_typing=True)
        ).value
    finally:
        probe.destroy_node()
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(
            f"agent_id: must be an integer, e.g. --ros-args -p agent_id:=3 (got {value!r})"
        )
    return value


#: s an agent's nodes may take to be destroyed: the robot's stand-still command (acknowledged
#: within robot_io.STOP_ACK_TIMEOUT), then the participant's deletion. At a run's end the whole
#: team deletes its participants at once; Fast DDS's deletion can then busy-wait, holding the
#: mutex a discovery callback in flight needs (eProsima/Fast-DDS#6513): about 1 agent exit in
#: 200 here, still spinning 7.5 s later.
AGENT_SHUTDOWN_TIMEOUT = 1.5


def main(argv=None) -> int:
    """
    Run `agent --ros-args -p agent_id:=3 --params-file config/example1.yaml`.

    Several agents in one process: `agent --ids 0,1,2 --ros-args --params-file ...`.
    """
    argv = sys.argv if argv is None else argv
    args = node_arguments("agent", "sample_consensus agent node(s) of one process", argv,
                          ("--ids", "comma-separated agent ids hosted by this process "
                                    "(default: the parameter agent_id)"))

    def build(context):
        ids = parse_agent_ids(args.ids, "--ids") if args.ids else [_agent_id_parameter(context)]
        host, agents = host_agents(ids, context)

        def outcome() -> int:
            failures = [
                f"{agent.get_name()}: {agent.failure}" for agent in agents if agent.failure
            ]
            for failure in failures:
                print(f"agent: {failure}", file=sys.stderr)
            return 1 if failures else 0

        return [host, *agents], lambda: host.done, outcome

    return node_main("agent", argv, build, shutdown_timeout=AGENT_SHUTDOWN_TIMEOUT)


if __name__ == "__main__":
    sys.exit(main())
