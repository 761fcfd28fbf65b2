"""The layers of docs/layout.md, read from the imports: each imports only itself and below."""

import ast

import pytest

from conftest import REPO
from test_package_xml import imported

PACKAGE = REPO / "sample_consensus"
#: bottom first; a module not listed fails the test, so a new one must be placed
LAYERS = {
    "core": ["errors", "yamlfile", "config", "models", "design", "certificate", "rigorous",
             "synthesis", "delay", "controller", "dynamics", "topology", "schedule", "simulate",
             "robots", "blas"],
    "wire and protocol": ["state_layout", "cdr", "timing", "bag", "lockstep", "lockstep.agent",
                          "lockstep.supervisor"],
    "ros": ["protocol", "spin", "agent", "robot_io", "supervisor", "recorder", "plant"],
    "processes, tools, command line": ["launch", "netns", "inspect_tools", "analysis", "plots",
                                       "cli"],
}
#: what no module below the ROS layer may import
ROS_IMPORTS = ("rclpy", "rosgraph_msgs", "builtin_interfaces", "rcl_interfaces",
               "ament_index_python", "launch", "launch_ros")


def module_name(path):
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path):
    """
    (package modules, other top-level names) that a module imports, in functions too.

    The other names are test_package_xml's reading: its extras' ``optional(...)`` imports too.
    """
    name = module_name(path)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    package = [p for p in package if p]
    ours = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = package[:len(package) - (node.level - 1)]
            target = [*base, *(node.module.split(".") if node.module else [])]
            ours.add(".".join(target))
            # `from . import x` or `from .lockstep import agent`: x may be a module of its own
            ours |= {".".join([*target, a.name]) for a in node.names
                     if (PACKAGE.joinpath(*target, f"{a.name}.py")).exists()}
    return ours - {""}, imported([path])     # "": the package's __init__, its version alone


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if module_name(p) != "")
LEVEL = {m: i for i, modules in enumerate(LAYERS.values()) for m in modules}


def test_every_module_has_a_layer():
    assert sorted(module_name(p) for p in MODULES) == sorted(LEVEL)


@pytest.mark.parametrize("path", MODULES, ids=module_name)
def test_a_module_imports_only_its_layer_and_those_below(path):
    name = module_name(path)
    ours, others = imports_of(path)
    above = {m: LEVEL.get(m) for m in ours if LEVEL.get(m, len(LAYERS)) > LEVEL[name]}
    assert not above, f"{name} ({list(LAYERS)[LEVEL[name]]}) imports from above: {above}"
    if LEVEL[name] < LEVEL["protocol"]:
        ros = {n for n in others if n in ROS_IMPORTS or n.endswith("_msgs")}
        assert not ros, f"{name} is below the ROS layer and imports {sorted(ros)}"
