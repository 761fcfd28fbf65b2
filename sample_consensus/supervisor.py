"""SupervisorNode: draws the sampling instants and topologies, and runs the lockstep.

The schedule comes from the core's ``draw_schedule`` (the simulator's own), every topology is
validated against the certified region before it is published, and sample 0 goes out only once
every agent has said it is ready (its subscriptions matched every publisher it needs) and the
supervisor's state subscription has matched every agent: discovery, not sleeping. Sample k+1 is published when all N states stamped t_k are
in (lockstep), and in paced mode also not before h_k * time_scale of wall time has passed.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import UInt64MultiArray

from . import __version__, protocol
from .certificate import certify
from .design import controller
from .dynamics import seconds
from .errors import InputError
from .schedule import draw_schedule
from .simulate import disagreement, lyapunov
from .spin import node_main
from .topology import validate_topology


class SupervisorNode(Node):
    """Runs one experiment: the schedule of (seed, run 0), the lockstep, the report."""

    def __init__(self, *, context=None, parameter_overrides=(), node_name: str = "supervisor"):
        super().__init__(node_name, context=context, parameter_overrides=list(parameter_overrides))
        self.config = protocol.declare_experiment(self)
        self.paced = protocol.declare_checked(self, "paced", False, bool)
        self.time_scale = protocol.declare_checked(self, "time_scale", 1.0, float, minimum=0.0)
        self.out_dir = protocol.declare_checked(self, "out_dir", "", str)
        self.start_timeout = protocol.declare_checked(self, "start_timeout", 60.0, float, minimum=0.0)
        self.observers = self._observers()
        self.gain, self.transform = controller(self.config.region, self.config.gain)
        self.certificate = certify(self.gain, self.transform, self.config.region)
        if not self.certificate.certified:
            raise InputError(f"gain {self.gain.tolist()} is not certified for {self.config.region}")
        self.file_topologies = self.config.topologies_from_file()
        self.schedule = draw_schedule(self.config, file_topologies=self.file_topologies)
        for index, weights in enumerate(self.schedule.weights):
            validate_topology(weights, self.config.region, f"scheduled topology {index}")
        self.stamps_ns = self.schedule.stamps_ns

        n, d, steps = self.config.agents, self.config.dimensions, self.config.steps
        self.position = np.full((steps + 1, n, d), np.nan)
        self.velocity = np.full((steps + 1, n, d), np.nan)
        self.disagreement: list[float] = []
        self.lyapunov: list[float] = []
        self.received = np.zeros(steps + 1, dtype=int)
        self.ready_agents: dict[str, dict[str, str]] = {}   # agent -> its latest 'ready' values
        self.dropped: dict[str, int] = {}
        self.k = -1                          # last sample published
        self.topology_stamp_ns = 0
        self.phase = "waiting"
        self.report: dict | None = None
        self._created = time.monotonic()
        self._started_wall = 0.0
        self._published_wall = 0.0
        self._last_progress = 0.0

        self.sample_publisher = self.create_publisher(UInt64MultiArray, protocol.SAMPLE_TOPIC, protocol.STREAM_QOS)
        self.topology_publisher = self.create_publisher(Image, protocol.TOPOLOGY_TOPIC, protocol.TOPOLOGY_QOS)
        self.run_publisher = self.create_publisher(DiagnosticStatus, protocol.RUN_STATUS_TOPIC, protocol.LATCHED_QOS)
        self.state_subscription = self.create_subscription(
            JointState, protocol.STATES_TOPIC, self._on_state, protocol.STREAM_READER_QOS)
        self.agent_status_subscription = self.create_subscription(
            DiagnosticStatus, protocol.AGENT_STATUS_TOPIC, self._on_agent_status, protocol.LATCHED_READER_QOS)
        self._publish_run_status("waiting")
        self.timer = self.create_timer(0.005 if self.paced else 0.02, self._tick)

    def _observers(self) -> list[str]:
        """Nodes besides the agents (a recorder) that must be ready before sample 0."""
        value = self.declare_parameter("observers", None, protocol.ParameterDescriptor(dynamic_typing=True)).value
        if value is None:
            return []
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
            raise InputError(f"observers: must be a list of node names, e.g. [recorder] (got {value!r})")
        return list(value)

    @property
    def done(self) -> bool:
        return self.phase in ("finished", "aborted")

    # --- status -------------------------------------------------------------------------------

    def _publish_run_status(self, phase: str, level=DiagnosticStatus.OK, **extra) -> None:
        self.phase = phase
        topologies = {} if self.file_topologies is None else {"topologies": json.dumps(self.file_topologies.tolist())}
        self.run_publisher.publish(protocol.status_message(
            self.get_name(), phase, level, sample=self.k, steps=self.config.steps,
            gain=json.dumps(self.gain.tolist()), transform=json.dumps(self.transform.tolist()),
            config=json.dumps(self.config.parameters()), version=__version__, **topologies, **extra))

    def _on_agent_status(self, msg: DiagnosticStatus) -> None:
        if msg.message == "ready":
            self.ready_agents[msg.name] = protocol.status_values(msg)
        elif msg.level == DiagnosticStatus.ERROR and not self.done:
            self._abort(f"{msg.name} failed: {msg.message}")

    def _abort(self, reason: str) -> None:
        self.get_logger().error(reason)
        self._finish("aborted", reason)

    # --- the lockstep -------------------------------------------------------------------------

    def _tick(self) -> None:
        if self.phase == "waiting":
            n = self.config.agents
            expected = {protocol.agent_name(i) for i in range(n)}
            if self._everyone_matched(expected) and set(self.observers) <= set(self.ready_agents):
                self._started_wall = time.monotonic()
                self._publish_run_status("running")
                self._publish_sample(0)
            elif time.monotonic() - self._created > self.start_timeout:
                missing = sorted((expected | set(self.observers)) - set(self.ready_agents))
                self._abort(f"not every agent was ready within {self.start_timeout:.0f} s; missing: {', '.join(missing[:10])}")
        elif self.phase == "running" and self.paced:
            self._maybe_publish_next()

    def _everyone_matched(self, expected: set[str]) -> bool:
        """Every agent ready, and every match on both sides: each agent's state writer has matched
        every host's reader, every observer's and ours; our writers have matched every host and
        observer."""
        if not expected <= set(self.ready_agents):
            return False
        readers = len({self.ready_agents[name].get("host") for name in expected}) + len(self.observers)
        return (all(int(self.ready_agents[name].get("state_readers", 0)) >= readers + 1 for name in expected)
                and self.sample_publisher.get_subscription_count() >= readers
                and self.topology_publisher.get_subscription_count() >= readers
                and self.state_subscription.get_publisher_count() >= len(expected))

    def _publish_sample(self, k: int) -> None:
        stamp_ns = int(self.stamps_ns[k])
        if self.schedule.switches_at(k):
            weights = self.schedule.weights[self.schedule.topology_index[k]]
            self.topology_publisher.publish(protocol.topology_message(weights, stamp_ns))
            self.topology_stamp_ns = stamp_ns
        self.k = k
        self._published_wall = time.monotonic()
        self.sample_publisher.publish(protocol.sample_message(k, stamp_ns, self.topology_stamp_ns))

    def _on_state(self, msg: JointState) -> None:
        if self.phase != "running":
            return
        try:
            index, stamp_ns, position, velocity = protocol.decode_state(msg, self.config.agents, self.config.dimensions)
        except InputError as error:
            self._count_drop("malformed state", str(error))
            return
        k = self.k
        if stamp_ns != self.stamps_ns[k]:
            self._count_drop("state not of the current sample", f"{msg.header.frame_id} at t={stamp_ns} ns")
            return
        if not np.isnan(self.position[k, index, 0]):
            self._count_drop("duplicate state", f"{msg.header.frame_id} at t={stamp_ns} ns")
            return
        self.position[k, index] = position
        self.velocity[k, index] = velocity
        self.received[k] += 1
        if self.received[k] == self.config.agents:
            self._sample_complete(k)

    def _count_drop(self, cause: str, detail: str) -> None:
        self.dropped[cause] = self.dropped.get(cause, 0) + 1
        self.get_logger().warning(f"dropped a message ({cause}): {detail}", throttle_duration_sec=1.0)

    def _sample_complete(self, k: int) -> None:
        self.disagreement.append(float(disagreement(self.position[k], self.velocity[k])))
        self.lyapunov.append(float(lyapunov(self.position[k], self.velocity[k], self.transform)))
        self._progress(k)
        if k == self.config.steps or self.disagreement[-1] < self.config.tolerance:
            self._finish("finished", "")
        else:
            self._maybe_publish_next()

    def _maybe_publish_next(self) -> None:
        k = self.k
        if self.received[k] < self.config.agents:
            return
        if self.paced:
            wait = float(seconds(self.schedule.h_ns[k])) * self.time_scale
            if time.monotonic() - self._published_wall < wait:
                return
        self._publish_sample(k + 1)

    def _progress(self, k: int) -> None:
        """One machine-readable line per sample at most every 0.2 s, and at the end."""
        now = time.monotonic()
        if now - self._last_progress >= 0.2 or k == self.config.steps:
            self._last_progress = now
            print(json.dumps({"progress": k, "steps": self.config.steps, "disagreement": self.disagreement[-1],
                              "lyapunov": self.lyapunov[-1]}), flush=True)

    # --- the report ---------------------------------------------------------------------------

    def _finish(self, phase: str, reason: str) -> None:
        completed = int(np.sum(self.received == self.config.agents))
        wall = time.monotonic() - self._started_wall if self._started_wall else 0.0
        v = np.array(self.lyapunov)
        self.report = {
            "outcome": phase, "reason": reason, "samples": completed, "steps": self.config.steps,
            "final_disagreement": self.disagreement[-1] if self.disagreement else None,
            "lyapunov_decreased_every_sample": bool(np.all(np.diff(v) < 0)) if v.size > 1 else None,
            "wall_time_s": wall, "samples_per_second": completed / wall if wall > 0 else None,
            "K": self.gain.tolist(), "T": self.transform.tolist(), "seed": self.config.seed,
            "certified_rate": self.certificate.certified_rate, "config": self.config.parameters(),
            "dropped_messages": dict(self.dropped), "paced": self.paced, "version": __version__,
        }
        level = DiagnosticStatus.OK if phase == "finished" else DiagnosticStatus.ERROR
        self._publish_run_status(phase, level, reason=reason)
        if self.out_dir:
            self.write_outputs(Path(self.out_dir))

    def trajectories(self) -> dict[str, np.ndarray]:
        """The simulator's trajectory schema, with one run and the samples completed."""
        completed = int(np.sum(self.received == self.config.agents))
        intervals = max(completed - 1, 0)
        return {
            "h": seconds(self.schedule.h_ns[:intervals])[None],
            "position": self.position[None, :completed], "velocity": self.velocity[None, :completed],
            "weights": self.schedule.weights[None], "topology_index": self.schedule.topology_index[None, :intervals],
            "disagreement": np.array(self.disagreement)[None], "lyapunov": np.array(self.lyapunov)[None],
        }

    def write_outputs(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(self.report, indent=2))
        np.savez_compressed(out / "trajectories.npz", **self.trajectories())


def main(argv=None) -> int:
    """`supervisor --ros-args --params-file config/example1.yaml [-p paced:=true -p out_dir:=runs/x]`."""
    from rclpy.duration import Duration

    def build(context):
        node = SupervisorNode(context=context)

        def outcome() -> int:
            node.run_publisher.wait_for_all_acked(Duration(seconds=5.0))  # agents learn the end
            if node.report and node.report["outcome"] != "finished":
                print(f"supervisor: run aborted: {node.report['reason']}", file=sys.stderr)
                return 1
            return 0

        return [node], lambda: node.done, outcome

    return node_main("supervisor", sys.argv if argv is None else argv, build)

if __name__ == "__main__":
    sys.exit(main())
