"""Both ways of installing: the pip install the suite runs against, and a colcon build."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import sample_consensus
from conftest import REPO


def test_suite_runs_against_the_pip_installed_package():
    assert Path(sample_consensus.__file__).resolve().is_relative_to(Path(sys.prefix).resolve())
    share = Path(sys.prefix) / "share" / "sample_consensus"
    assert (share / "package.xml").is_file()
    assert sorted(p.name for p in (share / "config").glob("*.yaml")) == sorted(
        p.name for p in (REPO / "config").glob("*.yaml")
    )
    assert (
        Path(sys.prefix) / "share/ament_index/resource_index/packages/sample_consensus"
    ).is_file()
    assert shutil.which("sample-consensus", path=str(Path(sys.executable).parent))


def test_ament_index_finds_the_package_with_the_venv_prefix():
    code = ("from ament_index_python.packages import get_package_share_directory as g; "
            "print(g('sample_consensus'))")
    env = {**os.environ, "AMENT_PREFIX_PATH": sys.prefix}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()) == Path(sys.prefix) / "share" / "sample_consensus"


def test_colcon_build_installs_scripts_and_config(tmp_path):
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent))
    if colcon is None:
        pytest.fail("colcon is pinned in requirements/ and must be installed")
    source = tmp_path / "src" / "sample_consensus"
    shutil.copytree(
        REPO,
        source,
        ignore=shutil.ignore_patterns(
            ".git", ".venv", "build", "install", "log", "runs", "*.egg-info", "__pycache__"
        ),
    )
    out = subprocess.run(
        [colcon, "build", "--base-paths", "src", "--event-handlers", "console_direct-"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    prefix = tmp_path / "install" / "sample_consensus"
    assert sorted(p.name for p in (prefix / "share/sample_consensus/config").glob("*.yaml")) == \
        sorted(p.name for p in (REPO / "config").glob("*.yaml"))
    assert (prefix / "share/ament_index/resource_index/packages/sample_consensus").is_file()
    script = prefix / "lib" / "sample_consensus" / "sample-consensus"
    assert script.is_file()
    # What `ros2 run sample_consensus sample-consensus` does after sourcing the install space:
    site = next(prefix.glob("lib/python3*/site-packages"))
    env = {**os.environ, "PYTHONPATH": str(site), "AMENT_PREFIX_PATH": f"{prefix}:{sys.prefix}"}
    where = subprocess.run(
        [sys.executable, "-c", "import sample_consensus; print(sample_consensus.__file__)"],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert Path(where.stdout.strip()).is_relative_to(site)
    run = subprocess.run(
        [
            str(script),
            "design",
            "--hmax",
            "1",
            "--lambda-min",
            "5",
            "--lambda-max",
            "60",
            "--json",
        ],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr


def test_env_sh_holds_the_shells_domain_as_runs_hold_theirs():
    """
    A shell that sources tools/env.sh reserves its domain id: no run or session takes it.

    With a random id alone, runs started from such a shell once shared a test session's domain
    and broke two of its tests. The child tries the id's lock as reserve_domain_id does.
    """
    probe = ("import fcntl, os; from sample_consensus.launch import DOMAIN_LOCKS\n"
             "lock = open(DOMAIN_LOCKS / (os.environ['ROS_DOMAIN_ID'] + '.lock'), 'w')\n"
             "try:\n"
             "    fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)\n"
             "    print('free')\n"
             "except OSError:\n"
             "    print('held')")
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    result = subprocess.run(
        ["bash", "-c", f"source {REPO / 'tools/env.sh'} && {sys.executable} -c \"{probe}\""],
        capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["held"]
