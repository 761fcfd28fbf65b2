"""
Robots in the loop, without ROS: odometry to a sampled state, the sampled law to commands.

REP 103 / REP 105: the pose of an odometry message is in its ``frame_id`` (the team's shared
frame, ``map`` by default), its twist in ``child_frame_id`` (the robot's ``base_link``), so the
velocity is rotated by the pose's orientation before it joins the state. Units are SI: m, m/s,
m/s^2, rad, rad/s. A differential-drive robot follows the double integrator with its hand
position, the point ``offset`` ahead of the axle: its velocity is any vector the robot can be
given, (v, omega) = R(-yaw) [dx, dy] / diag(1, offset). This module also integrates the robots
that stand in for hardware, exactly between commands.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .dynamics import MAX_STATE_MAGNITUDE, plausible_values, step_double_integrator
from .errors import InputError

#: An orientation whose quaternion norm is further than this from 1 is refused, not normalised.
QUATERNION_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Odometry:
    """The fields of a nav_msgs/Odometry the agent uses, decoded."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    position: tuple          # x, y, z, m, in frame_id
    orientation: tuple       # x, y, z, w: base_link in frame_id
    linear: tuple            # m/s, in child_frame_id
    angular: tuple           # rad/s, in child_frame_id


def rotation(orientation) -> np.ndarray:
    """Return the rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = orientation
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def yaw_of(orientation) -> float:
    """Heading about z of a quaternion (x, y, z, w), rad in (-pi, pi]."""
    x, y, z, w = orientation
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def orientation_of(yaw: float) -> tuple:
    """Return the quaternion (x, y, z, w) of a heading about z."""
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def measured_state(odometry: Odometry, frame: str, dimensions: int) -> np.ndarray:
    """
    Return the sampled state (dimensions, 2): position and velocity per axis, in ``frame``.

    Odometry in another frame, with a value that is not finite or beyond the states' bound, or an
    orientation that is not a unit quaternion is refused (InputError naming why): a robot must
    never act on it.
    """
    if odometry.frame_id != frame:
        raise InputError(f"odometry in frame {odometry.frame_id!r}, not the team's {frame!r}")
    values = np.array([*odometry.position, *odometry.orientation, *odometry.linear], float)
    if values.shape != (10,) or not plausible_values(values.tolist()):
        raise InputError(f"odometry with a value that is not finite or beyond "
                         f"{MAX_STATE_MAGNITUDE:g}")
    if abs(np.linalg.norm(odometry.orientation) - 1.0) > QUATERNION_TOLERANCE:
        raise InputError("odometry orientation is not a unit quaternion")
    velocity = rotation(odometry.orientation) @ np.asarray(odometry.linear, float)
    position = np.asarray(odometry.position, float)
    return np.stack([position[:dimensions], velocity[:dimensions]], axis=-1)


def velocity_reference(velocity, held_input, elapsed: float) -> np.ndarray:
    """Return the velocity at t_k + elapsed under the held u_k: v_k + u_k elapsed."""
    return np.asarray(velocity, float) + np.asarray(held_input, float) * elapsed


def hand_point(position, yaw: float, offset: float) -> np.ndarray:
    """Return the point ``offset`` ahead of the axle, (x, y)."""
    return np.asarray(position, float)[:2] + offset * np.array([math.cos(yaw), math.sin(yaw)])


def hand_velocity(speed: float, yaw_rate: float, yaw: float, offset: float) -> np.ndarray:
    """Return the hand point's velocity (x, y) when the robot drives at (v, omega)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([speed * c - offset * yaw_rate * s, speed * s + offset * yaw_rate * c])


def unicycle_command(desired, yaw: float, offset: float) -> tuple[float, float]:
    """(v, omega) that give the hand point the velocity ``desired`` (x, y): exact, offset > 0."""
    if not offset > 0:
        raise InputError(f"hand_offset: must be > 0 m (got {offset})")
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = float(desired[0]), float(desired[1])
    return c * dx + s * dy, (-s * dx + c * dy) / offset


@dataclass(frozen=True)
class Limits:
    """Actuator limits of a simulated robot (inf: none)."""

    speed: float = math.inf          # m/s, per axis for the double integrator
    acceleration: float = math.inf   # m/s^2, per axis
    yaw_rate: float = math.inf       # rad/s


class CommandDelay:
    """Commands take effect ``latency_ns`` after they were sent: a delay line, in send order."""

    def __init__(self, latency_ns: int, initial):
        self.latency_ns = int(latency_ns)
        self.in_force = initial
        self._pending: deque = deque()

    def send(self, now_ns: int, command) -> None:
        self._pending.append((now_ns + self.latency_ns, command))

    def at(self, now_ns: int):
        """Return the command in force at ``now_ns``: the latest whose latency has passed."""
        while self._pending and self._pending[0][0] <= now_ns:
            self.in_force = self._pending.popleft()[1]
        return self.in_force


class PointRobot:
    """
    A robot that moves as a double integrator per axis, commanded in acceleration or velocity.

    An acceleration command is held exactly (the ZOH step of dynamics.py); a velocity command is
    tracked at the acceleration limit, reached at once when there is none.
    """

    def __init__(self, position, velocity, limits: Limits = Limits()):
        self.position = np.array(position, float)
        self.velocity = np.array(velocity, float)
        self.limits = limits

    def step(self, dt: float, acceleration=None, velocity=None) -> None:
        if velocity is not None:
            wanted = np.clip(np.asarray(velocity, float), -self.limits.speed, self.limits.speed)
            if math.isinf(self.limits.acceleration):
                self.position += 0.5 * dt * (self.velocity + wanted)
                self.velocity = wanted
                return
            acceleration = np.clip((wanted - self.velocity) / dt, -self.limits.acceleration,
                                   self.limits.acceleration)
        acceleration = np.clip(np.asarray(acceleration, float), -self.limits.acceleration,
                               self.limits.acceleration)
        self.position, self.velocity = step_double_integrator(
            self.position, self.velocity, acceleration, dt)
        self.velocity = np.clip(self.velocity, -self.limits.speed, self.limits.speed)


class UnicycleRobot:
    """A differential-drive robot in the plane: x' = v cos(yaw), y' = v sin(yaw), yaw' = omega."""

    def __init__(self, x: float, y: float, yaw: float, limits: Limits = Limits()):
        self.x, self.y, self.yaw = float(x), float(y), float(yaw)
        self.speed, self.yaw_rate = 0.0, 0.0
        self.limits = limits

    def step(self, dt: float, speed: float, yaw_rate: float) -> None:
        """Drive (v, omega), clipped to the limits, for dt: the exact arc."""
        v = float(np.clip(speed, -self.limits.speed, self.limits.speed))
        w = float(np.clip(yaw_rate, -self.limits.yaw_rate, self.limits.yaw_rate))
        if abs(w * dt) < 1e-9:
            self.x += v * dt * math.cos(self.yaw + 0.5 * w * dt)
            self.y += v * dt * math.sin(self.yaw + 0.5 * w * dt)
        else:
            end = self.yaw + w * dt
            self.x += v / w * (math.sin(end) - math.sin(self.yaw))
            self.y += v / w * (math.cos(self.yaw) - math.cos(end))
        self.yaw = math.atan2(math.sin(self.yaw + w * dt), math.cos(self.yaw + w * dt))
        self.speed, self.yaw_rate = v, w


#: Drives an agent can command, and the commands each takes (topic type names in agent.py).
DRIVES = {"double_integrator": ("accel", "twist", "twist_plain"),
          "unicycle": ("twist", "twist_plain")}
#: The robots `run --plant simulated` can stand in for: (drive, command) of each kind.
ROBOT_KINDS = {"accel": ("double_integrator", "accel"),
               "velocity": ("double_integrator", "twist"),
               "unicycle": ("unicycle", "twist")}
#: `run --plant simulated`'s robots unless told, cycled over the agents.
DEFAULT_ROBOTS = ("accel", "velocity", "unicycle")
#: m, the hand point's distance ahead of a unicycle's axle unless given.
HAND_OFFSET = 0.1


@dataclass(frozen=True)
class Command:
    """What an agent sends its robot: an acceleration, or a twist (linear, angular), SI units."""

    kind: str                 # "accel" or "twist"
    linear: tuple = (0.0, 0.0, 0.0)
    angular: tuple = (0.0, 0.0, 0.0)


class RobotLink:
    """
    One agent's robot, seen through its odometry and driven by its commands (no ROS, no clock).

    The point that follows the double integrator is the robot's own origin (``drive:
    double_integrator``) or its hand point (``unicycle``, in the plane). The state at a sampling
    instant is the newest odometry advanced exactly to that instant under the inputs commanded
    since its stamp, each from when it was first sent: never under an input before the robot
    could have had it (a robot's own latency it cannot know). Odometry older than
    ``state_timeout`` s, refused or missing gives no state (InputError why).
    Between samples the command is u_k (``accel``) or the velocity reference v_k + u_k (t - t_k)
    (``twist``), the unicycle's mapped to (v, omega) with its newest heading.
    """

    def __init__(self, drive: str, command: str, dimensions: int, *, frame: str = "map",
                 hand_offset: float = HAND_OFFSET, state_timeout: float = 0.5):
        if drive not in DRIVES:
            raise InputError(f"drive: {' or '.join(DRIVES)} (got {drive!r})")
        if command not in DRIVES[drive]:
            raise InputError(
                f"command: {drive} takes {', '.join(DRIVES[drive])} (got {command!r})")
        if drive == "unicycle" and dimensions != 2:
            raise InputError(f"drive unicycle: the team must be planar, dimensions 2 "
                             f"(got {dimensions})")
        if drive == "unicycle" and not hand_offset > 0:
            raise InputError(f"hand_offset: must be > 0 m (got {hand_offset})")
        if not state_timeout > 0:
            raise InputError(f"state_timeout: must be > 0 s (got {state_timeout})")
        self.drive, self.kind, self.dimensions = drive, command.split("_")[0], dimensions
        self.frame, self.hand_offset, self.state_timeout = frame, hand_offset, state_timeout
        self.odometry: Odometry | None = None
        self.refused: str | None = None       # why the newest odometry was refused
        #: (since ns, u m/s^2) of the inputs commanded, oldest first: the newest odometry's on;
        #: held: (u_k, v_k, t_k ns) of the command being sent
        self.inputs: list[tuple[float, np.ndarray]]
        self.held: tuple | None
        self.stop()

    def on_odometry(self, odometry: Odometry) -> str | None:
        """Take a robot's odometry; return why it is refused (and remember it), else None."""
        try:
            measured_state(odometry, self.frame, self.dimensions)
        except InputError as error:
            self.refused = str(error)
            return self.refused
        if self.odometry is None or odometry.stamp_ns >= self.odometry.stamp_ns:
            self.odometry, self.refused = odometry, None
            self._forget_inputs_before(odometry.stamp_ns)
        return None

    def _forget_inputs_before(self, stamp_ns: int) -> None:
        """Keep the inputs from the one in force at ``stamp_ns`` on: no odometry is older."""
        while len(self.inputs) > 1 and self.inputs[1][0] <= stamp_ns:
            self.inputs.pop(0)

    def fault(self, now_ns: int) -> str | None:
        """Return why the robot must not act now (refused or stale odometry), else None."""
        if self.refused is not None:
            return self.refused
        if self.odometry is None:
            return "no odometry received"
        age = (now_ns - self.odometry.stamp_ns) * 1e-9
        if age > self.state_timeout:
            return f"odometry {age:.3f} s old (state_timeout {self.state_timeout} s)"
        return None

    def _point(self, odometry: Odometry) -> np.ndarray:
        """Return position and velocity (dimensions, 2) of the point the double integrator is."""
        state = measured_state(odometry, self.frame, self.dimensions)
        if self.drive == "unicycle":
            yaw = yaw_of(odometry.orientation)
            state = np.stack([
                hand_point(odometry.position, yaw, self.hand_offset),
                hand_velocity(odometry.linear[0], odometry.angular[2], yaw, self.hand_offset),
            ], axis=-1)
        return state

    def sample(self, now_ns: int) -> np.ndarray:
        """Return the state (dimensions, 2) at ``now_ns``; InputError says why there is none."""
        fault = self.fault(now_ns)
        if fault is not None:
            raise InputError(fault)
        state = self._point(self.odometry)
        position, velocity = state[:, 0], state[:, 1]
        ends = [since for since, _ in self.inputs[1:]] + [now_ns]
        for (since, held_input), end in zip(self.inputs, ends):
            elapsed = (min(end, now_ns) - max(since, self.odometry.stamp_ns)) * 1e-9
            if elapsed > 0:
                position, velocity = step_double_integrator(
                    position, velocity, held_input, elapsed)
        return np.stack([position, velocity], axis=-1)

    def hold(self, held_input, sampled_state, sampled_ns: int, since_ns: int) -> None:
        """
        Drive by u_k from ``since_ns`` (when its first command leaves) on.

        ``sampled_state`` and ``sampled_ns`` are the sample's: the velocity reference's origin.
        """
        held_input = np.asarray(held_input, float).reshape(self.dimensions)
        self.inputs.append((int(since_ns), held_input))
        self.held = (held_input, np.asarray(sampled_state, float)[:, 1], int(sampled_ns))

    def stop(self) -> None:
        """Command the robot to stand still from now on."""
        self.inputs, self.held = [(-math.inf, np.zeros(self.dimensions))], None

    def command(self, now_ns: int) -> Command:
        """Return the command to send at ``now_ns``: zero when stopped or before any input."""
        if self.held is None:
            return Command(self.kind)
        held_input, velocity, since_ns = self.held
        if self.kind == "accel":
            return Command("accel", _padded(held_input))
        wanted = velocity_reference(velocity, held_input, (now_ns - since_ns) * 1e-9)
        if self.drive == "double_integrator":   # a twist is in the robot's frame (REP 105)
            body = rotation(self.odometry.orientation).T @ np.array(_padded(wanted))
            return Command("twist", tuple(float(v) for v in body))
        yaw = yaw_of(self.odometry.orientation) + self.odometry.angular[2] * max(
            0.0, (now_ns - self.odometry.stamp_ns) * 1e-9)
        speed, yaw_rate = unicycle_command(wanted, yaw, self.hand_offset)
        return Command("twist", (speed, 0.0, 0.0), (0.0, 0.0, yaw_rate))


def _padded(vector) -> tuple:
    """Return a vector of 1 to 3 axes as (x, y, z)."""
    values = [float(v) for v in vector]
    return tuple(values + [0.0] * (3 - len(values)))
