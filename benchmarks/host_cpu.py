"""
CPU time one agent process's protocol code costs a sample, without ROS: read, machines, write.

    python benchmarks/host_cpu.py [--team 100,10] [--samples 300] [--rounds 3]
    python benchmarks/host_cpu.py --baseline DIR [--team 100,10]

The hosts of a team (N agents, P a process; Example 2's config, its schedule and topologies) run
in this process, in order: at each sample every host takes the sample (its agents step) and
writes its state message as an agent process does (``protocol.serialized_states``), then reads
every host's message (``protocol.decode_serialized_states``, ``HostMachine.on_states``). Every
agent's state at every t_k must equal the simulator's bit for bit, or the benchmark fails. The
figures are host 0's CPU time a sample (best of ``--rounds``; an instant t_k, t_0 included), by
phase; next to them, as the baseline of the same run, the simulator's time an instant for the
whole team: the array arithmetic of the same law. What rclpy and DDS cost a process is not here
(benchmarks/process_cpu.py measures whole processes).

``--baseline DIR`` runs the same from DIR's source tree (another commit, e.g. made with
`git worktree add DIR <commit>`), alternated with this tree's.
"""

import argparse
import functools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from sample_consensus import protocol
from sample_consensus.blas import one_blas_thread
from sample_consensus.config import load_config
from sample_consensus.design import controller
from sample_consensus.lockstep import PublishState
from sample_consensus.lockstep.agent import HostMachine
from sample_consensus.schedule import draw_schedule
from sample_consensus.simulate import draw_runs, simulate
from sample_consensus.state_layout import StateLayout

from examples import EXAMPLE_2

PHASES = ("sample", "write", "read", "take")


def host_run(config, per_process: int) -> tuple[dict, np.ndarray]:
    """Run the hosts once: host 0's CPU seconds by phase, and every agent's state at each t_k."""
    layout = StateLayout.of(config)
    schedule = draw_schedule(config)
    hosts = [HostMachine(config, list(range(first, min(first + per_process, config.agents))))
             for first in range(0, config.agents, per_process)]
    cost = dict.fromkeys(PHASES, 0.0)
    position = np.full((config.steps + 1, config.agents, config.dimensions), np.nan)
    clock = time.process_time
    for k, stamp_ns in enumerate(int(t) for t in schedule.stamps_ns):
        topology_id = int(schedule.topology_index[min(k, config.steps - 1)])
        if schedule.switches_at(k):
            for host in hosts:
                host.on_topology(topology_id, schedule.weights[topology_id])
        messages = []
        for index, host in enumerate(hosts):
            start = clock()
            states = [a for a in host.on_sample(k, stamp_ns, topology_id)
                      if isinstance(a, PublishState)]
            stepped = clock()
            messages.append(protocol.serialized_states(
                host.name if len(host.agents) > 1 else None, stamp_ns,
                [(a.agent_id, a.state, a.held_input) for a in states], layout))
            if index == 0:
                cost["sample"] += stepped - start
                cost["write"] += clock() - stepped
            for action in states:
                position[k, action.agent_id] = action.state[:, 0]
        for index, host in enumerate(hosts):
            for data in messages:
                start = clock()
                decoded = protocol.decode_serialized_states(data, config.agents, layout)
                read = clock()
                host.on_states(*decoded)
                if index == 0:
                    cost["read"] += read - start
                    cost["take"] += clock() - read
    return cost, position


@functools.cache
def example(team: str, samples: int) -> tuple:
    """Return Example 2's config for ``team`` ("agents,agents per process"), its gain and T."""
    config = load_config(EXAMPLE_2, agents=int(team.split(",")[0]), steps=samples)
    return (config, *controller(config.region))


def measure(team: str, samples: int, rounds: int) -> dict:
    """Return host 0's ms a sampling instant by phase, the best of ``rounds`` runs of this tree."""
    per_process = int(team.split(",")[1])
    config, gain, transform = example(team, samples)
    expected = simulate(config, gain, transform, runs=1, save_trajectories=True).position[0]
    best = None
    for _ in range(rounds):
        cost, position = host_run(config, per_process)
        if not np.array_equal(position, expected):
            raise SystemExit("host_cpu: the agents' states are not the simulator's bit for bit")
        best = cost if best is None else {p: min(best[p], cost[p]) for p in PHASES}
    return {p: 1e3 * best[p] / (samples + 1) for p in PHASES}


def simulator_ms(team: str, samples: int, rounds: int) -> float:
    """
    Return the simulator's ms a sampling instant for the whole team, the same config.

    The best of ``rounds``, over the same samples + 1 instants as the hosts; without drawing the
    schedule (its random topologies), which the hosts get drawn too.
    """
    config, gain, transform = example(team, samples)
    best = float("inf")
    for _ in range(rounds):
        start = time.process_time()
        draw_runs(config, 1)
        drawn = time.process_time()
        simulate(config, gain, transform, runs=1)
        best = min(best, time.process_time() - drawn - (drawn - start))
    return 1e3 * best / (samples + 1)


def line(name: str, ms: dict) -> str:
    return (f"{name:>10}: " + ", ".join(f"{p} {ms[p]:.3f}" for p in PHASES)
            + f"; total {sum(ms.values()):.3f} ms a sample")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--team", default="100,10", help="agents,agents per process")
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--baseline", type=Path, help="another commit's source tree")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    one_blas_thread()
    if args.json:   # one measurement, for the tree on PYTHONPATH (--baseline's child)
        print(json.dumps(measure(args.team, args.samples, args.rounds)))
        return
    print(f"team {args.team} (agents, a process), {args.samples} samples; host 0's CPU, "
          f"best of {args.rounds}")
    if args.baseline is None:
        ms = measure(args.team, args.samples, args.rounds)
        sim = simulator_ms(args.team, args.samples, args.rounds)
        print(line("host", ms))
        print(f"the simulator, the whole team: {sim:.3f} ms a sample; the host "
              f"{sum(ms.values()) / sim:.1f}x that")
        return
    results = {"this tree": [], "baseline": []}
    for _ in range(args.rounds):
        for name, tree in (("this tree", Path(__file__).resolve().parents[1]),
                           ("baseline", args.baseline.resolve())):
            out = subprocess.run(
                [sys.executable, __file__, "--json", "--team", args.team, "--samples",
                 str(args.samples), "--rounds", "1"],
                env={**os.environ, "PYTHONPATH": str(tree)}, check=True, capture_output=True,
                text=True, timeout=600).stdout
            results[name].append(json.loads(out.splitlines()[-1]))
    best = {name: {p: min(r[p] for r in runs) for p in PHASES}
            for name, runs in results.items()}
    for name, ms in best.items():
        print(line(name, ms))
    this, base = (sum(ms.values()) for ms in best.values())
    print(f"this tree / baseline: {this / base:.3f}")


if __name__ == "__main__":
    main()
