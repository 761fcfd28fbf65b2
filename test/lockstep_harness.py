"""
A deterministic network for whole teams of lockstep machines, driven by an adversary.

What reliable DDS allows and the harness therefore lets happen: every writer's messages reach
each reader in the order written; messages of different writers (the sample and the topology
of one sample, two agents' states) arrive in any order; a reader matches late (its discovery
completes whenever the adversary says); a process may crash at any event (the messages it had
sent may be lost, but only a suffix of each writer's), freeze and resume (its queue grows
meanwhile, up to the writers' keep-last ``history`` if one is given: then a frozen reader loses
the oldest); a hostile sender may inject states and topologies. Time is virtual and passes only
when the adversary advances it; a message not delivered within ``latency`` of virtual time is
delivered before time passes further, unless its reader is frozen.

``choose(n)`` is the adversary: it returns an index in range(n) (from hypothesis, a seeded
random generator or an exhaustive search).
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from sample_consensus.controller import agent_law
from sample_consensus.dynamics import seconds
from sample_consensus.lockstep import (
    ALIVE,
    RUN_STATUS_PERIOD,
    STATES_TOPIC,
    Drop,
    Ended,
    HoldInput,
    Log,
    Progress,
    PublishRunStatus,
    PublishSample,
    PublishState,
    PublishTopology,
    Report,
    agent_name,
)
from sample_consensus.lockstep.agent import HostMachine
from sample_consensus.lockstep.supervisor import SupervisorMachine
from sample_consensus.schedule import initial_model_state
from sample_consensus.topology import laplacian

SUPERVISOR = "supervisor"
TICK = 0.02


@dataclass
class Message:
    writer: tuple
    seq: int
    kind: str                # sample, topology, run_status, state, status
    payload: tuple
    sent: float


@dataclass
class Record:
    """Everything the machines did, for the properties."""

    states: list = field(default_factory=list)        # PublishState
    inputs: list = field(default_factory=list)        # HoldInput
    samples: list = field(default_factory=list)       # PublishSample
    topologies: dict = field(default_factory=dict)    # id -> weights
    reports: list = field(default_factory=list)       # (name, Report)
    lost_at: dict = field(default_factory=dict)  # agent -> virtual time the supervisor lost it
    ended: dict | None = None


class Channels(dict):
    """
    (writer, reader) -> the queue of messages between them, kept in the adversary's order.

    The adversary picks among the channels by their place in ``order`` (sorted by repr), which
    is kept as channels come and go, not sorted again at every step.
    """

    def __init__(self):
        super().__init__()
        self.order: list[tuple[str, tuple]] = []       # (repr(key), key), sorted

    def setdefault(self, key, default):
        if key not in self:
            self[key] = default
        return self[key]

    def __setitem__(self, key, queue) -> None:
        if key not in self:
            bisect.insort(self.order, (repr(key), key))
        super().__setitem__(key, queue)

    def __delitem__(self, key) -> None:
        super().__delitem__(key)
        del self.order[bisect.bisect_left(self.order, (repr(key), key))]


class Network:
    """Supervisor + agent processes (``groups`` of agent ids) on a virtual network."""

    def __init__(
        self, config, groups, *, latency: float = 0.1, supervisor_options=None, agent_options=None,
        history: int | None = None,
    ):
        self.config = config
        self.latency = latency
        #: a reliable keep-last writer's depth: a reader that has not taken this many newer
        #: messages of a writer never gets the older ones (None: keep all)
        self.history = history
        self.now = 0.0
        options = {"run_id": "run-under-test", **(supervisor_options or {})}
        self.supervisor = SupervisorMachine(config, now=0.0, **options)
        self.hosts = [HostMachine(config, ids, now=0.0, **(agent_options or {})) for ids in groups]
        self.host_of = {agent_id: h for h, ids in enumerate(groups) for agent_id in ids}
        self.channels = Channels()
        self.seq: dict[tuple, int] = {}
        self.dead: set = set()                   # endpoints: SUPERVISOR or a host index
        self.frozen: set = set()
        self.deaf: set = set()                   # endpoints that tick but read nothing
        #: (host, reader) -> virtual time before which the host's messages to the reader stay
        #: queued: the transport holding streams back after the reader's stall
        self.held: dict[tuple, float] = {}
        self.flood = 0                           # refused messages the supervisor reads per tick
        self.discovered: set = set()             # hosts whose readers have matched
        self.record = Record()
        self.hostile_seq = 0
        self.last_heartbeat = 0.0
        self._deliver_actions(SUPERVISOR, self.supervisor.start())

    # --- plumbing -------------------------------------------------------------------------

    def endpoints(self) -> list:
        return [SUPERVISOR, *range(len(self.hosts))]

    def readers(self, kind: str) -> list:
        if kind in ("sample", "topology", "run_status"):
            return list(range(len(self.hosts)))
        if kind == "state":
            return [SUPERVISOR, *range(len(self.hosts))]
        return [SUPERVISOR]      # statuses

    def send(self, writer: tuple, kind: str, payload: tuple) -> None:
        seq = self.seq[writer] = self.seq.get(writer, -1) + 1
        for reader in self.readers(kind):
            if reader not in self.dead:
                self.channels.setdefault((writer, reader), deque(maxlen=self.history)).append(
                    Message(writer, seq, kind, payload, self.now))

    def _deliver_actions(self, source, actions) -> None:
        for action in actions:
            if isinstance(action, PublishSample):
                self.record.samples.append(action)
                self.send(
                    (SUPERVISOR, "sample"),
                    "sample",
                    (action.k, action.stamp_ns, action.topology_id),
                )
            elif isinstance(action, PublishTopology):
                self.record.topologies[action.topology_id] = action.weights
                self.send(
                    (SUPERVISOR, "topology"), "topology", (action.topology_id, action.weights)
                )
            elif isinstance(action, PublishRunStatus):
                status = action.status
                self.send((SUPERVISOR, "run_status"), "run_status", (status.phase, status.run_id))
            elif isinstance(action, PublishState):
                self.record.states.append(action)
                values = action.state.ravel().tolist()
                self.send(
                    ("agent", action.agent_id, "state"),
                    "state",
                    (action.agent_id, action.stamp_ns, values),
                )
            elif isinstance(action, HoldInput):
                self.record.inputs.append(action)
            elif isinstance(action, Report):
                name = (
                    self.hosts[source].name
                    if action.agent_id is None
                    else agent_name(action.agent_id)
                )
                self.record.reports.append((name, action))
                writer = (
                    ("host", source, "status")
                    if action.agent_id is None
                    else ("agent", action.agent_id, "status")
                )
                self.send(
                    writer, "status", (name, action.message, action.level, dict(action.values))
                )
            elif isinstance(action, Ended):
                self.record.ended = action.report
            elif not isinstance(action, (Drop, Log, Progress)):
                raise AssertionError(f"unknown action {action!r}")
        if source == SUPERVISOR:
            for event in self.supervisor.events:
                if event["event"] == "agent lost":
                    for agent in event["agents"]:
                        self.record.lost_at.setdefault(agent, self.now)

    def deliver(self, key) -> None:
        reader, message = key[1], self.channels[key].popleft()
        if not self.channels[key]:
            del self.channels[key]
        if reader == SUPERVISOR:
            if message.kind == "state":
                actions = self.supervisor.on_state(*message.payload, self.now)
            else:
                name, text, level, values = message.payload
                actions = self.supervisor.on_agent_status(name, text, level, values, self.now)
        else:
            host = self.hosts[reader]
            if message.kind == "sample":
                actions = host.on_sample(*message.payload)
            elif message.kind == "topology":
                actions = host.on_topology(*message.payload)
            elif message.kind == "run_status":
                actions = host.each("on_run_status", *message.payload)
            else:
                actions = host.on_state(*message.payload)
        self._deliver_actions(reader, actions)

    def graph(self) -> dict[str, list[str]]:
        """
        Return the states topic's publishers as the supervisor's graph shows them.

        A host that is done has ended its process and left the graph; a crashed one stays (a
        killed process's endpoints stay until its lease ends).
        """
        return {STATES_TOPIC: [f"/{agent_name(i)}" for i, h in self.host_of.items()
                               if not self.hosts[h].done]}

    def tick(self, endpoint) -> None:
        if endpoint == SUPERVISOR:
            for _ in range(self.flood):   # a flooder's states, of no agent of the team
                self._deliver_actions(SUPERVISOR, self.supervisor.on_malformed_state(
                    "state: frame_id 'agent_99' is not an agent of the team"))
            hosts = len([h for h in range(len(self.hosts)) if h in self.discovered])
            self._deliver_actions(
                SUPERVISOR, self.supervisor.on_tick(self.now, hosts, hosts, self.config.agents)
            )
            if self.now - self.last_heartbeat >= RUN_STATUS_PERIOD:
                self.last_heartbeat = self.now
                self._deliver_actions(SUPERVISOR, self.supervisor.on_heartbeat(self.graph(),
                                                                               self.now))
            return
        host = self.hosts[endpoint]
        actions = host.on_tick(self.now)
        if endpoint in self.discovered:
            actions += host.on_discovery(True, [len(self.hosts) + 1] * len(host.agents))
        self._deliver_actions(endpoint, actions)

    # --- what the adversary may do --------------------------------------------------------

    def awake(self, endpoint) -> bool:
        return endpoint not in self.dead and endpoint not in self.frozen

    def writer_host(self, writer: tuple) -> int | None:
        if writer[0] == "agent":
            return self.host_of[writer[1]]
        return writer[1] if writer[0] == "host" else None

    def deliverable(self) -> list:
        """Return the channels whose next message may go now, in the adversary's order."""
        keys = [key for _, key in self.channels.order]
        blocked = self.dead | self.frozen | self.deaf
        held = {pair for pair, until in self.held.items() if self.now < until}
        if not blocked and not held:
            return keys
        return [key for key in keys if key[1] not in blocked
                and (self.writer_host(key[0]), key[1]) not in held]

    def overdue(self) -> list:
        """Messages that must be delivered before time may pass (their reader is awake)."""
        return [
            key
            for key in self.deliverable()
            if self.now - self.channels[key][0].sent >= self.latency
        ]

    def advance(self, dt: float) -> None:
        """Time passes by ``dt``; first every overdue message is delivered (in channel order)."""
        overdue = self.overdue()
        while overdue:
            self.deliver(overdue[0])
            overdue = self.overdue()
        self.now = round(self.now + dt, 9)

    def crash(self, endpoint, keep) -> None:
        """Kill ``endpoint``: of each writer's undelivered messages only ``keep(n)`` arrive."""
        self.dead.add(endpoint)
        for key in list(self.channels):
            writer, reader = key
            writes_here = (self.writer_host(writer) == endpoint
                           or (writer[0] == SUPERVISOR == endpoint))
            if reader == endpoint:
                del self.channels[key]
            elif writes_here:
                queue = self.channels[key]
                kept = keep(len(queue) + 1)
                while len(queue) > kept:
                    queue.pop()
                if not queue:
                    del self.channels[key]

    def inject_state(self, agent: int, stamp_ns: int, values: list, at_once: bool = False) -> None:
        """
        Send a hostile writer's state in the name of ``agent``.

        Its own writer: no order with the agent's; ``at_once``: read by every awake reader now, not
        whenever the adversary says.
        """
        self.hostile_seq += 1
        writer = ("hostile", self.hostile_seq)
        self.send(writer, "state", (agent, stamp_ns, values))
        if at_once:
            for key in [key for key in self.deliverable() if key[0] == writer]:
                self.deliver(key)

    def inject_topology(self, topology_id: int, weights: np.ndarray) -> None:
        self.hostile_seq += 1
        self.send(("hostile", self.hostile_seq), "topology", (topology_id, weights))

    def inject(self, kind: str, payload: tuple) -> None:
        """Send a hostile writer's sample or run status (its own writer, in no order)."""
        self.hostile_seq += 1
        self.send(("hostile", self.hostile_seq), kind, payload)

    # --- a whole run ----------------------------------------------------------------------

    def step(self, choose, dt: float = TICK) -> None:
        """One adversarial step: deliver one message, tick one endpoint, or let time pass."""
        options = self.deliverable()
        awake = [e for e in self.endpoints() if self.awake(e)]
        pick = choose(len(options) + len(awake) + 1)
        if pick < len(options):
            self.deliver(options[pick])
        elif pick < len(options) + len(awake):
            self.tick(awake[pick - len(options)])
        else:
            for endpoint in awake:        # time passes: every awake process ticks once
                self.tick(endpoint)
            self.advance(dt)

    def in_order(self, n: int) -> int:
        """Pick as the benign adversary: the oldest channel first, time passes when idle."""
        return 0 if self.deliverable() else n - 1

    def run(self, choose, *, max_steps: int = 200_000, until=None, faults=()) -> Record:
        """
        Step until the supervisor ends and every live host is done (or ``until()``).

        ``faults``: (virtual time, callable(network)) applied once time reaches it.
        """
        pending = sorted(faults, key=lambda f: f[0])
        for _ in range(max_steps):
            while pending and self.now >= pending[0][0]:
                pending.pop(0)[1](self)
            if until is not None and until():
                return self.record
            if (self.supervisor.done or SUPERVISOR in self.dead) and not self.deliverable() \
                    and all(h.done or i in self.dead for i, h in enumerate(self.hosts)):
                return self.record
            self.step(choose)
        raise AssertionError(
            f"no end after {max_steps} steps (t = {self.now:.2f} s, sample {self.supervisor.k})"
        )


def discover_all(network: Network) -> None:
    network.discovered.update(range(len(network.hosts)))


# --- the reference: the same law, in order, with the topologies the supervisor issued ---------

def issued(record: Record) -> dict[int, list[int]]:
    """Return the topology ids the supervisor issued for each sample, in order."""
    ids: dict[int, list[int]] = {}
    for sample in record.samples:
        ids.setdefault(sample.k, []).append(sample.topology_id)
    return ids


def final_topologies(record: Record) -> dict[tuple, int]:
    """(agent, k) -> the topology of the last input the agent computed for sample k."""
    return {(held.agent_id, held.k): held.topology_id for held in record.inputs}


def reference_states(config, record: Record) -> dict[int, np.ndarray]:
    """
    Step every agent in order: x(t_k) (agents, dimensions, n) for each sample issued.

    Every agent stepped, with the law the nodes and the simulator share, under the input of the
    topology it finally used for k (the last issued for k unless it never computed u_k).
    """
    law, _ = agent_law(config)
    ids = issued(record)
    used = final_topologies(record)
    stamps = {s.k: s.stamp_ns for s in record.samples}
    states = initial_model_state(config, law.b.shape[0])
    result = {}
    for k in range(max(ids) + 1):
        result[k] = states.copy()
        if k + 1 not in stamps:
            break
        h = seconds(stamps[k + 1] - stamps[k])
        inputs = [   # row i of the whole product, as the agents and the simulator compute it
            law.input(laplacian(record.topologies[used.get((i, k), ids[k][-1])]), states)[i]
            for i in range(config.agents)
        ]
        states = np.stack([law.step(states[i], inputs[i], h) for i in range(config.agents)])
    return result


def assert_inputs_match_reference(config, record: Record, alive=None) -> None:
    """
    Every published state and every held input equals the in-order reference bit for bit.

    Every input names a topology issued for its sample; the last one an agent still in the team
    computed is the last issued for k, or a re-issue of k + 1 (the supervisor's rebuilt team, for
    an agent that never got a lost neighbour's state of t_k), never a scheduled switch.
    """
    law, _ = agent_law(config)
    states = reference_states(config, record)
    ids = issued(record)
    sample_of = {s.stamp_ns: s.k for s in record.samples}
    for published in record.states:
        k = sample_of[published.stamp_ns]
        assert np.array_equal(published.state, states[k][published.agent_id]), \
            f"agent {published.agent_id} published a state at sample {k} off the reference"
    for held in record.inputs:
        allowed = ids[held.k] + ids.get(held.k + 1, [])[1:]
        assert held.topology_id in allowed, (
            f"agent {held.agent_id} computed u_{held.k} with topology {held.topology_id}, not one "
            f"issued for sample {held.k} ({ids[held.k]}) nor a re-issue of the next"
        )
        expected = law.input(laplacian(record.topologies[held.topology_id]),
                             states[held.k])[held.agent_id]
        assert np.array_equal(
            held.held_input, expected
        ), f"agent {held.agent_id}: u_{held.k} off the reference"
    used = final_topologies(record)
    completed = record.ended["samples"] if record.ended else 0
    for agent in (alive if alive is not None else range(config.agents)):
        for k in range(completed - 1):
            held = used.get((agent, k))
            assert held in [ids[k][-1], *ids.get(k + 1, [])[1:]], (
                f"agent {agent} held u_{k} of topology {held}; the last issued is {ids[k][-1]}")


def heartbeat_names(record: Record) -> list[str]:
    return [name for name, report in record.reports if report.message == ALIVE]
