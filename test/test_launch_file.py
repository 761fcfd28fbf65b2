"""What ROS 2 tools find: `ros2 run`'s executables under lib/, and launch/team.launch.py."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory

from conftest import CONFIG_DIR, REPO

EXECUTABLES = ("agent", "supervisor", "recorder", "plant", "sample-consensus")


@pytest.mark.parametrize("name", EXECUTABLES)
def test_ros2_run_finds_every_executable_through_the_ament_index(name):
    """`ros2 run sample_consensus NAME` and launch_ros run <prefix>/lib/sample_consensus/NAME."""
    path = Path(get_package_prefix("sample_consensus")) / "lib" / "sample_consensus" / name
    assert os.access(path, os.X_OK), f"{path} is not an executable"
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    result = subprocess.run(
        [str(path), "--help"], capture_output=True, text=True, timeout=60, env=env
    )
    assert result.returncode == 0, result.stderr[-500:]
    assert result.stdout.startswith("usage:")


def test_the_launch_file_is_installed_with_the_package():
    installed = Path(get_package_share_directory("sample_consensus")) / "launch" / "team.launch.py"
    assert installed.read_text() == (REPO / "launch" / "team.launch.py").read_text()


def _team(arguments: dict):
    """Make the actions the launch file's OpaqueFunction makes for these launch arguments."""
    launch = pytest.importorskip("launch", reason="ROS 2 launch is not installed (not on PyPI)")
    pytest.importorskip("launch_ros", reason="launch_ros is not installed (not on PyPI)")
    from launch.launch_description_sources import get_launch_description_from_python_launch_file

    description = get_launch_description_from_python_launch_file(
        str(REPO / "launch" / "team.launch.py")
    )
    context = launch.LaunchContext()
    for name, value in arguments.items():
        context.launch_configurations[name] = value
    entities = []
    for entity in description.entities:
        if isinstance(entity, launch.actions.DeclareLaunchArgument):
            context.launch_configurations.setdefault(entity.name, entity.default_value[0].text)
        elif isinstance(entity, launch.actions.OpaqueFunction):
            entities += entity.execute(context)
    return description, entities


def test_the_launch_description_declares_its_arguments():
    description, _ = _team({})
    names = {argument.name for argument in description.get_launch_arguments()}
    assert names == {"config", "agents", "agents_per_process", "namespace", "record", "out_dir"}


def test_the_launch_file_places_every_agent_process_and_the_recorder():
    _, entities = _team({"config": str(CONFIG_DIR / "example1.yaml"), "agents_per_process": "4",
                         "namespace": "robot_{i}", "record": "bag"})
    from launch import LaunchContext
    from launch_ros.actions import Node

    nodes = [e for e in entities if isinstance(e, Node)]
    executables = [node.node_executable for node in nodes]
    assert executables == ["recorder", "supervisor", "agent", "agent"]   # agents {0..3}, {4, 5}
    for node in nodes:
        node._perform_substitutions(LaunchContext())   # as launch_ros's own tests read a Node
    assert [node.expanded_node_namespace for node in nodes[2:]] == ["/robot_0", "/robot_4"]
