"""The launcher: separate processes, the same numbers as in-process, nothing left running."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sample_consensus.config import from_mapping
from sample_consensus.design import controller
from sample_consensus.errors import InputError
from sample_consensus.launch import (Child, RunOptions, child_environment, run, run_in_process,
                                     shared_memory_of)
from processes import processes_mentioning
from sample_consensus.simulate import simulate

pytestmark = pytest.mark.processes


def test_multi_process_run_equals_in_process_and_the_simulator(tmp_path):
    config = from_mapping(dict(agents=5, dimensions=2, hmax=1.0, lambda_min=0.5, lambda_max=8.0,
                               switch_every=3, steps=60, seed=21))
    summary = run(config, RunOptions(out=tmp_path, agents_per_process=2, start_timeout=60))
    assert summary["outcome"] == "finished" and summary["samples"] == 61
    assert summary["launcher"]["processes"] == 4  # supervisor + agents {0,1}, {2,3}, {4}
    assert summary["launcher"]["left_running"] == [] and summary["launcher"]["killed"] == []
    assert summary["lyapunov_decreased_every_sample"] is True
    assert processes_mentioning(str(tmp_path)) == []

    distributed = np.load(tmp_path / "trajectories.npz")
    in_process = run_in_process(config, timeout=60).trajectories()
    for key in ("h", "position", "velocity", "weights", "topology_index"):
        np.testing.assert_array_equal(distributed[key], in_process[key])  # bit for bit
    gain, transform = controller(config.region)
    expected = simulate(config, gain, transform, runs=1, save_trajectories=True)
    np.testing.assert_array_equal(distributed["position"], expected.position)
    np.testing.assert_array_equal(distributed["velocity"], expected.velocity)


def test_every_agent_in_its_own_namespace_under_another_name_joins_its_team(tmp_path):
    """
    Run the usual multi-robot layout (robot_<i>/...) with `name:=`-style renames.

    The team topics are absolute and an agent's identity is its agent_id, so the run is the
    simulator's.
    """
    config = from_mapping(dict(agents=4, dimensions=2, hmax=1.0, lambda_min=0.5, lambda_max=8.0,
                               switch_every=3, steps=40, seed=5))
    options = RunOptions(out=tmp_path, start_timeout=60, namespace="robot_{i}",
                         agent_ros_args=["-r", "__node:=consensus_agent"])
    summary = run(config, options)
    assert summary["outcome"] == "finished" and summary["samples"] == 41
    assert not [e for e in summary.get("events", []) if e["event"] == "foreign publisher"]
    distributed = np.load(tmp_path / "trajectories.npz")
    gain, transform = controller(config.region)
    expected = simulate(config, gain, transform, runs=1, save_trajectories=True)
    np.testing.assert_array_equal(distributed["position"], expected.position)
    np.testing.assert_array_equal(distributed["velocity"], expected.velocity)
    assert summary["agent_nodes"] == {
        f"agent_{i}": f"/robot_{i}/consensus_agent" for i in range(4)
    }


def test_a_childs_failure_report_keeps_its_reason_ahead_of_a_stack_dump(tmp_path):
    """
    A child that says why it failed, then hangs and dumps its stacks: the report keeps the why.

    Seen in CI: "agent_5 exited with 1" followed only by the last frames of a dump.
    """
    log = tmp_path / "agent_5.log"
    script = ("import faulthandler, sys\n"
              "print('agent: agent_5: supervisor silent for 3.0 s', file=sys.stderr)\n"
              "def deep(n):\n"
              "    return deep(n - 1) if n else faulthandler.dump_traceback()\n"
              "deep(20)\n")
    with open(log, "wb") as stream:
        process = subprocess.run([sys.executable, "-c", script], stderr=stream, timeout=60)
    child = Child("agent_5", process, log)
    lines = child.tail().splitlines()
    assert lines[0] == "agent: agent_5: supervisor silent for 3.0 s"
    assert lines[-1] == log.read_text().strip().splitlines()[-1] and len(lines) == 6


def test_by_default_no_process_of_a_run_opens_fast_dds_shared_memory(tmp_path, monkeypatch):
    """
    The launcher's default transport is UDP held to the loopback: no Fast DDS segment appears.

    Over shared memory a neighbour's SIGKILL left an agent blocked in publish for ever (a loop
    of the process tests); ``--transport shm`` still gives Fast DDS's own transports.
    """
    config = from_mapping(dict(agents=3, dimensions=1, hmax=1.0, lambda_min=0.5, lambda_max=8.0,
                               switch_every=3, steps=300, seed=5))
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    seen, looked_at = set(), set()

    def look(record):
        """Note what the run's own processes map or hold open (other tests may run beside it)."""
        for pid in processes_mentioning(str(tmp_path / "udp")):
            looked_at.add(pid)
            seen.update(shared_memory_of(pid))

    summary = run(config, RunOptions(out=tmp_path / "udp", progress=look, paced=True,
                                     time_scale=0.01))
    assert summary["outcome"] == "finished" and summary["samples"] == 301
    assert len(looked_at) >= 4   # the supervisor and three agents
    assert not [name for name in seen if "fastrtps" in name], sorted(seen)[:5]
    env = child_environment(RunOptions(out=None, transport="shm"), 7)
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"].endswith("fastdds_discovery.xml")
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    with pytest.raises(InputError, match="transport 'tcp'"):
        child_environment(RunOptions(out=None, transport="tcp"), 7)


def test_a_namespace_pattern_that_is_not_a_ros_namespace_is_refused_before_any_process(tmp_path):
    config = from_mapping(dict(agents=3, dimensions=1, hmax=1.0, lambda_min=0.5, lambda_max=8.0,
                               switch_every=1, steps=5, seed=1))
    for pattern in ("robot {i}", "3robot_{i}", "robot_{j}", "robot_{i}//x"):
        with pytest.raises(InputError, match="namespace"):
            run(config, RunOptions(out=tmp_path / "out", namespace=pattern))
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("domain_id", [-1, 233, 300])
def test_a_domain_id_outside_dds_port_mapping_is_refused_before_any_process(tmp_path, domain_id):
    """Seen: 300 ended the supervisor with an empty error; -1 ran, in no domain of its own."""
    config = from_mapping(dict(agents=3, dimensions=1, hmax=1.0, lambda_min=0.5, lambda_max=8.0,
                               switch_every=1, steps=5, seed=1))
    with pytest.raises(InputError, match=r"domain id: must be in 0\.\.232"):
        run(config, RunOptions(out=tmp_path / "out", domain_id=domain_id))
    assert not (tmp_path / "out").exists()


def test_a_start_that_discovery_never_completes_is_retried_once_and_reported(tmp_path):
    """
    Retry a start that fails, once: agent 4 never comes (this host does not run it).

    Every start fails; the launcher starts everything once more, then fails with both reasons in
    the summary, nothing left running.
    """
    config = from_mapping(dict(agents=5, dimensions=1, hmax=1.0, lambda_min=0.5, lambda_max=8.0,
                               switch_every=3, steps=20, seed=21))
    options = RunOptions(out=tmp_path, start_timeout=2.0, agent_ids=[0, 1, 2, 3])
    with pytest.raises(RuntimeError, match="supervisor exited with 1"):
        run(config, options)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] == "aborted" and "never heard: agent_4;" in summary["reason"]
    assert summary["launcher"]["start_attempts"] == 2
    (first,) = summary["launcher"]["failed_starts"]
    # the others are ready: each has matched the four processes that exist
    assert "never heard: agent_4; heard but not matched with every process: none" in first
    assert processes_mentioning(str(tmp_path)) == []


def test_an_agent_process_that_fails_before_sample_0_ends_the_start_with_its_reason(tmp_path):
    """
    Agent processes refusing a parameter end the run at once, not after the start timeout.

    Seen: agents that crashed on start left the supervisor waiting 60 s for them, twice (the
    start was retried), and the error said only that they were never heard.
    """
    config = from_mapping(dict(agents=3, dimensions=1, hmax=1.0, lambda_min=0.5, lambda_max=8.0,
                               switch_every=1, steps=5, seed=1))
    options = RunOptions(out=tmp_path / "out", start_timeout=120.0,
                         agent_ros_args=["-p", "plant:=bogus"])
    with pytest.raises(RuntimeError, match=r"agent_\d exited with 2 before sample 0: .*plant"):
        run(config, options)
    assert processes_mentioning(str(tmp_path)) == []
    assert not (tmp_path / "out").exists()     # nothing kept: it failed before sample 0


def test_ctrl_c_ends_every_child(tmp_path):
    out = tmp_path / "run"
    config = Path(__file__).resolve().parents[1] / "config" / "example1.yaml"
    launcher = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sample_consensus.cli",
            "run",
            str(config),
            "--paced",
            "--time-scale",
            "0.05",
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(processes_mentioning(str(out))) < 8:
            time.sleep(0.1)
        assert (
            len(processes_mentioning(str(out))) >= 7
        ), "supervisor and six agents never all started"
        time.sleep(1.0)
        launcher.send_signal(signal.SIGINT)
        _, stderr = launcher.communicate(timeout=60)
        assert launcher.returncode == 130, stderr.decode()
        assert processes_mentioning(str(out)) == []
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait(10)
        for pid in processes_mentioning(str(out)):
            os.kill(pid, signal.SIGKILL)


def test_run_command_writes_summary_and_trajectories(tmp_path):
    config = Path(__file__).resolve().parents[1] / "config" / "example1.yaml"
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "sample_consensus.cli",
            "run",
            str(config),
            "--steps",
            "40",
            "--seed",
            "9",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("final_disagreement", "samples", "wall_time_s", "samples_per_second", "K", "seed"):
        assert key in summary
    assert summary["seed"] == 9 and summary["samples"] == 41
    data = np.load(tmp_path / "trajectories.npz")
    assert data["position"].shape == (1, 41, 6, 1) and data["h"].shape == (1, 40)
