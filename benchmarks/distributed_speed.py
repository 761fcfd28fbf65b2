"""
Samples per second of the distributed system, next to the reference simulator on the same work.

    python benchmarks/distributed_speed.py [--steps 500] [--example2-steps 1000]
                                           [--large-steps 200] [--only 5,10] [--namespaces]
                                           [--transport shm]
    python benchmarks/distributed_speed.py --baseline DIR [--rounds 4] [--steps 2000]
                                           [--transport shm] [--baseline-args "--transport udp"]
                                           [--team 100,10]

Each row is one launcher run (supervisor + agent processes, lockstep, on this host, a domain of
its own): N = 5, 10, 20 agents with one process each, Example 2 (N = 100, ten agents per
process) and N = 1000 in ten processes. "rate" counts samples from sample 0 to the last;
"start" is the time from the launch to sample 0 (process start-up and discovery), "total" the
whole run. The simulator column is one run of the same config and seed, timed in this process.
"ceiling" is the bare message pattern of the same deliveries, measured in the same run
(message_ceiling.py: as many worker processes as the run has agent processes, each sending one
state message a round, as a process sends all its agents' states in one), and "of ceiling" the
system's share of it: what is left to gain without changing the protocol. "agent barrier" is
the same deliveries with the supervisor off the critical path (each worker goes on to round k + 1
once it holds round k's states; message_ceiling.py --barrier agents): what moving the barrier
into the agents could gain at most. "MB" is the largest
resident memory of one agent process (VmHWM, read from /proc while it runs); "cores" the CPU
time of all the run's processes from sample 0, per second of wall time, while all of them ran
(2.00 would be both cores of the machine: the run is CPU-bound).

``--baseline DIR`` measures only whether a change made the system slower: 10 agents in 11
processes (``--team 100,10``: Example 2's 100 agents, 10 a process), from this tree and from DIR
(the source tree of another commit, e.g. made with `git worktree add DIR <commit>`), alternated
``--rounds`` times so that the machine's drift falls on both alike. This tree runs with
``--transport``, the baseline with its own defaults and ``--baseline-args``: a transport named as
that commit names it.
"""

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from sample_consensus.blas import one_blas_thread
from sample_consensus.config import load_config
from sample_consensus.design import controller
from sample_consensus.launch import RunOptions, run
from sample_consensus.lockstep import TRANSPORTS
from sample_consensus.simulate import simulate

from examples import EXAMPLE_2
from message_ceiling import ceiling


def simulator_rate(config) -> float:
    gain, transform = controller(config.region)
    start = time.perf_counter()
    simulate(config, gain, transform, runs=1)
    return (config.steps + 1) / (time.perf_counter() - start)


@dataclass
class Watch:
    """What ``watch_run`` saw of a run's processes."""

    megabytes: dict = field(default_factory=dict)   # agent pid -> peak resident MB
    cpu: list = field(default_factory=list)         # (s, CPU s of all) from sample 0, all alive

    def busy_cores(self) -> float:
        """Cores the run's processes kept busy from sample 0 while all of them ran."""
        if len(self.cpu) < 2:
            return float("nan")
        (t0, c0), (t1, c1) = self.cpu[0], self.cpu[-1]
        return (c1 - c0) / (t1 - t0)


def watch_run(marker: str, stop: threading.Event, sample_zero: list, seen: Watch) -> None:
    """
    Poll /proc for the run's processes (command lines holding ``marker``).

    The peak RSS of each agent process (VmHWM), and once ``sample_zero`` holds the time of
    sample 0, the CPU time of all of them together, while every process seen then is there.
    """
    ticks = os.sysconf("SC_CLK_TCK")
    present = None
    while not stop.wait(0.5):
        cpu = {}
        for proc in Path("/proc").iterdir():
            try:
                cmdline = (proc / "cmdline").read_bytes()
                if marker.encode() not in cmdline or b"sample_consensus." not in cmdline:
                    continue
                fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
                cpu[proc.name] = (int(fields[11]) + int(fields[12])) / ticks   # utime + stime
                if b"sample_consensus.agent" in cmdline:
                    status = (proc / "status").read_text()
                    peak = int(status.split("VmHWM:")[1].split()[0]) / 1024
                    seen.megabytes[proc.name] = max(seen.megabytes.get(proc.name, 0.0), peak)
            except (OSError, IndexError, ValueError):
                continue   # gone meanwhile, or not ours
        if sample_zero:
            present = present or set(cpu)
            if present <= set(cpu):
                seen.cpu.append((time.monotonic(), sum(cpu.values())))


def timed_run(config, per_process: int, transport: str) -> tuple[dict, float, Watch, float]:
    """
    Run the team once; return (summary, start, what was seen of its processes, off).

    ``start``: s from the launch to sample 0; ``off``: the largest difference of its positions
    and velocities from the simulator's.
    """
    import numpy as np

    first = []
    with tempfile.TemporaryDirectory() as out:
        stop, seen = threading.Event(), Watch()
        watcher = threading.Thread(target=watch_run, args=(out, stop, first, seen))
        watcher.start()
        started = time.monotonic()
        try:
            summary = run(config, RunOptions(
                out=Path(out), agents_per_process=per_process, transport=transport,
                progress=lambda record: first or first.append(time.monotonic()),
                # a thousand nodes take longer to discover each other than the default allows
                start_timeout=max(60.0, 0.5 * config.agents),
                agent_timeout=max(2.0, 0.01 * config.agents)))
        finally:
            stop.set()
            watcher.join()
        got = np.load(Path(out) / "trajectories.npz")
        gain, transform = controller(config.region)
        expected = simulate(config, gain, transform, runs=1, save_trajectories=True)
        deviation = max(float(np.max(np.abs(got[name] - getattr(expected, name))))
                        if got[name].shape == getattr(expected, name).shape else float("inf")
                        for name in ("position", "velocity"))
    start = first[0] - started if first else float("nan")
    return summary, start, seen, deviation


def in_process_rate(steps: int) -> float:
    """
    Run the same 10 agents with every node on one executor in this process.

    No inter-process deliveries at all (its progress lines are swallowed).
    """
    import contextlib
    import io

    from sample_consensus.launch import run_in_process

    with contextlib.redirect_stdout(io.StringIO()):
        supervisor = run_in_process(load_config(EXAMPLE_2, agents=10, steps=steps), timeout=600)
    return supervisor.report["samples_per_second"]


def across_namespaces(steps: int) -> None:
    """
    Run six agents over three routed network namespaces (UDP, static peers).

    Against the same six on one host, UDP and then shared memory (transport shm). Needs root;
    skipped with the reason if not.
    """
    import subprocess
    import sys

    from sample_consensus.netns import in_namespace, namespaces_supported, routed_hosts

    refused = namespaces_supported()
    if refused:
        print(f"across namespaces: skipped ({refused})")
        return
    shares = [("--skip-agents", "2,3,4,5"), ("--only-agents", "2,3"), ("--only-agents", "4,5")]
    base = [
        sys.executable,
        "-m",
        "sample_consensus.cli",
        "run",
        str(EXAMPLE_2),
        "--agents",
        "6",
        "--steps",
        str(steps),
    ]
    with tempfile.TemporaryDirectory() as out, routed_hosts(
        3, f"scb{os.getpid() % 10000}"
    ) as hosts:
        processes = []
        for index, ((namespace, _), (flag, ids)) in enumerate(zip(hosts, shares, strict=True)):
            peers = ";".join(address for j, (_, address) in enumerate(hosts) if j != index)
            argv = [
                *base,
                "--domain-id",
                "77",
                "--transport",
                "udp",
                "--discovery-range",
                "SUBNET",
                "--static-peers",
                peers,
                flag,
                ids,
                "--out",
                f"{out}/host{index}",
            ]
            processes.append(
                subprocess.Popen(
                    in_namespace(namespace, argv),
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        for process in processes:
            process.wait(timeout=600)
        spread = json.loads(Path(f"{out}/host0/summary.json").read_text())["samples_per_second"]
    config = load_config(EXAMPLE_2, agents=6, steps=steps)
    rates = {}
    for transport in ("udp", "shm"):
        with tempfile.TemporaryDirectory() as out:
            rates[transport] = run(config, RunOptions(out=Path(out), transport=transport))[
                "samples_per_second"
            ]
    print(
        f"6 agents over 3 namespaces (UDP): {spread:.1f} samples/s; on one host: "
        f"{rates['udp']:.1f} (UDP), "
        f"{rates['shm']:.1f} (shared memory); spread / one host (UDP): "
        f"{spread / rates['udp']:.2f}"
    )


def alternated(baseline: Path, rounds: int, steps: int, this_args: list,
               baseline_args: list, agents: int = 10, per_process: int = 1) -> None:
    """Print the rates of a team, this tree's and ``baseline``'s, alternated ``rounds`` times."""
    trees = {"this tree": (Path(__file__).resolve().parents[1], this_args),
             "baseline": (baseline.resolve(), baseline_args)}
    rates: dict[str, list] = {name: [] for name in trees}
    for round_ in range(rounds):
        for name, (tree, extra) in trees.items():
            with tempfile.TemporaryDirectory() as out:
                subprocess.run(
                    [sys.executable, "-m", "sample_consensus.cli", "run",
                     "config/example2.yaml", "--agents", str(agents), "--agents-per-process",
                     str(per_process), "--steps", str(steps), "--out", out, *extra],
                    cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, check=True,
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=600)
                summary = json.loads((Path(out) / "summary.json").read_text())
            rates[name].append(summary["samples_per_second"])
        print(f"round {round_ + 1}: " + ", ".join(
            f"{name} {values[-1]:.1f}" for name, values in rates.items()) + " samples/s",
            flush=True)
    this, base = (statistics.median(values) for values in rates.values())
    pairs = [a / b for a, b in zip(*rates.values())]
    print(f"median: this tree {this:.1f}, baseline {base:.1f} samples/s; ratio {this / base:.3f} "
          f"(round by round {min(pairs):.3f} to {max(pairs):.3f})")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--example2-steps", type=int, default=1000)
    parser.add_argument("--large-steps", type=int, default=200)
    parser.add_argument("--only", help="comma-separated subset of 5,10,20,100,1000")
    parser.add_argument(
        "--namespaces",
        action="store_true",
        help="also time 6 agents over 3 network namespaces (root)",
    )
    parser.add_argument("--transport", choices=TRANSPORTS, default=TRANSPORTS[0],
                        help="of the runs and the ceilings (run --transport)")
    parser.add_argument("--baseline", type=Path,
                        help="source tree of another commit: alternate 10-agent runs with it")
    parser.add_argument("--rounds", type=int, default=4, help="of --baseline")
    parser.add_argument("--baseline-args", default="",
                        help="more options of the baseline's runs, e.g. its transport")
    parser.add_argument("--team", default="10,1", help="of --baseline: agents,agents per process")
    args = parser.parse_args()
    one_blas_thread()   # as the nodes: "off simulator" then compares the same sums
    if args.baseline:
        agents, per_process = (int(v) for v in args.team.split(","))
        alternated(args.baseline, args.rounds, args.steps, ["--transport", args.transport],
                   shlex.split(args.baseline_args), agents, per_process)
        return
    cases = [
        (5, 1, args.steps),
        (10, 1, args.steps),
        (20, 1, args.steps),
        (100, 10, args.example2_steps),
        (1000, 100, args.large_steps),
    ]
    if args.only:
        keep = {int(v) for v in args.only.split(",")}
        cases = [case for case in cases if case[0] in keep]
    print(
        f"{'agents':>6} {'processes':>9} {'samples':>7} {'rate /s':>9} {'start s':>8} "
        f"{'total s':>8} {'MB':>5} {'cores':>5} {'simulator /s':>12} {'ratio':>6} "
        f"{'ceiling /s':>10} {'of ceiling':>10} {'agent barrier /s':>16} {'off simulator':>13}"
    )
    for agents, per_process, steps in cases:
        config = load_config(EXAMPLE_2, agents=agents, steps=steps)
        summary, start, seen, deviation = timed_run(config, per_process, args.transport)
        reference = simulator_rate(config)
        rate = summary["samples_per_second"]
        bare = ceiling(-(-agents // per_process), transport=args.transport)
        barrier = ceiling(-(-agents // per_process), barrier="agents", transport=args.transport)
        print(
            f"{agents:>6} {summary['launcher']['processes']:>9} {summary['samples']:>7} "
            f"{rate:>9.1f} {start:>8.1f} "
            f"{summary['launcher']['total_wall_time_s']:>8.1f} "
            f"{max(seen.megabytes.values(), default=float('nan')):>5.0f} "
            f"{seen.busy_cores():>5.2f} "
            f"{reference:>12.0f} {reference / rate:>6.0f}x {bare:>10.1f} "
            f"{100 * rate / bare:>9.0f}% {barrier:>16.1f} {deviation:>13.1e}",
            flush=True,
        )
    if not args.only or "10" in args.only.split(","):
        print(
            "10 agents and the supervisor as nodes of one process (run_in_process): "
            f"{in_process_rate(args.steps):.0f} "
            "samples/s"
        )
    print(
        "targets: 10 agents in 11 processes >= 60% of the ceiling; Example 2 (100 agents in 10 "
        "processes) >= 100 samples/s and < 20 s total; 1000 agents in 10 processes: 200 samples, "
        "equal to the simulator"
    )
    if args.namespaces:
        across_namespaces(args.steps)


if __name__ == "__main__":
    main()
