"""SupervisorNode: draws the sampling instants and topologies, and runs the lockstep.

The schedule comes from the core's ``draw_schedule`` (the simulator's own), every topology is
validated against the certified region before it is published, and sample 0 goes out only once
every agent has said it is ready (its subscriptions matched every publisher it needs) and every
match exists on both sides: discovery, not sleeping. Sample k+1 is published when the states
stamped t_k of every agent in the team are in (lockstep), in paced mode also not before
h_k * time_scale of wall time has passed.

An agent whose state does not come within ``agent_timeout`` seconds is lost: the run aborts
(``on_agent_loss: abort``), or (``drop``) the agent leaves the team: the topology in force, and
every later one, is rebuilt on the others inside the certified region and sample k is re-issued
with it.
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
from .controller import agent_law
from .dynamics import seconds
from .errors import InputError
from .schedule import draw_schedule
from .simulate import SimulationResult, state_disagreement, state_lyapunov
from .spin import node_main
from .state_layout import StateLayout
from .topology import nonzero_spectrum, random_topologies, validate_topology

LOSS_POLICIES = ("abort", "drop")
#: What the ROS graph calls a node whose name discovery has not brought yet.
UNNAMED_NODE = "_NODE_NAME_UNKNOWN_"
#: Heartbeats (0.5 s apart) a publisher may stay nameless before it counts as foreign.
UNNAMED_CHECKS = 4


class SupervisorNode(Node):
    """Runs one experiment: the schedule of (seed, run 0), the lockstep, the report."""

    def __init__(self, *, context=None, parameter_overrides=(), node_name: str = "supervisor"):
        super().__init__(node_name, context=context, parameter_overrides=list(parameter_overrides))
        self.config = protocol.declare_experiment(self)
        self.paced = protocol.declare_checked(self, "paced", False, bool)
        self.time_scale = protocol.declare_checked(self, "time_scale", 1.0, float, minimum=0.0)
        self.out_dir = protocol.declare_checked(self, "out_dir", "", str)
        self.start_timeout = protocol.declare_checked(self, "start_timeout", 60.0, float, minimum=0.0)
        self.agent_timeout = protocol.declare_checked(self, "agent_timeout", 2.0, float, minimum=0.0)
        self.on_agent_loss = protocol.declare_checked(self, "on_agent_loss", "abort", str)
        if self.on_agent_loss not in LOSS_POLICIES:
            raise InputError(f"on_agent_loss: must be one of {', '.join(LOSS_POLICIES)} (got {self.on_agent_loss!r})")
        self.observers = self._observers()
        law, self.transform = agent_law(self.config)
        self.gain = law.gain[0] if law.double_integrator else law.gain
        self.certificate = certify(law.gain, self.transform, self.config.region, law.a, law.b)
        if not self.certificate.certified:
            raise InputError(f"gain {self.gain.tolist()} is not certified for {self.config.region}")
        self.layout = StateLayout.of(self.config)
        self.file_topologies = self.config.topologies_from_file()
        self.schedule = draw_schedule(self.config, file_topologies=self.file_topologies)
        for index, weights in enumerate(self.schedule.weights):
            validate_topology(weights, self.config.region, f"scheduled topology {index}")
        self.stamps_ns = self.schedule.stamps_ns

        n, d, steps = self.config.agents, self.config.dimensions, self.config.steps
        self.state = np.full((steps + 1, n, d, self.layout.states), np.nan)
        self.active = np.ones(n, dtype=bool)
        self.disagreement: list[float] = []
        self.lyapunov: list[float] = []
        self.completed = 0
        self.ready_agents: dict[str, dict[str, str]] = {}   # agent -> its latest 'ready' values
        self.last_heard = np.zeros(n)                       # monotonic time of each agent's last message
        self.agent_reports: dict[str, str] = {}             # agent -> its latest 'dropped' counts
        self.dropped = protocol.DropCounter()
        self.events: list[dict] = []
        self.foreign_publishers: set[tuple[str, str]] = set()
        self._unnamed_checks: dict[str, int] = {}           # topic -> checks in a row with a nameless publisher
        self.k = -1                          # last sample published
        self.topology_id = -1                # last topology published
        self.in_force: np.ndarray | None = None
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
            JointState, protocol.STATES_TOPIC, self._on_state, protocol.STREAM_READER_QOS, raw=True)
        self.agent_status_subscription = self.create_subscription(
            DiagnosticStatus, protocol.AGENT_STATUS_TOPIC, self._on_agent_status, protocol.LATCHED_READER_QOS)
        self._publish_run_status("waiting")
        self.timer = self.create_timer(0.005 if self.paced else 0.02, self._tick)
        self.heartbeat = self.create_timer(0.5, self._heartbeat)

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
        return self.phase in ("finished", "aborted", "interrupted")

    # --- status -------------------------------------------------------------------------------

    def _publish_run_status(self, phase: str, level=DiagnosticStatus.OK, **extra) -> None:
        self.phase = phase
        topologies = {} if self.file_topologies is None else {"topologies": json.dumps(self.file_topologies.tolist())}
        self.run_publisher.publish(protocol.status_message(
            self.get_name(), phase, level, sample=self.k, steps=self.config.steps,
            gain=json.dumps(self.gain.tolist()), transform=json.dumps(self.transform.tolist()),
            config=json.dumps(self.config.parameters()), version=__version__, **topologies, **extra))

    def _heartbeat(self) -> None:
        """Repeat the run status while running, so agents can tell a silent supervisor from a slow one."""
        if self.phase == "running":
            self._publish_run_status("running")
            self._check_foreign_publishers()

    def _heard(self, name: str) -> None:
        index = protocol.agent_index(name, self.config.agents)
        if index is not None:
            self.last_heard[index] = time.monotonic()

    def _on_agent_status(self, msg: DiagnosticStatus) -> None:
        self._heard(msg.name)
        values = protocol.status_values(msg)
        if msg.message == "alive":  # a process's heartbeat, for all its agents
            for agent in filter(None, values.get("agents", "").split(",")):
                if agent.isdigit():
                    self._heard(protocol.agent_name(int(agent)))
            return
        if values.get("dropped"):
            self.agent_reports[msg.name] = values["dropped"]
        if msg.message == "ready":
            self.ready_agents[msg.name] = values
        elif msg.level == DiagnosticStatus.ERROR and not self.done:
            self._abort(f"{msg.name} failed: {msg.message}")

    def _check_foreign_publishers(self) -> None:
        """Publishers that are not the team's: an impostor shows as an extra endpoint.

        The graph can know an endpoint before the name of its node (it then says
        _NODE_NAME_UNKNOWN_): such an endpoint counts as foreign only once it has stayed nameless
        for UNNAMED_CHECKS checks in a row (a non-ROS writer, say), not on its first sight.
        """
        own = {protocol.agent_name(i) for i in range(self.config.agents)}
        for topic, allowed in ((protocol.STATES_TOPIC, own), (protocol.SAMPLE_TOPIC, {self.get_name()}),
                               (protocol.TOPOLOGY_TOPIC, {self.get_name()})):
            infos = self.get_publishers_info_by_topic("/" + topic)
            per_node: dict[str, int] = {}
            for info in infos:
                per_node[info.node_name] = per_node.get(info.node_name, 0) + 1
            unnamed = UNNAMED_NODE in per_node
            self._unnamed_checks[topic] = self._unnamed_checks.get(topic, 0) + 1 if unnamed else 0
            if unnamed and self._unnamed_checks[topic] < UNNAMED_CHECKS:
                del per_node[UNNAMED_NODE]
            for node, count in per_node.items():
                if (node not in allowed or count > 1) and (topic, node) not in self.foreign_publishers:
                    self.foreign_publishers.add((topic, node))
                    what = f"a second publisher in the name of {node}" if node in allowed else f"foreign node {node!r}"
                    self.get_logger().error(f"{what} publishes on /{topic}")
                    self.events.append({"sample": self.k, "event": "foreign publisher", "topic": "/" + topic,
                                        "node": node, "publishers": count})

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
                self.get_logger().info(f"every agent is ready after {self._started_wall - self._created:.2f} s; "
                                       "starting sample 0")
                self._publish_run_status("running")
                self._check_foreign_publishers()
                self._publish_sample(0)
            elif time.monotonic() - self._created > self.start_timeout:
                missing = sorted((expected | set(self.observers)) - set(self.ready_agents))
                self._abort(f"not every agent was ready within {self.start_timeout:.0f} s; missing: {', '.join(missing[:10])}")
        elif self.phase == "running":
            if self.paced:
                self._maybe_publish_next()
            self._check_for_lost_agents()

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

    def _publish_topology(self, weights: np.ndarray, stamp_ns: int) -> None:
        self.topology_id += 1
        self.in_force = weights
        self.topology_publisher.publish(protocol.topology_message(weights, stamp_ns, self.topology_id))

    def _publish_sample(self, k: int) -> None:
        stamp_ns = int(self.stamps_ns[k])
        if self.schedule.switches_at(k):
            scheduled = self.schedule.weights[self.schedule.topology_index[k]]
            weights = scheduled if self.active.all() else self._team_topology(scheduled, k)
            if weights is None:
                return
            self._publish_topology(weights, stamp_ns)
        self.k = k
        self._published_wall = time.monotonic()
        self.sample_publisher.publish(protocol.sample_message(k, stamp_ns, self.topology_id))

    def _on_state(self, data: bytes) -> None:
        if self.phase != "running":
            return
        try:
            index, stamp_ns, values = protocol.decode_serialized_state(data, self.config.agents, self.layout)
        except InputError as error:
            self._count_drop("malformed state", str(error))
            return
        self.last_heard[index] = time.monotonic()
        k = self.k
        if stamp_ns != self.stamps_ns[k]:
            self._count_drop("state not of the current sample", f"{protocol.agent_name(index)} at t={stamp_ns} ns")
            return
        if not self.active[index]:
            self._count_drop("state of a dropped agent", f"{protocol.agent_name(index)} at t={stamp_ns} ns")
            return
        if not np.isnan(self.state[k, index, 0, 0]):
            same = self.state[k, index].ravel().tolist() == values
            self._count_drop("duplicate state" if same else "conflicting duplicate", f"{protocol.agent_name(index)} at t={stamp_ns} ns")
            return
        self.state[k, index] = self.layout.array(values)
        if self._complete(k):
            self._sample_complete(k)

    def _complete(self, k: int) -> bool:
        return not np.isnan(self.state[k, self.active, 0, 0]).any()

    def _count_drop(self, cause: str, detail: str) -> None:
        """Count a dropped message; log it at most once a second per cause."""
        if self.dropped.count(cause):
            self.get_logger().warning(f"dropped ({cause}, {self.dropped[cause]} so far): {detail}")

    def _sample_complete(self, k: int) -> None:
        team = self.active
        self.completed = k + 1
        self.disagreement.append(float(state_disagreement(self.state[k, team])))
        self.lyapunov.append(float(state_lyapunov(self.state[k, team], self.transform)))
        self._progress(k)
        if k == self.config.steps or self.disagreement[-1] < self.config.tolerance:
            self._finish("finished", "")
        else:
            self._maybe_publish_next()

    def _maybe_publish_next(self) -> None:
        k = self.k
        if k < 0 or not self._complete(k) or len(self.disagreement) <= k:
            return
        if self.paced:
            wait = float(seconds(self.schedule.h_ns[k])) * self.time_scale
            if time.monotonic() - self._published_wall < wait:
                return
        self._publish_sample(k + 1)

    # --- losing an agent ----------------------------------------------------------------------

    def _check_for_lost_agents(self) -> None:
        """An agent whose state of sample k is missing after agent_timeout, and that has sent
        nothing (no state, no heartbeat) for that long, is lost. One that is still heard is
        blocked on a lost neighbour; it goes on once the lost one is dropped."""
        k = self.k
        if k < 0 or self._complete(k):
            return
        now = time.monotonic()
        waited = now - self._published_wall
        if waited <= self.agent_timeout:
            return
        missing = self.active & np.isnan(self.state[k, :, 0, 0])
        lost = [int(i) for i in np.flatnonzero(missing & (now - self.last_heard > self.agent_timeout))]
        if not lost:
            if waited > 5 * self.agent_timeout:
                self._abort(f"sample {k} stalled: {', '.join(protocol.agent_name(i) for i in np.flatnonzero(missing))} "
                            f"still heard but sent no state for {waited:.1f} s")
            return
        names = ", ".join(protocol.agent_name(i) for i in lost)
        self.events.append({"sample": k, "event": "agent lost", "agents": lost, "policy": self.on_agent_loss,
                            "waited_s": round(waited, 3)})
        if self.on_agent_loss == "abort":
            self._abort(f"lost {names} at sample {k}: no state within {self.agent_timeout:.1f} s")
            return
        self.get_logger().warning(f"lost {names} at sample {k}; dropping from the team")
        self.active[lost] = False
        if self.active.sum() < 2:
            self._abort(f"lost {names} at sample {k}: fewer than two agents left")
            return
        weights = self._team_topology(self.in_force, k)
        if weights is None:
            return
        self._publish_topology(weights, int(self.stamps_ns[k]))
        self._published_wall = time.monotonic()
        self.sample_publisher.publish(protocol.sample_message(k, int(self.stamps_ns[k]), self.topology_id))
        if self._complete(k):
            self._sample_complete(k)

    def _team_topology(self, weights: np.ndarray, k: int) -> np.ndarray | None:
        """``weights`` on the agents still in the team, inside the certified region: the dropped
        agents' edges removed, then if need be rescaled, then if need be redrawn; None (and the
        run aborted) if no balanced topology in the region can be built."""
        region = self.config.region
        team = np.flatnonzero(self.active)
        reduced = np.zeros_like(weights)
        reduced[np.ix_(team, team)] = weights[np.ix_(team, team)]
        candidates = [("reduced", reduced)]
        spectrum = nonzero_spectrum(reduced[np.ix_(team, team)])
        if spectrum[0] > 1e-9:
            low, high = region.lambda_min / spectrum[0], region.lambda_max / spectrum[-1]
            if low <= high:
                candidates.append(("rescaled", reduced * np.sqrt(low * high)))
        try:
            rng = np.random.default_rng([self.config.seed, k, 2])
            redrawn = np.zeros_like(weights)
            redrawn[np.ix_(team, team)] = random_topologies(rng, 1, team.size, region)[0]
            candidates.append(("redrawn", redrawn))
        except InputError:
            pass
        for how, candidate in candidates:
            try:  # on the whole team: a reduction that isolates an agent is not a topology for it
                validate_topology(candidate[np.ix_(team, team)], region, f"topology for the remaining {team.size} agents")
            except InputError:
                continue
            self.events.append({"sample": k, "event": "topology rebuilt", "how": how, "agents": team.tolist()})
            return candidate
        self._abort(f"no balanced topology inside the certified region for the remaining agents at sample {k}")
        return None

    def _progress(self, k: int) -> None:
        """One machine-readable line per sample at most every 0.2 s, and at the end."""
        now = time.monotonic()
        if now - self._last_progress >= 0.2 or k == self.config.steps:
            self._last_progress = now
            print(json.dumps({"progress": k, "steps": self.config.steps, "disagreement": self.disagreement[-1],
                              "lyapunov": self.lyapunov[-1]}), flush=True)

    # --- the report ---------------------------------------------------------------------------

    def _build_report(self, phase: str, reason: str) -> dict:
        wall = time.monotonic() - self._started_wall if self._started_wall else 0.0
        v = np.array(self.lyapunov)
        lost = [i for event in self.events if event["event"] == "agent lost" for i in event["agents"]]
        # V is over the team: compare only samples after the team last changed
        after_last_change = v[max([e["sample"] for e in self.events if e["event"] == "agent lost"] or [0]):]
        return {
            "outcome": phase, "reason": reason, "samples": self.completed, "steps": self.config.steps,
            "final_disagreement": self.disagreement[-1] if self.disagreement else None,
            "lyapunov_decreased_every_sample": bool(np.all(np.diff(after_last_change) < 0)) if v.size > 1 else None,
            "wall_time_s": wall, "samples_per_second": self.completed / wall if wall > 0 else None,
            "K": self.gain.tolist(), "T": self.transform.tolist(), "seed": self.config.seed,
            "certified_rate": self.certificate.certified_rate, "config": self.config.parameters(),
            "on_agent_loss": self.on_agent_loss, "lost_agents": lost, "team": np.flatnonzero(self.active).tolist(),
            "events": self.events, "dropped_messages": dict(self.dropped), "agent_drops": dict(self.agent_reports),
            "paced": self.paced, "version": __version__,
        }

    def _finish(self, phase: str, reason: str) -> None:
        self.report = self._build_report(phase, reason)
        level = DiagnosticStatus.OK if phase == "finished" else DiagnosticStatus.ERROR
        self._publish_run_status(phase, level, reason=reason)
        if self.out_dir:
            self.write_outputs(Path(self.out_dir))

    def interrupted(self) -> None:
        """Ctrl-C or SIGTERM: keep what the run produced, marked as interrupted."""
        if not self.done:
            self.phase = "interrupted"
            self.report = self._build_report("interrupted", "interrupted by a signal")
            if self.out_dir:
                self.write_outputs(Path(self.out_dir))

    @property
    def position(self) -> np.ndarray:
        """(steps + 1, agents, dimensions), m; NaN where no state came."""
        return self.state[..., 0]

    @property
    def velocity(self) -> np.ndarray | None:
        return self.state[..., 1] if self.layout.states > 1 else None

    def trajectories(self) -> dict[str, np.ndarray]:
        """The simulator's trajectory schema (``simulate``'s for the double integrator,
        ``simulate_linear``'s with ``state`` for other models), one run, the samples completed.

        A dropped agent's states after it left are NaN; disagreement and V are over the team.
        """
        completed = self.completed
        intervals = max(completed - 1, 0)
        velocity = self.velocity
        result = SimulationResult(
            h=seconds(self.schedule.h_ns[:intervals])[None], disagreement=np.array(self.disagreement)[None],
            lyapunov=np.array(self.lyapunov)[None], topology_index=self.schedule.topology_index[None, :intervals],
            weights=self.schedule.weights[None], position=self.position[None, :completed],
            velocity=None if velocity is None else velocity[None, :completed],
            state=None if self.config.double_integrator else self.state[None, :completed])
        return result.trajectories()

    def write_outputs(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(self.report, indent=2))
        np.savez_compressed(out / "trajectories.npz", **self.trajectories())

    def destroy_node(self):
        self.interrupted()
        return super().destroy_node()


def main(argv=None) -> int:
    """`supervisor --ros-args --params-file config/example1.yaml [-p paced:=true -p out_dir:=runs/x]`."""
    from rclpy.duration import Duration

    def build(context):
        node = SupervisorNode(context=context)

        def outcome() -> int:
            node.run_publisher.wait_for_all_acked(Duration(seconds=5.0))  # agents learn the end
            if node.report and node.report["outcome"] != "finished":
                print(f"supervisor: run {node.report['outcome']}: {node.report['reason']}", file=sys.stderr)
                return 1
            return 0

        return [node], lambda: node.done, outcome

    return node_main("supervisor", sys.argv if argv is None else argv, build)


if __name__ == "__main__":
    sys.exit(main())
