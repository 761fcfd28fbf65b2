"""
RecorderNode: every topic of the consensus system into a rosbag2 bag (MCAP storage).

Messages are written as received: the serialized CDR bytes of a raw subscription, with the
receive time as the MCAP log time (the sample instant t_k is the message's own stamp). The run's
provenance (config, K, T, seed, version) comes from the supervisor's latched run status, which is
recorded like any topic and copied into the bag's metadata (custom_data). The bag is flushed every
``flush_interval`` seconds (see bag.py), closed on SIGINT, SIGTERM or the end of the run.

Before the start it reports "ready" on the agent status topic once it has matched every
publisher, so that a supervisor told to wait for it (`-p observers:=[recorder]`) records sample 0.
"""

from __future__ import annotations

import json
import sys
import time

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from . import protocol
from .bag import BagWriter, qos_dict
from .cdr import decode_joint_state
from .errors import InputError
from .lockstep import Phase
from .spin import node_arguments, node_main


class RecorderNode(Node):
    def __init__(self, *, context=None, parameter_overrides=(), node_name: str = "recorder"):
        super().__init__(node_name, context=context, parameter_overrides=list(parameter_overrides))
        folder = protocol.declare_checked(self, "bag", "", str)
        self.flush_interval = protocol.declare_checked(
            self, "flush_interval", 0.5, float, minimum=0.01
        )
        self.drain_timeout = protocol.declare_checked(
            self, "drain_timeout", 2.0, float, minimum=0.0
        )
        if not folder:
            raise InputError("bag: the output folder is required, e.g. -p bag:=runs/bag1")
        self.bag = BagWriter(folder)
        self.agents: int | None = None
        self.run_phase = ""
        self.final_sample = -1
        self.states_at: dict[int, int] = {}
        self.sample_stamps: dict[int, int] = {}
        self._finished_at: float | None = None
        self.done = False
        self.reported_writers = None   # the state writers matched when it last said 'ready'
        self.subscriptions_by_topic = {}
        for topic, msg_type, writer_qos, reader_qos in protocol.system_topics():
            self.bag.add_topic(topic, protocol.type_name(msg_type), [qos_dict(writer_qos)])
            self.subscriptions_by_topic[topic] = self.create_subscription(
                msg_type, topic, self._writer_for(topic, msg_type), reader_qos, raw=True)
        self.status_publisher = self.create_publisher(
            DiagnosticStatus, protocol.AGENT_STATUS_TOPIC, protocol.LATCHED_QOS
        )
        self.flush_timer = self.create_timer(self.flush_interval, self._flush)
        self.watch_timer = self.create_timer(0.02, self._watch)

    def _writer_for(self, name: str, msg_type):
        def write(data: bytes) -> None:
            self.bag.write(name, time.time_ns(), data)
            if msg_type is DiagnosticStatus and name.endswith(protocol.RUN_STATUS_TOPIC):
                self._on_run_status(deserialize_message(data, DiagnosticStatus))
            elif name.endswith(protocol.STATES_TOPIC) or name.endswith(protocol.SAMPLE_TOPIC):
                self._count(name, data, msg_type)
        return write

    def _count(self, name: str, data: bytes, msg_type) -> None:
        """
        Track the instants seen, to know when the last sample's states are all in.

        A state's stamp is read from its bytes, as the agents read theirs: N states a sample come
        in.
        """
        if name.endswith(protocol.SAMPLE_TOPIC):
            k, stamp_ns, _ = protocol.decode_sample(deserialize_message(data, msg_type))
            self.sample_stamps[k] = stamp_ns
        else:
            stamp_ns = decode_joint_state(data).stamp_ns
            self.states_at[stamp_ns] = self.states_at.get(stamp_ns, 0) + 1

    def _on_run_status(self, msg: DiagnosticStatus) -> None:
        try:
            status = protocol.decode_run_status(msg)
        except InputError:
            return   # not the supervisor's payload: recorded, but it says nothing of the run
        self.run_phase = status.phase.value
        self.agents = int(status.config["agents"])
        self.bag.custom_data.update(
            {
                "sample_consensus.config": json.dumps(status.config),
                "sample_consensus.K": json.dumps(status.gain),
                "sample_consensus.T": json.dumps(status.transform),
                "sample_consensus.seed": str(status.config["seed"]),
                "sample_consensus.version": status.version,
            }
        )
        if status.topologies is not None:
            self.bag.custom_data["sample_consensus.topologies"] = json.dumps(status.topologies)
        if status.phase in (Phase.FINISHED, Phase.ABORTED) and self._finished_at is None:
            self._finished_at = time.monotonic()
            self.final_sample = status.sample

    def _watch(self) -> None:
        if self.agents is not None and self._finished_at is None:
            # said again as more state writers match: the supervisor knows how many there are
            subs = self.subscriptions_by_topic
            writers = subs[protocol.STATES_TOPIC].get_publisher_count()
            if (writers >= 1 and writers != self.reported_writers
                    and subs[protocol.SAMPLE_TOPIC].get_publisher_count() >= 1
                    and subs[protocol.TOPOLOGY_TOPIC].get_publisher_count() >= 1):
                self.reported_writers = writers
                self.status_publisher.publish(
                    protocol.status_message(
                        self.get_name(),
                        "ready",
                        node=self.get_fully_qualified_name(),
                        observer="true",
                        state_writers=str(writers),
                    )
                )
        if self._finished_at is not None:
            stamp = self.sample_stamps.get(self.final_sample)
            complete = stamp is not None and self.states_at.get(stamp, 0) >= (self.agents or 0)
            if complete or time.monotonic() - self._finished_at > self.drain_timeout:
                self.done = True

    def _flush(self) -> None:
        if not self.bag.closed:
            self.bag.flush()

    def destroy_node(self):
        self.bag.close()
        return super().destroy_node()


def main(argv=None) -> int:
    """Run `recorder --ros-args -p bag:=runs/bag1` until the run ends, SIGINT or SIGTERM."""
    argv = sys.argv if argv is None else argv
    node_arguments(
        "recorder", "sample_consensus recorder: every team topic into a rosbag2 (MCAP)", argv
    )

    def build(context):
        node = RecorderNode(context=context)
        return [node], lambda: node.done, lambda: 0

    return node_main("recorder", argv, build)


if __name__ == "__main__":
    sys.exit(main())
