"""The ROS docstring style, as `ament_pep257` checks it (PEP 257, the ament convention)."""

import pytest
from ament_pep257.main import main

from conftest import REPO
from test_flake8 import CHECKED


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=[str(REPO / path) for path in CHECKED])
    assert rc == 0, "docstring style errors (listed above)"
