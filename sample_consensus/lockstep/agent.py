"""
One agent of the lockstep, and the process that hosts several (no ROS, no clock).

At sample k the agent advances its own state from t_{k-1} to t_k under the input it held (the
core's exact ZOH step), publishes x_i(t_k) stamped t_k, and, once it has the topology the sample
names and every neighbour's state stamped t_k, computes u_i(t_k) and holds it. Messages are
matched by stamp and topology id, never by arrival order: a sample that arrives early waits in a
queue, states of the next instant wait in a buffer, one per process (each state is checked and
kept once, for all the agents of the process). Every agent draws the schedule from the seed it
holds, as the supervisor does, so it knows the sampling instants: a sample off the schedule is
refused, and a state is kept only for the instants of the process's agents or the next one (the
lockstep never needs another), so no flood of states can fill the buffer. A sample re-issued
(same k and t_k, another topology) makes the agent recompute u_k: that is how the supervisor
drops a lost agent; an agent left with no edge has been dropped, and ends quietly.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ..controller import agent_law
from ..dynamics import seconds
from ..errors import InputError
from ..schedule import draw_schedule, initial_model_state
from ..state_layout import StateLayout
from ..topology import laplacian, validate_team_topology
from . import (AGENT_START_TIMEOUT, ALIVE, HEARTBEAT_PERIOD, READY, RUN_STATUS_TOPIC,
               SAMPLE_TOPIC, SUPERVISOR_TIMEOUT, TOPOLOGY_WAIT, AwakeClock, Drop, HoldInput,
               Level, Phase, PublishState, Report, agent_name, positive_seconds)

#: The topics only the supervisor publishes: a second publisher is an intruder.
SUPERVISOR_TOPICS = (SAMPLE_TOPIC, RUN_STATUS_TOPIC)

#: Samples back whose late states are expected (a neighbour of others, still on its way).
RECENT_INSTANTS = 4


def counts_summary(dropped: dict[str, int]) -> str:
    """Say what was refused, 'cause=count,...': a status value."""
    return ",".join(f"{cause}={count}" for cause, count in sorted(dropped.items()))


class InstantStates:
    """The states a process holds of one instant: a row per agent of the team, and which are in."""

    def __init__(self, agents: int, size: int):
        self.values = np.zeros((agents, size))
        self.have = np.zeros(agents, dtype=bool)
        self.count = 0
        self._inputs: dict[int, tuple] = {}   # topology id -> (count, inputs of that count)

    def get(self, index: int) -> list | None:
        return self.values[index].tolist() if self.have[index] else None

    def put(self, index: int, values) -> None:
        self.values[index] = values
        self.count += not self.have[index]
        self.have[index] = True

    def holds(self, indices: np.ndarray) -> bool:
        """Whether the states of all ``indices`` are in (counted first: most often short)."""
        return self.count >= indices.size and bool(self.have[indices].all())

    def inputs(self, topology_id: int, team_laplacian: np.ndarray, law, shape) -> np.ndarray:
        """
        Return u of every agent under a topology, from the states in: (agents, dimensions, m).

        The simulator's arithmetic: the whole Laplacian times every state (zero where none came:
        L_ij = 0 there for each agent whose neighbours are in), so row i has the simulator's bits;
        a row alone would be summed in another order. Kept until another state comes, so the
        agents of a process that go on together share one product.
        """
        cached = self._inputs.get(topology_id)
        if cached is None or cached[0] != self.count:
            cached = self._inputs[topology_id] = (
                self.count, law.input(team_laplacian, self.values.reshape(-1, *shape)))
        return cached[1]


class StateBuffer(dict):
    """t ns -> InstantStates: the states a process holds, one buffer its agents share."""

    def __init__(self, agents: int, size: int):
        super().__init__()
        self.agents, self.size = agents, size

    def of(self, stamp_ns: int) -> InstantStates:
        """Return the states of ``stamp_ns``, empty if none has come yet."""
        instant = self.get(stamp_ns)
        if instant is None:
            instant = self[stamp_ns] = InstantStates(self.agents, self.size)
        return instant


class AgentMachine:
    """
    Agent ``agent_id``: its state, its held input and the sampled law; events in, actions out.

    ``state`` and ``held_input`` are replaced, never changed in place, so the arrays an action
    carries stay what they were when it was made (no copy on the hot path).
    """

    def __init__(
        self,
        config,
        agent_id: int,
        *,
        now: float = 0.0,
        start_timeout: float = AGENT_START_TIMEOUT,
        supervisor_timeout: float = SUPERVISOR_TIMEOUT,
        sample_of: dict[int, int],
        states: StateBuffer,
        external: bool = False,
    ):
        self.config = config
        #: the state at a sample is measured on a robot (``on_sample``'s ``measured``), not stepped
        self.external = external
        self.measured: dict[int, object] = {}               # t ns -> the robot's state or fault
        #: k of each sampling instant t_k (ns), from the schedule of the config's seed
        self.sample_of = sample_of
        self.agent_id = agent_id
        self.start_timeout = positive_seconds("start_timeout", start_timeout)
        self.supervisor_timeout = positive_seconds("supervisor_timeout", supervisor_timeout)
        self.law, _ = agent_law(config, on_robots=external)
        self.layout = StateLayout.of(config)
        self.state = initial_model_state(config, self.layout.states)[agent_id]   # (dimensions, n)
        self.held_input = np.zeros((config.dimensions, self.layout.inputs))
        self.last_stamp_ns: int | None = None

        self.pending_samples: deque[tuple[int, int, int]] = deque()
        self.current: tuple[int, int, int] | None = None  # sample whose input is not computed yet
        self.taken: tuple[int, int, int] | None = None  # the last sample whose input was computed
        #: topology id -> (neighbours, the whole Laplacian)
        self.topologies: dict[int, tuple] = {}
        #: the process's buffer (HostMachine's), shared by its agents
        self.neighbour_states = states
        self.dropped: dict[str, int] = {}
        self.finished = False
        self.failure: str | None = None

        self.clock = AwakeClock(now)
        self.run_id: str | None = None      # of the run this agent joined (its first status)
        self._topology_wait: tuple | None = None   # (sample, since, reported) while one is missing
        self.started = False
        self.heard_supervisor = 0.0                          # on the awake clock
        #: the furthest sample of the team's states past this agent's next, since it last
        #: heard the supervisor
        self.team_ahead_at: int | None = None
        self._reported_readers: tuple | None = None   # (state readers, state writers) reported

    @property
    def name(self) -> str:
        return agent_name(self.agent_id)

    def report(self, message: str, level: Level = Level.OK, **values) -> Report:
        values = {"agent_id": self.agent_id, "dropped": counts_summary(self.dropped), **values}
        return Report(self.agent_id, message, level, tuple((k, str(v)) for k, v in values.items()))

    def _drop(self, cause: str, detail: str, level: str = "warning") -> list:
        self.dropped[cause] = self.dropped.get(cause, 0) + 1
        return [Drop(self.agent_id, cause, detail, level, report=not self.finished)]

    def _fail(self, reason: str) -> list:
        self.failure = reason
        self.finished = True
        self.held_input = np.zeros_like(self.held_input)
        return [self.report(reason, Level.ERROR)]

    # --- events -----------------------------------------------------------------------------

    def on_discovery(self, readers_matched: bool, state_readers: int, host: str,
                     state_writers: int | None = None, writer: str | None = None) -> list:
        """
        Report 'ready' before the start, once the process's readers have matched every writer.

        And again whenever the number of readers of this agent's states changes, or of the state
        writers its process reads (``state_writers``): only the supervisor knows how many there
        are, one per process. ``writer`` is the node that publishes this agent's states.
        """
        counts = (state_readers, state_writers)
        if (self.started or self.finished or not readers_matched
                or counts == self._reported_readers):
            return []
        self._reported_readers = counts
        values = dict(host=host, state_readers=state_readers)
        if state_writers is not None:
            values.update(state_writers=state_writers, writer=writer)
        return [self.report(READY, **values)]

    def on_tick(self, now: float) -> list:
        """
        Stop on a silent supervisor: hold zero input.

        No first sample within start_timeout, or a supervisor silent for supervisor_timeout after
        the start (both on the awake clock). Unless the team's states went on meanwhile: then the
        supervisor did too, and this agent is out of its team (``on_state_ahead``).
        """
        awake = self.clock.tick(now)
        if self.finished:
            return []
        if not self.started:
            if awake > self.start_timeout:
                return self._fail(f"no sample from a supervisor within {self.start_timeout:.0f} s")
            return []
        silent = awake - self.heard_supervisor
        if silent > self.supervisor_timeout:
            if self.team_ahead_at is not None:
                return self._leave(self.team_ahead_at, supervisor_unheard_s=f"{silent:.1f}")
            return self._fail(
                f"supervisor silent for {self.supervisor_timeout:.1f} s; holding zero input"
            )
        return self._topology_overdue(awake)

    def _topology_overdue(self, awake: float) -> list:
        """Report, once, a topology the current sample names that has not come in TOPOLOGY_WAIT."""
        if self.current is None or self.current[2] in self.topologies:
            self._topology_wait = None
            return []
        if self._topology_wait is None or self._topology_wait[0] != self.current:
            self._topology_wait = (self.current, awake, False)
            return []
        current, since, reported = self._topology_wait
        if reported or awake - since < TOPOLOGY_WAIT:
            return []
        self._topology_wait = (current, since, True)
        k, _, topology_id = current
        return [self.report(f"sample {k} names topology {topology_id}, not received in "
                            f"{TOPOLOGY_WAIT:.1f} s", Level.WARN, sample=k,
                            waiting_for_topology=topology_id)]

    def on_run_status(self, phase: Phase, run_id: str = "") -> list:
        """
        Take a run status: a sign of the supervisor's life; a final one ends the agent.

        The agent joins the run of the first waiting or running status it hears; a status of
        another run (latched by an old supervisor, or forged) is counted and changes nothing,
        and so is a final status before the agent has joined a run.
        """
        if self.run_id is None:
            if phase.ended:
                return self._drop("status of no run joined", f"{phase.value} of run {run_id!r}")
            self.run_id = run_id
        elif run_id != self.run_id:
            return self._drop("status of another run", f"{phase.value} of run {run_id!r}")
        self._heard_supervisor()
        if phase == Phase.RUNNING:
            self.started = True   # from now on a silent supervisor is noticed, first sample or not
        if phase in (Phase.FINISHED, Phase.ABORTED) and not self.finished:
            self.finished = True
            self.held_input = np.zeros_like(self.held_input)
            return [self.report("finished")]
        return []

    def on_sample(self, k: int, stamp_ns: int, topology_id: int, measured=None) -> list:
        """
        Queue sample k; an external agent's ``measured`` is its robot's state on arrival.

        That is the state (dimensions, n) at the instant the sample arrived, or why the robot has
        none (a string); the first one of an instant is kept (a re-issue measures nothing).
        """
        self._heard_supervisor()
        self.started = True
        if self.finished:
            return []
        if self.sample_of.get(stamp_ns) != k:
            return self._drop(
                "sample off the schedule", f"sample {k} at t={stamp_ns} ns", level="error"
            )
        if self.external and measured is not None:
            self.measured.setdefault(stamp_ns, measured)
        self.pending_samples.append((k, stamp_ns, topology_id))
        return self._advance()

    def on_state_ahead(self, k: int) -> None:
        """
        Note a state of the team at sample k, two or more past this agent's sample.

        The supervisor issues k only once every member's state of k - 1 is in, so such a state
        says, as a sample beyond does, that the team went on without this agent. Alone it changes
        nothing (a forger can send one); only if the supervisor then stays silent for the
        timeout does the agent leave as dropped instead of failing: its stream is held back
        (a reader frozen while the writers' keep-last history overflowed), not dead.
        """
        self.team_ahead_at = max(k, self.team_ahead_at or k)

    def _heard_supervisor(self) -> None:
        self.heard_supervisor = self.clock.awake
        self.team_ahead_at = None

    def on_plant_fault(self, reason: str) -> list:
        """Stop on a robot that must not act (stale or refused odometry): zero input, reported."""
        return [] if self.finished else self._fail(f"robot stopped: {reason}")

    def on_topology(self, topology_id: int, team_laplacian: np.ndarray | None,
                    error: str = "") -> list:
        """
        Take a validated topology's Laplacian, or (None) a topology refused for leaving the region.

        The supervisor publishes only topologies it has validated, so a refused one is foreign:
        it is counted and the agent goes on waiting for the supervisor's topology of that id. The
        process makes the Laplacian once for all its agents.
        """
        if self.finished:
            return []
        if team_laplacian is None:
            return self._drop("refused topology", error, level="error")
        row = team_laplacian[self.agent_id]
        if topology_id in self.topologies:
            if np.array_equal(self.topologies[topology_id][1][self.agent_id], row):
                return []
            return self._drop(
                "conflicting topology",
                f"a second topology {topology_id}: the first is kept",
                level="error",
            )
        self.topologies[topology_id] = (np.flatnonzero(row), team_laplacian)
        return self._advance()

    def on_malformed(self, cause: str, detail: str) -> list:
        return self._drop(cause, detail)

    def on_states_of(self, stamp_ns: int) -> list:
        """Compute the input if the process's buffer now holds what the current sample needs."""
        if self.finished or self.current is None or self.current[1] != stamp_ns:
            return []   # a state of another instant changes nothing until its sample starts
        return self._advance()

    # --- the sampled law --------------------------------------------------------------------

    def _next_sample(self) -> list:
        """Start the next queued sample: step to it and publish, or recompute a re-issue."""
        k, stamp_ns, topology_id = self.pending_samples.popleft()
        if self.last_stamp_ns is not None and stamp_ns == self.last_stamp_ns:
            if (
                self.taken is not None
                and self.taken[:2] == (k, stamp_ns)
                and topology_id > self.taken[2]
            ):
                # re-issued with a newer topology: recompute u_k
                self.current = (k, stamp_ns, topology_id)
                return []
            return self._drop("duplicate sample", f"sample {k} at t={stamp_ns} ns")
        if self.last_stamp_ns is not None and stamp_ns < self.last_stamp_ns:
            return self._drop("stale sample", f"sample {k} at t={stamp_ns} ns")
        if self.last_stamp_ns is not None and k > self.sample_of[self.last_stamp_ns] + 1:
            return self._leave(k)   # the team went on without this agent (_leave_if_dropped_later)
        actions = []
        if self.external:
            measured = self.measured.pop(stamp_ns, "not measured")
            self.measured = {t: m for t, m in self.measured.items() if t > stamp_ns}
            if isinstance(measured, str):
                return self._fail(f"robot stopped: no state at sample {k}: {measured}")
            self.state = measured
        elif self.last_stamp_ns is not None:
            self.state = self.law.step(
                self.state, self.held_input, seconds(stamp_ns - self.last_stamp_ns)
            )
        self.last_stamp_ns = stamp_ns
        actions.append(PublishState(self.agent_id, stamp_ns, self.state, self.held_input))
        self.neighbour_states.of(stamp_ns).put(self.agent_id, self.state.ravel())
        self.current = (k, stamp_ns, topology_id)
        return actions

    def _route_around(self, missing: list[int]) -> bool:
        """
        Route around neighbours a newer topology has removed from the team; True if so.

        Blocked on neighbours that a later sample, re-issued after a drop, has removed: compute
        this input with that topology instead.

        Only a re-issue (a sample queued again with a newer topology) says that an agent left: a
        scheduled switch at the next sample does not, and the neighbours' states of this instant
        may still be on their way.
        """
        k, stamp_ns, topology_id = self.current
        first_issue: dict[int, int] = {}
        for later, _, newer in self.pending_samples:
            # a replayed copy is no re-issue
            reissued = newer > first_issue.setdefault(later, newer)
            if reissued and newer > topology_id and newer in self.topologies:
                row = self.topologies[newer][1][self.agent_id]
                if all(row[j] == 0 for j in missing) and row.any():
                    self.current = (k, stamp_ns, newer)
                    return True
        return False

    def _leave(self, k: int, **why) -> list:
        """Leave the team the supervisor dropped this agent from, at sample k: hold zero, end."""
        self.finished = True
        self.held_input = np.zeros_like(self.held_input)
        self.pending_samples.clear()
        return [self.report("dropped from the team", sample=k, **why)]

    def _leave_if_dropped_later(self) -> list:
        """
        Leave if a sample beyond the next one has come: the team went on without this agent.

        The supervisor issues sample k + 2 only once every member's state of k + 1 is in, so one
        that comes while this agent has not started k + 1 says that it was dropped: the re-issue
        that said so was lost (a reader frozen while the writers' keep-last history overflowed).
        """
        beyond = [later for later, _, _ in self.pending_samples if later > self.current[0] + 1]
        return self._leave(beyond[0]) if beyond else []

    def _advance(self) -> list:
        """Take every step the messages received so far allow."""
        actions = []
        while not self.finished:
            if (
                self.current is not None
                and self.pending_samples
                and self.pending_samples[0][:2] == self.current[:2]
            ):
                again = self.pending_samples.popleft()
                if again[2] > self.current[2]:
                    self.current = again   # re-issued while we wait: its newer topology applies
                else:
                    actions += self._drop(
                        "duplicate sample", f"sample {again[0]} at t={again[1]} ns"
                    )
                continue
            if self.current is None:
                if not self.pending_samples:
                    return actions
                actions += self._next_sample()
                continue
            k, stamp_ns, topology_id = self.current
            if topology_id not in self.topologies:
                return actions + self._leave_if_dropped_later()   # its topology is on its way
            neighbours, team_laplacian = self.topologies[topology_id]
            if not neighbours.size:   # the row names nobody, itself neither: no edge left
                return actions + self._leave(k)
            # our own state is in since the sample started
            states = self.neighbour_states[stamp_ns]
            if not states.holds(neighbours):
                if not self.pending_samples:
                    return actions   # only a later sample can route around or say we left
                if not self._route_around(neighbours[~states.have[neighbours]].tolist()):
                    return actions + self._leave_if_dropped_later()
                continue
            self.held_input = states.inputs(topology_id, team_laplacian, self.law,
                                            self.state.shape)[self.agent_id]
            actions.append(HoldInput(self.agent_id, k, stamp_ns, self.current[2], self.held_input))
            self.taken, self.current = self.current, None
            for old in [t for t in self.topologies if t < topology_id]:
                del self.topologies[old]
        return actions


class HostMachine:
    """
    The agents of one process: every event goes to each, and the process's heartbeat.

    The states the process reads are checked and kept once, in one buffer its agents read, and
    refused ones are counted once, as the process's (``dropped``). After the start the process
    says every HEARTBEAT_PERIOD that its agents are alive: an agent blocked on a lost neighbour
    is then not taken for lost itself (a process dies with all its agents).
    """

    def __init__(self, config, ids, *, now: float = 0.0, **agent_options):
        self.sample_of = schedule_index(config)
        self.states = StateBuffer(config.agents, StateLayout.of(config).size)
        self.agents = [
            AgentMachine(config, agent_id, now=now, sample_of=self.sample_of, states=self.states,
                         **agent_options)
            for agent_id in ids
        ]
        self.members = set(ids)
        self.name = f"agent_host_{self.agents[0].agent_id}"
        self.dropped: dict[str, int] = {}
        self._last_heartbeat = now
        self._intruders: set[tuple] = set()

    def report(self, message: str, level: Level = Level.OK) -> Report:
        """Make a status of the process itself (no agent id), with what it has refused."""
        return Report(None, message, level, (("dropped", counts_summary(self.dropped)),))

    def _drop(self, cause: str, detail: str) -> list:
        self.dropped[cause] = self.dropped.get(cause, 0) + 1
        return [Drop(None, cause, detail, report=not self.done)]

    def on_malformed_state(self, detail: str) -> list:
        return self._drop("malformed state", detail)

    def on_state(self, index: int, stamp_ns: int, values: list) -> list:
        return self.on_states(stamp_ns, [(index, values)])

    def on_states(self, stamp_ns: int, states: list) -> list:
        """
        Take the states of one message, [(agent index, values)], all stamped ``stamp_ns``.

        Each is checked against the samples of the process's agents still in the team: kept for
        one of their instants or the next, ignored a few samples late, refused otherwise. The
        agents waiting for that instant then try their law, once a message.
        """
        running = [agent for agent in self.agents if not agent.finished]
        if not running:
            return []   # out of the team: nothing is buffered any more
        k = self.sample_of.get(stamp_ns)
        if k is None:
            return [action for index, _ in states for action in self._drop(
                "stamp not a sample", f"{agent_name(index)} at t={stamp_ns} ns")]
        at = [-1 if a.last_stamp_ns is None else self.sample_of[a.last_stamp_ns] for a in running]
        first, last = min(at), max(at)
        actions = []
        if k < first:   # late: a neighbour of others, our own echo; or a replay
            if first - k > RECENT_INSTANTS:
                # the process's own echo is needed by nobody in it, so it may come any time later
                for index, _ in states:
                    if index not in self.members:
                        actions += self._drop("stale state", f"{agent_name(index)} at sample {k}")
            return actions
        if k > last + 1 + (last < 0):
            for agent in running:
                agent.on_state_ahead(k)
            return [action for index, _ in states for action in self._drop(
                "state ahead of the lockstep",
                f"{agent_name(index)} at sample {k}, this process at {last}")]
        kept = self.states.of(stamp_ns)
        before = kept.count
        for index, values in states:
            actions += self._keep(kept, index, stamp_ns, values)
        if kept.count == before:
            return actions   # nothing new (our own echo, a duplicate): nobody can go on
        for agent in running:
            actions += agent.on_states_of(stamp_ns)
        return actions

    def _keep(self, kept: InstantStates, index: int, stamp_ns: int, values: list) -> list:
        """Store one state of an instant the process may need, or say why not."""
        if index in self.members:   # our own, echoed back by the shared topic, or an impostor
            if kept.get(index) != values:
                return self._drop("impostor", f"a state claiming to be {agent_name(index)} at "
                                              f"t={stamp_ns} ns")
            return []
        if kept.have[index]:
            same = kept.get(index) == values
            return self._drop("duplicate state" if same else "conflicting duplicate",
                              f"{agent_name(index)} at t={stamp_ns} ns"
                              + ("" if same else ": a second sender claims this agent"))
        kept.put(index, values)
        return []

    def _prune(self) -> None:
        """Forget the instants before the earliest sample of the agents still in the team."""
        stamps = [a.last_stamp_ns for a in self.agents if not a.finished]
        if None in stamps:
            return
        earliest = min(stamps, default=None)
        for old in [t for t in self.states if earliest is None or t < earliest]:
            del self.states[old]

    @property
    def done(self) -> bool:
        return all(agent.finished for agent in self.agents)

    def each(self, event: str, *args) -> list:
        return [action for agent in self.agents for action in getattr(agent, event)(*args)]

    def on_tick(self, now: float) -> list:
        actions = self.each("on_tick", now)
        if now - self._last_heartbeat >= HEARTBEAT_PERIOD:
            self._last_heartbeat = now
            alive = [
                str(agent.agent_id)
                for agent in self.agents
                if agent.started and not agent.finished
            ]
            if alive:
                actions.append(Report(None, ALIVE, Level.OK, (("agents", ",".join(alive)),)))
        return actions

    def on_sample(self, k: int, stamp_ns: int, topology_id: int, measured=None) -> list:
        """
        Give each agent the sample; ``measured`` holds external agents' states by agent id.

        An agent's own state is in the buffer as soon as it steps, so the agents of one process
        need no echo of each other's: those still waiting try again once all have stepped.
        """
        measured = measured or {}
        actions = [action for agent in self.agents
                   for action in agent.on_sample(k, stamp_ns, topology_id,
                                                 measured.get(agent.agent_id))]
        for agent in self.agents:
            actions += agent.on_states_of(stamp_ns)
        self._prune()
        return actions

    def on_topology(self, topology_id: int, weights: np.ndarray) -> list:
        """Check a topology once for all agents against the certified region."""
        try:
            validate_team_topology(
                weights, self.agents[0].config.region, f"topology {topology_id}"
            )
        except InputError as error:
            return self.each("on_topology", topology_id, None, str(error))
        return self.each("on_topology", topology_id, laplacian(weights))

    def on_discovery(self, readers_matched: bool, state_readers: list[int],
                     state_writers: int | None = None, writer: str | None = None) -> list:
        return [action for agent, readers in zip(self.agents, state_readers)
                for action in agent.on_discovery(readers_matched, readers, self.name,
                                                 state_writers, writer)]

    def on_graph(self, publishers: dict[str, list[str]]) -> list:
        """
        Report, once each, a second publisher of a topic only the supervisor publishes.

        ``publishers`` holds the nodes' full names by topic. Without authentication an agent
        cannot tell whose sample or status it reads; it names the intruder to the supervisor.
        """
        actions = []
        for topic in SUPERVISOR_TOPICS:
            nodes = tuple(sorted(publishers.get(topic, [])))[:16]
            if len(nodes) > 1 and (topic, nodes) not in self._intruders:
                self._intruders.add((topic, nodes))
                actions.append(Report(None, "intruder", Level.WARN,
                                      (("topic", topic), ("publishers", ",".join(nodes)))))
        return actions


def schedule_index(config) -> dict[int, int]:
    """{t_k ns: k} of the config's schedule: the instants every agent can check samples against."""
    return {int(stamp): k for k, stamp in enumerate(draw_schedule(config).stamps_ns)}
