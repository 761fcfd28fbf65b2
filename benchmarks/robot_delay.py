"""
Command delay and sampling jitter of a team of simulated robots, each agent in its own process.

    python benchmarks/robot_delay.py [--config config/robots.yaml] [--robots KINDS]

One `run --plant simulated` (the robots in one plant process, an external agent process per
robot, each pair in /robot_<i>, paced in real time). Printed: the command delay (sampling to
command, the input delay tau_k of the delayed model) and the sampling jitter (|H_k - h_k|, H_k
the interval an agent had between its own samplings), p50/p99/max in ms, each as a fraction of
the config's hmax, the interval the certificate is about.
"""

import argparse
import tempfile
from pathlib import Path

from sample_consensus.config import load_config
from sample_consensus.launch import RunOptions, run
from sample_consensus.robots import DEFAULT_ROBOTS

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--config", default=str(REPO / "config" / "robots.yaml"))
    parser.add_argument("--robots", default=",".join(DEFAULT_ROBOTS))
    args = parser.parse_args()
    config = load_config(args.config)
    with tempfile.TemporaryDirectory() as folder:
        summary = run(config, RunOptions(out=Path(folder), paced=True,
                                         robots=tuple(args.robots.split(","))))
    timing = summary["timing"]
    print(f"{config.agents} robots ({args.robots}), {summary['launcher']['processes']} processes,"
          f" {summary['samples']} samples in {summary['wall_time_s']:.1f} s, outcome "
          f"{summary['outcome']}; hmax {config.hmax * 1e3:.0f} ms")
    for name in ("command_delay_s", "sampling_jitter_s"):
        spread = timing[name]
        print(f"  {name[:-2]:16s}" + "".join(
            f"  {key} {value * 1e3:7.2f} ms ({value / config.hmax:6.2%} of hmax)"
            for key, value in spread.items()))


if __name__ == "__main__":
    main()
