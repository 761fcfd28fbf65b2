"""
RobotIO: an agent node's robot on the standard topics, odometry in and commands out.

An agent with ``plant: external`` does not integrate a model: when a sample reaches it, it
measures its robot (robots.RobotLink: the newest ``odom``, nav_msgs/Odometry, advanced to now);
once its input is computed it commands the robot on ``cmd_accel`` (geometry_msgs/AccelStamped)
or ``cmd_vel`` (TwistStamped, or Twist for simulator bridges), re-sent at ``command_rate`` Hz,
and publishes when it sampled and commanded on ``/consensus/timing``. Stale or refused
odometry, the end of the run or of the process: the robot is commanded to stop. The topics are
relative, so ``-r __ns:=/robot_3`` or ``-r odom:=/tb3_0/odom`` places them.

QoS: odometry is read best effort, newest first (a sensor stream: a reliable or best-effort
writer matches); commands are written reliable, depth 1 (a best-effort or reliable robot
driver matches, and the newest command is the only one that matters).
"""

from __future__ import annotations

from geometry_msgs.msg import AccelStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, qos_profile_sensor_data

from . import protocol
from .errors import InputError
from .robots import Odometry as Measured
from .robots import HAND_OFFSET, RobotLink

#: (topic, type) of each command kind an agent can send.
COMMAND_TOPICS = {"accel": ("cmd_accel", AccelStamped), "twist": ("cmd_vel", TwistStamped),
                  "twist_plain": ("cmd_vel", Twist)}

#: s an ending agent waits for reliable robot drivers to have its "stand still" (about 6 ms here).
STOP_ACK_TIMEOUT = 0.5


def decode_odometry(msg: Odometry) -> Measured:
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    return Measured(protocol.nanoseconds(msg.header.stamp), msg.header.frame_id,
                    msg.child_frame_id, (p.x, p.y, p.z), (o.x, o.y, o.z, o.w),
                    (v.x, v.y, v.z), (w.x, w.y, w.z))


class RobotIO:
    """The robot of agent ``node`` (an AgentNode): its parameters, topics and command timer."""

    def __init__(self, node, dimensions: int):
        def declare(name, default, kind=str, minimum=None):
            return protocol.declare_checked(node, name, default, kind, minimum=minimum)

        self.node = node
        self.command_kind = declare("command", "accel")
        self.link = RobotLink(
            declare("drive", "double_integrator"), self.command_kind, dimensions,
            frame=declare("frame", "map"), hand_offset=declare("hand_offset", HAND_OFFSET, float),
            state_timeout=declare("state_timeout", 0.5, float))
        rate = declare("command_rate", 50.0, float, minimum=1e-3)
        topic, self.command_type = COMMAND_TOPICS[self.command_kind]
        self.command_publisher = node.create_publisher(
            self.command_type, topic, QoSProfile(depth=1))
        newest = QoSProfile(depth=5, reliability=qos_profile_sensor_data.reliability)
        node.create_subscription(Odometry, "odom", self._on_odometry, newest)
        self.timing_publisher = node.create_publisher(
            protocol.DiagnosticStatus, protocol.TIMING_TOPIC, protocol.STREAM_QOS)
        self.sampled_ns: dict[int, int] = {}      # t_k ns -> when the robot was measured
        self.timed: set[int] = set()
        node.create_timer(1.0 / rate, self.send)

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def _on_odometry(self, msg: Odometry) -> None:
        refused = self.link.on_odometry(decode_odometry(msg))
        if refused is None:
            return
        if self.node.log_limiter.due("odometry"):
            self.node.get_logger().error(
                f"odometry refused on {self.node.resolve_topic_name('odom')}: {refused}")
        if self.node.machine is not None:   # before the start too: the run must not start
            self.node.apply_all(self.node.machine.on_plant_fault(refused))

    def ready(self) -> bool:
        """Whether the robot can be sampled now: the agent is not ready to start before."""
        return self.link.fault(self.now_ns()) is None

    def measure(self, stamp_ns: int):
        """Return the robot's state now, for the sample at t_k = ``stamp_ns``, or why not."""
        now = self.sampled_ns.setdefault(stamp_ns, self.now_ns())
        try:
            return self.link.sample(now)
        except InputError as error:
            return str(error)

    def hold(self, action, state) -> None:
        """Drive by the input just computed; say when it was sampled and commanded."""
        sampled = self.sampled_ns.get(action.stamp_ns, self.now_ns())
        self.sampled_ns = {t: s for t, s in self.sampled_ns.items() if t >= action.stamp_ns}
        command_ns = self.now_ns()
        self.link.hold(action.held_input, state, sampled, command_ns)
        self._send_at(command_ns)
        if action.stamp_ns not in self.timed:
            self.timed.add(action.stamp_ns)
            self.timing_publisher.publish(protocol.timing_message(
                self.node.agent_id, action.k, sampled, command_ns,
                self.node.get_fully_qualified_name()))

    def stop(self) -> None:
        """
        Command the robot to stand still, the last word of an ending agent.

        Its publisher goes with the node: a sample no reliable reader has acknowledged yet would
        go with it, and the robot would drive on under the last input until its own watchdog.
        """
        self.link.stop()
        self.send()
        self.command_publisher.wait_for_all_acked(Duration(seconds=STOP_ACK_TIMEOUT))

    def send(self) -> None:
        """Publish the command in force now (zero once stopped): the command timer's."""
        self._send_at(self.now_ns())

    def _send_at(self, now: int) -> None:
        machine = self.node.machine
        if machine is not None and not machine.finished and machine.started:
            fault = self.link.fault(now)
            if fault is not None:
                self.node.apply_all(machine.on_plant_fault(fault))
        if machine is None or machine.finished:
            self.link.stop()
        command = self.link.command(now)
        if self.command_type is Twist:
            msg = Twist()
        else:
            msg = self.command_type()
            msg.header.stamp = protocol.stamp(now)
            msg.header.frame_id = self.link.frame if command.kind == "accel" else "base_link"
        body = msg.accel if command.kind == "accel" else getattr(msg, "twist", msg)
        body.linear.x, body.linear.y, body.linear.z = command.linear
        body.angular.x, body.angular.y, body.angular.z = command.angular
        self.command_publisher.publish(msg)
