"""The simulated robot node on its standard topics, in process, each test with its own context."""

import math
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import AccelStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from sample_consensus.errors import InputError
from sample_consensus.plant import PlantNode
from sample_consensus.robots import yaw_of
from sample_consensus.spin import run_nodes

pytestmark = pytest.mark.processes


@pytest.fixture
def context():
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


def _drive(context, parameters, command_type, topic, command, seconds, clock=None):
    """Spin a plant with ``command`` published at 50 Hz for ``seconds``; its odometry."""
    plant = PlantNode(context=context, node_name="plant_under_test", parameter_overrides=[
        Parameter(name, value=value) for name, value in parameters.items()])
    driver = rclpy.create_node("driver", context=context)
    received = []
    driver.create_subscription(Odometry, "odom", received.append, 50)
    publisher = driver.create_publisher(command_type, topic, 10)
    driver.create_timer(0.02, lambda: publisher.publish(command))
    if clock is not None:
        driver.create_timer(0.002, clock)
    end = time.monotonic() + seconds
    try:
        run_nodes([plant, driver], context, lambda: time.monotonic() > end)
    finally:
        plant.destroy_node()
        driver.destroy_node()
    assert received, "no odometry within the test's time"
    return received


def _stamp(msg):
    """Seconds of the stamp (about 1e-7 s off for a wall stamp; see _elapsed)."""
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _elapsed(first, last):
    """Seconds between two stamps, in integer ns first: exact."""
    a, b = first.header.stamp, last.header.stamp
    return ((b.sec - a.sec) * 1_000_000_000 + b.nanosec - a.nanosec) * 1e-9


def test_an_acceleration_commanded_robot_gains_a_dt_in_velocity(context):
    """Between two odometry messages dv = a dt: the odometry is the exact state at its stamp."""
    command = AccelStamped()
    command.accel.linear.x, command.accel.linear.y = 0.5, -0.2
    odometry = _drive(context, {"drive": "double_integrator", "command": "accel"},
                      AccelStamped, "cmd_accel", command, 1.5)
    moving = [m for m in odometry if m.twist.twist.linear.x > 0]
    first, last = moving[0], moving[-1]
    dt = _elapsed(first, last)
    assert dt > 0.5
    for axis, a in (("x", 0.5), ("y", -0.2)):
        dv = getattr(last.twist.twist.linear, axis) - getattr(first.twist.twist.linear, axis)
        assert abs(dv - a * dt) <= 1e-9
    assert (first.header.frame_id, first.child_frame_id) == ("map", "base_link")


def test_a_unicycle_drives_the_exact_circle_of_its_command(context):
    """From (1, 2, 0) at v = 0.5 m/s, omega = 0.5 rad/s: every pose on the circle of radius 1."""
    command = TwistStamped()
    command.twist.linear.x, command.twist.angular.z = 0.5, 0.5
    odometry = _drive(context, {"drive": "unicycle", "command": "twist",
                                "initial_pose": [1.0, 2.0, 0.0]},
                      TwistStamped, "cmd_vel", command, 1.5)
    centre = np.array([1.0, 3.0])      # v / omega to the left of the start, heading +x
    moved = [m for m in odometry if m.twist.twist.linear.x == 0.5]
    assert len(moved) > 10 and abs(yaw_of(_quaternion(moved[-1]))) > 0.2
    for m in moved:
        p = np.array([m.pose.pose.position.x, m.pose.pose.position.y])
        assert abs(np.linalg.norm(p - centre) - 1.0) < 1e-9
        assert math.isclose(m.twist.twist.angular.z, 0.5)


def _quaternion(msg):
    o = msg.pose.pose.orientation
    return (o.x, o.y, o.z, o.w)


def test_under_sim_time_the_robot_follows_the_clock(context):
    """/clock runs 10x the wall: the odometry's stamps and motion follow it, not the wall."""
    clock_node = rclpy.create_node("test_clock", context=context)
    clock_publisher = clock_node.create_publisher(Clock, "/clock", 10)
    sim = {"ns": 1_000_000_000}

    def tick():
        sim["ns"] += 20_000_000            # 20 ms of sim time every 2 ms of wall time
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(sim["ns"], 1_000_000_000)
        clock_publisher.publish(msg)

    command = AccelStamped()
    command.accel.linear.x = 1.0
    try:
        odometry = _drive(context, {"use_sim_time": True}, AccelStamped, "cmd_accel", command,
                          1.0, clock=tick)
    finally:
        clock_node.destroy_node()
    stamps = [_stamp(m) for m in odometry]
    end = sim["ns"] * 1e-9
    assert 1.0 <= stamps[0] and stamps[-1] <= end     # sim instants, not wall ones (~1.7e9 s)
    assert stamps[-1] - stamps[0] > 0.5 * (end - 1.0)
    moving = [m for m in odometry if m.twist.twist.linear.x > 0]
    dt = _stamp(moving[-1]) - _stamp(moving[0])
    dv = moving[-1].twist.twist.linear.x - moving[0].twist.twist.linear.x
    assert abs(dv - dt) < 0.05 * dt


@pytest.mark.parametrize("parameters, message", [
    ({"drive": "unicycle", "command": "accel"}, "command: unicycle takes twist, twist_plain"),
    ({"drive": "tracked"}, "drive: double_integrator or unicycle"),
    ({"initial_pose": [0.0, 1.0]}, "initial_pose: \\[x, y, yaw\\]"),
    ({"rate": -1.0}, "rate: must be >="),
])
def test_bad_plant_parameters_are_refused(context, parameters, message):
    with pytest.raises(InputError, match=message):
        PlantNode(context=context, parameter_overrides=[
            Parameter(name, value=value) for name, value in parameters.items()])
