"""Odometry to state, the hand-position map and the simulated robots (robots.py)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import examples
from sample_consensus.dynamics import zoh, DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B
from sample_consensus.errors import InputError
from sample_consensus.robots import (
    CommandDelay,
    Limits,
    Odometry,
    PointRobot,
    RobotLink,
    UnicycleRobot,
    hand_point,
    hand_velocity,
    measured_state,
    orientation_of,
    rotation,
    unicycle_command,
    velocity_reference,
    yaw_of,
)

angles = st.floats(-math.pi, math.pi)


def _odometry(yaw=0.0, linear=(1.0, 0.0, 0.0), frame="map", position=(1.0, 2.0, 0.0)):
    return Odometry(0, frame, "base_link", position, orientation_of(yaw), linear, (0.0, 0.0, 0.0))


@given(angles)
def test_yaw_round_trips_and_the_rotation_is_the_planar_one(yaw):
    q = orientation_of(yaw)
    assert math.isclose(math.cos(yaw_of(q)), math.cos(yaw), abs_tol=1e-12)
    assert math.isclose(math.sin(yaw_of(q)), math.sin(yaw), abs_tol=1e-12)
    planar = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                       [0, 0, 1]])
    np.testing.assert_allclose(rotation(q), planar, atol=1e-12)


def test_rotation_of_a_general_quaternion_is_orthonormal_and_turns_as_scipy_does():
    from scipy.spatial.transform import Rotation

    q = np.array([0.3, -0.5, 0.2, 0.78])
    q /= np.linalg.norm(q)
    matrix = rotation(q)
    np.testing.assert_allclose(matrix @ matrix.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(matrix, Rotation.from_quat(q).as_matrix(), atol=1e-12)


def test_the_body_twist_is_rotated_into_the_shared_frame():
    """A robot heading +y (yaw pi/2) driving forward at 1 m/s moves along +y in the map."""
    state = measured_state(_odometry(yaw=math.pi / 2), "map", 2)
    np.testing.assert_allclose(state, [[1.0, 0.0], [2.0, 1.0]], atol=1e-12)


@pytest.mark.parametrize("odometry, reason", [
    (_odometry(frame="odom"), "frame 'odom', not the team's 'map'"),
    (_odometry(linear=(math.nan, 0.0, 0.0)), "not finite"),
    (_odometry(position=(math.inf, 0.0, 0.0)), "not finite"),
    (_odometry(position=(0.0, -1.7e308, 0.0)), "not finite or beyond 1e"),
    (Odometry(0, "map", "base_link", (0, 0, 0), (0, 0, 0, 2.0), (0, 0, 0), (0, 0, 0)),
     "unit quaternion"),
])
def test_odometry_a_robot_must_not_act_on_is_refused(odometry, reason):
    with pytest.raises(InputError, match=reason):
        measured_state(odometry, "map", 2)


@settings(max_examples=examples(200))
@given(angles, st.floats(-2, 2), st.floats(-2, 2), st.floats(0.01, 1.0))
def test_the_unicycle_command_gives_the_hand_point_exactly_the_wanted_velocity(yaw, dx, dy,
                                                                               offset):
    speed, yaw_rate = unicycle_command((dx, dy), yaw, offset)
    np.testing.assert_allclose(hand_velocity(speed, yaw_rate, yaw, offset), [dx, dy], atol=1e-12)


def test_the_hand_point_moves_as_commanded_on_a_simulated_unicycle():
    """Its velocity from a finite difference of the exact arc, against the commanded one."""
    robot = UnicycleRobot(0.5, -0.2, 0.7)
    offset, dt = 0.2, 1e-6
    speed, yaw_rate = unicycle_command((0.3, -0.4), robot.yaw, offset)
    before = hand_point((robot.x, robot.y), robot.yaw, offset)
    robot.step(dt, speed, yaw_rate)
    after = hand_point((robot.x, robot.y), robot.yaw, offset)
    np.testing.assert_allclose((after - before) / dt, [0.3, -0.4], atol=1e-5)
    with pytest.raises(InputError, match="hand_offset"):
        unicycle_command((1, 0), 0.0, 0.0)


def test_the_unicycle_arc_equals_a_fine_euler_integration():
    exact = UnicycleRobot(0.0, 0.0, 0.3)
    exact.step(0.8, 0.5, 1.2)
    x, y, yaw, steps = 0.0, 0.0, 0.3, 200_000
    for _ in range(steps):
        x += 0.5 * math.cos(yaw) * 0.8 / steps
        y += 0.5 * math.sin(yaw) * 0.8 / steps
        yaw += 1.2 * 0.8 / steps
    # Euler's error is O(dt): 4e-6 m for dt = 4 us here
    assert math.isclose(exact.x, x, abs_tol=1e-5) and math.isclose(exact.y, y, abs_tol=1e-5)
    assert math.isclose(exact.yaw, yaw, abs_tol=1e-12)


def test_a_point_robot_under_an_acceleration_command_is_the_exact_zoh():
    robot = PointRobot([1.0, -1.0], [0.5, 0.0])
    for _ in range(7):
        robot.step(0.01, acceleration=[0.2, -0.3])
    f, g = zoh(DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B, 0.07)
    for axis, (p, v, a) in enumerate([(1.0, 0.5, 0.2), (-1.0, 0.0, -0.3)]):
        expected = f @ [p, v] + g[:, 0] * a
        np.testing.assert_allclose([robot.position[axis], robot.velocity[axis]], expected,
                                   atol=1e-14)


def test_a_point_robot_tracks_a_velocity_within_its_limits():
    robot = PointRobot([0.0], [0.0], Limits(speed=1.0, acceleration=2.0))
    robot.step(0.1, velocity=[5.0])
    assert robot.velocity[0] == pytest.approx(0.2)            # 2 m/s^2 for 0.1 s
    for _ in range(20):
        robot.step(0.1, velocity=[5.0])
    assert robot.velocity[0] == pytest.approx(1.0)            # the speed limit
    ideal = PointRobot([0.0], [1.0])
    ideal.step(0.5, velocity=[3.0])
    assert ideal.velocity[0] == 3.0 and ideal.position[0] == pytest.approx(1.0)


def test_commands_act_after_their_latency_in_order():
    line = CommandDelay(5_000_000, initial="stop")
    line.send(0, "a")
    line.send(2_000_000, "b")
    assert line.at(4_999_999) == "stop"
    assert line.at(5_000_000) == "a"
    assert line.at(6_999_999) == "a"
    assert line.at(50_000_000) == "b"


def test_the_velocity_reference_is_the_double_integrators_velocity():
    np.testing.assert_allclose(velocity_reference([1.0, -2.0], [0.5, 0.1], 0.4), [1.2, -1.96])


def test_odometry_is_advanced_under_each_input_only_from_when_it_was_commanded():
    """
    Odometry at 0 s, u_1 commanded at 0.01 s and u_2 at 0.03 s, sampled at 0.05 s.

    The robot had u_0 = 0 before 0.01 s (an agent's input cannot act before it is sent): the
    sample is the robot's exact path over the three pieces, here integrated by a PointRobot.
    CI found samples advanced under u_2 from the odometry's stamp on.
    """
    link = RobotLink("double_integrator", "accel", 2)
    link.on_odometry(Odometry(0, "map", "base_link", (1.0, 2.0, 0.0), orientation_of(0.0),
                              (0.5, -0.2, 0.0), (0.0, 0.0, 0.0)))
    first, second = [0.3, -0.1], [-0.4, 0.2]
    link.hold(first, np.zeros((2, 2)), 5_000_000, 10_000_000)
    link.hold(second, np.zeros((2, 2)), 25_000_000, 30_000_000)

    def path(*pieces):
        robot = PointRobot([1.0, 2.0], [0.5, -0.2])
        for duration, acceleration in pieces:
            robot.step(duration, acceleration=acceleration)
        return robot

    robot = path((0.01, [0.0, 0.0]), (0.02, first), (0.02, second))
    np.testing.assert_allclose(link.sample(50_000_000),
                               np.stack([robot.position, robot.velocity], axis=-1), atol=1e-15)
    # odometry after the second command: only the second acts, and the first is forgotten
    robot = path((0.01, [0.0, 0.0]), (0.02, first), (0.01, second))
    link.on_odometry(Odometry(40_000_000, "map", "base_link", (*robot.position, 0.0),
                              orientation_of(0.0), (*robot.velocity, 0.0), (0.0, 0.0, 0.0)))
    assert len(link.inputs) == 1
    robot.step(0.02, acceleration=second)
    np.testing.assert_allclose(link.sample(60_000_000),
                               np.stack([robot.position, robot.velocity], axis=-1), atol=1e-15)
