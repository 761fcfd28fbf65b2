"""
A double-integrator agent written from docs/protocol.md alone, in plain rclpy and numpy.

It imports nothing of sample_consensus: what it needs to know is what "Writing an agent of your
own" says (names, QoS, the gain and the config from the run status, the initial-state draw, the
ready handshake, the per-sample order and arithmetic, the heartbeat, the end). It handles the
undisturbed run only: no re-issue, no drop, no refusal of hostile messages.
"""

import json

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import UInt64MultiArray

AXES = ("x", "y", "z")


def _qos(durability, depth=None):
    """Make the protocol page's QoS: reliable; readers of the per-sample topics keep all."""
    history = HistoryPolicy.KEEP_ALL if depth is None else HistoryPolicy.KEEP_LAST
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=durability,
                      history=history, depth=depth or 1)


VOLATILE, LATCHED = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL


class ForeignAgent(Node):
    """Agent ``index`` of the team, under a node name of its own."""

    def __init__(self, index: int, *, context=None, name: str = "foreign_agent"):
        super().__init__(name, context=context)
        self.index, self.me = index, f"agent_{index}"
        self.run_id = self.config = self.gain = None
        self.position = self.velocity = self.held = None
        self.samples, self.topologies, self.states = [], {}, {}
        self.last_stamp = self.current = None
        self.running = self.finished = False
        self.announced = None
        self.state_out = self.create_publisher(JointState, "/consensus/states", _qos(VOLATILE, 64))
        self.status_out = self.create_publisher(
            DiagnosticStatus, "/consensus/agent_status", _qos(LATCHED, 1))
        self.subscriptions_in = [
            self.create_subscription(UInt64MultiArray, "/consensus/sample", self.on_sample,
                                     _qos(VOLATILE)),
            self.create_subscription(Image, "/consensus/topology", self.on_topology,
                                     _qos(LATCHED, 64)),
            self.create_subscription(DiagnosticStatus, "/consensus/run_status",
                                     self.on_run_status, _qos(LATCHED, 1)),
            self.create_subscription(JointState, "/consensus/states", self.on_states,
                                     _qos(VOLATILE)),
        ]
        self.create_timer(0.05, self.on_timer)
        self.create_timer(0.2, self.heartbeat)

    def status(self, message, **values):
        self.status_out.publish(DiagnosticStatus(
            name=self.me, message=message, hardware_id=self.get_fully_qualified_name(),
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()]))

    def on_run_status(self, msg):
        values = {kv.key: kv.value for kv in msg.values}
        if self.run_id is None and msg.message in ("waiting", "running"):
            self.run_id = values["run_id"]
            self.config, self.gain = json.loads(values["config"]), json.loads(values["gain"])
            rng = np.random.default_rng(np.random.SeedSequence([self.config["seed"], 0, 1]))
            shape = (self.config["agents"], self.config["dimensions"])
            spread_p = self.config["initial_position_spread"]
            spread_v = self.config["initial_velocity_spread"]
            self.position = rng.uniform(-spread_p, spread_p, shape)[self.index]
            self.velocity = rng.uniform(-spread_v, spread_v, shape)[self.index]
            self.held = np.zeros(shape[1])
        if values.get("run_id") != self.run_id:
            return
        self.running = self.running or msg.message == "running"
        if msg.message in ("finished", "aborted"):
            self.held, self.finished = np.zeros_like(self.held), True

    def on_timer(self):
        """Say ready once matched, and again whenever a count changes (the ready handshake)."""
        if self.config is None or self.finished:
            return
        states_in = self.subscriptions_in[3].get_publisher_count()
        supervisor = all(s.get_publisher_count() for s in self.subscriptions_in[:3])
        counts = (self.state_out.get_subscription_count(), states_in)
        if states_in and supervisor and counts != self.announced:
            self.announced = counts
            fqn = self.get_fully_qualified_name()
            self.status("ready", host=fqn, state_readers=counts[0], state_writers=counts[1],
                        writer=fqn)

    def heartbeat(self):
        if self.running and not self.finished:
            self.status("alive", agents=self.index)

    def on_sample(self, msg):
        self.samples.append(tuple(int(x) for x in msg.data))
        self.advance()

    def on_topology(self, msg):
        n = msg.width
        self.topologies[msg.header.frame_id] = np.frombuffer(
            bytes(msg.data), dtype=">f8" if msg.is_bigendian else "<f8").reshape(n, n)
        self.advance()

    def on_states(self, msg):
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        dims = self.config["dimensions"] if self.config else len(msg.name)
        frame = msg.header.frame_id
        if frame.startswith("agent_host_"):
            for at in range(0, len(msg.name), dims):
                agent = msg.name[at].split("/")[0]
                self.keep(stamp, agent, msg.position[at:at + dims], msg.velocity[at:at + dims])
        else:
            self.keep(stamp, frame, msg.position, msg.velocity)
        self.advance()

    def keep(self, stamp, agent, position, velocity):
        if agent != self.me:
            self.states.setdefault(stamp, {})[int(agent.split("_")[1])] = (
                np.array(position), np.array(velocity))

    def advance(self):
        """Start queued samples, and compute u_k once its topology and neighbours are in."""
        while not self.finished and self.config is not None:
            if self.current is None:
                if not self.samples:
                    return
                k, stamp, topology = self.current = self.samples.pop(0)
                if self.last_stamp is not None:
                    h = (stamp - self.last_stamp) / 1e9
                    self.position = self.position + h * self.velocity + (0.5 * h * h) * self.held
                    self.velocity = self.velocity + h * self.held
                self.last_stamp = stamp
                self.publish_state(stamp)
            k, stamp, topology = self.current
            weights = self.topologies.get(f"topology/{topology}")
            if weights is None:
                return
            laplacian = np.diag(weights.sum(axis=1)) - weights
            have = self.states.get(stamp, {})
            neighbours = [j for j in np.flatnonzero(laplacian[self.index]) if j != self.index]
            if any(j not in have for j in neighbours):
                return
            z = np.zeros((self.config["agents"], self.config["dimensions"]))
            z[self.index] = self.gain[0] * self.position + self.gain[1] * self.velocity
            for j in neighbours:
                z[j] = self.gain[0] * have[j][0] + self.gain[1] * have[j][1]
            self.held = -(laplacian @ z)[self.index]
            self.current = None
            self.states = {t: s for t, s in self.states.items() if t > stamp}

    def publish_state(self, stamp):
        dims = self.config["dimensions"]
        msg = JointState(name=list(AXES[:dims]), position=self.position.tolist(),
                         velocity=self.velocity.tolist(), effort=self.held.tolist())
        msg.header.frame_id = self.me
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
        self.state_out.publish(msg)
