"""
CPU time a sample costs each kind of process: the system's, and the bare message pattern's.

    python benchmarks/process_cpu.py [--team 10,1] [--samples 500,2000]

The system is a launcher run (``--team N,P``: N agents, P a process, and the supervisor); the
bare pattern is message_ceiling.py with as many workers as the run has agent processes: the same
deliveries, nothing computed. Start-up (imports, discovery, the certificate) costs a short run as
much as a long one, so each figure is the difference of two runs' CPU time (utime + stime, read
from /proc while they run) over the difference of their samples. It says where the system's
rate goes: into the work of its own processes beyond the pattern's, or into the pattern.
"""

import argparse
import os
import sys
import tempfile
import threading
from pathlib import Path

from sample_consensus.blas import one_blas_thread
from sample_consensus.config import load_config
from sample_consensus.launch import RunOptions, run

from examples import EXAMPLE_2
from message_ceiling import WARM_UP, ceiling

#: What names each kind of child process in its command line.
KINDS = {"agent process": b"sample_consensus.agent", "supervisor": b"sample_consensus.supervisor",
         "worker": b"--role\x00worker", "coordinator": b"--role\x00coordinator"}


class ChildCpu:
    """The CPU time of this process's children by kind, polled from /proc until ``stop``."""

    def __init__(self):
        self.last: dict[str, tuple[str, float]] = {}     # pid -> (kind, CPU s when last seen)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._poll)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join()

    def _poll(self) -> None:
        ticks, parent = os.sysconf("SC_CLK_TCK"), str(os.getpid())
        while not self.stop.wait(0.1):
            for proc in Path("/proc").iterdir():
                try:
                    fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
                    if fields[1] != parent:
                        continue
                    cmdline = (proc / "cmdline").read_bytes()
                except (OSError, IndexError):
                    continue   # gone meanwhile
                for kind, marker in KINDS.items():
                    if marker in cmdline:
                        self.last[proc.name] = (kind, (int(fields[11]) + int(fields[12])) / ticks)

    def by_kind(self) -> dict[str, tuple[int, float]]:
        """{kind: (processes, CPU s of all of them)}."""
        totals: dict[str, tuple[int, float]] = {}
        for kind, seconds in self.last.values():
            count, total = totals.get(kind, (0, 0.0))
            totals[kind] = (count + 1, total + seconds)
        return totals


def system_cpu(agents: int, per_process: int, samples: int) -> dict:
    config = load_config(EXAMPLE_2, agents=agents, steps=samples - 1)
    with tempfile.TemporaryDirectory() as out, ChildCpu() as cpu:
        run(config, RunOptions(out=Path(out), agents_per_process=per_process))
    return cpu.by_kind()


def pattern_cpu(workers: int, rounds: int) -> dict:
    with ChildCpu() as cpu:
        ceiling(workers, rounds=rounds + WARM_UP)
    return cpu.by_kind()


def per_sample(short: dict, long: dict, samples: int) -> dict[str, tuple[int, float]]:
    """{kind: (processes, ms of CPU a sample for one of them)} from two runs' CPU."""
    return {kind: (count, 1e3 * (long[kind][1] - short[kind][1]) / count / samples)
            for kind, (count, _) in long.items() if kind in short}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--team", default="10,1", help="N,P: N agents, P of them a process")
    parser.add_argument("--samples", default="500,2000", help="the two runs' samples")
    args = parser.parse_args()
    agents, per_process = map(int, args.team.split(","))
    short, long = map(int, args.samples.split(","))
    one_blas_thread()
    workers = -(-agents // per_process)
    system = per_sample(system_cpu(agents, per_process, short),
                        system_cpu(agents, per_process, long), long - short)
    pattern = per_sample(pattern_cpu(workers, short), pattern_cpu(workers, long), long - short)
    print(f"{agents} agents, {per_process} a process: ms of CPU a sample, for one process "
          f"(runs of {short} and {long} samples)")
    rows = [("agent process", "worker"), ("supervisor", "coordinator")]
    for mine, theirs in rows:
        (count, ms), (_, bare) = system[mine], pattern[theirs]
        print(f"  {mine:14s} x{count:<3d} {ms:7.3f}   bare pattern's {theirs:11s} {bare:7.3f}"
              f"   {ms / bare:5.2f}x")
    total = sum(count * ms for count, ms in system.values())
    bare = sum(count * ms for count, ms in pattern.values())
    print(f"  all processes       {total:7.3f}   bare pattern's all         {bare:7.3f}"
          f"   {total / bare:5.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
