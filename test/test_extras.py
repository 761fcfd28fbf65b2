"""The install extras: an agent needs none of them; a command that needs one says which."""

import ast
import subprocess
import sys

import pytest

from conftest import REPO

#: the modules each extra of setup.py brings, as Python imports them
EXTRA_MODULES = {
    "synthesis": ["cvxpy", "clarabel"],
    "plots": ["matplotlib"],
    "bags": ["mcap", "mcap_ros2", "rosbags"],
}
#: the distributions each extra installs, as setup.py names them
EXTRA_DISTRIBUTIONS = {
    "synthesis": ["cvxpy", "clarabel"],
    "plots": ["matplotlib"],
    "bags": ["mcap", "mcap-ros2-support", "rosbags"],
}


def without(modules, code):
    """Run ``code`` in a fresh interpreter in which ``modules`` cannot be imported."""
    blocker = "import sys\n" + "".join(f"sys.modules[{m!r}] = None\n" for m in modules)
    return subprocess.run([sys.executable, "-c", blocker + code], capture_output=True, text=True,
                          timeout=120, cwd=REPO)


def setup_keywords():
    """install_requires and extras_require as setup.py writes them (literals, read by ast)."""
    tree = ast.parse((REPO / "setup.py").read_text())
    call = next(node for node in ast.walk(tree)
                if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "setup")
    return {k.arg: ast.literal_eval(k.value) for k in call.keywords
            if k.arg in ("install_requires", "extras_require")}


def test_the_extras_of_setup_py_are_the_ones_the_messages_name():
    keywords = setup_keywords()
    extras = keywords["extras_require"]
    assert {name: extras[name] for name in EXTRA_DISTRIBUTIONS} == EXTRA_DISTRIBUTIONS
    assert sorted(extras["all"]) == sorted(d for ds in EXTRA_DISTRIBUTIONS.values() for d in ds)
    assert not set(extras["all"]) & set(keywords["install_requires"])


@pytest.mark.parametrize("extra, argv", [
    ("synthesis", ["synthesize", "--hmax", "1", "--lambda-min", "5", "--lambda-max", "60"]),
    ("plots", ["design", "--hmax", "1", "--lambda-min", "5", "--lambda-max", "60", "--plot",
               "{tmp}/sigma.png"]),
    ("bags", ["analyze", "{tmp}"]),
])
def test_a_command_whose_extra_is_missing_says_which_in_one_line(tmp_path, extra, argv):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    out = without(EXTRA_MODULES[extra],
                  f"from sample_consensus.cli import main\nsys.exit(main({argv!r}))")
    assert out.returncode == 2, out.stderr
    assert f"pip install 'sample_consensus[{extra}]'" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.processes
def test_a_recorder_without_the_bags_extra_says_so_and_makes_no_folder(tmp_path):
    bag = tmp_path / "bag"
    out = without(EXTRA_MODULES["bags"], (
        "from sample_consensus.recorder import main\n"
        f"sys.argv = ['recorder', '--ros-args', '-p', 'bag:={bag}']\nsys.exit(main())"))
    assert out.returncode == 2, out.stderr
    assert "pip install 'sample_consensus[bags]'" in out.stderr
    assert not bag.exists()


@pytest.mark.processes
def test_a_team_runs_with_none_of_the_extras(tmp_path):
    """What a robot computer installs without extras carries the agents and the supervisor."""
    blocked = [m for modules in EXTRA_MODULES.values() for m in modules]
    out = without(blocked, (
        "from sample_consensus.config import from_mapping\n"
        "from sample_consensus.launch import run_in_process\n"
        "config = from_mapping(dict(agents=3, dimensions=1, hmax=1.0, lambda_min=0.5,\n"
        "                           lambda_max=4.0, switch_every=5, steps=20, seed=3))\n"
        "supervisor = run_in_process(config, timeout=60.0)\n"
        "print(supervisor.report['outcome'], supervisor.report['samples'])\n"
        f"print(sorted(n for n, m in sys.modules.items() if m is not None\n"
        f"             and n.split('.')[0] in {blocked!r}))\n"))
    assert out.returncode == 0, out.stderr
    outcome, loaded = out.stdout.strip().splitlines()[-2:]
    assert outcome == "finished 21"     # 20 intervals, 21 sampling instants
    assert loaded == "[]"
