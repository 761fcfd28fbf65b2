"""
Shared fixtures, and the hypothesis profiles.

ROS isolation (a domain of the session's own, localhost only) is set before any rclpy import: the
session holds the lock of its domain id, so no other test session or run of this package on the
host uses it meanwhile (a random id alone collided between parallel runs).

Hypothesis profiles: ``ci`` (the default) gives each property the budget written at it with
``examples(n)``, sized so that the whole suite runs in minutes; ``deep`` (``pytest
--hypothesis-profile=deep``, run by ``tools/soak.sh``) gives ten times as many, with no deadline.
The schedules that once found a bug are kept as explicit examples or plain tests, so they run
whatever the draw.
"""

import os
from pathlib import Path

from sample_consensus.launch import reserve_domain_id

SESSION_DOMAIN_ID, _SESSION_DOMAIN_LOCK = reserve_domain_id()   # held until the session ends
os.environ["ROS_DOMAIN_ID"] = str(SESSION_DOMAIN_ID)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

from sample_consensus.blas import one_blas_thread  # noqa: E402
from sample_consensus.config import from_mapping  # noqa: E402

one_blas_thread()   # the in-process nodes' certificates, as in their processes

#: A property's examples under ci when it names no budget (hypothesis's own default), and the
#: factor of the deep profile.
CI_EXAMPLES, DEEP_FACTOR = 100, 10
settings.register_profile(
    "ci", max_examples=CI_EXAMPLES, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile(
    "deep", parent=settings.get_profile("ci"), max_examples=DEEP_FACTOR * CI_EXAMPLES)
settings.load_profile("ci")   # `pytest --hypothesis-profile=deep` loads another after this


def examples(ci: int) -> int:
    """Return a property's examples: ``ci`` under the ci profile, DEEP_FACTOR times under deep."""
    return ci * settings.default.max_examples // CI_EXAMPLES


REPO = Path(__file__).resolve().parents[1]
CONFIG_DIR = REPO / "config"


def pytest_collection_modifyitems(config, items):
    """
    Scale a property's hang guard (pytest-timeout) with its examples under the deep profile.

    The guard is sized for the ci budget; ten times the examples on a slow day took the
    message-order property past 300 s in a soak.
    """
    factor = settings.default.max_examples // CI_EXAMPLES
    if factor <= 1:
        return
    for item in items:
        if getattr(getattr(item, "obj", None), "is_hypothesis_test", False):
            marker = item.get_closest_marker("timeout")
            guard = float(marker.args[0] if marker and marker.args else config.getini("timeout"))
            item.add_marker(pytest.mark.timeout(guard * factor), append=False)


def pytest_unconfigure(config):
    """Let the session's domain id go: its lock file closed, not left to the interpreter's end."""
    _SESSION_DOMAIN_LOCK.close()


@pytest.fixture(scope="session", autouse=True)
def no_shared_memory_left_behind():
    """Remove the Fast DDS segments of the processes some tests SIGKILL on purpose."""
    yield
    from sample_consensus.launch import remove_stale_shared_memory

    remove_stale_shared_memory()


@pytest.fixture
def small_config():
    """Five agents in one dimension, random topologies, switching every sample."""
    return from_mapping(dict(agents=5, dimensions=2, hmax=1.0, lambda_min=0.5, lambda_max=8.0,
                             switch_every=1, steps=30, seed=7))
