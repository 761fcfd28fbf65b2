"""The ROS Python style, as `ament_flake8` checks it: flake8 at 99 columns."""

import pytest
from ament_flake8.main import main_with_errors

from conftest import REPO

CHECKED = ["sample_consensus", "launch", "test", "benchmarks", "setup.py"]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=[str(REPO / path) for path in CHECKED])
    assert rc == 0, f"{len(errors)} code style errors:\n" + "\n".join(errors)
