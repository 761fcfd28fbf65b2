"""The paper's example configs the benchmarks run, found from this source tree."""

from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"
#: Example 2 (100 agents; the benchmarks override ``agents`` and ``steps``).
EXAMPLE_2 = CONFIG_DIR / "example2.yaml"
