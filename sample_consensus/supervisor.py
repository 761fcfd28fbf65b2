"""
SupervisorNode: the lockstep's supervisor as a ROS node.

What the supervisor decides (the schedule, the barrier, losing an agent, the report) is
``lockstep.supervisor``'s; this node declares the parameters, decodes what it hears, hands it to
the machine with the time, publishes the actions it returns and writes the run's outputs.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import UInt64MultiArray

from . import protocol
from .errors import InputError
from .lockstep import (
    AGENT_TIMEOUT,
    RUN_STATUS_PERIOD,
    SUPERVISOR_START_TIMEOUT,
    Drop,
    Ended,
    Log,
    Phase,
    Progress,
    PublishRunStatus,
    PublishSample,
    PublishTopology,
)
from .lockstep.supervisor import WATCHED_TOPICS, SupervisorMachine
from .spin import node_arguments, node_main
from .timing import decode_timing


class SupervisorNode(Node):
    """Runs one experiment; the machine is ``machine``, its report ``report`` once it ended."""

    def __init__(self, *, context=None, parameter_overrides=(), node_name: str = "supervisor"):
        super().__init__(node_name, context=context, parameter_overrides=list(parameter_overrides))
        self.seconds = protocol.seconds_of(self)
        config = protocol.declare_experiment(self)
        paced = protocol.declare_checked(self, "paced", False, bool)
        self.out_dir = protocol.declare_checked(self, "out_dir", "", str)
        self.machine = SupervisorMachine(
            config,
            name=self.get_fully_qualified_name(),
            now=self.seconds(),
            paced=paced,
            time_scale=protocol.declare_checked(self, "time_scale", 1.0, float, minimum=0.0),
            start_timeout=protocol.declare_checked(
                self, "start_timeout", SUPERVISOR_START_TIMEOUT, float, minimum=0.0
            ),
            agent_timeout=protocol.declare_checked(
                self, "agent_timeout", AGENT_TIMEOUT, float, minimum=0.0
            ),
            on_agent_loss=protocol.declare_checked(self, "on_agent_loss", "abort", str),
            observers=self._observers(),
            run_id=os.urandom(8).hex(),   # told apart from any other run's latched status
        )
        self.log_limiter = protocol.LogLimiter()
        self.sample_publisher = self.create_publisher(
            UInt64MultiArray, protocol.SAMPLE_TOPIC, protocol.STREAM_QOS
        )
        self.topology_publisher = self.create_publisher(
            Image, protocol.TOPOLOGY_TOPIC, protocol.TOPOLOGY_QOS
        )
        self.run_publisher = self.create_publisher(
            DiagnosticStatus, protocol.RUN_STATUS_TOPIC, protocol.LATCHED_QOS
        )
        self.state_subscription = self.create_subscription(
            JointState, protocol.STATES_TOPIC, self._on_state, protocol.STREAM_READER_QOS, raw=True
        )
        self.agent_status_subscription = self.create_subscription(
            DiagnosticStatus,
            protocol.AGENT_STATUS_TOPIC,
            self._on_agent_status,
            protocol.LATCHED_READER_QOS,
        )
        self.timing_subscription = self.create_subscription(
            DiagnosticStatus, protocol.TIMING_TOPIC, self._on_timing, protocol.STREAM_READER_QOS)
        self._apply(self.machine.start())
        self.timer = self.create_timer(0.005 if paced else 0.02, self._tick)
        self.heartbeat = self.create_timer(RUN_STATUS_PERIOD, self._heartbeat)

    def _observers(self) -> list[str]:
        """Nodes besides the agents (a recorder) that must be ready before sample 0."""
        value = self.declare_parameter(
            "observers", None, protocol.ParameterDescriptor(dynamic_typing=True)
        ).value
        if value is None:
            return []
        if not isinstance(value, (list, tuple)) or not all(
            isinstance(v, str) and v for v in value
        ):
            raise InputError(
                f"observers: must be a list of node names, e.g. [recorder] (got {value!r})"
            )
        return list(value)

    @property
    def done(self) -> bool:
        return self.machine.done

    @property
    def report(self) -> dict | None:
        return self.machine.report

    def trajectories(self) -> dict[str, np.ndarray]:
        return self.machine.trajectories()

    def _apply(self, actions) -> None:
        for action in actions:
            if isinstance(action, PublishSample):
                self.sample_publisher.publish(
                    protocol.serialized_sample(action.k, action.stamp_ns, action.topology_id))
            elif isinstance(action, PublishTopology):
                self.topology_publisher.publish(
                    protocol.topology_message(action.weights, action.stamp_ns, action.topology_id))
            elif isinstance(action, PublishRunStatus):
                self.run_publisher.publish(protocol.run_status_message(
                    self.get_name(), action.status, action.level, self.get_fully_qualified_name()))
            elif isinstance(action, Log):
                protocol.log(self.get_logger(), action.level, action.text)
            elif isinstance(action, Drop) and self.log_limiter.due(action.cause):
                self.get_logger().warning(
                    f"dropped ({action.cause}, {self.machine.dropped[action.cause]} so far): "
                    f"{action.detail}"
                )
            elif isinstance(action, Progress):
                print(json.dumps(action.record), flush=True)
            elif isinstance(action, Ended) and self.out_dir:
                self.write_outputs(Path(self.out_dir))

    # --- events -------------------------------------------------------------------------------

    def _tick(self) -> None:
        if self.machine.phase != Phase.WAITING:
            self._apply(self.machine.on_tick(self.seconds()))
            return
        self._apply(
            self.machine.on_tick(
                self.seconds(),
                self.sample_publisher.get_subscription_count(),
                self.topology_publisher.get_subscription_count(),
                self.state_subscription.get_publisher_count(),
            )
        )
        if self.machine.phase == Phase.RUNNING:
            # the graph as the run starts: a short run may end before a heartbeat
            self._heartbeat()

    def _heartbeat(self) -> None:
        publishers = protocol.publishers_by_topic(self, WATCHED_TOPICS) if not self.done else {}
        self._apply(self.machine.on_heartbeat(publishers, self.seconds()))

    def _on_agent_status(self, msg: DiagnosticStatus) -> None:
        level = protocol.status_level(msg)
        if level is not None:
            self._apply(
                self.machine.on_agent_status(
                    msg.name,
                    msg.message,
                    level,
                    protocol.status_values(msg),
                    self.seconds(),
                    node=msg.hardware_id,
                )
            )

    def _on_timing(self, msg: DiagnosticStatus) -> None:
        try:
            timing = decode_timing(msg.name, msg.message, protocol.status_values(msg),
                                   self.machine.config.agents)
        except InputError as error:
            self._apply(self.machine.on_malformed_state(str(error), "malformed timing"))
            return
        self._apply(self.machine.on_timing(*timing))

    def _on_state(self, data: bytes) -> None:
        try:
            stamp_ns, states = protocol.decode_serialized_states(
                data, self.machine.config.agents, self.machine.layout
            )
        except InputError as error:
            self._apply(self.machine.on_malformed_state(str(error)))
            return
        self._apply(self.machine.on_states(stamp_ns, states, self.seconds()))

    # --- outputs ------------------------------------------------------------------------------

    def write_outputs(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(self.report, indent=2))
        np.savez_compressed(out / "trajectories.npz", **self.trajectories())

    def destroy_node(self):
        from rclpy.duration import Duration

        self._apply(self.machine.interrupt(self.seconds()))
        # The last run status tells the agents to end: a writer destroyed before every reader has
        # it loses it for good if its datagram was dropped (an agent then waited, and failed).
        self.run_publisher.wait_for_all_acked(Duration(seconds=FINAL_STATUS_WAIT))
        return super().destroy_node()


#: s the supervisor waits at its end for every reader to acknowledge its last run status (a dead
#: agent's reader never does); under the shutdown watchdog's SHUTDOWN_TIMEOUT.
FINAL_STATUS_WAIT = 2.0


def main(argv=None) -> int:
    """Run `supervisor --ros-args --params-file config/example1.yaml [-p out_dir:=runs/x]`."""
    from rclpy.duration import Duration

    argv = sys.argv if argv is None else argv
    node_arguments(
        "supervisor", "sample_consensus supervisor: the schedule, the barrier, the report", argv
    )

    def build(context):
        node = SupervisorNode(context=context)

        def outcome() -> int:
            node.run_publisher.wait_for_all_acked(Duration(seconds=5.0))  # agents learn the end
            if node.report and node.report["outcome"] != "finished":
                print(
                    f"supervisor: run {node.report['outcome']}: {node.report['reason']}",
                    file=sys.stderr,
                )
                return 1
            return 0

        return [node], lambda: node.done, outcome

    return node_main("supervisor", argv, build)


if __name__ == "__main__":
    sys.exit(main())
