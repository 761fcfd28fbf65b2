"""
The supervisor of the lockstep: schedule, barrier, loss detection, drop policy, report.

The schedule comes from the core's ``draw_schedule`` (the simulator's own), and every topology
is validated against the certified region before it is published. Sample 0 goes out once every
agent has said it is ready and every match exists on both sides. Sample k+1 goes out when the
states stamped t_k of every agent in the team are in (in paced mode also not before h_k *
time_scale has passed).

An agent whose state of the current sample is missing after ``agent_timeout``, and that has sent
nothing for that long, is lost: the run aborts (``abort``), or (``drop``) the agent leaves the
team: the topology in force, and every later one, is rebuilt on the others inside the certified
region and sample k is re-issued with it. Silences are measured on the supervisor's awake clock:
its own stall, with messages still queued for it, is no agent's silence. Nor is a flood: while it
refuses more than FLOOD_RATE messages a second, what the team sends reaches it late, so it judges
nobody and aborts nothing: the flood costs time (it is reported, with its causes).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .. import __version__
from ..certificate import certify
from ..controller import agent_law, delayed_controller
from ..dynamics import seconds
from ..errors import InputError
from ..schedule import draw_schedule
from ..simulate import (SimulationResult, decreased_every_sample, state_disagreement,
                        lyapunov_floor, rounding_scale, state_lyapunov)
from ..state_layout import StateLayout
from ..timing import MAX_RECORDS, timing_summary
from ..topology import laplacian, nonzero_spectrum, random_topologies, validate_topology
from . import (AGENT_TIMEOUT, ALIVE, LONG_STALL, LOSS_POLICIES, NOT_READY, READY,
               RUN_STATUS_TOPIC, SAMPLE_TOPIC, STARTING, STATES_TOPIC,
               SUPERVISOR_START_TIMEOUT, TOPOLOGY_TOPIC, AwakeClock, Drop, Ended, Level, Log,
               Phase, Progress, PublishRunStatus, PublishSample, PublishTopology, RunStatus,
               UNNAMED_NODE, agent_index, agent_name, positive_seconds)

#: Graph checks a publisher may stay nameless before it counts as foreign.
UNNAMED_CHECKS = 4
#: s between two progress records.
PROGRESS_PERIOD = 0.2
#: s without hearing any agent after which the supervisor takes its own reception, not the team,
#: for stalled (every live agent process says it is alive every HEARTBEAT_PERIOD = 0.2 s).
DEAF_AFTER = 0.5
#: The topics whose publishers the supervisor checks against the team (by node's full name).
WATCHED_TOPICS = (STATES_TOPIC, SAMPLE_TOPIC, TOPOLOGY_TOPIC, RUN_STATUS_TOPIC)
#: A sample whose missing agents are still heard (blocked, not dead) aborts after this many
#: agent timeouts.
STALL_TIMEOUTS = 5
#: Refused messages per second (over the last agent_timeout) from which the supervisor takes itself
#: for flooded. An undisturbed run refuses a few a second (echoes of a finished sample).
FLOOD_RATE = 200.0
#: Flood episodes recorded in the report's events (later ones are only counted).
FLOOD_EVENTS = 20
#: The supervisor's own long stalls while running (no tick for over LONG_STALL), which its
#: judgement skips with the recovery after them, recorded in the report's events.
STALL_EVENTS = 20


class SupervisorMachine:
    """One experiment: the schedule of (seed, run 0), the lockstep and the report."""

    def __init__(self, config, *, name: str = "/supervisor", now: float = 0.0, paced: bool = False,
                 time_scale: float = 1.0, start_timeout: float = SUPERVISOR_START_TIMEOUT,
                 agent_timeout: float = AGENT_TIMEOUT, on_agent_loss: str = "abort", observers=(),
                 run_id: str = ""):
        if on_agent_loss not in LOSS_POLICIES:
            raise InputError(
                f"on_agent_loss: must be one of {', '.join(LOSS_POLICIES)} (got {on_agent_loss!r})"
            )
        self.config = config
        self.name = name
        self.run_id = run_id
        self.paced, self.time_scale = paced, time_scale
        self.start_timeout = positive_seconds("start_timeout", start_timeout)
        self.agent_timeout = positive_seconds("agent_timeout", agent_timeout)
        self.on_agent_loss = on_agent_loss
        self.observers = list(observers)
        # a delay bound is the robots' (internal agents refuse one): V is then of z = [x; u_(k-1)]
        self.law, self.transform = agent_law(config, on_robots=config.delayed)
        law = self.law
        self.gain = law.gain[0] if law.double_integrator else law.gain
        if config.delayed:
            *_, self.transform, self.certificate = delayed_controller(config)
        else:
            self.certificate = _certificate(law, self.transform, config.region)
        if not self.certificate.certified:
            raise InputError(f"gain {self.gain.tolist()} is not certified for {config.region}"
                             + (f" with input delays up to {config.delay_bounds[1]} s and "
                                f"h_min {config.h_min} s" if config.delayed else ""))
        self.layout = StateLayout.of(config)
        self.file_topologies = config.topologies_from_file()
        self.schedule = draw_schedule(config, file_topologies=self.file_topologies)
        for index, weights in enumerate(self.schedule.weights):
            validate_topology(weights, config.region, f"scheduled topology {index}")
        self.stamps_ns = self.schedule.stamps_ns

        n, d, steps = config.agents, config.dimensions, config.steps
        self.state = np.full((steps + 1, n, d, self.layout.states), np.nan)
        self.active = np.ones(n, dtype=bool)
        self.disagreement: list[float] = []
        self.lyapunov: list[float] = []
        self.rounding_scale: list[float] = []   # of V's rounding floor, at each sample
        self.completed = 0
        self.ready_agents: dict[str, dict[str, str]] = {}   # node -> its latest 'ready' values
        self.heard_names: set[str] = set()                  # nodes heard while waiting (bounded)
        self.agent_nodes: dict[int, str] = {}               # agent -> the graph node it said it is
        self.state_writers: dict[int, str] = {}             # agent -> the node writing its states
        self._troubles: set[tuple] = set()                  # intruders and missing topologies
        self.agent_reports: dict[str, str] = {}             # agent -> its latest 'dropped' counts
        self.dropped: dict[str, int] = {}
        self.events: list[dict] = []
        self.foreign_publishers: set[tuple[str, str]] = set()
        # topic -> checks in a row with a nameless publisher
        self._unnamed_checks: dict[str, int] = {}
        self._team_absent = 0                  # heartbeats in a row without the team's writers
        self.k = -1                                          # last sample published
        self._received = np.zeros(n, dtype=bool)     # whose state of sample k is in
        self._awaited = n                            # team members whose state of k is not
        self.topology_id = -1                                # last topology published
        self.in_force: np.ndarray | None = None
        self.phase = Phase.WAITING
        self.report: dict | None = None

        self.clock = AwakeClock(now)
        self.last_heard = np.zeros(n)  # awake time of each agent's last message
        self._deaf = False                                   # no agent heard for a whole timeout
        # awake times of the latest refused messages: all of them recent means a flood
        self._refused = deque(maxlen=max(2, int(FLOOD_RATE * agent_timeout)))
        self._flooded_since: float | None = None
        self.floods = 0
        self.stalls = 0                                      # long stalls recorded
        self._started_wall: float | None = None
        self.timing: list[tuple] = []                        # (agent, k, sampled ns, command ns)
        self._inputs: np.ndarray | None = None               # u_k of the last complete sample
        self._published_wall = now
        self._published_awake = 0.0
        self._last_progress = -np.inf

    @property
    def done(self) -> bool:
        return self.phase.ended

    def status(self, level: Level = Level.OK, reason: str = "") -> PublishRunStatus:
        topologies = None if self.file_topologies is None else self.file_topologies.tolist()
        return PublishRunStatus(
            RunStatus(
                self.phase,
                self.k,
                self.config.steps,
                self.gain.tolist(),
                self.transform.tolist(),
                self.config.parameters(),
                __version__,
                topologies,
                reason,
                self.run_id,
                self.time_scale,
            ),
            level,
        )

    def start(self) -> list:
        """Return what the supervisor publishes as it comes up."""
        return [self.status()]

    def _drop(self, cause: str, detail: str) -> list:
        self.dropped[cause] = self.dropped.get(cause, 0) + 1
        self._refused.append(self.clock.awake)
        return [Drop(None, cause, detail)]

    # --- events -----------------------------------------------------------------------------

    def on_tick(self, now: float, sample_readers: int = 0, topology_readers: int = 0,
                state_writers: int = 0) -> list:
        """Run the periodic check; while waiting, with the match counts of our endpoints."""
        gap = now - self.clock.last_tick
        self.clock.tick(now)
        if gap > LONG_STALL and self.phase == Phase.RUNNING and self.stalls < STALL_EVENTS:
            self.stalls += 1
            self.events.append({"sample": self.k, "event": "stalled", "seconds": round(gap, 3),
                                "recovery_s": self.clock.recovery, "at": now})
        if self.phase == Phase.WAITING:
            expected = {agent_name(i) for i in range(self.config.agents)}
            if self._everyone_matched(expected, sample_readers, topology_readers, state_writers):
                return self._start(now)
            if self.clock.awake > self.start_timeout:
                missing = sorted((expected | set(self.observers)) - set(self.ready_agents))
                silent = [name for name in missing if name not in self.heard_names]
                matching = [name for name in missing if name in self.heard_names] + sorted(
                    self._short_of_matches(expected))
                return self._abort(
                    now,
                    f"{NOT_READY} within {self.start_timeout:.0f} s; never heard: "
                    f"{', '.join(silent[:10]) or 'none'}; heard but not matched with "
                    f"every process: {', '.join(matching[:10]) or 'none'}",
                )
            return []
        if self.phase == Phase.RUNNING:
            return (
                self._maybe_publish_next(now) if self.paced else []
            ) + self._check_for_lost_agents(now)
        return []

    def on_heartbeat(self, publishers: dict[str, list[str]], now: float) -> list:
        """
        Repeat the running status and check the graph for foreign writers and for the team.

        Every RUN_STATUS_PERIOD: agents tell a silent supervisor from a slow one by the status;
        ``publishers`` is the graph by topic (a topic missing from it is not known).
        """
        if self.phase != Phase.RUNNING:
            return []
        if self._team_left_the_graph(publishers.get(STATES_TOPIC)):
            stall = self.clock.longest_stall
            return self._abort(now, (
                f"every agent process of the team ended at sample {self.k} (no state writer of "
                "the team is in the ROS graph)" + (
                    f"; this supervisor itself stalled {stall:.1f} s at the longest, and agents "
                    "stop when the supervisor is silent for their supervisor_timeout"
                    if stall > LONG_STALL
                    else "")))
        return [self.status()] + self._check_foreign_publishers(publishers)

    def _team_left_the_graph(self, writers: list[str] | None) -> bool:
        """
        Tell whether the graph has shown no state writer of the team at two heartbeats in a row.

        A process that ends leaves the graph (a killed one stays until its lease ends): none of
        the team can send a state again, and its last reports may have gone with it (they did,
        its agents having given up on this supervisor during its own stall). Not judged while
        the awake clock recovers from a stall: discovery may be catching up too.
        """
        if writers is None or UNNAMED_NODE in writers or self.clock.recovering:
            self._team_absent = 0
            return False
        team = {self._state_writer(int(i)) for i in np.flatnonzero(self.active)}
        self._team_absent = 0 if team & set(writers) else self._team_absent + 1
        return self._team_absent >= 2

    def on_agent_status(
        self,
        name: str,
        message: str,
        level: Level,
        values: dict[str, str],
        now: float,
        node: str = "",
    ) -> list:
        """Take a status of ``name`` (agent_3, agent_host_0, an observer) from node ``node``."""
        self._heard(name)
        if (
            self.phase == Phase.WAITING
            and len(self.heard_names) < self.config.agents + len(self.observers) + 64
        ):
            self.heard_names.add(name[:100])
        if message == ALIVE:   # a process's heartbeat, for all its agents
            for agent in filter(None, values.get("agents", "").split(",")[:self.config.agents]):
                self._heard(agent_name(int(agent)) if agent.isdigit() and len(agent) < 10 else "")
            return []
        if values.get("dropped"):
            self.agent_reports[name] = values["dropped"][:1000]
        actions = self._heard_of_trouble(name, message, values)
        index = agent_index(name, self.config.agents)
        if message == READY and self.phase == Phase.WAITING:
            self.ready_agents[name] = values
            if index is not None and node:
                self.agent_nodes[index] = node[:300]
            if index is not None and values.get("writer"):
                self.state_writers[index] = values["writer"][:300]
        if level == Level.ERROR and not self.done and index is not None and self.active[index]:
            return actions + self._abort(now, f"{name} failed: {message[:200]}")
        return actions

    def _heard_of_trouble(self, name: str, message: str, values: dict[str, str]) -> list:
        """
        Record, once each, an intruder an agent process sees and a topology an agent waits for.

        A topology id this supervisor never published was named by a forged sample.
        """
        if message == "intruder":
            what = ("intruder", values.get("topic", "")[:100], values.get("publishers", "")[:500])
            text = f"{name[:100]} sees more than one publisher on {what[1]}: {what[2]}"
        elif values.get("waiting_for_topology", "").isdigit():
            topology = int(values["waiting_for_topology"][:12])
            forged = topology > self.topology_id
            what = ("topology never received", name[:100], topology)
            text = (f"{name[:100]} waits for topology {topology}"
                    + (", which this supervisor never published: a forged sample names it"
                       if forged else ""))
        else:
            return []
        if what in self._troubles or len(self._troubles) >= 64:
            return []
        self._troubles.add(what)
        self.events.append({"sample": self.k, "event": what[0], "detail": text})
        return [Log("error", text)]

    def on_timing(self, index: int, k: int, sampled_ns: int, command_ns: int | None) -> list:
        """Keep when an agent on a robot sampled k and sent its command (the node's clock)."""
        if len(self.timing) < MAX_RECORDS and 0 <= index < self.config.agents:
            self.timing.append((index, k, sampled_ns, command_ns))
        return []

    def on_malformed_state(self, detail: str, cause: str = "malformed state") -> list:
        return self._drop(cause, detail) if self.phase == Phase.RUNNING else []

    def on_state(self, index: int, stamp_ns: int, values: list, now: float) -> list:
        return self.on_states(stamp_ns, [(index, values)], now)

    def on_states(self, stamp_ns: int, states: list, now: float) -> list:
        """
        Take the states of one message, [(agent index, flat values)], all stamped ``stamp_ns``.

        Each is kept if it is a team member's first of the current sample, refused otherwise;
        the sample completes once, when the last member's is in.
        """
        if self.phase != Phase.RUNNING:
            return []
        k, actions, kept = self.k, [], False
        for index, values in states:
            self._heard_agent(index)
            if stamp_ns != self.stamps_ns[k]:
                actions += self._drop("state not of the current sample",
                                      f"{agent_name(index)} at t={stamp_ns} ns")
            elif not self.active[index]:
                actions += self._drop("state of a dropped agent",
                                      f"{agent_name(index)} at t={stamp_ns} ns")
            elif self._received[index]:
                same = self.state[k, index].ravel().tolist() == values
                actions += self._drop("duplicate state" if same else "conflicting duplicate",
                                      f"{agent_name(index)} at t={stamp_ns} ns")
            else:
                self.state[k, index] = self.layout.array(values)
                self._received[index] = True
                self._awaited -= 1
                kept = True
        if kept and self._complete():
            actions += self._sample_complete(k, now)
        return actions

    def interrupt(self, now: float) -> list:
        """Ctrl-C or SIGTERM: keep what the run produced, marked as interrupted."""
        if self.done:
            return []
        self.phase = Phase.INTERRUPTED
        self.report = self._build_report(now, "interrupted by a signal")
        return [Ended(self.report)]

    # --- the lockstep -----------------------------------------------------------------------

    def _heard(self, name: str) -> None:
        index = agent_index(name, self.config.agents)
        if index is not None:
            self._heard_agent(index)

    def _heard_agent(self, index: int) -> None:
        """
        End the supervisor's deafness at the first agent heard after hearing nobody.

        The rest of what was sent meanwhile is still queued, so every agent gets a fresh timeout.
        """
        if self._deaf:
            # reported: a loss is judged only after it, so it delays the detection of a dead agent;
            # nobody was heard meanwhile, so it began at the last agent heard
            self._deaf = False
            deaf = self.clock.awake - self.last_heard[self.active].max()
            self.events.append({"sample": self.k, "event": "deaf", "seconds": round(deaf, 3),
                                "at": self.clock.last_tick})
            self.last_heard[self.active] = self.clock.awake
        self.last_heard[index] = self.clock.awake

    def _everyone_matched(self, expected: set[str], sample_readers: int, topology_readers: int,
                          state_writers: int) -> bool:
        """
        Tell whether every agent and observer is ready, and every match exists on both sides.

        Each agent's state writer has matched every host's reader, every observer's and ours; our
        writers have matched every host and observer. The state writers are one per process (its
        agents' states in one message) or one per agent: each reader that says how many it
        matched (a foreign agent may not) has matched them all, and so have we.
        """
        if not expected | set(self.observers) <= set(self.ready_agents):
            return False
        readers, writers = self._processes(expected)
        return (
            not self._short_of_matches(expected)
            and sample_readers >= readers
            and topology_readers >= readers
            and state_writers >= writers
        )

    def _processes(self, expected: set[str]) -> tuple[int, int]:
        """(readers of the states but ours: hosts and observers, state writers) of the ready."""
        ready = [name for name in expected if name in self.ready_agents]
        hosts = {self.ready_agents[name].get("host") for name in ready}
        writers = {self._state_writer(agent_index(name, self.config.agents)) for name in ready}
        return len(hosts) + len(self.observers), len(writers)

    def _short_of_matches(self, expected: set[str]) -> list[str]:
        """Name the ready ones whose state reader or writer has not matched every process yet."""
        readers, writers = self._processes(expected)
        return [name for name, values in self.ready_agents.items()
                if (name in expected and _count(values.get("state_readers")) < readers + 1)
                or ("state_writers" in values and _count(values["state_writers"]) < writers)]

    def _state_writer(self, index: int) -> str:
        """Return the node that publishes agent ``index``'s states: its process's or its own."""
        own = self.agent_nodes.get(index, "/" + agent_name(index))
        return self.state_writers.get(index) or own

    def _start(self, now: float) -> list:
        self._started_wall = now
        self.phase = Phase.RUNNING
        return [
            Log("info", f"every agent is ready after {self.clock.awake:.2f} s; {STARTING}"),
            self.status(),
            *self._publish_sample(0, now),
        ]

    def _publish_topology(self, weights: np.ndarray, stamp_ns: int) -> list:
        self.topology_id += 1
        self.in_force = weights
        return [PublishTopology(self.topology_id, stamp_ns, weights)]

    def _publish_sample(self, k: int, now: float) -> list:
        stamp_ns = int(self.stamps_ns[k])
        actions = []
        if self.schedule.switches_at(k):
            scheduled = self.schedule.weights[self.schedule.topology_index[k]]
            if self.active.all():
                weights = scheduled
            else:
                weights, actions = self._team_topology(scheduled, k, now)
                if weights is None:
                    return actions
            actions += self._publish_topology(weights, stamp_ns)
        self.k = k
        self._await_team()
        self._published_wall, self._published_awake = now, self.clock.awake
        return actions + [PublishSample(k, stamp_ns, self.topology_id)]

    def _complete(self) -> bool:
        """Whether every team member's state of the current sample is in."""
        return self._awaited == 0

    def _await_team(self) -> None:
        """Count the team members whose state of the current sample is still to come."""
        self._received = ~np.isnan(self.state[self.k, :, 0, 0])
        self._awaited = int(np.count_nonzero(self.active & ~self._received))

    def _sample_complete(self, k: int, now: float) -> list:
        team = self.active
        self.completed = k + 1
        self.disagreement.append(float(state_disagreement(self.state[k, team])))
        measured = self._lyapunov_state(k)[team]
        self.lyapunov.append(float(state_lyapunov(measured, self.transform)))
        self.rounding_scale.append(float(rounding_scale(measured)))
        if self.config.delayed:   # u_k, held over the start of sample k + 1
            self._inputs = self.law.input(laplacian(self.in_force),
                                          np.nan_to_num(self.state[k]))   # a dropped agent's: none
        actions = self._progress(k, now)
        if k == self.config.steps or self.disagreement[-1] < self.config.tolerance:
            return actions + self._finish(now, Phase.FINISHED, "")
        return actions + self._maybe_publish_next(now)

    def _lyapunov_state(self, k: int) -> np.ndarray:
        """
        Return what V is of at sample k: x_k, or with a delay bound z_k = [x_k; u_(k-1)].

        u_(k-1) is the law on x_(k-1) and the topology then in force, as every agent computed
        it (recomputed here: the agents' held inputs need not travel).
        """
        if not self.config.delayed:
            return self.state[k]
        held = self._inputs if self._inputs is not None else np.zeros(
            (self.config.agents, self.config.dimensions, self.layout.inputs))
        return np.concatenate([self.state[k], held], axis=-1)

    def _maybe_publish_next(self, now: float) -> list:
        k = self.k
        if k < 0 or not self._complete() or len(self.disagreement) <= k:
            return []
        if (
            self.paced
            and now - self._published_wall
            < float(seconds(self.schedule.h_ns[k])) * self.time_scale
        ):
            return []
        return self._publish_sample(k + 1, now)

    # --- losing an agent --------------------------------------------------------------------

    def _check_for_lost_agents(self, now: float) -> list:
        """
        Lose the agents of the team that have been silent for agent_timeout while a sample waits.

        Silent: nothing (no state, no heartbeat) for that long, whether its own state of k is in or
        not: a dying process may leave a neighbour blocked on a state it never delivered to it. One
        that is still heard is blocked on a lost neighbour; it goes on once the lost one is dropped
        (the re-issued sample's topology routes around it). While the supervisor hears no agent at
        all it judges nobody: its reception, not the whole team, has stalled.
        """
        k = self.k
        if k < 0 or self._complete():
            return []
        awake = self.clock.awake
        waited = awake - self._published_awake
        if awake - self.last_heard[self.active].max() > DEAF_AFTER:
            self._deaf = True  # hearing nobody is the judge's own deafness, not everyone's silence
            if waited > STALL_TIMEOUTS * self.agent_timeout:
                return self._abort(now, f"sample {k} stalled: no agent heard for {waited:.1f} s")
            return []
        flood = self._flood(k, now)
        if flood is not None:
            return flood
        if waited <= self.agent_timeout or self._deaf:
            return []
        missing = self.active & np.isnan(self.state[k, :, 0, 0])
        lost = [
            int(i)
            for i in np.flatnonzero(self.active & (awake - self.last_heard > self.agent_timeout))
        ]
        if not lost:
            if waited > STALL_TIMEOUTS * self.agent_timeout:
                blocked = ", ".join(agent_name(i) for i in np.flatnonzero(missing))
                return self._abort(
                    now,
                    f"sample {k} stalled: {blocked} still heard but sent no state for "
                    f"{waited:.1f} s",
                )
            return []
        names = ", ".join(agent_name(i) for i in lost)
        self.events.append(
            {
                "sample": k,
                "event": "agent lost",
                "agents": lost,
                "policy": self.on_agent_loss,
                "waited_s": round(waited, 3),
                "at": now,
            }
        )
        if self.on_agent_loss == "abort":
            return self._abort(
                now, f"lost {names} at sample {k}: no state within {self.agent_timeout:.1f} s"
            )
        self.active[lost] = False
        self._await_team()
        actions = [Log("warning", f"lost {names} at sample {k}; dropping from the team")]
        if self.active.sum() < 2:
            return actions + self._abort(
                now, f"lost {names} at sample {k}: fewer than two agents left"
            )
        weights, rebuilt = self._team_topology(self.in_force, k, now)
        actions += rebuilt
        if weights is None:
            return actions
        actions += self._publish_topology(weights, int(self.stamps_ns[k]))
        self._published_wall, self._published_awake = now, awake
        actions.append(PublishSample(k, int(self.stamps_ns[k]), self.topology_id))
        return actions + (self._sample_complete(k, now) if self._complete() else [])

    def _flood(self, k: int, now: float) -> list | None:
        """
        While flooded, judge nobody (actions, maybe none); None once not flooded.

        A flood of refused messages delays what the team sends, so silence proves nothing and a
        stall is the flood's: it costs time, never a loss or an abort. Once it ends every agent
        gets a fresh timeout and the sample a fresh stall bound, as after deafness.
        """
        refused, awake = self._refused, self.clock.awake
        if len(refused) == refused.maxlen and awake - refused[0] <= self.agent_timeout:
            actions = []
            if self._flooded_since is None:
                self._flooded_since, self.floods = awake, self.floods + 1
                if self.floods <= FLOOD_EVENTS:
                    causes = self._worst_refused()
                    self.events.append({"sample": k, "event": "flooded", "at": now,
                                        "refused": causes})
                    actions.append(Log("warning", (
                        f"flooded at sample {k}: over {FLOOD_RATE:.0f} refused messages/s "
                        f"({causes}); no agent is judged lost meanwhile")))
            return actions
        if self._flooded_since is not None:
            if self.floods <= FLOOD_EVENTS:
                self.events.append({"sample": k, "event": "flood over", "at": now,
                                    "seconds": round(awake - self._flooded_since, 3)})
            self._flooded_since = None
            self.last_heard[self.active] = self._published_awake = awake
        return None

    def _worst_refused(self) -> str:
        """Name the three causes refused most often, with their counts."""
        worst = sorted(self.dropped.items(), key=lambda item: -item[1])[:3]
        return ", ".join(f"{cause}: {count}" for cause, count in worst)

    def _team_topology(
        self, weights: np.ndarray, k: int, now: float
    ) -> tuple[np.ndarray | None, list]:
        """
        Rebuild ``weights`` on the agents still in the team, inside the certified region.

        The dropped agents' edges removed, then if need be rescaled, then if need be redrawn; None
        (and the run aborted) if no balanced topology in the region can be built.
        """
        region = self.config.region
        team = np.flatnonzero(self.active)
        reduced = np.zeros_like(weights)
        reduced[np.ix_(team, team)] = weights[np.ix_(team, team)]
        candidates = [("reduced", reduced)]
        spectrum = nonzero_spectrum(reduced[np.ix_(team, team)])
        if spectrum[0] > 1e-9:
            low, high = region.lambda_min / spectrum[0], region.lambda_max / spectrum[-1]
            if low <= high:
                candidates.append(("rescaled", reduced * np.sqrt(low * high)))
        try:
            rng = np.random.default_rng([self.config.seed, k, 2])
            redrawn = np.zeros_like(weights)
            redrawn[np.ix_(team, team)] = random_topologies(rng, 1, team.size, region)[0]
            candidates.append(("redrawn", redrawn))
        except InputError:
            pass
        for how, candidate in candidates:
            try:   # on the whole team: a reduction that isolates an agent is not a topology for it
                validate_topology(
                    candidate[np.ix_(team, team)],
                    region,
                    f"topology for the remaining {team.size} agents",
                )
            except InputError:
                continue
            self.events.append(
                {"sample": k, "event": "topology rebuilt", "how": how, "agents": team.tolist()}
            )
            return candidate, []
        return None, self._abort(
            now,
            f"no balanced topology inside the certified region for the remaining "
            f"agents at sample {k}",
        )

    def _check_foreign_publishers(self, publishers: dict[str, list[str]]) -> list:
        """
        Report publishers that are not the team's: an impostor shows as an extra endpoint.

        The graph can know an endpoint before the name of its node (it then says
        _NODE_NAME_UNKNOWN_): such an endpoint counts as foreign only once it has stayed nameless
        for UNNAMED_CHECKS checks in a row (a non-ROS writer, say), not on its first sight.
        """
        own = {self._state_writer(i) for i in range(self.config.agents)}
        actions = []
        for topic, allowed in zip(WATCHED_TOPICS, (own, {self.name}, {self.name}, {self.name})):
            per_node: dict[str, int] = {}
            for node in publishers.get(topic, []):
                per_node[node] = per_node.get(node, 0) + 1
            unnamed = UNNAMED_NODE in per_node
            self._unnamed_checks[topic] = self._unnamed_checks.get(topic, 0) + 1 if unnamed else 0
            if unnamed and self._unnamed_checks[topic] < UNNAMED_CHECKS:
                del per_node[UNNAMED_NODE]
            for node, count in per_node.items():
                if (node not in allowed or count > 1) and (
                    topic,
                    node,
                ) not in self.foreign_publishers:
                    self.foreign_publishers.add((topic, node))
                    what = (
                        f"a second publisher in the name of {node}"
                        if node in allowed
                        else f"foreign node {node!r}"
                    )
                    actions.append(Log("error", f"{what} publishes on {topic}"))
                    self.events.append(
                        {
                            "sample": self.k,
                            "event": "foreign publisher",
                            "topic": topic,
                            "node": node,
                            "publishers": count,
                        }
                    )
        return actions

    # --- the end ----------------------------------------------------------------------------

    def _progress(self, k: int, now: float) -> list:
        """One machine-readable record per sample at most every PROGRESS_PERIOD, and at the end."""
        if now - self._last_progress < PROGRESS_PERIOD and k != self.config.steps:
            return []
        self._last_progress = now
        return [
            Progress(
                {
                    "progress": k,
                    "steps": self.config.steps,
                    "disagreement": self.disagreement[-1],
                    "lyapunov": self.lyapunov[-1],
                }
            )
        ]

    def _abort(self, now: float, reason: str) -> list:
        return [Log("error", reason)] + self._finish(now, Phase.ABORTED, reason)

    def _finish(self, now: float, phase: Phase, reason: str) -> list:
        self.phase = phase
        self.report = self._build_report(now, reason)
        return [
            self.status(Level.OK if phase == Phase.FINISHED else Level.ERROR, reason),
            Ended(self.report),
        ]

    def _build_report(self, now: float, reason: str) -> dict:
        wall = now - self._started_wall if self._started_wall is not None else 0.0
        v = np.array(self.lyapunov)
        lost = [
            i for event in self.events if event["event"] == "agent lost" for i in event["agents"]
        ]
        # V is over the team: compare only samples after the team last changed
        last_change = max([e["sample"] for e in self.events if e["event"] == "agent lost"] or [0])
        floor = lyapunov_floor(self.rounding_scale[last_change:], self.transform)
        return {
            "outcome": self.phase.value,
            "reason": reason,
            "samples": self.completed,
            "steps": self.config.steps,
            "final_disagreement": self.disagreement[-1] if self.disagreement else None,
            "lyapunov_decreased_every_sample": (
                decreased_every_sample(v[last_change:], floor) if v.size > 1 else None
            ),
            "wall_time_s": wall,
            "samples_per_second": self.completed / wall if wall > 0 else None,
            "K": self.gain.tolist(),
            "T": self.transform.tolist(),
            "seed": self.config.seed,
            "certified_rate": self.certificate.certified_rate,
            "config": self.config.parameters(),
            "on_agent_loss": self.on_agent_loss,
            "lost_agents": lost,
            "team": np.flatnonzero(self.active).tolist(),
            "events": self.events,
            "dropped_messages": dict(self.dropped),
            "floods": self.floods,
            "agent_drops": dict(self.agent_reports),
            "paced": self.paced,
            **({"timing": timing_summary(self.timing, self.stamps_ns, self.time_scale,
                                         self.config)} if self.timing else {}),
            "version": __version__,
            "agent_nodes": {agent_name(i): node for i, node in sorted(self.agent_nodes.items())},
        }

    # --- the trajectories -------------------------------------------------------------------

    @property
    def position(self) -> np.ndarray:
        """Return the positions (steps + 1, agents, dimensions), m; NaN where no state came."""
        return self.state[..., 0]

    @property
    def velocity(self) -> np.ndarray | None:
        return self.state[..., 1] if self.layout.states > 1 else None

    def trajectories(self) -> dict[str, np.ndarray]:
        """
        Return the simulator's trajectory schema for one run, the samples completed.

        ``simulate``'s for the double integrator, ``simulate_linear``'s with ``state`` for other
        models.

        A dropped agent's states after it left are NaN; disagreement and V are over the team.
        """
        completed = self.completed
        intervals = max(completed - 1, 0)
        velocity = self.velocity
        result = SimulationResult(
            h=seconds(self.schedule.h_ns[:intervals])[None],
            disagreement=np.array(self.disagreement)[None],
            lyapunov=np.array(self.lyapunov)[None],
            topology_index=self.schedule.topology_index[None, :intervals],
            weights=self.schedule.weights[None],
            position=self.position[None, :completed],
            velocity=None if velocity is None else velocity[None, :completed],
            state=None if self.config.double_integrator else self.state[None, :completed],
        )
        return result.trajectories()


_CERTIFICATES: dict[bytes, object] = {}


def _certificate(law, transform, region):
    """
    Check the law's gain by Theorem 2, once per process for the same arguments.

    A pure function of its arguments, kept: a process that runs many supervisors (the tests'
    harness) computes it once.
    """
    key = (
        b"".join(
            np.ascontiguousarray(m, dtype=float).tobytes()
            for m in (law.a, law.b, law.gain, transform)
        )
        + repr(region).encode()
    )
    if key not in _CERTIFICATES:
        _CERTIFICATES[key] = certify(law.gain, transform, region, law.a, law.b)
    return _CERTIFICATES[key]


def _count(text) -> int:
    """Return a count reported by an agent, 0 if it is not one."""
    return int(text) if isinstance(text, str) and text.isdigit() and len(text) < 10 else 0
