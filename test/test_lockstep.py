"""
Test the lockstep machines under adversarial schedules.

Message orders, duplicates, hostile senders, crashes, freezes. The reference is the same law
stepped in order with the topologies the supervisor issued (``lockstep_harness.reference_states``),
itself checked against ``simulate``.
"""

import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import examples
from lockstep_harness import (SUPERVISOR, Network, assert_inputs_match_reference, discover_all,
                              reference_states)
from sample_consensus.controller import agent_law
from sample_consensus.topology import laplacian
from sample_consensus.config import from_mapping
from sample_consensus.design import controller
from sample_consensus.lockstep import (HEARTBEAT_PERIOD, MAX_AWAKE_GAP, RESUME_RECOVERY,
                                       RUN_STATUS_PERIOD, AwakeClock, Level, Phase,
                                       PublishSample)
from sample_consensus.schedule import initial_model_state
from sample_consensus.simulate import simulate

TIMEOUT = 1.0


def team(agents=5, steps=12, switch_every=1, seed=7, dimensions=2):
    return from_mapping(
        dict(
            agents=agents,
            dimensions=dimensions,
            hmax=1.0,
            lambda_min=0.5,
            lambda_max=8.0,
            switch_every=switch_every,
            steps=steps,
            seed=seed,
        )
    )


def network(config, groups=None, policy="abort", latency=0.1, history=None, **agent_options):
    groups = groups or [[i] for i in range(config.agents)]
    net = Network(config, groups, latency=latency,
                  supervisor_options=dict(agent_timeout=TIMEOUT, on_agent_loss=policy),
                  agent_options=agent_options, history=history)
    discover_all(net)
    return net


def seeded(seed):
    rng = random.Random(seed)
    return lambda n: rng.randrange(n)


def partitions(agents):
    """Agent processes: the ids in order, cut into groups of 1 to 3."""
    return st.lists(st.integers(1, 3), min_size=agents, max_size=agents).map(
        lambda sizes: _cut(list(range(agents)), sizes))


def _cut(ids, sizes):
    groups = []
    while ids:
        groups.append(ids[:sizes[len(groups)]])
        ids = ids[len(groups[-1]):]
    return groups


class Adversary:
    """
    hypothesis chooses the first ``budget`` steps (shrinkable), a seeded generator the rest.

    The choices are drawn at once, as two bytes each, and taken modulo the options of their
    step: a draw per step cost half of a property's time in hypothesis's own bookkeeping. They
    shrink towards 0, the oldest deliverable channel, as they did drawn one at a time.
    """

    def __init__(self, data, budget=400):
        raw = data.draw(st.binary(min_size=2 * budget, max_size=2 * budget), label="choices")
        self.choices = iter(int.from_bytes(raw[i:i + 2], "big") for i in range(0, len(raw), 2))
        self.rng = random.Random(data.draw(st.integers(0, 2 ** 32 - 1), label="seed"))

    def __call__(self, n):
        choice = next(self.choices, None)
        return self.rng.randrange(n) if choice is None else choice % n


def test_the_in_order_reference_is_the_simulator():
    config = team(steps=30)
    net = network(config)
    record = net.run(net.in_order)
    assert record.ended["outcome"] == "finished"
    gain, transform = controller(config.region)
    expected = simulate(config, gain, transform, runs=1, save_trajectories=True)
    states = reference_states(config, record)
    position = np.array([states[k][..., 0] for k in range(config.steps + 1)])
    velocity = np.array([states[k][..., 1] for k in range(config.steps + 1)])
    np.testing.assert_array_equal(position, expected.position[0])   # the same sums, in order
    np.testing.assert_array_equal(velocity, expected.velocity[0])
    assert_inputs_match_reference(config, record)


def test_a_run_that_agrees_to_rounding_still_reports_v_decreased():
    """
    Run long enough for V to level off at rounding: the report still says V decreased.

    The supervisor's V stops falling there; its report judges V above the rounding floor only,
    so a run the certificate covers says True.
    """
    config = team(agents=3, steps=3000, switch_every=5)
    net = network(config)
    record = net.run(net.in_order)
    v = np.array(net.supervisor.lyapunov)
    assert record.ended["outcome"] == "finished"
    assert not np.all(np.diff(v) < 0)
    assert record.ended["lyapunov_decreased_every_sample"] is True


@settings(max_examples=examples(300))
@given(
    data=st.data(),
    agents=st.integers(2, 8),
    switch_every=st.integers(1, 3),
    seed=st.integers(0, 50),
)
def test_any_message_order_gives_the_reference_inputs_and_finishes(
    data, agents, switch_every, seed
):
    """Properties: inputs bit for bit; no deadlock (the run ends); no loss, no refused message."""
    config = team(agents, steps=8, switch_every=switch_every, seed=seed, dimensions=1)
    net = network(config, data.draw(partitions(agents), label="processes"))
    record = net.run(Adversary(data))
    assert record.ended["outcome"] == "finished", record.ended["reason"]
    assert record.ended["lost_agents"] == [] and record.ended["dropped_messages"] == {}
    assert all(not host.dropped and not any(machine.dropped for machine in host.agents)
               for host in net.hosts)
    assert_inputs_match_reference(config, record)


def test_a_process_reads_its_own_echo_whenever_it_comes_and_counts_nothing():
    """
    Take no late echo of the process's own states for a stale state (found by the test above).

    The agents of one process read each other's states from its buffer, so the echo of those
    states is needed by nobody in it and may come many samples late; it was counted as a refused
    message in an undisturbed run.
    """
    config = team(2, steps=12, dimensions=1)
    net = network(config, [[0, 1]])
    echoes = {(("agent", i, "state"), 0) for i in (0, 1)}
    for _ in range(10_000):   # everything but the echoes, with ticks to start the run
        if net.supervisor.k > 6:
            break
        others = [key for key in net.deliverable() if key not in echoes]
        if others:
            net.deliver(others[0])
        else:
            for endpoint in net.endpoints():
                net.tick(endpoint)
    assert 6 < net.supervisor.k < config.steps, "the run never got ahead of its echoes"
    record = net.run(seeded(0))
    assert record.ended["outcome"] == "finished", record.ended["reason"]
    assert net.hosts[0].dropped == {} and record.ended["dropped_messages"] == {}
    assert_inputs_match_reference(config, record)


def test_a_message_of_several_states_completes_the_sample_once_and_refuses_only_its_duplicate():
    """The supervisor takes a process's message at once: one completion, per-state refusals."""
    config = team(agents=4, steps=3)
    net = network(config, [[0, 1], [2, 3]])
    net.run(net.in_order, until=lambda: net.record.samples)
    supervisor, first = net.supervisor, net.record.samples[0]
    values = [state.ravel().tolist() for state in initial_model_state(config, 2)]
    assert supervisor.on_states(first.stamp_ns, [(0, values[0]), (1, values[1])], 1.0) == []
    actions = supervisor.on_states(first.stamp_ns, [(1, values[1]), (2, values[2]),
                                                    (3, values[3])], 1.0)
    samples = [action for action in actions if isinstance(action, PublishSample)]
    assert [sample.k for sample in samples] == [1]
    assert supervisor.dropped == {"duplicate state": 1}
    np.testing.assert_array_equal(supervisor.position[0], initial_model_state(config, 2)[..., 0])


@settings(max_examples=examples(60))
@given(data=st.data(), agents=st.integers(2, 6), seed=st.integers(0, 50))
def test_late_discovery_starts_nothing_before_everyone_is_matched(data, agents, seed):
    config = team(agents, steps=4, seed=seed, dimensions=1)
    net = Network(
        config, [[i] for i in range(agents)], supervisor_options=dict(agent_timeout=TIMEOUT)
    )
    order = data.draw(st.permutations(range(agents)))
    for host in order:
        for _ in range(data.draw(st.integers(0, 30))):
            net.step(seeded(host))
        assert not net.record.samples       # one host still unmatched: no sample 0
        net.discovered.add(host)
    record = net.run(Adversary(data, budget=100))
    assert record.ended["outcome"] == "finished"
    assert_inputs_match_reference(config, record)


def test_the_start_waits_until_every_reader_has_matched_every_process_s_state_writer():
    """
    Agent 0 alone, agents 1 and 2 in one process: two state writers, one per process.

    Only the supervisor can count them (from the ready reports); a process whose reader has
    matched one holds the start, as does the supervisor's own reader, until they match both.
    """
    from sample_consensus.lockstep import READY
    from sample_consensus.lockstep.supervisor import SupervisorMachine

    supervisor = SupervisorMachine(team(3, steps=2), now=0.0)

    def ready(i, host, writer, writers):
        supervisor.on_agent_status(
            f"agent_{i}", READY, Level.OK,
            dict(host=host, state_readers="3", state_writers=str(writers), writer=writer),
            0.0, node=f"/agent_{i}")

    ready(0, "agent_host_0", "/agent_0", 2)
    for i in (1, 2):
        ready(i, "agent_host_1", "/agent_host_1", 1)   # has not matched agent 0's writer yet
    supervisor.on_tick(0.1, 2, 2, 2)
    assert supervisor.phase == Phase.WAITING
    for i in (1, 2):
        ready(i, "agent_host_1", "/agent_host_1", 2)
    supervisor.on_tick(0.2, 2, 2, 1)                  # our own reader: one of two
    assert supervisor.phase == Phase.WAITING
    supervisor.on_tick(0.3, 2, 2, 2)
    assert supervisor.phase == Phase.RUNNING
    # and the graph may show those two nodes on the states topic, no other
    supervisor.on_heartbeat({"/consensus/states": ["/agent_0", "/agent_host_1"]}, 1.0)
    supervisor.on_heartbeat({"/consensus/states": ["/agent_0", "/agent_host_1", "/agent_1"]}, 1.0)
    assert [e["node"] for e in supervisor.events if e["event"] == "foreign publisher"] == [
        "/agent_1"]


def replay(net, data):
    """Replay any message sent so far, as a hostile writer of its own."""
    sent = [m for queue in net.channels.values() for m in queue]
    if sent:
        message = sent[data.draw(st.integers(0, len(sent) - 1))]
        net.hostile_seq += 1
        net.send(("hostile", net.hostile_seq), message.kind, message.payload)


def forge(net, data, config):
    """
    Send a message the protocol can refute.

    A state at an instant that is no sample, at a sample far ahead of the lockstep (read while it
    still is) or long past; a topology outside the region. (A forged state of the very instant a
    reader needs, read before the genuine one, cannot be told from it without authentication:
    docs/reliability.md says so.)
    """
    stamps = [int(s) for s in net.supervisor.stamps_ns]
    agent = data.draw(st.integers(0, config.agents - 1))
    k = max(net.supervisor.k, 0)
    kind = data.draw(st.sampled_from(["not a sample", "ahead", "past", "topology"]))
    values = [
        float(v)
        for v in data.draw(
            st.lists(
                st.floats(-1e3, 1e3),
                min_size=config.dimensions * 2,
                max_size=config.dimensions * 2,
            )
        )
    ]
    if kind == "not a sample":
        net.inject_state(
            agent, stamps[min(k, len(stamps) - 1)] + data.draw(st.integers(1, 10**6)), values
        )
    elif kind == "ahead" and k + 3 < len(stamps):
        net.inject_state(
            agent, stamps[data.draw(st.integers(k + 3, len(stamps) - 1))], values, at_once=True
        )
    elif kind == "past" and k > 6:
        net.inject_state(agent, stamps[data.draw(st.integers(0, k - 6))], values)
    elif kind == "topology":
        ring = np.roll(np.eye(config.agents), 1, axis=1)
        net.inject_topology(
            net.supervisor.topology_id + data.draw(st.integers(0, 3)), 50.0 * (ring + ring.T)
        )


@settings(max_examples=examples(150))
@given(data=st.data(), agents=st.integers(3, 8), seed=st.integers(0, 50))
def test_duplicates_and_hostile_messages_never_change_an_input(data, agents, seed):
    config = team(agents, steps=12, switch_every=2, seed=seed)
    net = network(config, data.draw(partitions(agents), label="processes"))
    adversary = Adversary(data, budget=300)
    for _ in range(data.draw(st.integers(1, 40), label="attacks")):
        for _ in range(data.draw(st.integers(0, 40))):
            if net.supervisor.done:
                break
            net.step(adversary)
        (replay if data.draw(st.booleans()) else lambda n, d: forge(n, d, config))(net, data)
    record = net.run(adversary)
    assert record.ended["outcome"] == "finished" and record.ended["lost_agents"] == []
    assert_inputs_match_reference(config, record)


# --- exhaustive: every delivery order at each agent of a team of three ------------------------

def machine_state(machine):
    return (
        machine.last_stamp_ns,
        tuple(machine.pending_samples),
        machine.current,
        machine.taken,
        tuple(sorted(machine.topologies)),
        tuple((s, tuple(np.flatnonzero(v.have)))
              for s, v in sorted(machine.neighbour_states.items())),
        machine.state.tobytes(),
        machine.held_input.tobytes(),
        machine.finished,
        machine.team_ahead_at,
        tuple(sorted(machine.dropped)),
    )


@pytest.mark.parametrize("agent", range(3))
def test_every_delivery_order_at_an_agent_of_three_over_four_samples(agent):
    """
    Exhaustive, one agent process at a time.

    As long as the others are correct, what a process receives is fixed: the samples, the
    topologies (a switch at every sample), each neighbour's states and the echo of its own, each
    stream in order. Every interleaving is tried that causality allows (a message of sample k
    exists only once this agent has published t_{k-1}: the supervisor waits for it), every output
    is checked as it is made, and every order must end with u_k held for every k. By induction over
    samples, a team of correct processes is then correct in every order. Paths that reach the same
    positions and machine state are merged.
    """
    import copy

    from sample_consensus.lockstep import HoldInput, PublishState
    from sample_consensus.lockstep.agent import HostMachine

    config = team(3, steps=3, switch_every=1, seed=3, dimensions=1)
    law, _ = agent_law(config)
    net = network(config)
    record = net.run(net.in_order)
    states = reference_states(config, record)
    sample_of = {s.stamp_ns: s.k for s in record.samples}
    issued_for = {s.k: s.topology_id for s in record.samples}
    streams = [[("sample", (s.k, s.stamp_ns, s.topology_id), s.k) for s in record.samples],
               [("topology", (i, record.topologies[i]), i) for i in sorted(record.topologies)]]
    for j in range(3):
        streams.append([("state", (j, p.stamp_ns, p.state.ravel().tolist()), sample_of[p.stamp_ns])
                        for p in record.states if p.agent_id == j])

    def check(actions, published):
        for action in actions:
            if isinstance(action, PublishState):
                k = sample_of[action.stamp_ns]
                assert np.array_equal(action.state, states[k][agent])
                published.add(k)
            elif isinstance(action, HoldInput):
                assert action.topology_id == issued_for[action.k]
                expected = law.input(laplacian(record.topologies[action.topology_id]),
                                     states[action.k])[agent]
                assert np.array_equal(action.held_input, expected)
        return published

    start = HostMachine(config, [agent])
    start.agents[0].started = True
    stack = [((0,) * len(streams), start, frozenset())]
    seen, leaves = set(), 0
    while stack:
        positions, host, published = stack.pop()
        machine = host.agents[0]
        if all(p == len(stream) for p, stream in zip(positions, streams)):
            assert (
                machine.taken is not None
                and machine.taken[0] == config.steps
                and not machine.dropped
                and not host.dropped
            )
            leaves += 1
            continue
        for index, stream in enumerate(streams):
            if positions[index] == len(stream):
                continue
            kind, payload, k = stream[positions[index]]
            if kind == "state" and payload[0] == agent and k not in published:
                continue      # its own echo: not before it published it
            if kind != "topology" and k > 0 and (k - 1) not in published:
                continue      # not sent yet: the supervisor still waits for this agent's t_{k-1}
            branch = copy.deepcopy(host)
            if kind == "sample":
                actions = branch.on_sample(*payload)
            elif kind == "topology":
                actions = branch.on_topology(*payload)
            else:
                actions = branch.on_state(*payload)
            now_published = frozenset(check(actions, set(published)))
            moved = positions[:index] + (positions[index] + 1,) + positions[index + 1:]
            mark = (moved, machine_state(branch.agents[0]), tuple(sorted(branch.dropped)),
                    now_published)
            if mark not in seen:
                seen.add(mark)
                stack.append((moved, branch, now_published))
    assert leaves >= 1 and len(seen) > 300, len(seen)   # the search really branched


# --- stalls, crashes, a supervisor that dies -------------------------------------------------

def freeze(endpoint, start, duration, first_tick=False):
    """
    Freeze ``endpoint`` at ``start`` for ``duration`` s.

    At resume, optionally a tick of it before anything queued for it is read (what the
    EventsExecutor may do).
    """
    def stop(net):
        net.frozen.add(endpoint)

    def resume(net):
        net.frozen.discard(endpoint)
        if first_tick:
            net.tick(endpoint)
    return [(start, stop), (start + duration, resume)]


@pytest.mark.parametrize(
    "awake_clock", [True, False], ids=["awake clock", "wall clock (before the fix)"]
)
def test_a_frozen_supervisor_never_loses_a_healthy_agent(awake_clock, monkeypatch):
    """
    The CI failure: the judge stalls (2.5 s here), resumes and judges before reading its queue.

    On the wall clock (and without the deafness guard) every agent looks silent for the whole
    stall: healthy agents are lost (the fixed bug, kept here to show that the schedule reproduces
    it). On the awake clock the stall is the supervisor's own, and nobody is lost.
    """
    if not awake_clock:   # and the deafness guard, which also sees a frozen judge hear nobody
        monkeypatch.setattr(
            "sample_consensus.lockstep.AwakeClock.__init__.__defaults__", (float("inf"), 0.0)
        )
        monkeypatch.setattr("sample_consensus.lockstep.supervisor.DEAF_AFTER", float("inf"))
    config = team(6, steps=400)
    net = network(config, policy="drop", supervisor_timeout=5.0)
    record = net.run(seeded(1), faults=freeze(SUPERVISOR, 1.0, 2.5, first_tick=True))
    if awake_clock:
        assert record.ended["outcome"] == "finished" and record.ended["lost_agents"] == []
        assert_inputs_match_reference(config, record)
    else:
        assert record.ended["lost_agents"] != []


@pytest.mark.parametrize("recovery", [True, False], ids=["recovery", "no recovery (before)"])
def test_streams_held_back_after_the_supervisors_stall_lose_nobody(recovery, monkeypatch):
    """
    The loop failure: frozen 2.5 s, the supervisor lost two healthy agents after it resumed.

    Fast DDS held some writers' streams to the resumed reader back for up to 3.04 s
    (benchmarks/resume_delay.py): here everything hosts 0 and 3 send the supervisor stays queued
    until 3.0 s after it resumes. The recovery after a long stall covers that; without it (the
    bug, kept to show that the schedule reproduces it) both are lost.
    """
    if not recovery:
        monkeypatch.setattr("sample_consensus.lockstep.AwakeClock.__init__.__defaults__",
                            (MAX_AWAKE_GAP, 0.0))
    config = team(6, steps=400)
    net = network(config, policy="drop", supervisor_timeout=5.0)

    def hold_back(n):
        n.held.update({(host, SUPERVISOR): n.now + 3.0 for host in (0, 3)})

    record = net.run(seeded(2), faults=[*freeze(SUPERVISOR, 1.0, 2.5, first_tick=True),
                                        (3.5, hold_back)])
    if recovery:
        assert record.ended["outcome"] == "finished" and record.ended["lost_agents"] == []
        assert_inputs_match_reference(config, record)
    else:
        assert record.ended["lost_agents"] == [0, 3]


def test_a_stream_held_back_past_the_writer_s_next_heartbeat_loses_nobody():
    """
    A clean-clone CI run: frozen 2.5 s, the supervisor lost agent 3, unheard 5.25 s after resuming.

    A repair that misses the writer's first heartbeat after the resume waits for its next one
    (Fast DDS's period: 3 s). Here host 3's stream stays queued until 6.0 s after the resume.
    """
    config = team(6, steps=400)
    net = network(config, policy="drop", supervisor_timeout=8.0)

    def hold_back(n):
        n.held[(3, SUPERVISOR)] = n.now + 6.0

    record = net.run(seeded(2), faults=[*freeze(SUPERVISOR, 1.0, 2.5, first_tick=True),
                                        (3.5, hold_back)])
    assert record.ended["outcome"] == "finished" and record.ended["lost_agents"] == []
    assert_inputs_match_reference(config, record)


def test_the_supervisor_reports_its_own_long_stalls():
    """
    Frozen 2.0 s and 1.0 s: the report names the long one (its judgement skipped it and more).

    A frozen agent not lost in a clean-clone CI run left a report without a word of why; a
    stall of the supervisor's own is what the awake clock makes nobody's silence.
    """
    config = team(4, steps=400)
    net = network(config, supervisor_timeout=5.0)
    stalls = [*freeze(SUPERVISOR, 1.0, 2.0), *freeze(SUPERVISOR, 4.0, 1.0)]
    record = net.run(seeded(1), faults=stalls)
    assert record.ended["outcome"] == "finished"
    stalls = [e for e in record.ended["events"] if e["event"] == "stalled"]
    assert [round(e["seconds"], 1) for e in stalls] == [2.0]
    assert stalls[0]["recovery_s"] == RESUME_RECOVERY


def test_the_awake_clock_skips_a_stall_and_the_recovery_after_a_long_one():
    clock = AwakeClock(0.0, max_gap=0.25, recovery=3.0)
    ticks = [round(0.02 * i, 2) for i in range(1, 51)]          # 1 s of ticks: all awake
    for t in ticks:
        clock.tick(t)
    assert clock.awake == pytest.approx(1.0)
    clock.tick(2.4)                         # a short stall (1.4 s): counts 0.25, no recovery
    assert clock.awake == pytest.approx(1.25)
    clock.tick(2.42)
    assert clock.awake == pytest.approx(1.27)
    clock.tick(4.92)                        # a long stall (2.5 s): 0.25, then 3 s not awake
    assert clock.awake == pytest.approx(1.52)
    for t in [4.92 + 0.02 * i for i in range(1, 150)]:
        clock.tick(t)
    assert clock.awake == pytest.approx(1.52)
    clock.tick(8.02)                        # 0.1 s past the recovery
    assert clock.awake == pytest.approx(1.62)


def test_a_judge_starved_into_long_stall_after_long_stall_still_advances():
    """Each long stall re-arms the recovery, and still counts its longest gap: no hang."""
    clock = AwakeClock(0.0, max_gap=0.25, recovery=3.0)
    for i in range(1, 41):
        clock.tick(1.6 * i)
    assert clock.awake == pytest.approx(40 * 0.25)


@pytest.mark.parametrize("seed", range(6))
def test_a_supervisor_that_reads_nothing_for_a_while_loses_only_the_dead_agent(seed):
    """
    Lose only the agent that really died when the supervisor reads nothing for a while.

    Seen in CI after a SIGKILL: the supervisor ticks on but reads nothing for over the timeout, so
    every agent looks silent, and every agent was lost ("fewer than two agents left"). Hearing
    nobody is the judge's own deafness.
    """
    config = team(6, steps=400)
    victim = seed % 6
    net = network(config, policy="drop", supervisor_timeout=5.0)

    def crash_and_deafen(n):
        n.crash(victim, lambda m: 0)
        n.deaf.add(SUPERVISOR)

    record = net.run(
        seeded(seed), faults=[(1.0, crash_and_deafen), (2.5, lambda n: n.deaf.discard(SUPERVISOR))]
    )
    assert record.ended["outcome"] == "finished", record.ended["reason"]
    assert record.ended["lost_agents"] == [victim]
    assert_inputs_match_reference(config, record, alive=[i for i in range(6) if i != victim])
    deaf = [e["seconds"] for e in record.ended["events"] if e["event"] == "deaf"]
    assert deaf and max(deaf) > 1.0         # reading nothing from 1.0 s to 2.5 s, reported


@pytest.mark.parametrize("seed", range(6))
def test_an_agent_frozen_shorter_than_the_timeout_is_not_lost(seed):
    config = team(5, steps=300)
    frozen = seed % 5
    margin = HEARTBEAT_PERIOD + 0.1 + 0.05    # its last heartbeat, the latency, a tick
    net = network(config)
    record = net.run(seeded(seed), faults=freeze(frozen, 1.0 + seed * 0.1, TIMEOUT - margin))
    assert record.ended["outcome"] == "finished" and record.ended["lost_agents"] == []
    assert_inputs_match_reference(config, record)


@pytest.mark.parametrize("seed", range(6))
def test_an_agent_frozen_longer_than_the_timeout_is_dropped_and_ends_quietly(seed):
    """
    Let a frozen agent be lost, and the team go on without it.

    On resume it learns it was dropped and says nothing that could end the run (no 'supervisor
    silent' error).
    """
    config = team(5, steps=300)
    frozen = seed % 5
    net = network(config, policy="drop", supervisor_timeout=2.0)
    record = net.run(seeded(seed), faults=freeze(frozen, 1.0, 3.0))
    assert record.ended["outcome"] == "finished", record.ended["reason"]
    assert record.ended["lost_agents"] == [frozen]
    machine = net.hosts[frozen].agents[0]
    assert machine.finished and machine.failure is None
    assert not [
        r for name, r in record.reports if name == f"agent_{frozen}" and r.level == Level.ERROR
    ]
    assert_inputs_match_reference(config, record, alive=[i for i in range(5) if i != frozen])


@pytest.mark.parametrize("seed", range(6))
def test_an_agent_that_lost_the_re_issue_dropping_it_still_leaves_the_team(seed):
    """
    Frozen while the writers' keep-last history overflowed, it never gets its re-issue.

    The CI process test: the agent stayed blocked on its last sample until the run ended. A later
    sample whose topology gives it no edge says the same as the re-issue: it was dropped.
    """
    config = team(5, steps=300)
    frozen = seed % 5
    net = network(config, policy="drop", supervisor_timeout=5.0, history=8)
    record = net.run(seeded(seed), faults=freeze(frozen, 1.0, 3.0))
    assert record.ended["outcome"] == "finished", record.ended["reason"]
    assert record.ended["lost_agents"] == [frozen]
    left = [r.message for name, r in record.reports
            if name == f"agent_{frozen}" and r.message in ("dropped from the team", "finished")]
    assert left[:1] == ["dropped from the team"], left
    assert net.hosts[frozen].agents[0].failure is None
    assert_inputs_match_reference(config, record, alive=[i for i in range(5) if i != frozen])


@pytest.mark.parametrize("seed", range(6))
def test_a_dropped_agent_whose_supervisor_stream_stays_held_back_still_leaves_quietly(seed):
    """
    Frozen past the timeout, then the supervisor's stream held back longer than it may be silent.

    The CI process test (agent 3 SIGSTOPped 4 s): on resume the agent read thousands of states
    of the team many samples ahead of it, but not one sample or run status for over 6 s, and
    reported "supervisor silent" at ERROR. A state two or more samples ahead says what a sample
    beyond says: the supervisor issued samples without this agent's state, so it was dropped.
    """
    config = team(5, steps=400)
    frozen = seed % 5
    net = network(config, policy="drop", history=8)
    machine = net.hosts[frozen].agents[0]
    held = RESUME_RECOVERY + machine.supervisor_timeout + 1.0

    def hold_the_supervisor_stream(n):
        n.held[(None, frozen)] = n.now + held
    record = net.run(seeded(seed), faults=[*freeze(frozen, 1.0, 4.0),
                                           (5.0, hold_the_supervisor_stream)])
    assert record.ended["outcome"] == "finished", record.ended["reason"]
    assert record.ended["lost_agents"] == [frozen]
    assert machine.finished and machine.failure is None
    reports = [r for name, r in record.reports if name == f"agent_{frozen}"]
    assert not [r for r in reports if r.level == Level.ERROR], reports
    assert "dropped from the team" in [r.message for r in reports]
    assert_inputs_match_reference(config, record, alive=[i for i in range(5) if i != frozen])


def flood(start, duration, per_tick):
    """Make the supervisor read ``per_tick`` refused messages a tick from ``start`` on."""
    def begin(net):
        net.flood = per_tick

    def end(net):
        net.flood = 0
    return [(start, begin), (start + duration, end)]


@pytest.mark.parametrize("seed", range(4))
def test_a_flood_of_refused_messages_costs_time_never_a_loss(seed):
    """
    An agent unheard for longer than the timeout during a flood is not lost; the flood is named.

    Seen with processes (benchmarks/state_flood.py): 10,000 states/s of an unknown agent delayed
    what healthy agents sent past the timeout, and they were lost. Here the supervisor refuses
    20 messages a tick (1,000/s) while agent ``frozen`` is unheard for 2.5 timeouts, then the
    flood stops: nobody is lost, the run finishes equal to the reference.
    """
    config = team(5, steps=300)
    frozen = seed % 5
    net = network(config, policy="drop", supervisor_timeout=5.0)
    record = net.run(seeded(seed), faults=[*flood(1.0, 3.0, 20), *freeze(frozen, 1.0, 2.5)])
    assert record.ended["outcome"] == "finished", record.ended["reason"]
    assert record.ended["lost_agents"] == []
    assert_inputs_match_reference(config, record)
    events = [e["event"] for e in record.ended["events"]]
    assert "flooded" in events and "flood over" in events
    assert record.ended["floods"] >= 1


def test_a_flood_longer_than_the_stall_bound_costs_time_not_the_run():
    """A sample stalled 8 s (five timeouts: 5 s) by a flood and a freeze goes on once both end."""
    config = team(5, steps=300)
    net = network(config, policy="drop", supervisor_timeout=20.0)
    record = net.run(seeded(0), faults=[*flood(1.0, 8.0, 20), *freeze(2, 1.0, 7.5)])
    assert record.ended["outcome"] == "finished", record.ended["reason"]
    assert record.ended["lost_agents"] == []
    assert_inputs_match_reference(config, record)


@pytest.mark.parametrize("seed", range(4))
def test_an_agent_that_dies_in_a_flood_is_lost_once_it_ends(seed):
    """A flood delays the detection of a dead agent by at most its length and one timeout."""
    config = team(5, steps=300)
    victim = seed % 5
    net = network(config, policy="drop", supervisor_timeout=5.0)
    record = net.run(seeded(seed), faults=[
        *flood(1.0, 2.0, 20), (1.2, lambda n: n.crash(victim, lambda m: 0))])
    assert record.ended["outcome"] == "finished", record.ended["reason"]
    assert record.ended["lost_agents"] == [victim]
    assert 3.0 <= record.lost_at[victim] <= 3.0 + 2 * TIMEOUT + 0.2
    assert_inputs_match_reference(config, record, alive=[i for i in range(5) if i != victim])


@settings(max_examples=examples(80))
@given(data=st.data(), agents=st.integers(3, 8), seed=st.integers(0, 50))
def test_a_crashed_agent_is_lost_within_the_timeout_and_the_rest_go_on(data, agents, seed):
    """
    Crash at any event (a prefix of what it sent arrives).

    Drop policy: the others finish with the rebuilt topology, bit for bit; loss declared within
    timeout + one heartbeat period.
    """
    config = team(agents, steps=60, switch_every=3, seed=seed)
    groups = [[i] for i in range(agents)]
    net = network(config, groups, policy="drop", supervisor_timeout=5.0)
    adversary = Adversary(data, budget=200)
    victim = data.draw(st.integers(0, agents - 1), label="victim")
    net.run(net.in_order, until=lambda: net.record.samples)      # the run has started
    for _ in range(data.draw(st.integers(0, 600), label="crash after")):
        if net.supervisor.done:
            break
        net.step(adversary)
    if net.supervisor.done:
        return
    crashed_at = net.now
    net.crash(victim, lambda n: data.draw(st.integers(0, n - 1)))
    record = net.run(adversary)
    if victim in record.lost_at:
        assert record.lost_at[victim] - crashed_at <= TIMEOUT + HEARTBEAT_PERIOD + 0.1
    else:      # it had sent all it had to: the run could finish without it
        assert record.ended["samples"] == config.steps + 1 or record.ended["outcome"] == "aborted"
    if record.ended["outcome"] == "finished":
        assert set(record.ended["lost_agents"]) <= {victim}
        assert_inputs_match_reference(
            config, record, alive=[i for i in range(agents) if i != victim]
        )
    else:       # too few agents or no topology left inside the region: an honest abort
        assert (
            "fewer than two" in record.ended["reason"]
            or "no balanced topology" in record.ended["reason"]
        )


@pytest.mark.parametrize("seed", range(4))
def test_a_dead_supervisor_leaves_every_agent_holding_zero(seed):
    config = team(4, steps=500)
    timeout = 2.0
    net = network(config, supervisor_timeout=timeout)
    died = []
    record = net.run(
        seeded(seed),
        faults=[(1.0, lambda n: (n.crash(SUPERVISOR, lambda m: 0), died.append(n.now)))],
    )
    assert record.ended is None
    for host in net.hosts:
        for machine in host.agents:
            assert machine.finished and "supervisor silent" in machine.failure
            assert not machine.held_input.any()
    assert net.now - died[0] <= timeout + RUN_STATUS_PERIOD + 0.1   # the last one gave up by then


def test_a_team_that_gave_up_on_a_frozen_supervisor_ends_the_run_once_it_has_recovered():
    """
    The CI failure: the supervisor frozen past the agents' supervisor timeout.

    Every agent holds zero and its process ends; their last reports are lost (the writers went
    before the frozen reader took them, as Fast DDS may do). No state writer of the team is left
    in the graph: once it has resumed and recovered, the supervisor ends the run saying so.
    Before, it took the silence for its own deafness, waited its stall bound (10 s awake) and
    said "no agent heard".
    """
    config = team(4, steps=400)
    net = network(config, supervisor_timeout=1.0)

    def lose_their_last_reports(n):
        for key in [key for key in n.channels if key[1] == SUPERVISOR]:
            del n.channels[key]

    record = net.run(seeded(1), faults=[*freeze(SUPERVISOR, 1.0, 2.0),
                                        (2.9, lose_their_last_reports)])
    assert all(machine.failure for host in net.hosts for machine in host.agents)
    assert record.ended["outcome"] == "aborted"
    assert "every agent process of the team ended" in record.ended["reason"]
    assert "stalled 2.0 s" in record.ended["reason"]
    assert net.now <= 3.0 + RESUME_RECOVERY + 3 * RUN_STATUS_PERIOD


@pytest.mark.parametrize("phase", [Phase.FINISHED, Phase.ABORTED])
def test_a_final_status_of_another_run_ends_nobody(phase):
    """Latched before the run (an old supervisor, a forger), then repeated mid-run: ignored."""
    config = team(4, steps=40)
    net = network(config)
    net.inject("run_status", (phase, "another-run"))
    mid_run = (2.0, lambda n: n.inject("run_status", (phase, "another-run")))
    record = net.run(seeded(1), faults=[mid_run])
    assert record.ended["outcome"] == "finished" and record.ended["samples"] == 41
    assert_inputs_match_reference(config, record)
    counts = [machine.dropped for host in net.hosts for machine in host.agents]
    causes = ("status of no run joined", "status of another run")
    assert all(sum(c.get(cause, 0) for cause in causes) == 2 for c in counts)


def test_forged_samples_off_the_schedule_are_refused_and_change_nothing():
    """2 hmax after an instant, 1 us after it, a sample far ahead: none is an instant drawn."""
    config = team(4, steps=40)
    net = network(config)
    stamps = net.supervisor.stamps_ns
    forged = [(5, int(stamps[5]) + 2_000_000_000 * 2, 0), (5, int(stamps[5]) + 1_000, 0),
              (30, int(stamps[5]), 0)]
    faults = [(1.0 + 0.3 * i, lambda n, sample=sample: n.inject("sample", sample))
              for i, sample in enumerate(forged)]
    record = net.run(seeded(2), faults=faults)
    assert record.ended["outcome"] == "finished" and record.ended["samples"] == 41
    assert_inputs_match_reference(config, record)
    for host in net.hosts:
        for machine in host.agents:
            assert machine.dropped.get("sample off the schedule") == 3


def test_a_re_issue_naming_a_topology_never_published_is_reported_and_ends_the_run():
    """Every agent waits for topology 9999: each says so, and the supervisor names the forgery."""
    config = team(4, steps=400)
    net = network(config)

    def forge(n):
        k = n.supervisor.k
        n.inject("sample", (k, int(n.supervisor.stamps_ns[k]), 9999))

    record = net.run(seeded(3), faults=[(1.0, forge)])
    assert record.ended["outcome"] == "aborted"
    forged = [e for e in record.ended["events"] if e["event"] == "topology never received"]
    assert forged and all("never published: a forged sample" in e["detail"] for e in forged)


def test_a_second_publisher_of_samples_or_statuses_is_named_once():
    from sample_consensus.lockstep import RUN_STATUS_TOPIC, SAMPLE_TOPIC
    from sample_consensus.lockstep.agent import HostMachine

    host = HostMachine(team(4), [0, 1])
    graph = {SAMPLE_TOPIC: ["/supervisor"], RUN_STATUS_TOPIC: ["/supervisor"]}
    assert host.on_graph(graph) == []
    graph[RUN_STATUS_TOPIC] = ["/supervisor", "/forger"]
    (report,) = host.on_graph(graph)
    assert report.message == "intruder"
    assert dict(report.values)["publishers"] == "/forger,/supervisor"
    assert host.on_graph(graph) == []          # once


@pytest.mark.parametrize("machine, option", [
    ("supervisor", "agent_timeout"), ("supervisor", "start_timeout"),
    ("host", "supervisor_timeout"), ("host", "start_timeout")])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan")])
def test_a_timeout_that_gives_up_at_once_is_refused_by_the_machine(machine, option, value):
    """
    The rule of the command line's timeout flags, held by the machines, so by the nodes too.

    At 0 s the supervisor would lose every agent, and an agent its supervisor, on their first
    tick; the nodes started by hand took it (``supervisor -p agent_timeout:=0``).
    """
    from sample_consensus.errors import InputError
    from sample_consensus.lockstep.agent import HostMachine
    from sample_consensus.lockstep.supervisor import SupervisorMachine

    with pytest.raises(InputError, match=f"^{option}: must be > 0 s"):
        if machine == "supervisor":
            SupervisorMachine(team(3, steps=2), **{option: value})
        else:
            HostMachine(team(3, steps=2), [0], **{option: value})
