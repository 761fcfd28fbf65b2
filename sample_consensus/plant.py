"""
PlantNode: a simulated robot standing in for hardware or Gazebo, on the standard topics.

It integrates its dynamics (robots.py) at ``rate`` Hz on the node's clock (ROS time under
``use_sim_time``), takes commands after ``latency`` seconds, and publishes nav_msgs/Odometry on
``odom`` at ``odom_rate`` Hz: the pose in ``frame`` (REP 105: ``map``), the twist in
``child_frame`` (``base_link``), with optional Gaussian noise. ``drive``: ``double_integrator``
(``command: accel`` takes geometry_msgs/AccelStamped on ``cmd_accel``; ``twist`` TwistStamped and
``twist_plain`` Twist on ``cmd_vel``) or ``unicycle`` (``twist`` or ``twist_plain``: linear.x and
angular.z). Like a robot base's watchdog, it stands still once no command has come for
``command_timeout`` s, and it ignores a command that is not finite. QoS: odometry reliable,
depth 10, so any reader matches; commands are read best effort, depth 1, the newest one wins,
from a reliable or best-effort writer alike.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data

from . import protocol
from .errors import InputError
from .robot_io import COMMAND_TOPICS
from .robots import DRIVES, CommandDelay, Limits, PointRobot, UnicycleRobot, orientation_of
from .spin import node_arguments, node_main


class PlantNode(Node):
    def __init__(self, *, context=None, parameter_overrides=(), node_name: str = "plant",
                 namespace: str | None = None):
        super().__init__(node_name, context=context, parameter_overrides=list(parameter_overrides),
                         namespace=namespace)

        def number(name, default, minimum=0.0):
            return protocol.declare_checked(self, name, default, float, minimum=minimum)

        self.drive = protocol.declare_checked(self, "drive", "double_integrator", str)
        self.command = protocol.declare_checked(self, "command", "accel", str)
        if self.drive not in DRIVES:
            raise InputError(f"drive: double_integrator or unicycle (got {self.drive!r})")
        allowed = DRIVES[self.drive]
        if self.command not in allowed:
            raise InputError(f"command: {self.drive} takes {', '.join(allowed)} "
                             f"(got {self.command!r})")
        rate, odom_rate = number("rate", 200.0, 1e-3), number("odom_rate", 50.0, 1e-3)
        self.latency_ns = int(number("latency", 0.0) * 1e9)
        #: a robot base's watchdog: no command for this long (0: never) and it stands still
        self.command_timeout_ns = int(number("command_timeout", 0.5) * 1e9)
        self.last_command_ns: int | None = None
        self.noise = (number("position_noise", 0.0), number("velocity_noise", 0.0))
        self.rng = np.random.default_rng(protocol.declare_checked(self, "noise_seed", 0, int))
        self.frame = protocol.declare_checked(self, "frame", "map", str)
        self.child_frame = protocol.declare_checked(self, "child_frame", "base_link", str)
        limits = Limits(*(number(name, 0.0) or math.inf
                          for name in ("max_speed", "max_acceleration", "max_yaw_rate")))
        start = self._triple("initial_pose", "[x, y, yaw] in m and rad")
        if self.drive == "unicycle":
            self.robot = UnicycleRobot(*start, limits)
        else:
            velocity = self._triple("initial_velocity", "[vx, vy, vz] in m/s")
            self.robot = PointRobot([start[0], start[1], 0.0], velocity, limits)
        self.commands = CommandDelay(self.latency_ns, None)
        topic, msg_type = COMMAND_TOPICS[self.command]
        newest = QoSProfile(depth=1, reliability=qos_profile_sensor_data.reliability)
        self.create_subscription(msg_type, topic, self._on_command, newest)
        self.odom_publisher = self.create_publisher(Odometry, "odom", 10)
        self.last_ns = self.get_clock().now().nanoseconds
        self.create_timer(1.0 / rate, self._integrate)
        self.create_timer(1.0 / odom_rate, self._publish_odometry)

    def _triple(self, name: str, meaning: str) -> list:
        value = self.declare_parameter(
            name, [0.0, 0.0, 0.0], ParameterDescriptor(dynamic_typing=True)).value
        if not (isinstance(value, (list, tuple)) and len(value) == 3
                and all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)):
            raise InputError(f"{name}: {meaning} (got {value!r})")
        return [float(v) for v in value]

    def _on_command(self, msg) -> None:
        body = getattr(msg, "accel", None) or getattr(msg, "twist", msg)
        values = [getattr(getattr(body, part), axis)
                  for part in ("linear", "angular") for axis in "xyz"]
        if not all(math.isfinite(v) for v in values):
            self.get_logger().error("command with a value that is not finite: ignored")
            return
        now = self.get_clock().now().nanoseconds
        self.last_command_ns = now
        self.commands.send(now, msg)

    def _integrate(self) -> None:
        """Integrate from the last step to now under the command in force at the step's start."""
        now, start = self.get_clock().now().nanoseconds, self.last_ns
        dt, self.last_ns = (now - start) * 1e-9, now
        msg = self.commands.at(start)   # causal: a command acts from the first step after it
        if (msg is not None and self.command_timeout_ns
                and start - self.last_command_ns > self.command_timeout_ns + self.latency_ns):
            msg = None   # the commander fell silent: stand still (zero velocity or acceleration)
        if dt <= 0:
            return
        twist = getattr(msg, "twist", msg)
        if self.drive == "unicycle":
            speed, rate = (twist.linear.x, twist.angular.z) if msg is not None else (0.0, 0.0)
            self.robot.step(dt, speed, rate)
        elif msg is None:
            self.robot.step(dt, acceleration=np.zeros(3))
        elif self.command == "accel":
            a = msg.accel.linear
            self.robot.step(dt, acceleration=[a.x, a.y, a.z])
        else:
            self.robot.step(dt, velocity=[twist.linear.x, twist.linear.y, twist.linear.z])

    def _publish_odometry(self) -> None:
        self._integrate()   # up to now: the odometry is the state at its stamp, however late
        msg = Odometry()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self.last_ns, 1_000_000_000)
        msg.header.frame_id, msg.child_frame_id = self.frame, self.child_frame
        if self.drive == "unicycle":
            position, yaw = [self.robot.x, self.robot.y, 0.0], self.robot.yaw
            linear, msg.twist.twist.angular.z = [self.robot.speed, 0.0, 0.0], self.robot.yaw_rate
        else:
            position, yaw, linear = list(self.robot.position), 0.0, list(self.robot.velocity)
        planar = self.drive == "unicycle"   # no noise across the wheels or off the plane
        position = np.asarray(position) + self.rng.normal(0.0, self.noise[0], 3) * (
            [1, 1, 0] if planar else 1)
        linear = np.asarray(linear) + self.rng.normal(0.0, self.noise[1], 3) * (
            [1, 0, 0] if planar else 1)
        p, v = msg.pose.pose.position, msg.twist.twist.linear
        p.x, p.y, p.z = (float(c) for c in position)
        v.x, v.y, v.z = (float(c) for c in linear)
        o = msg.pose.pose.orientation
        o.x, o.y, o.z, o.w = orientation_of(yaw)
        self.odom_publisher.publish(msg)


def robot_namespaces(text: str) -> list[str]:
    """Parse 'robot_0,robot_1' into absolute namespaces, each once, each a valid ROS name."""
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace

    namespaces = ["/" + name.strip().lstrip("/") for name in text.split(",")]
    if "/" in namespaces:
        raise InputError(f"--robots: a namespace for each robot (got {text!r})")
    for namespace in namespaces:
        try:
            validate_namespace(namespace)
        except InvalidNamespaceException as error:
            raise InputError(f"--robots: {namespace!r} is not a ROS namespace "
                             f"({str(error).splitlines()[0].rstrip(':')})") from None
    if len(set(namespaces)) != len(namespaces):
        raise InputError(f"--robots: each namespace once (got {text!r})")
    return namespaces


def main(argv=None) -> int:
    """
    Run `plant --ros-args -p drive:=unicycle -p command:=twist -r __ns:=/robot_0`.

    Several robots in one process, one node each: `plant --robots robot_0,robot_1 --ros-args
    --params-file FILE`; a parameter file's `/robot_0/plant:` section is robot 0's alone.
    """
    argv = sys.argv if argv is None else argv
    args = node_arguments(
        "plant", "sample_consensus plant: simulated robots (odom out, commands in)", argv,
        ("--robots", "comma-separated namespaces, a robot in each (default: one robot, in the "
                     "node's namespace; then do not remap __ns)"))

    def build(context):
        namespaces = robot_namespaces(args.robots) if args.robots is not None else [None]
        nodes = [PlantNode(context=context, namespace=namespace) for namespace in namespaces]
        names = [node.get_fully_qualified_name() for node in nodes]
        if len(set(names)) != len(names):
            for node in nodes:
                node.destroy_node()
            raise InputError(f"--robots: the robots would share the name {names[0]} "
                             "(a __ns remap applies to every node of the process)")
        return nodes, lambda: False, lambda: 0

    return node_main("plant", argv, build)


if __name__ == "__main__":
    sys.exit(main())
