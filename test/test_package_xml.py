"""package.xml against the code: every import is a dependency, every dependency is used."""

import ast
import sys
import xml.etree.ElementTree as ET

from conftest import REPO

#: The ROS packages imported: each is its own key.
ROS_PACKAGES = {"ament_flake8", "ament_index_python", "ament_pep257", "builtin_interfaces",
                "diagnostic_msgs", "geometry_msgs", "launch", "launch_ros", "nav_msgs",
                "rcl_interfaces", "rclpy", "rosgraph_msgs", "sensor_msgs", "std_msgs"}
#: The rosdep key of each import (None: no key exists; see the comment in package.xml).
ROSDEP_KEYS = {
    **{name: name for name in ROS_PACKAGES},
    "cvxpy": "python3-cvxpy-pip", "hypothesis": "python3-hypothesis",
    "matplotlib": "python3-matplotlib", "mcap": None, "mcap_ros2": None,
    "numpy": "python3-numpy", "pytest": "python3-pytest", "rosbags": "python3-rosbags-pip",
    "scipy": "python3-scipy", "threadpoolctl": "python3-threadpoolctl-pip", "tqdm": "python3-tqdm",
    "yaml": "python3-yaml",
}
#: Test tools that are run rather than imported: the netns tests' `ip`, the colcon build test,
#: and pytest-timeout (setup.cfg's timeout).
TEST_TOOLS = {"iproute2", "python3-colcon-common-extensions", "python3-pytest-timeout"}
LOCAL = {"sample_consensus", "conftest", "lockstep_harness", "processes", "test_flake8",
         "test_package_xml", "foreign_agent"}


def imported(paths) -> set[str]:
    names = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names.add(node.module.split(".")[0])
            elif (isinstance(node, ast.Call) and getattr(node.func, "id", "") == "optional"
                  and isinstance(node.args[0], ast.Constant)):    # an extra's import
                names.add(node.args[0].value.split(".")[0])
    return names - set(sys.stdlib_module_names) - LOCAL


def keys(imports: set[str]) -> set[str]:
    """Map imports to rosdep keys; an import missing from ROSDEP_KEYS fails the test."""
    unknown = imports - set(ROSDEP_KEYS)
    assert not unknown, f"imports with no entry in ROSDEP_KEYS: {sorted(unknown)}"
    return {ROSDEP_KEYS.get(name, name) for name in imports} - {None}


def declared(*tags: str) -> set[str]:
    root = ET.parse(REPO / "package.xml").getroot()
    return {element.text for tag in tags for element in root.iter(tag)}


def test_every_runtime_import_is_an_exec_dependency_and_nothing_else_is():
    code = [*REPO.glob("sample_consensus/**/*.py"), *REPO.glob("launch/*.py")]
    assert keys(imported(code)) == declared("depend", "exec_depend")


def test_every_test_import_and_tool_is_a_dependency():
    runtime = declared("depend", "exec_depend")
    tests = keys(imported(REPO.glob("test/*.py"))) | TEST_TOOLS
    assert tests - runtime == declared("test_depend")


def test_package_xml_is_format_3_with_the_ament_python_build_type():
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.find("export/build_type").text == "ament_python"
