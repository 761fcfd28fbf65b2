"""Input a careless user or an attacker gives: one line, exit 2, nothing written, nothing hung."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from sample_consensus.agent import AGENT_SHUTDOWN_TIMEOUT
from sample_consensus.config import from_mapping, load_config
from sample_consensus.errors import InputError
from sample_consensus.launch import (Child, RunOptions, _start, _wait_for_the_end, run,
                                     stop_children)
from sample_consensus.spin import latest_shutdown_end

EXAMPLE = dict(agents=4, dimensions=1, hmax=1.0, lambda_min=0.5, lambda_max=8.0,
               switch_every=5, steps=20, seed=3)


def cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "sample_consensus.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def write_config(path: Path, **changes) -> Path:
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {**EXAMPLE, **changes}}}))
    return path


def assert_refused(result, fragment: str):
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], result.stderr[-500:]
    assert len(result.stderr) < 500


@pytest.mark.parametrize("command", ["simulate", "run"])
def test_a_config_that_is_not_utf8_is_refused_in_one_line(tmp_path, command):
    config = tmp_path / "bad.yaml"
    config.write_bytes(b"/**:\n  ros__parameters:\n    agents: 4 \xff\xfe\n")
    assert_refused(cli(command, config, "--out", tmp_path / "out"), "is not UTF-8 text")
    assert not (tmp_path / "out").exists()


def test_a_yaml_alias_bomb_is_refused_at_once_without_printing_it(tmp_path):
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"{chr(98 + i)}: &{chr(98 + i)} [{','.join(['*' + chr(97 + i)] * 9)}]"
              for i in range(8)]
    config = tmp_path / "bomb.yaml"
    config.write_text("\n".join(lines) + "\n/**:\n  ros__parameters:\n    agents: *i\n")
    started = time.monotonic()
    assert_refused(cli("simulate", config, "--out", tmp_path / "out"), "aliases are not accepted")
    assert time.monotonic() - started < 30
    with pytest.raises(InputError, match="aliases"):
        load_config(config)


def test_a_file_too_large_is_refused_before_it_is_read(tmp_path):
    topologies = tmp_path / "huge.yaml"
    with open(topologies, "wb") as stream:
        stream.truncate(50 * 1024 * 1024)    # sparse: 50 MB that cost nothing
    config = write_config(tmp_path / "team.yaml", topology_file=str(topologies))
    assert_refused(cli("simulate", config, "--out", tmp_path / "out"), "more than the 32 MiB")


@pytest.mark.parametrize("change, fragment", [
    ({"agents": 100000}, "agents: at most 2000"),
    ({"steps": 10**9}, "more than the 5e+07 a trajectory may hold"),
    ({"gain": list(range(100000))}, "..."),
])
def test_sizes_are_bounded_and_messages_never_print_an_unbounded_value(tmp_path, change,
                                                                       fragment):
    config = write_config(tmp_path / "team.yaml", **change)
    for command in ("simulate", "run"):
        assert_refused(cli(command, config, "--out", tmp_path / "out"), fragment)
    assert not (tmp_path / "out").exists()


def test_more_processes_than_a_host_should_start_are_refused(tmp_path):
    config = write_config(tmp_path / "team.yaml", agents=1000, steps=10)
    assert_refused(cli("run", config, "--out", tmp_path / "out"), "make 1001 processes")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("flags, fragment", [
    (["--time-scale", "nan"], "--time-scale: must be a finite number"),
    (["--agent-timeout", "inf"], "--agent-timeout: must be a finite number"),
    (["--time-scale", "-1"], "--time-scale: must be >= 0"),
    (["--agent-timeout", "1.0", "--transport", "shm"],
     "--agent-timeout: at least 1.5 s over shared memory"),
    (["--supervisor-timeout", "0"], "--supervisor-timeout: must be > 0 s"),
    (["--supervisor-timeout", "nan"], "--supervisor-timeout: must be a finite number"),
    (["--domain-id", "233"], "--domain-id: must be in 0..232"),
    (["--domain-id", "-1"], "--domain-id: must be in 0..232"),
    (["--robots", "accel"], "--robots: only with --plant simulated"),
    (["--plant", "simulated", "--robots", "tank"], "--robots: kinds of accel, velocity"),
])
def test_every_number_flag_is_checked_at_the_command_line(tmp_path, flags, fragment):
    config = write_config(tmp_path / "team.yaml")
    assert_refused(cli("run", config, "--out", tmp_path / "out", *flags), fragment)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["simulate", "run"])
def test_an_output_that_is_a_file_or_cannot_be_written_is_refused_first(tmp_path, command):
    config = write_config(tmp_path / "team.yaml")
    a_file = tmp_path / "taken"
    a_file.write_text("mine")
    assert_refused(cli(command, config, "--out", a_file), "exists and is not a folder")
    assert a_file.read_text() == "mine"
    assert_refused(cli(command, config, "--out", "/proc/sample_consensus_out"),
                   "cannot write into /proc")


@pytest.mark.processes
def test_a_run_that_fails_before_its_first_sample_leaves_nothing(tmp_path):
    """Agent 3 never comes: both starts fail; the folders the run made are removed."""
    out, bag = tmp_path / "out", tmp_path / "bag"
    options = RunOptions(out=out, record=bag, start_timeout=2.0, agent_ids=[0, 1, 2])
    with pytest.raises(RuntimeError, match="failed before sample 0"):
        run(from_mapping(EXAMPLE), options)
    assert not out.exists() and not bag.exists()


def test_a_signal_while_a_child_starts_still_leaves_the_child_known(tmp_path, monkeypatch):
    """
    Ctrl-C lands just after the child started: it is held until the child is recorded.

    The handler in force is called directly, where Python would run it for a signal: the same
    code path, without depending on when the interpreter gets to a pending signal.
    """
    real_popen = subprocess.Popen

    def popen_then_signal(*args, **kwargs):
        process = real_popen(*args, **kwargs)
        signal.getsignal(signal.SIGINT)(signal.SIGINT, None)
        return process

    children: list[Child] = []
    monkeypatch.setattr(subprocess, "Popen", popen_then_signal)
    # Ctrl-C raises, as in a terminal: a background job of a shell starts with SIGINT ignored
    # (CI's), and _start rightly gives the held signal back to the handler it found.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            _start(children, "sleeper", ["sleep", "60"], dict(os.environ), tmp_path)
        assert len(children) == 1 and children[0].process.poll() is None
    finally:
        signal.signal(signal.SIGINT, previous)
        stop_children(children, grace=2.0)
    assert children[0].process.poll() is not None


def test_a_lost_agent_stuck_past_the_end_is_ended_without_failing_the_run(tmp_path):
    """
    The supervisor lost agent 1 and finished without it; its process never ends by itself.

    Seen in a loop of the process tests: an agent blocked in publish for ever after a
    neighbour's SIGKILL (over shared memory), lost by the supervisor; the launcher then failed
    the finished run ("still running 13 s after the run finished"). A healthy agent still running
    is still a failure.
    """
    (tmp_path / "summary.json").write_text(json.dumps({"lost_agents": [1]}))
    children: list[Child] = []
    env = dict(os.environ)
    try:
        supervisor = _start(children, "supervisor", ["true"], env, tmp_path)
        _start(children, "agent_1", ["sleep", "60"], env, tmp_path, agent_ids=[1])
        options = RunOptions(out=tmp_path, supervisor_timeout=0.5)
        summary = tmp_path / "summary.json"
        assert _wait_for_the_end(children, supervisor, options, summary) is None
        _start(children, "agent_2", ["sleep", "60"], env, tmp_path, agent_ids=[2])
        failure = _wait_for_the_end(children, supervisor, options, summary)
        assert failure == "agent_2 still running 10 s after the run finished"
    finally:
        stop_children(children, grace=2.0)
    assert all(child.process.poll() is not None for child in children)


def test_an_agent_failing_once_sample_0_is_out_is_the_supervisor_s_to_judge(tmp_path):
    """
    The supervisor has said "starting sample 0", its first progress record is not read yet.

    An agent process failing then is no start that failed: in drop mode the team goes on
    without it. Before, the launcher ended the run "before sample 0" in that window.
    """
    children: list[Child] = []
    env = dict(os.environ)
    said = "echo '[INFO] [supervisor]: every agent is ready; starting sample 0' >&2; sleep 1"
    try:
        supervisor = _start(children, "supervisor", ["sh", "-c", said], env, tmp_path)
        agent = _start(children, "agent_1", ["sh", "-c", "exit 1"], env, tmp_path, agent_ids=[1])
        agent.process.wait(10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and "sample 0" not in supervisor.log.read_text():
            time.sleep(0.01)
        options = RunOptions(out=tmp_path, supervisor_timeout=0.5)
        failure = _wait_for_the_end(children, supervisor, options, tmp_path / "summary.json")
        assert supervisor.process.poll() == 0             # waited for the supervisor's end
        assert failure.startswith("agent_1 exited with 1") and "before sample 0" not in failure
    finally:
        stop_children(children, grace=2.0)


def test_a_child_that_ignores_every_signal_is_killed_and_says_where_it_hung(tmp_path):
    """The launcher's SIGUSR1 before SIGKILL makes a hung node's log hold its stack."""
    hung = ("import faulthandler, signal, time\n"
            "faulthandler.register(signal.SIGUSR1, all_threads=True)\n"
            "for s in (signal.SIGINT, signal.SIGTERM): signal.signal(s, signal.SIG_IGN)\n"
            "print('started', flush=True)\n"
            "def stuck_in_cleanup():\n"
            "    time.sleep(600)\n"
            "stuck_in_cleanup()\n")
    children: list[Child] = []
    try:
        child = _start(children, "hung", [sys.executable, "-c", hung], dict(os.environ), tmp_path)
        deadline = time.monotonic() + 30
        while "started" not in child.log.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert stop_children(children, grace=0.5) == ["hung"]
    finally:
        for c in children:
            if c.process.poll() is None:
                c.process.kill()
                c.process.wait(10)
    assert "stuck_in_cleanup" in child.log.read_text()


@pytest.mark.parametrize("hang, timeout, said", [
    ("time.sleep(600)", 5.0, "agent: shutdown did not end within 5 s"),
    # a native call that keeps the GIL (ctypes.PyDLL does not release it): no Python thread runs.
    # Seen in CI: a finished agent's Fast DDS teardown hung so, and its exit 1 failed the run.
    ("ctypes.PyDLL(None).sleep(600)", 5.0, "Timeout (0:00:05"),
    # an agent's own, shorter bound: Fast DDS's participant deletion can spin for good
    ("ctypes.PyDLL(None).sleep(600)", AGENT_SHUTDOWN_TIMEOUT, "Timeout (0:00:02"),
])
def test_a_node_whose_shutdown_hangs_ends_with_its_status_and_its_stack(hang, timeout, said):
    script = ("import ctypes, time\n"
              "from sample_consensus.spin import ShutdownWatchdog\n"
              f"ShutdownWatchdog('agent', 3, {timeout})\n"
              "print(time.monotonic(), flush=True)\n"
              "def destroying_the_nodes():\n"
              f"    {hang}\n"
              "destroying_the_nodes()\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=60)
    ended_after = time.monotonic() - float(result.stdout)  # since the watchdog started
    assert result.returncode == 3, result.stderr
    assert said in result.stderr
    assert "destroying_the_nodes" in result.stderr
    # not before its bound (a healthy teardown is never cut short), and by a second after it
    assert timeout < ended_after < latest_shutdown_end(timeout) + 1.0
