"""Agent and supervisor nodes in one process, on one executor, each test with its own context."""

import random

import numpy as np
import pytest
import rclpy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt64MultiArray

from foreign_agent import ForeignAgent
from sample_consensus import protocol
from sample_consensus.agent import host_agents
from sample_consensus.config import from_mapping
from sample_consensus.design import controller
from sample_consensus.launch import run_in_process
from sample_consensus.schedule import draw_schedule, initial_state
from sample_consensus.simulate import simulate
from sample_consensus.state_layout import StateLayout

pytestmark = pytest.mark.processes


def reference(config):
    gain, transform = controller(config.region)
    return simulate(config, gain, transform, runs=1, save_trajectories=True)


def assert_matches_simulator(supervisor, config):
    expected = reference(config)
    got = supervisor.trajectories()
    assert got["position"].shape == expected.position.shape
    np.testing.assert_array_equal(got["position"], expected.position)
    np.testing.assert_array_equal(got["velocity"], expected.velocity)
    np.testing.assert_array_equal(got["h"], expected.h)
    np.testing.assert_array_equal(got["topology_index"], expected.topology_index)


def test_two_agents_exchange_one_sample():
    config = from_mapping(dict(agents=2, dimensions=1, hmax=1.0, lambda_min=0.5, lambda_max=4.0,
                               switch_every=1, steps=1, seed=3))
    supervisor = run_in_process(config, timeout=30)
    assert supervisor.report["outcome"] == "finished" and supervisor.report["samples"] == 2
    # By hand: u_i = K w (x_j - x_i) at t_0, then one exact step of h_0.
    gain, _ = controller(config.region)
    schedule = draw_schedule(config)
    w = schedule.weights[0][0, 1]
    p, v = initial_state(config)
    h = schedule.h_ns[0] * 1e-9
    for i, j in ((0, 1), (1, 0)):
        u = w * (gain[0] * (p[j, 0] - p[i, 0]) + gain[1] * (v[j, 0] - v[i, 0]))
        assert supervisor.machine.position[1, i, 0] == pytest.approx(
            p[i, 0] + h * v[i, 0] + h * h / 2 * u, rel=1e-12
        )
        assert supervisor.machine.velocity[1, i, 0] == pytest.approx(v[i, 0] + h * u, rel=1e-12)


def test_five_agents_match_the_reference_simulator():
    config = from_mapping(dict(agents=5, dimensions=3, hmax=2.0, lambda_min=0.4, lambda_max=9.0,
                               switch_every=7, steps=120, seed=11))
    supervisor = run_in_process(config, timeout=60)
    assert supervisor.report["outcome"] == "finished"
    assert_matches_simulator(supervisor, config)
    v = supervisor.trajectories()["lyapunov"][0]
    assert np.all(np.diff(v) < 0)


def test_a_team_of_hosts_of_one_three_and_six_agents_equals_the_simulator():
    """
    A lone agent's states travel as its own message, the others' as one message per host.

    Every reader takes both kinds. Equal to the bit: the simulator and each agent add their
    neighbours' terms in the same order (dynamics.laplacian_sum).
    """
    config = from_mapping(dict(agents=10, dimensions=2, hmax=1.0, lambda_min=0.5, lambda_max=12.0,
                               switch_every=3, steps=60, seed=5))
    frames = []

    def spy(context):
        node = rclpy.create_node("spy", context=context)
        node.create_subscription(JointState, protocol.STATES_TOPIC,
                                 lambda msg: frames.append(msg.header.frame_id),
                                 protocol.STREAM_READER_QOS)
        return [node]

    supervisor = run_in_process(config, timeout=90, groups=[[0], [1, 2, 3], range(4, 10)],
                                guests=spy)
    assert supervisor.report["outcome"] == "finished", supervisor.report["reason"]
    assert supervisor.report["samples"] == config.steps + 1
    # one message per process and sample (the spy may miss the first ones: it matched late)
    assert set(frames) == {"agent_0", "agent_host_1", "agent_host_4"}
    assert len(frames) <= 3 * (config.steps + 1)
    expected = reference(config)
    got = supervisor.trajectories()
    np.testing.assert_array_equal(got["position"], expected.position)
    np.testing.assert_array_equal(got["velocity"], expected.velocity)
    np.testing.assert_array_equal(got["topology_index"], expected.topology_index)


def test_a_foreign_agent_written_from_the_protocol_page_joins_the_team_and_changes_no_bit():
    """
    Run agent 4 as ``foreign_agent.py``: equal, bit for bit, to our agent 4 alone in a process.

    The foreign agent is plain rclpy, nothing of this package, beside hosts of one, three and
    five agents. So docs/protocol.md says enough to write an agent: its handshake, names, initial
    state, step and arithmetic (its own Laplacian row alone, a (1, N) product, fails this test).
    """
    config = from_mapping(dict(agents=10, dimensions=2, hmax=1.0, lambda_min=0.5, lambda_max=12.0,
                               switch_every=3, steps=60, seed=5))
    groups = [[0], [1, 2, 3], range(5, 10)]
    mixed = run_in_process(config, timeout=90, groups=groups,
                           guests=lambda context: [ForeignAgent(4, context=context)])
    ours = run_in_process(config, timeout=90, groups=[*groups, [4]])
    for supervisor in (mixed, ours):
        assert supervisor.report["outcome"] == "finished", supervisor.report["reason"]
        assert supervisor.report["samples"] == config.steps + 1
    for key in ("position", "velocity"):
        np.testing.assert_array_equal(mixed.trajectories()[key], ours.trajectories()[key])
    assert_matches_simulator(mixed, config)   # and both are the simulator's, bit for bit
    assert mixed.report["lost_agents"] == []
    assert [e for e in mixed.report["events"] if e["event"] != "stalled"] == []   # its own, said


def test_topology_switching_at_every_sample_is_applied_at_that_sample():
    config = from_mapping(dict(agents=6, dimensions=2, hmax=1.0, lambda_min=0.5, lambda_max=10.0,
                               switch_every=1, steps=80, seed=5))
    supervisor = run_in_process(config, timeout=60)
    assert_matches_simulator(supervisor, config)
    assert supervisor.report["dropped_messages"] == {}


def test_run_ends_early_below_the_tolerance():
    config = from_mapping(dict(agents=3, dimensions=1, hmax=1.0, lambda_min=1.0, lambda_max=6.0,
                               switch_every=10, steps=5000, seed=2, tolerance=1e-2))
    supervisor = run_in_process(config, timeout=60)
    report = supervisor.report
    assert report["outcome"] == "finished" and report["samples"] < 5001
    assert report["final_disagreement"] < 1e-2
    assert supervisor.machine.disagreement[-2] >= 1e-2  # and not one sample later than needed


# --- message order: an agent's callbacks driven directly, in every order ----------------------

@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("seed", range(16))
def test_agent_result_does_not_depend_on_message_order(context, seed):
    """
    Feed 4 samples, switching every sample, to an agent process's callbacks in any causal order.

    Samples, topologies and neighbour states as ROS messages, in a random order that causality
    allows.

    Each stream keeps its order (one reliable writer: DDS keeps it); across streams any order,
    except that nothing of sample k exists before the agent has published t_{k-1} (the
    supervisor waits for it). Six agents: their random topologies are not complete, so a
    neighbour at sample k may be none at k + 1. (test_lockstep.py tries every such order.)
    """
    config = from_mapping(dict(agents=6, dimensions=1, hmax=1.0, lambda_min=0.5, lambda_max=6.0,
                               switch_every=1, steps=3, seed=seed))
    expected = reference(config)
    position, velocity = expected.position[0], expected.velocity[0]
    schedule = draw_schedule(config)
    stamps = [int(s) for s in schedule.stamps_ns]
    layout = StateLayout(1, 2, 1)
    streams = [
        [(k, protocol.sample_message(k, stamps[k], min(k, 2))) for k in range(4)],
        [
            (
                k,
                protocol.topology_message(
                    schedule.weights[schedule.topology_index[k]], stamps[k], k
                ),
            )
            for k in range(3)
        ],
    ]
    streams += [
        [
            (
                k,
                protocol.state_message(
                    j,
                    stamps[k],
                    np.stack([position[k, j], velocity[k, j]], -1),
                    np.zeros((1, 1)),
                    layout,
                ),
            )
            for k in range(4)
        ]
        for j in range(1, 6)
    ]

    host, (agent,) = host_agents([0], context, protocol.experiment_overrides(config))
    published = []
    agent.state_publisher.publish = published.append
    handlers = {
        "UInt64MultiArray": lambda msg: host._on_sample(serialize_message(msg)),
        "Image": host._on_topology,
        "JointState": lambda msg: host._on_state(serialize_message(msg)),
    }  # samples and states are taken raw
    rng = random.Random(seed)
    try:
        while any(streams):
            ready = [s for s in streams if s and (s[0][0] == 0 or len(published) >= s[0][0])]
            stream = rng.choice(ready)
            handlers[type(stream[0][1]).__name__](stream.pop(0)[1])
        published = [deserialize_message(data, JointState) for data in published]   # as sent
        assert [protocol.nanoseconds(m.header.stamp) for m in published] == stamps
        np.testing.assert_array_equal([m.position[0] for m in published], position[:, 0, 0])
        np.testing.assert_array_equal([m.velocity[0] for m in published], velocity[:, 0, 0])
        assert agent.dropped == {}
    finally:
        agent.destroy_node()
        host.destroy_node()


def test_an_agent_counts_hostile_samples_and_still_takes_the_real_one(context):
    """Samples arrive as bytes: garbage, a cut one, one of two values, one off the schedule."""
    config = from_mapping(dict(agents=2, dimensions=1, hmax=1.0, lambda_min=0.5, lambda_max=6.0,
                               switch_every=1, steps=3, seed=5))
    stamp_ns = int(draw_schedule(config).stamps_ns[0])
    sample = protocol.serialized_sample(0, stamp_ns, 0)
    two_values = UInt64MultiArray(data=[0, stamp_ns])
    host, (agent,) = host_agents([0], context, protocol.experiment_overrides(config))
    published = []
    agent.state_publisher.publish = published.append
    try:
        for hostile in (b"\x00\x01\x00\x00" + bytes(40), sample[:-3], b"not cdr",
                        serialize_message(two_values)):
            host._on_sample(hostile)
        assert agent.dropped == {"malformed sample": 4} and published == []
        host._on_sample(protocol.serialized_sample(0, stamp_ns + 1, 0))
        assert agent.dropped["sample off the schedule"] == 1 and published == []
        host._on_sample(sample)
        assert [protocol.nanoseconds(deserialize_message(data, JointState).header.stamp)
                for data in published] == [stamp_ns]
        assert agent.failure is None
    finally:
        agent.destroy_node()
        host.destroy_node()


def test_paced_mode_waits_h_k_times_the_time_scale():
    config = from_mapping(dict(agents=3, dimensions=1, hmax=0.2, lambda_min=0.5, lambda_max=6.0,
                               switch_every=2, steps=10, seed=4))
    scale = 2.0
    supervisor = run_in_process(config, timeout=60, paced=True, time_scale=scale)
    assert supervisor.report["outcome"] == "finished" and supervisor.report["paced"] is True
    expected_wall = scale * float(np.sum(draw_schedule(config).h_ns)) * 1e-9
    # a lower bound: pacing never runs early
    assert supervisor.report["wall_time_s"] >= expected_wall
    assert_matches_simulator(supervisor, config)  # and pacing changes nothing in the numbers


def test_agents_sharing_a_process_start_no_parameter_services_and_a_lone_agent_does(context):
    """
    Seven services a node: at 1,000 agents most of a process's start and end went to them.

    The graph is read once the services of the node made last (the second host's) are seen, so
    any of the nodes made before it would be seen too.
    """
    import time

    config = from_mapping(dict(agents=4, dimensions=1, hmax=1.0, lambda_min=0.5, lambda_max=4.0,
                               switch_every=1, steps=1, seed=3))
    overrides = protocol.experiment_overrides(config)
    lone_host, lone = host_agents([0], context, overrides)
    shared_host, shared = host_agents([1, 2, 3], context, overrides)
    nodes = [lone_host, *lone, *shared, shared_host]
    try:
        def services(node):
            return {name for name, _ in lone_host.get_service_names_and_types_by_node(
                node.get_name(), node.get_namespace())}
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and "/agent_host_1/get_parameters" not in services(
                shared_host):
            time.sleep(0.05)
        assert {"/agent_0/get_parameters", "/agent_0/set_parameters",
                "/agent_0/get_type_description"} <= services(lone[0])
        assert "/agent_host_1/get_parameters" in services(shared_host)
        assert [services(agent) for agent in shared] == [set()] * 3
        assert [agent.get_parameter("agent_id").value for agent in shared] == [1, 2, 3]
    finally:
        for node in nodes:
            node.destroy_node()
