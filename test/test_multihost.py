"""
Agents on separate network stacks: three network namespaces routed through a fourth.

Multicast does not pass the router, so discovery works only through ROS_STATIC_PEERS; the
transport is UDP only, so every message crosses the namespaces' links. Skipped, with the reason,
where the kernel or the privileges refuse network namespaces.
"""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import CONFIG_DIR
from processes import finish, processes_mentioning
from sample_consensus.config import load_config
from sample_consensus.design import controller
from sample_consensus.launch import wait_until_started
from sample_consensus.netns import cut_link, in_namespace, namespaces_supported, routed_hosts
from sample_consensus.simulate import simulate

REFUSED = namespaces_supported()
pytestmark = [pytest.mark.processes,
              pytest.mark.skipif(REFUSED is not None, reason=f"network namespaces: {REFUSED}")]
SHARES = [("--skip-agents", "2,3,4,5"), ("--only-agents", "2,3"), ("--only-agents", "4,5")]


def start_hosts(hosts, tmp_path, steps, *extra):
    domain = str(int(os.environ["ROS_DOMAIN_ID"]))
    processes = []
    for index, ((namespace, _), (flag, ids)) in enumerate(zip(hosts, SHARES, strict=True)):
        peers = ";".join(address for j, (_, address) in enumerate(hosts) if j != index)
        argv = [
            sys.executable,
            "-m",
            "sample_consensus.cli",
            "run",
            str(CONFIG_DIR / "example2.yaml"),
            "--agents",
            "6",
            "--steps",
            str(steps),
            "--domain-id",
            domain,
            "--transport",
            "udp",
            "--discovery-range",
            "SUBNET",
            "--static-peers",
            peers,
            flag,
            ids,
            "--out",
            str(tmp_path / f"host{index}"),
            *extra,
        ]
        processes.append(subprocess.Popen(in_namespace(namespace, argv), stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, text=True))
    return processes


def end_all(processes, tmp_path) -> list[tuple]:
    """
    SIGKILL every process of the test's runs, the launchers' children first, and collect them.

    A launcher killed alone leaves its children holding its output pipes: reading them then
    timed out and hid the test's own failure (CI saw only "host0 did not end within 10 s").
    """
    for pid in processes_mentioning(str(tmp_path)):
        os.kill(pid, signal.SIGKILL)
    return finish(processes, timeout=30)


def wait_for_start(processes, tmp_path) -> None:
    """Until sample 0 of host 0's supervisor; else fail with what every host said."""
    try:
        wait_until_started(tmp_path / "host0")
    except TimeoutError as error:
        said = [err[-1500:] for _, _, err in end_all(processes, tmp_path)]
        logs = {str(log.relative_to(tmp_path)): log.read_text(errors="replace")[-500:]
                for log in sorted(tmp_path.glob("host*/logs/*.log"))}
        raise AssertionError(
            f"{error}; the launchers' stderr: {said}; their logs: {logs}") from None


@pytest.fixture(autouse=True)
def nothing_left_running(tmp_path):
    """Whatever happens, no process of the test's runs outlives it (a namespace stops none)."""
    yield
    for pid in processes_mentioning(str(tmp_path)):
        os.kill(pid, signal.SIGKILL)


def test_three_hosts_reproduce_the_reference_simulator(tmp_path):
    with routed_hosts(3, f"sc{os.getpid() % 10000}") as hosts:
        results = finish(start_hosts(hosts, tmp_path, 120), timeout=180)
    assert [code for code, _, _ in results] == [0, 0, 0], [err[-800:] for _, _, err in results]
    summary = json.loads((tmp_path / "host0" / "summary.json").read_text())
    assert summary["outcome"] == "finished" and summary["samples"] == 121
    config = load_config(CONFIG_DIR / "example2.yaml", agents=6, steps=120)
    gain, transform = controller(config.region)
    expected = simulate(config, gain, transform, runs=1, save_trajectories=True)
    data = np.load(tmp_path / "host0" / "trajectories.npz")
    np.testing.assert_array_equal(data["position"], expected.position)
    np.testing.assert_array_equal(data["velocity"], expected.velocity)
    assert processes_mentioning(str(tmp_path)) == []


def test_routed_hosts_need_no_tool_outside_a_plain_user_s_path(monkeypatch):
    """
    A plain user's PATH has no /usr/sbin: the router's forwarding must still be switched on.

    It failed with CalledProcessError from `ip netns exec ... sysctl` (sysctl is in /usr/sbin).
    """
    monkeypatch.setenv("PATH", "/usr/local/bin:/usr/bin:/bin")
    prefix = f"sc{os.getpid() % 10000}p"
    with routed_hosts(2, prefix):
        forwarding = subprocess.run(
            in_namespace(f"{prefix}_r", ["/bin/cat", "/proc/sys/net/ipv4/ip_forward"]),
            capture_output=True, text=True, timeout=30, check=True)
    assert forwarding.stdout.strip() == "1"


@pytest.mark.parametrize("policy", ["abort", "drop"])
def test_a_cut_link_is_detected_and_handled_by_the_policy(tmp_path, policy):
    prefix = f"sc{os.getpid() % 10000}{policy[0]}"
    with routed_hosts(3, prefix) as hosts:
        processes = start_hosts(hosts, tmp_path, 700, "--paced", "--time-scale", "0.01",
                                "--on-agent-loss", policy, "--agent-timeout", "1.0")
        try:
            wait_for_start(processes, tmp_path)
            time.sleep(1.0)
            cut_link(prefix, 2)  # host 2 (agents 4 and 5) loses its link, both ways
            cut_at = time.monotonic()
            results = finish(processes, timeout=180)
            elapsed = time.monotonic() - cut_at
        finally:
            end_all(processes, tmp_path)
    summary = json.loads((tmp_path / "host0" / "summary.json").read_text())
    losses = [e for e in summary["events"] if e["event"] == "agent lost"]
    assert all(e["waited_s"] < 1.0 + 0.5 for e in losses)  # each detected within the agent timeout
    lost = losses[0]  # the cut can fall between agent 4's and agent 5's state of one sample
    if policy == "abort":
        assert results[0][0] == 1 and summary["outcome"] == "aborted"
        assert set(lost["agents"]) <= {4, 5} and "lost agent_" in summary["reason"]
    else:
        assert {i for e in losses for i in e["agents"]} == {4, 5}
        assert results[0][0] == 0 and summary["outcome"] == "finished"
        assert (
            summary["team"] == [0, 1, 2, 3] and summary["lyapunov_decreased_every_sample"] is True
        )
        d = np.load(tmp_path / "host0" / "trajectories.npz")["disagreement"][0]
        assert d[-1] < 1e-3 * d[lost["sample"]]
    assert results[2][0] == 1  # the cut-off agents heard nothing from the supervisor and gave up
    assert "supervisor silent" in (tmp_path / "host2" / "logs" / "agent_4.log").read_text()
    assert elapsed < 120
    assert processes_mentioning(str(tmp_path)) == []
