"""
Topics, QoS and the mapping between core values and standard ROS 2 messages.

No custom messages can be built here, so every topic uses a standard type a plain ROS 2 install
can echo. Instants travel as whole nanoseconds, so h_k = t_{k+1} - t_k is exact on both sides.

=========================  =================================  =========================  ==========
topic (absolute)           type                               QoS                        publisher
=========================  =================================  =========================  ==========
/consensus/sample          std_msgs/UInt64MultiArray          reliable, volatile, 64     supervisor
                           [k, t_k ns, topology id]
/consensus/topology        sensor_msgs/Image (64FC1, N x N)   reliable, transient, 64    supervisor
                           stamp: t it takes effect, frame
                           topology/<id>
/consensus/states          sensor_msgs/JointState             reliable, volatile, 64     agent
                           stamp t_k, frame agent_<i>, one                               processes
                           joint per axis: p, v, held input
                           (other models: state_layout.py);
                           a process of several agents: one
                           message per t_k, frame its name,
                           joints agent_<i>/x, agent_<i>/y
/consensus/agent_status    diagnostic_msgs/DiagnosticStatus   reliable, transient, 1     agents
/consensus/run_status      diagnostic_msgs/DiagnosticStatus   reliable, transient, 1     supervisor
/consensus/timing          diagnostic_msgs/DiagnosticStatus   reliable, volatile, 64     agents on
                           name agent_<i>, values sample,                                robots
                           sampled_ns, command_ns (ROS time)
=========================  =================================  =========================  ==========

Why these QoS: every sample, state and topology must arrive (a lost one would stall the lockstep
or change the result), so all are reliable, and no sample is written before every reader is
matched; readers keep all history, since one reader takes the states of all N agents of a sample;
topologies and status are transient-local so that a late subscriber sees the ones in force.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import MultiArrayDimension, UInt64MultiArray

from .config import KEYS, MATRICES, ExperimentConfig, from_mapping
from .dynamics import NANOSECONDS_PER_SECOND
from .cdr import (decode_joint_state, decode_uint64_multi_array, encode_joint_state,
                  encode_uint64_multi_array)
from .errors import InputError
from .lockstep import (
    AGENT_STATUS_TOPIC,
    RUN_STATUS_TOPIC,
    SAMPLE_TOPIC,
    STATES_TOPIC,  # noqa: F401
    TIMING_TOPIC,
    TOPOLOGY_TOPIC,
    UNNAMED_NODE,
    Level,
    Report,
    RunStatus,
    agent_index,
    agent_name,
)
from .state_layout import StateLayout, batch_owners

SAMPLE_FIELDS = "k,stamp_ns,topology_id"


def _reliable(durability: DurabilityPolicy, depth: int | None = None) -> QoSProfile:
    """Return a reliable profile keeping the last ``depth`` messages (None: all of them)."""
    if depth is None:
        return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=durability)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


#: Samples and states: reliable and volatile, 64 messages kept per writer (the lockstep keeps
#: every reader within a couple of samples of every writer, so none is overwritten undelivered).
#: Volatile because transient-local cost about 30% of the distributed rate here; the start is
#: gated on discovery instead, on both sides of every match (see AgentHost and SupervisorNode).
STREAM_QOS = _reliable(DurabilityPolicy.VOLATILE, depth=64)
#: Their readers keep everything: one reader takes the states of all N agents of a sample.
STREAM_READER_QOS = _reliable(DurabilityPolicy.VOLATILE)
#: Topologies are rare and a late subscriber wants the one in force: transient-local.
TOPOLOGY_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=64)
TOPOLOGY_READER_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)
#: Readers of a latched topic with many writers keep every writer's last message.
LATCHED_READER_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL)


#: Every topic of the system: (name, message type, writers' QoS, readers' QoS), for tools that
#: take them all (the recorder, the inspector).
def system_topics():
    return [
        (SAMPLE_TOPIC, UInt64MultiArray, STREAM_QOS, STREAM_READER_QOS),
        (TOPOLOGY_TOPIC, Image, TOPOLOGY_QOS, TOPOLOGY_READER_QOS),
        (STATES_TOPIC, JointState, STREAM_QOS, STREAM_READER_QOS),
        (AGENT_STATUS_TOPIC, DiagnosticStatus, LATCHED_QOS, LATCHED_READER_QOS),
        (RUN_STATUS_TOPIC, DiagnosticStatus, LATCHED_QOS, LATCHED_READER_QOS),
        (TIMING_TOPIC, DiagnosticStatus, STREAM_QOS, STREAM_READER_QOS),
    ]


def type_name(msg_type) -> str:
    """'sensor_msgs/msg/JointState' for the class."""
    module = msg_type.__module__.split(".")
    return f"{module[0]}/{module[1]}/{msg_type.__name__}"


def stamp(nanoseconds: int) -> Time:
    seconds, rest = divmod(int(nanoseconds), NANOSECONDS_PER_SECOND)
    return Time(sec=seconds, nanosec=rest)


def nanoseconds(time: Time) -> int:
    return time.sec * NANOSECONDS_PER_SECOND + time.nanosec


# --- sample -----------------------------------------------------------------------------------

def sample_message(k: int, stamp_ns: int, topology_id: int) -> UInt64MultiArray:
    """
    Sample k at t_k with the topology in force.

    The same k and t_k again with another topology id re-issues the sample: agents recompute u_k
    with the new topology (an agent was dropped).
    """
    msg = UInt64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=SAMPLE_FIELDS, size=3, stride=3)]
    msg.data = [int(k), int(stamp_ns), int(topology_id)]
    return msg


def serialized_sample(k: int, stamp_ns: int, topology_id: int) -> bytes:
    """Return ``sample_message`` serialized, as the supervisor publishes it each t_k."""
    return encode_uint64_multi_array(SAMPLE_FIELDS, [int(k), int(stamp_ns), int(topology_id)])


def decode_sample(msg: UInt64MultiArray) -> tuple[int, int, int]:
    return _sample_fields(msg.data)


def decode_serialized_sample(data: bytes) -> tuple[int, int, int]:
    """(k, t_k ns, topology id) of a serialized sample (any layout), or InputError."""
    return _sample_fields(decode_uint64_multi_array(data))


def _sample_fields(values) -> tuple[int, int, int]:
    if len(values) != 3:
        raise InputError(f"sample: expected [{SAMPLE_FIELDS}], got {len(values)} values")
    k, stamp_ns, topology_id = (int(v) for v in values)
    return k, stamp_ns, topology_id


# --- topology ---------------------------------------------------------------------------------

TOPOLOGY_FRAME = "topology/"


def topology_message(weights: np.ndarray, effective_ns: int, topology_id: int) -> Image:
    """
    Return the adjacency matrix as a one-channel float64 image: row i is agent i's weights.

    ``header.stamp`` is the instant it takes effect, ``header.frame_id`` "topology/<id>", the id
    the samples name. An agent with no edge (a zero row) has been dropped from the team.
    """
    w = np.ascontiguousarray(weights, dtype=np.float64)
    msg = Image()
    msg.header.stamp = stamp(effective_ns)
    msg.header.frame_id = f"{TOPOLOGY_FRAME}{int(topology_id)}"
    msg.height, msg.width = w.shape
    msg.encoding = "64FC1"
    msg.is_bigendian = int(sys.byteorder == "big")
    msg.step = 8 * w.shape[1]
    msg.data = w.tobytes()
    return msg


def decode_topology(msg: Image, agents: int) -> tuple[int, int, np.ndarray]:
    """(topology id, effective stamp ns, weights), or InputError."""
    frame = msg.header.frame_id
    if not frame.startswith(TOPOLOGY_FRAME) or not frame[len(TOPOLOGY_FRAME):].isdigit():
        raise InputError(f"topology: frame_id {frame!r} is not 'topology/<id>'")
    if (
        msg.encoding != "64FC1"
        or msg.height != agents
        or msg.width != agents
        or msg.step != 8 * agents
    ):
        raise InputError(
            f"topology: expected a {agents}x{agents} 64FC1 image, got {msg.height}x{msg.width} "
            f"{msg.encoding!r}"
        )
    data = bytes(msg.data)
    if len(data) != 8 * agents * agents:
        raise InputError(f"topology: {len(data)} bytes of data for {agents}x{agents} float64")
    dtype = ">f8" if msg.is_bigendian else "<f8"
    weights = np.frombuffer(data, dtype=dtype).reshape(agents, agents).astype(float)
    return int(frame[len(TOPOLOGY_FRAME):]), nanoseconds(msg.header.stamp), weights


# --- agent state ------------------------------------------------------------------------------


def state_message(
    index: int, stamp_ns: int, state: np.ndarray, held_input: np.ndarray, layout: StateLayout
) -> JointState:
    """
    Encode agent ``index``'s sample at t_k in the joints of ``layout`` (state_layout.py).

    State (dimensions, n) and held input (dimensions, m): for the double integrator one joint per
    axis with position, velocity, and as effort the acceleration held over [t_{k-1}, t_k).
    """
    return _joint_state(stamp_ns, *_lone_fields(index, state, held_input, layout))


def batch_message(host: str, stamp_ns: int, parts, layout: StateLayout) -> JointState:
    """
    Encode the samples at t_k of a process's agents, ``parts`` = [(index, state, held input)].

    One message for all: frame ``host``, agent i's joints named ``agent_<i>/x``, ``agent_<i>/y``,
    ..., its values at the same places of position, velocity and effort.
    """
    return _joint_state(stamp_ns, *_batch_fields(host, parts, layout))


def serialized_states(host: str | None, stamp_ns: int, parts, layout: StateLayout) -> bytes:
    """
    Return the bytes of ``batch_message`` (``host`` None: of ``state_message``, one part).

    What the agents publish: the same message, serialized without a message object.
    """
    if host is None:
        (part,) = parts   # a lone agent's message holds its own state only
        return encode_joint_state(stamp_ns, *_lone_fields(*part, layout))
    return encode_joint_state(stamp_ns, *_batch_fields(host, parts, layout))


def _lone_fields(index: int, state: np.ndarray, held_input: np.ndarray, layout: StateLayout):
    """(frame, names, position, velocity, effort) of one agent's state message."""
    return (agent_name(index), layout.joint_names(), *layout.encode(state, held_input))


def _batch_fields(host: str, parts, layout: StateLayout):
    """(frame, names, position, velocity, effort) of a process's message of several agents."""
    names, position, velocity, effort = [], [], [], []
    for index, state, held_input in parts:
        names += layout.joint_names_of(agent_name(index))
        p, v, e = layout.encode(state, held_input)
        position += p
        velocity += v
        effort += e
    return host, names, position, velocity, effort


def _joint_state(stamp_ns: int, frame: str, names, position, velocity, effort) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp(stamp_ns)
    msg.header.frame_id = frame
    msg.name, msg.position, msg.velocity, msg.effort = names, position, velocity, effort
    return msg


def decode_states(msg: JointState, agents: int, layout: StateLayout) -> tuple[int, list]:
    """(stamp ns, [(agent index, flat state values)]), or InputError saying what is wrong."""
    return _checked_states(msg.header.frame_id, nanoseconds(msg.header.stamp), msg.name,
                           msg.position, msg.velocity, agents, layout)


def decode_serialized_states(data: bytes, agents: int, layout: StateLayout) -> tuple[int, list]:
    """
    Decode states taken as bytes (a subscription with raw=True), as ``decode_states``.

    The agents and the supervisor read every state of every sample, and skip building a message
    object.
    """
    fields = decode_joint_state(data)
    return _checked_states(fields.frame_id, fields.stamp_ns, fields.name, fields.position,
                           fields.velocity, agents, layout)


def _checked_states(frame: str, stamp_ns: int, names, position, velocity, agents: int,
                    layout: StateLayout) -> tuple[int, list]:
    if stamp_ns < 0:
        raise InputError(f"state from {frame[:40]}: negative stamp")
    index = agent_index(frame, agents)
    if index is not None:   # a lone agent's message
        return stamp_ns, [(index, _decoded(frame, layout, position, velocity))]
    owners = batch_owners(frame, names, (position, velocity), agents, layout)
    values = _decoded(frame, layout, position, velocity, len(names))   # every agent's at once
    per_joint = layout.values_per_joint
    return stamp_ns, [(index, values[block.start * per_joint:block.stop * per_joint])
                      for index, block in owners]


def _decoded(frame: str, layout: StateLayout, position, velocity, joints=None) -> list:
    try:
        return layout.decode(position, velocity, joints)
    except InputError as error:
        raise InputError(f"state from {frame[:40]}: {error}") from None


class LogLimiter:
    """
    Tell whether to log a refused message of some cause now: at most once a second per cause.

    A flood of bad messages does not flood the log (the machines count every one).
    """

    def __init__(self):
        self._logged: dict[str, float] = {}

    def due(self, cause: str) -> bool:
        now = time.monotonic()
        if now - self._logged.get(cause, -1.0) >= 1.0:
            self._logged[cause] = now
            return True
        return False


def log(logger, level: str, text: str) -> None:
    """``logger.<level>(text)``: rclpy ties a call site to one severity, so one call per level."""
    if level == "error":
        logger.error(text)
    elif level == "warning":
        logger.warning(text)
    else:
        logger.info(text)


# --- status -----------------------------------------------------------------------------------

def status_message(name: str, message: str, level: bytes = DiagnosticStatus.OK, *, node: str = "",
                   **values) -> DiagnosticStatus:
    """
    Make a status of ``name``, the protocol's identity of the sender.

    The identity is agent_3, agent_host_0 or recorder; the status is published by the node whose
    fully qualified name is ``node``: a renamed or namespaced node keeps its identity, and the
    supervisor learns which graph node speaks for it.
    """
    msg = DiagnosticStatus()
    msg.level = level
    msg.name = name
    msg.hardware_id = node or name
    msg.message = message
    msg.values = [KeyValue(key=key, value=str(value)) for key, value in values.items()]
    return msg


def status_values(msg: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.values}


def status_level(msg: DiagnosticStatus) -> Level | None:
    """Return the level of a received status, None for a value that is no level."""
    value = (
        int.from_bytes(bytes(msg.level), "little")
        if isinstance(msg.level, bytes)
        else int(msg.level)
    )
    return Level(value) if value in iter(Level) else None


def report_message(name: str, report: Report, node: str = "") -> DiagnosticStatus:
    """Make an agent's or an agent process's Report into an agent status message."""
    return status_message(
        name, report.message, bytes([int(report.level)]), node=node, **dict(report.values)
    )


def run_status_message(
    name: str, status: RunStatus, level: Level, node: str = ""
) -> DiagnosticStatus:
    return status_message(
        name, status.phase.value, bytes([int(level)]), node=node, **status.values()
    )


def decode_run_status(msg: DiagnosticStatus) -> RunStatus:
    """
    Decode the run status payload, or raise InputError.

    ``RunStatus.decode``, which the recorder and ``watch`` use through this and the ROS-free bag
    analysis directly.
    """
    return RunStatus.decode(msg.message, status_values(msg))


def timing_message(agent_id: int, k: int, sampled_ns: int, command_ns: int | None,
                   node: str = "") -> DiagnosticStatus:
    """When agent ``agent_id`` sampled k and sent its command (None: it sent none)."""
    values = {"sample": k, "sampled_ns": sampled_ns}
    if command_ns is not None:
        values["command_ns"] = command_ns
    return status_message(agent_name(agent_id), "timing", node=node, **values)


def publishers_by_topic(node: Node, topics) -> dict[str, list[str]]:
    """
    Return the full names (/namespace/name) of the nodes publishing each of ``topics``.

    A publisher whose name discovery has not brought yet is UNNAMED_NODE.
    """
    return {topic: [UNNAMED_NODE if info.node_name == UNNAMED_NODE
                    else f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                    for info in node.get_publishers_info_by_topic(topic)]
            for topic in topics}


# --- parameters -------------------------------------------------------------------------------

def experiment_overrides(config: ExperimentConfig) -> list[Parameter]:
    """Return the config as node parameter overrides (what --params-file would give)."""
    return [Parameter(key, value=value) for key, value in config.ros_parameters().items()]


def declare_experiment(node: Node) -> ExperimentConfig:
    """
    Declare the experiment parameters on ``node`` and validate their values into a config.

    Types are checked by the core's validator, not by rclpy, so that `hmax: 3` in a file is 3 s
    and a wrong value is reported the same way as on the command line.
    """
    values = {}
    for key in KEYS:
        value = node.declare_parameter(
            key, descriptor=ParameterDescriptor(dynamic_typing=True)
        ).value
        if value is not None:
            values[key] = list(value) if key in MATRICES else value
    if values.get("topology_file"):
        values["topology_file"] = str(resolve_shared_file(values["topology_file"]))
    return from_mapping(values)


def seconds_of(node: Node):
    """
    Return the clock a node's protocol runs on, in seconds: ROS time under use_sim_time.

    So that with a simulator publishing /clock (Gazebo) the pacing, the timeouts and the timing
    of robots follow it; else the steady wall clock, which no clock change can make jump.
    """
    if node.get_parameter("use_sim_time").value:
        clock = node.get_clock()
        return lambda: clock.now().nanoseconds * 1e-9
    return time.monotonic


def declare_checked(node: Node, name: str, default, kind: type, minimum: float | None = None):
    """Declare a node parameter of one kind; an int is accepted for a float, as in the core."""
    value = node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True)).value
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (kind is float and not np.isfinite(value)):
        raise InputError(f"{name}: must be a finite {kind.__name__} (got {value!r})")
    if minimum is not None and value < minimum:
        raise InputError(f"{name}: must be >= {minimum} (got {value})")
    return value


def resolve_shared_file(path: str) -> Path:
    """Find an absolute path, a path relative to the working folder, or a file in config/."""
    candidate = Path(path)
    if candidate.is_absolute() or candidate.exists():
        return candidate.resolve()
    try:
        from ament_index_python.packages import get_package_share_directory
        shared = Path(get_package_share_directory("sample_consensus")) / "config" / path
    except (ImportError, LookupError, ValueError):  # not installed in an ament prefix
        return candidate
    return shared if shared.exists() else candidate
