"""
The robots figure of docs/robots.md: `python docs/robots_figure.py` (about a minute).

One `run config/robots.yaml --plant simulated` (six simulated robots, two of each kind, each with
its agent in its own process, in real time), then the ideal simulator for the same config and
schedule: paths in the plane and the disagreement of both (docs/figures/robots.png). Prints the
run's timing line and the largest position difference.
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

from sample_consensus.cli import timing_line
from sample_consensus.config import load_config
from sample_consensus.design import controller
from sample_consensus.launch import RunOptions, robot_kind, run
from sample_consensus.plots import robots_figure
from sample_consensus.robots import DEFAULT_ROBOTS
from sample_consensus.simulate import simulate

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    config = load_config(REPO / "config" / "robots.yaml")
    with tempfile.TemporaryDirectory() as folder:
        summary = run(config, RunOptions(out=Path(folder), paced=True, robots=DEFAULT_ROBOTS))
        measured = dict(np.load(Path(folder) / "trajectories.npz"))
    gain, transform = controller(config.region)
    ideal = simulate(config, gain, transform, runs=1, save_trajectories=True)
    kinds = [f"{robot_kind(DEFAULT_ROBOTS, i)[0]}, {DEFAULT_ROBOTS[i % len(DEFAULT_ROBOTS)]}"
             for i in range(config.agents)]
    path = REPO / "docs" / "figures" / "robots.png"
    robots_figure(measured, ideal, kinds, path)
    difference = np.abs(measured["position"][0] - ideal.position[0, :len(measured["position"][0])])
    print(f"{summary['outcome']}: {summary['samples']} samples in {summary['wall_time_s']:.1f} s; "
          f"final disagreement {summary['final_disagreement']:.3f} m (simulator "
          f"{ideal.disagreement[0, summary['samples'] - 1]:.3f} m); largest |robot - simulator| "
          f"position {difference.max():.3f} m")
    print(timing_line(summary["timing"]))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
