"""Samples per second of the distributed system, next to the reference simulator on the same work.

    python benchmarks/distributed_speed.py [--steps 500] [--example2-steps 1000] [--only 5,10]

Each row is one launcher run (supervisor + agent processes, lockstep, on this host, a domain of
its own): N = 5, 10, 20 agents with one process each, and Example 2 (N = 100, ten agents per
process). "rate" counts samples from sample 0 to the last; "total" adds process start-up and
discovery. The simulator row is one run of the same config and seed, timed in this process.
"""

import argparse
import tempfile
import time
from pathlib import Path

from sample_consensus.config import load_config
from sample_consensus.design import controller
from sample_consensus.launch import RunOptions, run
from sample_consensus.simulate import simulate

EXAMPLE_2 = Path(__file__).resolve().parents[1] / "config" / "example2.yaml"


def simulator_rate(config) -> float:
    gain, transform = controller(config.region)
    start = time.perf_counter()
    simulate(config, gain, transform, runs=1)
    return (config.steps + 1) / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--example2-steps", type=int, default=1000)
    parser.add_argument("--only", help="comma-separated subset of 5,10,20,100")
    args = parser.parse_args()
    cases = [(5, 1, args.steps), (10, 1, args.steps), (20, 1, args.steps), (100, 10, args.example2_steps)]
    if args.only:
        keep = {int(v) for v in args.only.split(",")}
        cases = [case for case in cases if case[0] in keep]
    print(f"{'agents':>6} {'processes':>9} {'samples':>7} {'rate /s':>9} {'total s':>8} {'simulator /s':>12} {'ratio':>6}")
    for agents, per_process, steps in cases:
        config = load_config(EXAMPLE_2, agents=agents, steps=steps)
        with tempfile.TemporaryDirectory() as out:
            summary = run(config, RunOptions(out=Path(out), agents_per_process=per_process))
        reference = simulator_rate(config)
        rate = summary["samples_per_second"]
        print(f"{agents:>6} {summary['launcher']['processes']:>9} {summary['samples']:>7} {rate:>9.1f} "
              f"{summary['launcher']['total_wall_time_s']:>8.1f} {reference:>12.0f} {reference / rate:>6.0f}x", flush=True)
    print("targets: 10 agents in 10 processes >= 300 samples/s; Example 2 (100 agents, 1000 samples) < 120 s total")


if __name__ == "__main__":
    main()
