"""Faults and hostile traffic: each case made by a foreign node or a killed process."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import UInt64MultiArray

from sample_consensus import protocol
from sample_consensus.agent import AGENT_SHUTDOWN_TIMEOUT
from sample_consensus.config import from_mapping
from sample_consensus.design import controller
from sample_consensus.errors import InputError
from sample_consensus.launch import (RunOptions, child_environment, run_in_process,
                                     udp_receive_drops, wait_until_started)
from sample_consensus.lockstep import RESUME_RECOVERY
from sample_consensus.simulate import simulate
from sample_consensus.spin import latest_shutdown_end
from sample_consensus.state_layout import StateLayout
from processes import end, processes_mentioning

pytestmark = pytest.mark.processes

CONFIG = dict(
    agents=5,
    dimensions=2,
    hmax=1.0,
    lambda_min=0.5,
    lambda_max=8.0,
    switch_every=4,
    steps=60,
    seed=17,
)


def matches_simulator(supervisor, config):
    gain, transform = controller(config.region)
    expected = simulate(config, gain, transform, runs=1, save_trajectories=True)
    got = supervisor.trajectories()
    np.testing.assert_array_equal(got["position"], expected.position)
    np.testing.assert_array_equal(got["velocity"], expected.velocity)


def joint_state(index, stamp_ns, position, velocity):
    """Make a state message of any shape, as a faulty or hostile node could send it."""
    msg = JointState(position=position, velocity=velocity)
    msg.header.stamp = protocol.stamp(stamp_ns)
    msg.header.frame_id = protocol.agent_name(index)
    return msg


class Intruder(Node):
    """On every sample, publishes hostile states stamped at (or near) that sample's instant."""

    def __init__(self, context, name="intruder"):
        super().__init__(name, context=context)
        self.publisher = self.create_publisher(
            JointState, protocol.STATES_TOPIC, protocol.STREAM_QOS
        )
        self.create_subscription(
            UInt64MultiArray, protocol.SAMPLE_TOPIC, self.on_sample, protocol.STREAM_READER_QOS
        )
        self.create_subscription(
            JointState, protocol.STATES_TOPIC, self.on_state, protocol.STREAM_READER_QOS
        )
        self.echoed = set()

    def on_sample(self, msg):
        k, t, _ = protocol.decode_sample(msg)
        bad = [
            joint_state(1, t, [float("nan"), 0.0], [0.0, 0.0]),      # NaN
            joint_state(1, t, [float("inf"), 0.0], [0.0, 0.0]),      # inf
            joint_state(2, t, [0.0], [0.0]),                              # wrong axes
            joint_state(99, t, [0.0, 0.0], [0.0, 0.0]),              # unknown agent
            joint_state(3, t + 1, [0.0, 0.0], [0.0, 0.0]),           # not a sample
        ]
        not_an_agent = joint_state(0, t, [0.0, 0.0], [0.0, 0.0])
        not_an_agent.header.frame_id = "robot_0"
        for m in [*bad, not_an_agent]:
            self.publisher.publish(m)

    def on_state(self, msg):
        key = (msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec)
        try:   # a real agent's or process's message (the team has 5 agents, 2-D)
            protocol.decode_states(msg, 5, StateLayout(2, 2, 1))
        except InputError:
            return
        if key not in self.echoed:
            self.echoed.add(key)
            self.publisher.publish(msg)  # an exact duplicate of a real sample's states


def test_hostile_states_are_dropped_and_change_nothing():
    """Three senders of states: an echo can come while a reader still waits for another."""
    config = from_mapping(CONFIG)
    supervisor = run_in_process(config, timeout=60, guests=lambda context: [Intruder(context)],
                                groups=[[0], [1, 2], [3, 4]])
    assert supervisor.report["outcome"] == "finished"
    matches_simulator(supervisor, config)
    dropped = supervisor.report["dropped_messages"]
    assert dropped["malformed state"] >= 4 * 61 - 5        # NaN, inf, axes, unknown, robot_0 ...
    assert dropped["state not of the current sample"] >= 61 - 5   # t_k + 1 ns, and late duplicates
    reports = supervisor.report["agent_drops"]                     # what the agents counted
    assert any("duplicate state=" in text for text in reports.values())
    assert any("malformed state=" in text for text in reports.values())
    assert any("stamp not a sample=" in text for text in reports.values())
    events = [e for e in supervisor.report["events"] if e["event"] == "foreign publisher"]
    assert any(e["node"] == "/intruder" and e["topic"] == "/consensus/states" for e in events)


@pytest.mark.parametrize("groups, publishers", [
    ([[i] for i in range(5)], 2),    # agent 3 alone: a second writer in its name
    (None, 1),                       # one process for all: agent 3's node writes no states
])
def test_an_impostor_node_named_like_an_agent_is_detected(groups, publishers):
    config = from_mapping(CONFIG)
    supervisor = run_in_process(
        config, timeout=60, guests=lambda context: [Intruder(context, name="agent_3")],
        groups=groups,
    )
    events = [e for e in supervisor.report["events"] if e["event"] == "foreign publisher"]
    assert any(e["node"] == "/agent_3" and e["publishers"] == publishers for e in events), events


def test_a_publisher_whose_name_is_not_discovered_yet_is_foreign_only_if_it_stays_nameless():
    from sample_consensus.lockstep.supervisor import (
        UNNAMED_CHECKS,
        UNNAMED_NODE,
        SupervisorMachine,
    )

    supervisor = SupervisorMachine(from_mapping(CONFIG))
    supervisor.phase = supervisor.phase.RUNNING
    topic = protocol.STATES_TOPIC
    named = [f"/agent_{i}" for i in range(5)]
    for _ in range(UNNAMED_CHECKS - 1):
        supervisor.on_heartbeat({topic: named + [UNNAMED_NODE]}, 1.0)
    assert supervisor.events == []                       # discovery may still bring its name
    supervisor.on_heartbeat({topic: named}, 1.0)         # it did: nothing to report
    for _ in range(UNNAMED_CHECKS):
        supervisor.on_heartbeat({topic: named + [UNNAMED_NODE]}, 1.0)
    assert [e["node"] for e in supervisor.events] == [UNNAMED_NODE]  # nameless for good: foreign


class TopologyInjector(Node):
    """Publishes, under the ids the supervisor will use, topologies outside the region."""

    def __init__(self, context, config, weight):
        super().__init__("injector", context=context)
        self.publisher = self.create_publisher(
            Image, protocol.TOPOLOGY_TOPIC, protocol.TOPOLOGY_QOS
        )
        ring = np.roll(np.eye(config.agents), 1, axis=1)
        too_strong = weight * (ring + ring.T)        # lambda_N = 4 weight > lambda_max = 8
        for topology_id in range(0, 20):
            self.publisher.publish(protocol.topology_message(too_strong, 0, topology_id))


@pytest.mark.parametrize("weight", [10.0, 1e308])   # 1e308: a Laplacian degree overflows
def test_a_foreign_topology_outside_the_region_is_refused_by_every_agent(weight):
    config = from_mapping(CONFIG)
    supervisor = run_in_process(
        config, timeout=60, guests=lambda context: [TopologyInjector(context, config, weight)]
    )
    assert supervisor.report["outcome"] == "finished"
    matches_simulator(supervisor, config)  # every agent kept the valid topology
    drops = supervisor.report["agent_drops"]
    assert {f"agent_{i}" for i in range(config.agents)} <= set(drops)
    assert all("refused topology=" in text for text in drops.values())
    events = [e for e in supervisor.report["events"] if e["event"] == "foreign publisher"]
    assert any(e["node"] == "/injector" and e["topic"] == "/consensus/topology" for e in events)


def test_two_runs_are_bit_identical():
    config = from_mapping(CONFIG)
    first = run_in_process(config, timeout=60).trajectories()
    second = run_in_process(config, timeout=60).trajectories()
    for key in first:
        np.testing.assert_array_equal(first[key], second[key])


# --- processes killed --------------------------------------------------------------------------

def _write_config(tmp_path, steps):
    path = tmp_path / "team.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "agents": 6, "dimensions": 1, "hmax": 1.0, "lambda_min": 0.5, "lambda_max": 8.0,
        "switch_every": 10, "steps": steps, "seed": 4}}}))
    return path


def _launch(tmp_path, config, *extra):
    out = tmp_path / "out"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sample_consensus.cli",
            "run",
            str(config),
            "--out",
            str(out),
            "--paced",
            "--time-scale",
            "0.01",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    return process, out


def _pid_of(marker, run, timeout=60):
    """
    Return the PID of this test's ``run`` whose command line has ``marker``.

    Never one of another run on the host (a kill test once killed a parallel run's agent).
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pids = [
            pid for pid in processes_mentioning(marker) if pid in processes_mentioning(str(run))
        ]
        if pids:
            return pids[0]
        time.sleep(0.05)
    raise AssertionError(f"no process of {run} with {marker!r} started")


def _wait_until_running(out, timeout=60):
    """Until the supervisor has started sample 0, and a second more."""
    wait_until_started(out, timeout)
    time.sleep(1.0)


def test_killed_agent_aborts_the_run_within_the_timeout(tmp_path):
    config = _write_config(tmp_path, 3000)
    launcher, out = _launch(tmp_path, config, "--agent-timeout", "2.0")
    try:
        _wait_until_running(out)
        os.kill(_pid_of("--ids 2 ", tmp_path), signal.SIGKILL)
        killed_at = time.monotonic()
        _, stderr = launcher.communicate(timeout=60)
        assert launcher.returncode == 1
        assert "lost agent_2" in stderr
        summary = json.loads((out / "summary.json").read_text())
        assert summary["outcome"] == "aborted" and summary["lost_agents"] == [2]
        (lost,) = [e for e in summary["events"] if e["event"] == "agent lost"]
        # Within agent_timeout, plus a tick and a heartbeat; and plus the time the supervisor heard
        # nobody, which it reports: the kill can stall every healthy writer for about 1 s (Fast
        # DDS shared memory), and a silence of everyone is judged the supervisor's own deafness,
        # after which every agent, the dead one too, gets a fresh timeout (seen in CI: 2.548 s).
        deaf = sum(e["seconds"] for e in summary["events"]
                   if e["event"] == "deaf" and e["sample"] == lost["sample"])
        assert lost["waited_s"] < 2.0 + deaf + 0.5
        assert time.monotonic() - killed_at < 30
        assert processes_mentioning(str(tmp_path)) == []
    finally:
        end(launcher, str(tmp_path))


def test_killed_agent_is_dropped_and_the_rest_reach_consensus(tmp_path):
    config = _write_config(tmp_path, 1500)
    launcher, out = _launch(tmp_path, config, "--on-agent-loss", "drop", "--agent-timeout", "2.0")
    try:
        _wait_until_running(out)
        os.kill(_pid_of("--ids 4 ", tmp_path), signal.SIGKILL)
        _, stderr = launcher.communicate(timeout=120)
        assert launcher.returncode == 0, stderr[-2000:]
        summary = json.loads((out / "summary.json").read_text())
        assert summary["outcome"] == "finished" and summary["lost_agents"] == [4]
        assert summary["team"] == [0, 1, 2, 3, 5]
        (lost,) = [e for e in summary["events"] if e["event"] == "agent lost"]
        rebuilt = [e for e in summary["events"] if e["event"] == "topology rebuilt"]
        assert (
            rebuilt
            and rebuilt[0]["sample"] == lost["sample"]
            and rebuilt[0]["agents"] == [0, 1, 2, 3, 5]
        )
        # from the rebuild on, over the team
        assert summary["lyapunov_decreased_every_sample"] is True
        data = np.load(out / "trajectories.npz")
        d = data["disagreement"][0]
        assert d[-1] < 1e-3 * d[lost["sample"]]
        assert np.isnan(data["position"][0, -1, 4]).all()
        assert processes_mentioning(str(tmp_path)) == []
    finally:
        end(launcher, str(tmp_path))


def _freeze(pid, seconds, until=lambda: True, longest=30.0):
    """
    SIGSTOP a process for ``seconds`` and then until ``until()`` (``longest`` s more at most).

    Then SIGCONT it, whatever happens meanwhile. Return the datagrams the kernel dropped at its
    sockets until then (full receive buffers).
    """
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
        deadline = time.monotonic() + longest
        while not until() and time.monotonic() < deadline:
            time.sleep(0.05)
        return udp_receive_drops(pid)
    finally:
        os.kill(pid, signal.SIGCONT)


def _reference(config_path):
    values = yaml.safe_load(config_path.read_text())["/**"]["ros__parameters"]
    config = from_mapping(values)
    gain, transform = controller(config.region)
    return simulate(config, gain, transform, runs=1, save_trajectories=True)


@pytest.mark.parametrize("policy", ["drop", "abort"])
def test_a_supervisor_frozen_longer_than_the_agent_timeout_loses_nobody(tmp_path, policy):
    """
    SIGSTOP the supervisor 2.5 s (agent timeout 2.0 s): the run finishes equal to the simulator.

    Its own stall is nobody's silence: before the awake clock it dropped four healthy agents
    (drop) or reported one lost (abort). The agents wait 6 s for a silent supervisor: with the
    default 3 s, once in CI they had all heard nothing for 3 s by the time its messages came
    after the resume, and stopped (what that does is the next test's).
    """
    config = _write_config(tmp_path, 1500)
    launcher, out = _launch(tmp_path, config, "--on-agent-loss", policy, "--agent-timeout", "2.0",
                            "--supervisor-timeout", "6.0")
    try:
        _wait_until_running(out)
        # its sockets keep what the team sends meanwhile (a datagram the kernel dropped would hold
        # its writer's stream back until a heartbeat repaired it)
        assert _freeze(_pid_of("sample_consensus.supervisor", tmp_path), 2.5) == 0
        _, stderr = launcher.communicate(timeout=120)
        assert launcher.returncode == 0, stderr[-2000:]
        summary = json.loads((out / "summary.json").read_text())
        # seen once in 12 loops before the awake clock's recovery, and once in about 90 runs
        # since (with 0.1 s writer heartbeats): healthy agents lost, cause not found; say what the
        # judge saw
        assert summary["outcome"] == "finished" and summary["lost_agents"] == [], (
            summary["events"], summary.get("dropped_messages"), stderr[-2000:])
        assert summary["team"] == list(range(6))
        got = np.load(out / "trajectories.npz")
        expected = _reference(config)
        np.testing.assert_array_equal(got["position"], expected.position)
        assert processes_mentioning(str(tmp_path)) == []
    finally:
        end(launcher, str(tmp_path))


def test_agents_that_gave_up_on_a_frozen_supervisor_end_the_run_saying_why(tmp_path):
    """
    SIGSTOP the supervisor 2.0 s, past the agents' supervisor timeout (1.0 s): the run ends.

    Every agent holds zero and stops while it is frozen. On its resume it must say so, soon:
    before, it took the silence for its own deafness, waited its stall bound (10 s after its
    recovery) and said "no agent heard", and the agents' words were nowhere in the failure
    (seen in CI: the supervisor frozen 2.5 s, the agents' timeout 3 s run out all the same).
    """
    config = _write_config(tmp_path, 1500)
    launcher, out = _launch(tmp_path, config, "--supervisor-timeout", "1.0")
    try:
        _wait_until_running(out)
        _freeze(_pid_of("sample_consensus.supervisor", tmp_path), 2.0)
        resumed = time.monotonic()
        _, stderr = launcher.communicate(timeout=120)
        assert launcher.returncode == 1
        assert "supervisor silent for 1.0 s" in stderr, stderr[-2000:]    # the agents' own words
        summary = json.loads((out / "summary.json").read_text())
        assert summary["outcome"] == "aborted"
        # their last reports, or (if the transport lost them) the graph the team left
        assert ("supervisor silent for 1.0 s" in summary["reason"]
                or "every agent process of the team ended" in summary["reason"]), summary["reason"]
        # its recovery and two heartbeats, well before the stall bound (10 s after the recovery)
        assert time.monotonic() - resumed < RESUME_RECOVERY + 5.0
        assert processes_mentioning(str(tmp_path)) == []
    finally:
        end(launcher, str(tmp_path))


@pytest.mark.parametrize("seconds", [4.0, 8.0])
def test_an_agent_frozen_past_the_timeout_is_dropped_and_its_resume_ends_nothing(
        tmp_path, seconds):
    """
    SIGSTOP agent 3 for 4 s (8 s) in drop mode: it is dropped, the rest finish, exit 0.

    On resume it has left the team: it must end quietly (before, it reported "supervisor
    silent" at ERROR, which aborted the run it was no longer part of). It learns that it was
    dropped from the re-issued sample, or, if the writers' keep-last history overflowed while
    it was frozen (it acknowledged nothing), from a sample beyond the next one; if the
    supervisor's stream stays held back after the resume (seen once: over 6 s), from the
    team's states far ahead of it once the supervisor has been unheard for its timeout; or
    from the run's end: always without an error. It stays frozen until the supervisor has lost
    it: a stall of the supervisor's own is skipped by its judgement, with the recovery after it
    (seen once in a clean-clone CI run: agent 3 frozen 4 s was not lost, and the run finished
    with it).
    """
    config = _write_config(tmp_path, 1500)
    launcher, out = _launch(tmp_path, config, "--on-agent-loss", "drop", "--agent-timeout", "2.0",
                            "--time-scale", "0.03" if seconds > 5 else "0.01")   # outlasts it
    try:
        _wait_until_running(out)
        frozen = _pid_of("--ids 3 ", tmp_path)
        log = out / "logs" / "supervisor.log"
        # the team goes on at full rate: with the system's default buffers, thousands were lost
        assert _freeze(frozen, seconds, until=lambda: "lost agent_3" in log.read_text()) == 0
        _, stderr = launcher.communicate(timeout=120)
        assert launcher.returncode == 0, stderr[-2000:]
        summary = json.loads((out / "summary.json").read_text())
        assert summary["outcome"] == "finished", summary["reason"]
        assert summary["lost_agents"] == [3] and summary["team"] == [0, 1, 2, 4, 5]
        assert summary["lyapunov_decreased_every_sample"] is True
        d = np.load(out / "trajectories.npz")["disagreement"][0]
        (lost,) = [e for e in summary["events"] if e["event"] == "agent lost"]
        assert d[-1] < 1e-3 * d[lost["sample"]]
        log = (out / "logs" / "agent_3.log").read_text()
        assert "[ERROR]" not in log, log[-2000:]
        assert processes_mentioning(str(tmp_path)) == []
    finally:
        end(launcher, str(tmp_path))


def _first_line(stream, timeout: float) -> str:
    """Read the first line a child writes, or raise AssertionError after ``timeout`` s."""
    import selectors

    with selectors.DefaultSelector() as selector:
        selector.register(stream, selectors.EVENT_READ)
        assert selector.select(timeout), f"nothing written within {timeout} s"
    return stream.readline()


def test_killed_supervisor_agents_hold_zero_input_and_exit(tmp_path):
    """
    Kill the supervisor once the run has started (its first progress line).

    Before sample 0 an agent waits for its start timeout instead (a fixed 6 s sleep was before
    sample 0 on a loaded machine). The processes get the launcher's environment: over Fast DDS's
    shared memory an agent's writer could stall for seconds after the SIGKILL.
    """
    config = _write_config(tmp_path, 3000)
    out = tmp_path / "manual"
    env = child_environment(RunOptions(out=None), int(os.environ["ROS_DOMAIN_ID"]))
    ros = ["--ros-args", "--params-file", str(config)]
    supervisor = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sample_consensus.supervisor",
            *ros,
            "-p",
            "paced:=true",
            "-p",
            "time_scale:=0.01",
            "-p",
            f"out_dir:={out}",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    agents = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sample_consensus.agent",
                "--ids",
                str(i),
                *ros,
                "-p",
                "supervisor_timeout:=2.0",
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(6)
    ]
    try:
        assert '"progress": 0' in _first_line(supervisor.stdout, timeout=60)
        time.sleep(1.0)  # a second of running
        assert all(
            a.poll() is None for a in agents
        ), "agents ended before the supervisor was killed"
        supervisor.kill()
        killed_at = time.monotonic()
        for agent in agents:
            agent.wait(timeout=30)
        elapsed = time.monotonic() - killed_at
        # supervisor_timeout, the 0.5 s heartbeat and a margin; then the teardown, which Fast
        # DDS can hang (see AGENT_SHUTDOWN_TIMEOUT) until the watchdog ends the process; and one
        # stall of an agent's own of up to 2 s, which its awake clock skips with the recovery
        # after it (seen once in a clean-clone CI run: 8.4 s, the minute another test's
        # supervisor did not judge a frozen agent)
        teardown = latest_shutdown_end(AGENT_SHUTDOWN_TIMEOUT)
        said = [agent.stderr.read() for agent in agents]
        assert elapsed < 2.0 + 2.0 + teardown + 2.0 + RESUME_RECOVERY, said
        for agent, words in zip(agents, said):
            assert agent.returncode == 1
            assert "supervisor silent for 2.0 s; holding zero input" in words
    finally:
        for process in [supervisor, *agents]:
            if process.poll() is None:
                process.kill()
                process.wait(10)


@pytest.mark.parametrize("change, fragment", [
    ({"agents": 1}, "agents: must be >= 2"),
    ({"dimensions": 4}, "dimensions: must be in 1..3"),
    ({"hmax": 0.0}, "hmax: must be > 0.0"),
    ({"lambda_min": 9.0}, "lambda_min must be <= lambda_max"),
    ({"colour": "red"}, "colour: unknown key"),
    ({"topology_file": "asym.yaml"}, "weights must be symmetric"),
    ({"topology_file": "outside.yaml"}, "above lambda_max"),
])
def test_bad_config_is_refused_before_any_process_starts(tmp_path, change, fragment):
    (tmp_path / "asym.yaml").write_text("topologies:\n  - [[0, 1, 0], [2, 0, 1], [0, 1, 0]]\n")
    (tmp_path / "outside.yaml").write_text("topologies:\n  - [[0, 9, 9], [9, 0, 9], [9, 9, 0]]\n")
    values = {"agents": 3, "dimensions": 1, "hmax": 1.0, "lambda_min": 0.5, "lambda_max": 8.0,
              "switch_every": 5, "steps": 10, "seed": 1, **change}
    config = tmp_path / "bad.yaml"
    config.write_text(yaml.safe_dump({"/**": {"ros__parameters": values}}))
    out = tmp_path / "out"
    result = subprocess.run(
        [sys.executable, "-m", "sample_consensus.cli", "run", str(config), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2 and fragment in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
    assert not out.exists()  # nothing was started, nothing written
