"""
The lockstep protocol of the agents and the supervisor, as pure state machines (no ROS).

A machine takes plain events (a sample, a topology, a state, a status, the time now) and returns
plain actions (publish this state, hold this input, report this status, re-issue this sample,
end). Time enters only as an argument. The rclpy nodes decode a message, call the machine and
publish what it returns; the tests run whole teams of machines under adversarial schedules.

``agent.AgentMachine`` and ``agent.HostMachine`` are one agent and one agent process;
``supervisor.SupervisorMachine`` runs the schedule, the barrier, loss detection and the report.
This module holds what both sides and the tools share: names, defaults, run phases, the run
status payload, the actions and the awake clock.
"""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

#: s without an agent's state (and without any message of it) before the supervisor loses it.
AGENT_TIMEOUT = 2.0
#: Shortest AGENT_TIMEOUT over Fast DDS's shared memory: when a process is killed, the writers
#: still delivering to its port may block for the port health check (1 s by default) before
#: they move on. Seen here: three healthy agents silent 1.05 s after one was SIGKILLed, all lost
#: with a 1.0 s timeout. Over UDP (the default transport) no such stall exists.
MIN_SHM_AGENT_TIMEOUT = 1.5
#: The Fast DDS transports a run can use; the first is the default. Over shared memory a process
#: killed by SIGKILL can stall the writers still delivering to it: 1 s each (the port health
#: check), and once an agent blocked in publish for ever (a loop of the process tests). UDP on
#: the loopback cost nothing measurable, with 10 agents or 100 (docs/benchmarks.md).
TRANSPORTS = ("udp", "shm")
#: s without a message from the supervisor, after the start, before agents hold zero and stop.
SUPERVISOR_TIMEOUT = 3.0
#: s an agent waits, on its awake clock, for the topology a sample names before it reports it
#: (the supervisor publishes every topology before the sample that names it).
TOPOLOGY_WAIT = 2.0
#: s an agent waits for its first sample; s the supervisor waits for every agent to be ready.
AGENT_START_TIMEOUT = 120.0
SUPERVISOR_START_TIMEOUT = 60.0
#: s between an agent process's "alive" statuses, and between the supervisor's "running" ones.
HEARTBEAT_PERIOD = 0.2
RUN_STATUS_PERIOD = 0.5
#: Longest gap between two of its own ticks that a judge counts as time it was awake to listen.
#: A longer gap is the judge's own stall (a frozen or starved process): its messages are still
#: queued, so that time is nobody's silence.
MAX_AWAKE_GAP = 0.25
#: A judge's stall longer than LONG_STALL is followed by RESUME_RECOVERY s that do not count as
#: awake either: Fast DDS then holds some reliable streams to the resumed reader back before it
#: delivers what was sent meanwhile, over shared memory and UDP alike: up to 3.04 s after
#: freezes of 2 to 5 s, about its writers' 3 s heartbeat period, at most 0.49 s after 1.5 s and
#: never after 1 s (benchmarks/resume_delay.py). The supervisor frozen 2.5 s lost two healthy
#: agents that way. LONG_STALL stays above the ~1 s that every writer stalls when a reader's
#: process is SIGKILLed (the port health check): with 1 s, that stall made the agents of a
#: killed supervisor wait 3.5 s longer before they stopped. What a reader's full buffer dropped
#: waits for its writer's next heartbeat (3 s); the launcher's UDP profiles take 4 MiB receive
#: buffers against that, but shared memory and a user's own profile may not, so the recovery stays.
#: A repair that misses the writer's first heartbeat after the resume waits for its next one: in
#: a clean-clone CI run the supervisor, frozen 2.5 s, lost agent 3 unheard 5.25 s after it
#: resumed (with 3.5 s). So the recovery covers two heartbeat periods.
LONG_STALL = 1.5
RESUME_RECOVERY = 6.5
#: What the supervisor does with a lost agent: end the run, or rebuild the team without it.
LOSS_POLICIES = ("abort", "drop")

#: The team's topics are absolute: a node pushed into a namespace (one per robot, say) still
#: joins its team; what belongs to one robot (odometry, commands) stays relative.
SAMPLE_TOPIC = "/consensus/sample"
TOPOLOGY_TOPIC = "/consensus/topology"
STATES_TOPIC = "/consensus/states"
AGENT_STATUS_TOPIC = "/consensus/agent_status"
RUN_STATUS_TOPIC = "/consensus/run_status"
#: Agents on robots: when each sampled and sent its command (timing.py).
TIMING_TOPIC = "/consensus/timing"

#: What the ROS graph calls a node whose name discovery has not brought yet.
UNNAMED_NODE = "_NODE_NAME_UNKNOWN_"

#: How the supervisor's reason for a start that discovery never completed begins.
NOT_READY = "not every agent was ready"
#: How the supervisor's log line that it publishes sample 0 ends (the launcher watches for it).
STARTING = "starting sample 0"

#: Agent status messages (``consensus/agent_status``) the supervisor acts on.
READY = "ready"
ALIVE = "alive"
RUNNING = "running"


class Phase(str, enum.Enum):
    """The run's phase, published as the run status message."""

    WAITING = "waiting"
    RUNNING = "running"
    FINISHED = "finished"
    ABORTED = "aborted"
    INTERRUPTED = "interrupted"

    @property
    def ended(self) -> bool:
        return self in (Phase.FINISHED, Phase.ABORTED, Phase.INTERRUPTED)


class Level(enum.IntEnum):
    """Severity of a status, as diagnostic_msgs/DiagnosticStatus levels."""

    OK = 0
    WARN = 1
    ERROR = 2


def positive_seconds(name: str, value: float) -> float:
    """
    Check a timeout of the protocol: above 0 s (at 0 everyone would be given up on at once).

    The one rule for the machines, hence the nodes' parameters, and the command line's flags;
    ``name`` is what the user gave.
    """
    if not value > 0:
        raise InputError(f"{name}: must be > 0 s (got {value})")
    return value


def agent_name(index: int) -> str:
    return f"agent_{index}"


def agent_index(name: str, agents: int) -> int | None:
    """Return i for 'agent_<i>' with i < agents, else None (the inverse of agent_name)."""
    prefix = "agent_"
    digits = name[len(prefix):]
    if name.startswith(prefix) and digits.isdigit() and len(digits) < 10 and int(digits) < agents:
        return int(digits)
    return None


@dataclass(frozen=True)
class RunStatus:
    """
    Hold the payload of ``/consensus/run_status``, as key/value strings.

    What an agent, a recorder or a foreign tool needs to know of the run: the gain every agent
    applies, T, the config.
    """

    phase: Phase
    sample: int
    steps: int
    gain: list
    transform: list
    config: dict
    version: str
    topologies: list | None = None
    reason: str = ""
    #: drawn by the supervisor at its start: a latched status of another run is told apart by it
    run_id: str = ""
    #: wall seconds per schedule second when paced: robots' intervals are timed against h_k * it
    time_scale: float = 1.0

    def values(self) -> dict[str, str]:
        values = {
            "sample": str(self.sample),
            "steps": str(self.steps),
            "gain": json.dumps(self.gain),
            "transform": json.dumps(self.transform),
            "config": json.dumps(self.config),
            "version": self.version,
        }
        if self.topologies is not None:
            values["topologies"] = json.dumps(self.topologies)
        if self.reason:
            values["reason"] = self.reason
        if self.run_id:
            values["run_id"] = self.run_id
        values["time_scale"] = repr(self.time_scale)
        return values

    @classmethod
    def decode(cls, message: str, values: dict[str, str]) -> "RunStatus":
        """Decode a received status, or raise InputError naming what is missing or wrong."""
        try:
            phase = Phase(message)
            topologies = values.get("topologies")
            return cls(
                phase,
                int(values["sample"]),
                int(values["steps"]),
                json.loads(values["gain"]),
                json.loads(values["transform"]),
                json.loads(values["config"]),
                values["version"],
                None if topologies is None else json.loads(topologies),
                values.get("reason", ""),
                values.get("run_id", "")[:64],
                float(values.get("time_scale", 1.0)),
            )
        except (KeyError, ValueError, TypeError) as error:
            raise InputError(
                f"run status {message[:40]!r}: not a run status ({type(error).__name__}: "
                f"{str(error)[:80]})"
            ) from None


class AwakeClock:
    """
    The time a judge was awake to listen, advanced by its own ticks.

    A gap between two ticks counts at most ``MAX_AWAKE_GAP``: when a process is frozen or starved,
    the messages sent to it meanwhile are still queued, unread, so the gap is its own stall, not
    the silence of whoever it judges. After a gap over ``LONG_STALL`` the next ``recovery`` s do
    not count either: the transport is still delivering what that stall held up. A judge
    starved into one long stall after another still advances, by ``max_gap`` a stall.
    Silences are measured on this clock.
    """

    def __init__(self, now: float, max_gap: float = MAX_AWAKE_GAP,
                 recovery: float = RESUME_RECOVERY):
        self.max_gap = max_gap
        self.recovery = recovery
        self.last_tick = now
        self.awake = 0.0
        self.recovering_until = now
        self.longest_stall = 0.0                 # s, the longest gap between two ticks

    @property
    def recovering(self) -> bool:
        """Whether the last tick fell in the recovery after a long stall."""
        return self.last_tick < self.recovering_until

    def tick(self, now: float) -> float:
        self.longest_stall = max(self.longest_stall, now - self.last_tick)
        if now - self.last_tick > LONG_STALL:   # counts as the longest gap, then recovers
            self.awake += min(now - self.last_tick, self.max_gap)
            self.recovering_until = now + self.recovery
        else:
            counted_from = max(self.last_tick, self.recovering_until)
            self.awake += min(max(now - counted_from, 0.0), self.max_gap)
        self.last_tick = max(now, self.last_tick)
        return self.awake


# --- actions ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class PublishState:
    """Agent ``agent_id``'s state at t_k (dimensions, n), the input held up to it (dims, m)."""

    agent_id: int
    stamp_ns: int
    state: np.ndarray
    held_input: np.ndarray


@dataclass(frozen=True)
class HoldInput:
    """Agent ``agent_id`` holds ``held_input`` from t_k on: u_i(t_k) of sample k, topology id."""

    agent_id: int
    k: int
    stamp_ns: int
    topology_id: int
    held_input: np.ndarray


@dataclass(frozen=True)
class Report:
    """A status of agent ``agent_id`` (or, for None, of its process ``host``) to publish."""

    agent_id: int | None
    message: str
    level: Level = Level.OK
    values: tuple = ()          # (key, value) pairs


@dataclass(frozen=True)
class Drop:
    """
    Refuse and count a message under ``cause``.

    ``report`` says whether the agent should also publish its counts (only while it is in the
    team).
    """

    agent_id: int | None
    cause: str
    detail: str
    level: str = "warning"
    report: bool = False


@dataclass(frozen=True)
class PublishSample:
    k: int
    stamp_ns: int
    topology_id: int


@dataclass(frozen=True)
class PublishTopology:
    topology_id: int
    stamp_ns: int
    weights: np.ndarray


@dataclass(frozen=True)
class PublishRunStatus:
    status: RunStatus
    level: Level = Level.OK


@dataclass(frozen=True)
class Log:
    level: str          # "info", "warning", "error"
    text: str


@dataclass(frozen=True)
class Progress:
    record: dict


@dataclass(frozen=True)
class Ended:
    """The run is over; ``report`` is the summary to write."""

    report: dict
