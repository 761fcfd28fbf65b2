"""The node entry points as `ros2 run` targets: --ros-args, -p and --params-file."""

import os
import shutil
import subprocess
import time
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIG_DIR
from processes import finish

pytestmark = pytest.mark.processes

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
        # the run rules of the command line hold for the nodes started by hand too
        (["supervisor", "--ros-args", "--params-file", str(CONFIG_DIR / "example1.yaml"),
          "-p", "agent_timeout:=0.0"], "agent_timeout: must be > 0 s (got 0.0)"),
        (["supervisor", "--ros-args", "--params-file", str(CONFIG_DIR / "example1.yaml"),
          "-p", "start_timeout:=0"], "start_timeout: must be > 0 s (got 0.0)"),
        (["agent", "--ros-args", "-p", "agent_id:=0", "--params-file",
          str(CONFIG_DIR / "example1.yaml"), "-p", "supervisor_timeout:=0.0"],
         "supervisor_timeout: must be > 0 s (got 0.0)"),
        (["agent", "--ros-args", "-p", "agent_id:=0", "--params-file",
          str(CONFIG_DIR / "example1.yaml"), "-p", "start_timeout:=0.0"],
         "start_timeout: must be > 0 s (got 0.0)"),
        (["plant", "--robots", "robot_0,robot_0"], "--robots: each namespace once"),
        (["plant", "--robots", "robot_0,,robot_1"], "--robots: a namespace for each robot"),
        (["plant", "--robots", "3d"], "--robots: '/3d' is not a ROS namespace"),
        (["plant", "--robots", "a,b", "--ros-args", "-r", "__ns:=/x"],
         "--robots: the robots would share the name /x/plant"),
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


def test_one_plant_process_hosts_a_robot_per_namespace_each_with_its_own_parameters(tmp_path):
    """`plant --robots a,b`: a node per robot; a parameter file's `/b/plant:` section is b's."""
    import rclpy
    import yaml
    from nav_msgs.msg import Odometry

    parameters = tmp_path / "plants.yaml"
    parameters.write_text(yaml.safe_dump({
        "/**": {"ros__parameters": {"odom_rate": 20.0}},
        "/robot_b/plant": {"ros__parameters": {"initial_pose": [1.5, -2.0, 0.0]}}}))
    plants = spawn([script("plant"), "--robots", "robot_a,/robot_b", "--ros-args",
                    "--params-file", str(parameters)], cwd=tmp_path)
    context = rclpy.Context()
    rclpy.init(context=context)
    probe = rclpy.create_node("probe", context=context)
    poses = {}
    try:
        for name in ("robot_a", "robot_b"):
            probe.create_subscription(
                Odometry, f"/{name}/odom",
                lambda msg, name=name: poses.setdefault(name, msg.pose.pose.position), 10)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(probe)
        deadline = time.monotonic() + 20.0
        while len(poses) < 2 and time.monotonic() < deadline and plants.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
    finally:
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
        plants.terminate()
        (code, _, err), = finish([plants], timeout=20)
    assert set(poses) == {"robot_a", "robot_b"}, err
    assert (poses["robot_a"].x, poses["robot_a"].y) == (0.0, 0.0)
    assert (poses["robot_b"].x, poses["robot_b"].y) == (1.5, -2.0)
    assert code == 130, err   # SIGTERM: ended as asked
