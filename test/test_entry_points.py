"""The node entry points as `ros2 run` targets: --ros-args, -p and --params-file."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIG_DIR
from processes import finish

BIN = Path(sys.executable).parent


def script(name: str) -> str:
    path = shutil.which(name, path=str(BIN))
    assert path, f"console script {name} is not installed"
    return path


def spawn(argv, cwd, env=None):
    return subprocess.Popen(
        argv, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def test_supervisor_and_agents_started_by_hand_complete_a_run(tmp_path):
    """
    Run as a user would: one terminal per node.

    The installed config found through the ament index, Fast DDS's default discovery. Start
    timeouts below the test's own, so a process that is never discovered ends with its reason
    instead of a hang; that was seen once here and not reproduced.
    """
    env = {**os.environ, "AMENT_PREFIX_PATH": sys.prefix}
    params = str(Path(sys.prefix) / "share/sample_consensus/config/example1.yaml")
    processes = [
        spawn(
            [
                script("supervisor"),
                "--ros-args",
                "--params-file",
                params,
                "-p",
                "steps:=25",
                "-p",
                f"out_dir:={tmp_path}",
                "-p",
                "start_timeout:=40.0",
            ],
            tmp_path,
            env,
        )
    ]
    processes += [
        spawn(
            [
                script("agent"),
                "--ros-args",
                "-p",
                f"agent_id:={i}",
                "--params-file",
                params,
                "-p",
                "steps:=25",
                "-p",
                "start_timeout:=40.0",
            ],
            tmp_path,
            env,
        )
        for i in range(6)
    ]
    results = finish(processes)
    assert all(code == 0 for code, _, _ in results), [err[-500:] for _, _, err in results]
    data = np.load(tmp_path / "trajectories.npz")
    assert data["position"].shape == (1, 26, 6, 1)


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (
            [
                "agent",
                "--ros-args",
                "-p",
                "agent_id:=9",
                "--params-file",
                str(CONFIG_DIR / "example1.yaml"),
            ],
            "agent_id: must be in 0..5",
        ),
        (
            ["agent", "--ros-args", "--params-file", str(CONFIG_DIR / "example1.yaml")],
            "agent_id: must be an integer",
        ),
        (
            [
                "agent",
                "--ros-args",
                "-p",
                "agent_id:=0",
                "--params-file",
                str(CONFIG_DIR / "example1.yaml"),
                "-p",
                "hmax:=-1.0",
            ],
            "hmax: must be > 0.0",
        ),
        (
            [
                "supervisor",
                "--ros-args",
                "--params-file",
                str(CONFIG_DIR / "example1.yaml"),
                "-p",
                "agents:=1",
            ],
            "agents: must be >= 2",
        ),
        (
            [
                "supervisor",
                "--ros-args",
                "--params-file",
                str(CONFIG_DIR / "example1.yaml"),
                "-p",
                "time_scale:=fast",
            ],
            "time_scale: must be a finite float",
        ),
        (
            [
                "agent",
                "--ids",
                "0,x",
                "--ros-args",
                "--params-file",
                str(CONFIG_DIR / "example1.yaml"),
            ],
            "--ids: must be comma-separated integers",
        ),
        (
            ["recorder", "--ros-args", "-p", "flush_interval:=0.5"],
            "bag: the output folder is required",
        ),
    ],
)
def test_bad_parameters_end_the_node_with_exit_2(argv, fragment, tmp_path):
    out = subprocess.run(
        [script(argv[0]), *argv[1:]], cwd=CONFIG_DIR, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2, out.stderr
    assert fragment in out.stderr
    assert "Traceback" not in out.stderr


def test_an_agent_without_a_supervisor_gives_up(tmp_path):
    out = subprocess.run([script("agent"), "--ros-args", "-p", "agent_id:=0", "--params-file",
                          str(CONFIG_DIR / "example1.yaml"), "-p", "start_timeout:=1.0"],
                         cwd=CONFIG_DIR, capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert "no sample from a supervisor within 1 s" in out.stderr
