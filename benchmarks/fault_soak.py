"""
Many distributed runs in drop mode, each with one agent process killed or frozen at random.

    python benchmarks/fault_soak.py [--runs 12] [--steps 1500] [--agent-timeout 2.0] [--seed 0] \
        [--victim agent|supervisor] [--keep-failed DIR]

Each run: 6 agents in 6 processes, paced at 1 % of real time, recorded. At a random moment one
random agent is SIGKILLed, or SIGSTOPped for a random 0.2 to 2.5 s and then SIGCONTed
(``--victim supervisor``: the supervisor is SIGSTOPped so, and no agent may be lost). Printed:
- false drops: agents lost that were never touched, or frozen for less than the timeout minus
  one heartbeat period and the tick (must be 0);
- datagrams the kernel dropped at the UDP sockets of the run's processes because a receive
  buffer was full, at the victim and at the untouched processes: each one holds its writer's
  reliable stream back until Fast DDS repairs it;
- detection latency of killed agents (kill to "agent lost"), p50 and p99, against the timeout
  (the bound is the timeout plus one heartbeat period);
- whether every surviving agent followed the law at every sample: from the bag, its recorded
  held input (``effort``) is u_k of a topology the supervisor issued for k (or a re-issue of k+1
  after a loss) computed from the recorded states of t_k, and its next state is the exact step;
  and the steps the bag could not decide, for want of a neighbour's recorded state.

Exit status 1 if any run had a false drop, broke the law or did not finish (tools/soak.sh
counts on it), else 0.
"""

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from sample_consensus.analysis import iter_messages
from sample_consensus.config import load_config
from sample_consensus.controller import agent_law
from sample_consensus.dynamics import seconds
from sample_consensus.launch import (processes_mentioning, udp_receive_drops,
                                     wait_until_started)
from sample_consensus.lockstep import HEARTBEAT_PERIOD
from sample_consensus.topology import laplacian

AGENTS = 6


def write_config(folder: Path, steps: int, seed: int) -> Path:
    path = folder / "team.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "agents": AGENTS, "dimensions": 1, "hmax": 1.0, "lambda_min": 0.5, "lambda_max": 8.0,
        "switch_every": 10, "steps": steps, "seed": seed}}}))
    return path


def check_law(bag: Path, config, team: list[int]) -> tuple[str | None, list[str]]:
    """
    Return the first law-breaking step of ``team`` in the bag (or None), and the undecided steps.

    What is checked: the module's docstring. A step is undecided when no topology allowed for it
    gives the recorded input, and each one that might uses a neighbour's state the bag lacks
    (a SIGKILL can end a writer after some readers had its last state, the recorder not).
    """
    law, _ = agent_law(config)
    issued, topologies, states = {}, {}, {}
    for topic, _, msg in iter_messages(bag):
        if topic.endswith("/sample"):
            k, stamp, topology = (int(v) for v in msg.data)
            issued.setdefault(k, (stamp, []))[1].append(topology)
        elif topic.endswith("/topology"):
            topologies[int(msg.header.frame_id.rsplit("/", 1)[1])] = np.frombuffer(
                bytes(msg.data), dtype="<f8").reshape(msg.height, msg.width)
        elif topic.endswith("/states"):
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            state = np.array([msg.position, msg.velocity]).T      # (dimensions, 2)
            states[stamp, int(msg.header.frame_id.rsplit("_", 1)[1])] = (
                state,
                np.array(msg.effort)[:, None],
            )
    undecided = []
    for k in range(len(issued) - 1):
        stamp, ids = issued[k]
        following, _ = issued[k + 1]
        allowed = [ids[-1], *issued.get(k + 1, (0, []))[1][1:]]
        team_now = np.zeros((AGENTS, config.dimensions, 2))
        for j in range(AGENTS):
            if (stamp, j) in states:
                team_now[j] = states[stamp, j][0]
        inputs = {t: law.input(laplacian(topologies[t]), team_now) for t in allowed}
        for i in team:
            if (following, i) not in states:
                return f"sample {k + 1}: no state of agent {i} in the bag", undecided
            x_next, u = states[following, i]
            if not np.array_equal(
                law.step(states[stamp, i][0], u, seconds(following - stamp)), x_next
            ):
                return (f"sample {k + 1}: agent {i}'s state is not the step from sample {k}",
                        undecided)
            if any(np.array_equal(inputs[t][i], u) for t in allowed):
                continue
            unknown = {int(j) for t in allowed for j in np.flatnonzero(topologies[t][i])
                       if (stamp, j) not in states}
            if not unknown:
                return (f"sample {k}: agent {i}'s input is u_k of none of the topologies "
                        f"{allowed}"), undecided
            undecided.append(f"sample {k}: agent {i}'s input, without the state of "
                             f"{sorted(unknown)}")
    return None, undecided


class SocketDrops:
    """Poll the kernel's drop counts of the UDP sockets of a run's processes, by role."""

    PERIOD = 0.1

    def __init__(self, marker: str):
        self.marker = marker
        self.roles = {}              # pid -> its role, read once from its command line
        self.drops = {}              # pid -> drops seen last
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.wait(self.PERIOD):
            for pid in processes_mentioning(self.marker):
                try:
                    self.drops[pid] = udp_receive_drops(pid)
                except OSError:      # ended meanwhile: its last count stays
                    continue
                if pid not in self.roles:
                    self.roles[pid] = _role(_cmdline(pid))

    def stop(self) -> dict[str, int]:
        """End polling; return the drops of each role that had any."""
        self._stop.set()
        self._thread.join()
        totals = {}
        for pid, drops in self.drops.items():
            if drops:
                role = self.roles[pid]
                totals[role] = totals.get(role, 0) + drops
        return totals


def _role(cmdline: str) -> str:
    if "sample_consensus.supervisor" in cmdline:
        return "supervisor"
    if "--ids " in cmdline:
        return "agent " + cmdline.split("--ids ", 1)[1].split()[0]
    return "other"


def soak(run: int, args, folder: Path, rng: random.Random) -> dict:
    out, bag = folder / f"run{run}", folder / f"run{run}.bag"
    config_path = write_config(folder, args.steps, args.seed + run)
    launcher = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sample_consensus.cli",
            "run",
            str(config_path),
            "--out",
            str(out),
            "--paced",
            "--time-scale",
            "0.01",
            "--on-agent-loss",
            "drop",
            "--agent-timeout",
            str(args.agent_timeout),
            "--record",
            str(bag),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    victim, kill = rng.randrange(AGENTS), rng.random() < 0.5
    if args.victim == "supervisor":
        victim, kill = "supervisor", False
    freeze = 0.0 if kill else rng.uniform(0.2, 2.5)
    marker = "sample_consensus.supervisor" if victim == "supervisor" else f"--ids {victim} "
    sockets = SocketDrops(str(out))
    try:
        wait_until_started(out)
        time.sleep(rng.uniform(0.5, 4.0))
        pids = [p for p in processes_mentioning(marker) if str(out) in _cmdline(p)]
        if not pids:
            raise RuntimeError(f"run {run} ended before its fault: give it more --steps")
        pid = pids[0]
        faulted_at = time.monotonic()
        if kill:
            os.kill(pid, signal.SIGKILL)
        else:
            os.kill(pid, signal.SIGSTOP)
            time.sleep(freeze)
            os.kill(pid, signal.SIGCONT)
        launcher.communicate(timeout=180)
    finally:
        drops = sockets.stop()
        if launcher.poll() is None:
            launcher.kill()
        for pid in processes_mentioning(str(folder)):
            os.kill(pid, signal.SIGKILL)
    victim_role = _role(marker)
    summary = json.loads((out / "summary.json").read_text())
    lost = {
        i: event["at"]
        for event in summary["events"]
        if event["event"] == "agent lost"
        for i in event["agents"]
    }
    must_stay = args.agent_timeout - HEARTBEAT_PERIOD - 0.05
    false = [i for i in lost if i != victim or (not kill and freeze < must_stay)]
    config = load_config(config_path)
    losses = [
        {key: event[key] for key in ("sample", "agents", "waited_s")}
        | {"after_fault_s": event["at"] - faulted_at}
        for event in summary["events"]
        if event["event"] == "agent lost"
    ]
    broken, undecided = check_law(bag, config, summary["team"])
    return {
        "kill": kill,
        "freeze_s": round(freeze, 2),
        "victim": victim,
        "outcome": summary["outcome"],
        "lost": sorted(lost),
        "false_drops": false,
        "losses": losses,
        "latency_s": lost[victim] - faulted_at if kill and victim in lost else None,
        "law_broken": broken,
        "law_undecided": undecided,
        "socket_drops_victim": drops.pop(victim_role, 0),
        "socket_drops_untouched": drops,
    }


def _cmdline(pid: int) -> str:
    try:
        return (
            Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        )
    except OSError:
        return ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=12)
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--agent-timeout", type=float, default=2.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--victim", choices=("agent", "supervisor"), default="agent")
    parser.add_argument("--keep-failed", type=Path, metavar="DIR",
                        help="copy the folder and bag of every run with a false drop, a broken "
                             "law or an undecided step into DIR")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    results = []
    with tempfile.TemporaryDirectory(prefix="fault_soak_") as folder:
        for run in range(args.runs):
            result = soak(run, args, Path(folder), rng)
            results.append(result)
            print(json.dumps(result), flush=True)
            if args.keep_failed and (result["false_drops"] or result["law_broken"]
                                     or result["law_undecided"]):
                for name in (f"run{run}", f"run{run}.bag"):   # the run's folder has params.yaml
                    shutil.copytree(Path(folder) / name, args.keep_failed / name)
    latencies = [r["latency_s"] for r in results if r["latency_s"] is not None]
    print(f"\n{len(results)} runs ({sum(r['kill'] for r in results)} kills, "
          f"{sum(not r['kill'] for r in results)} freezes), agent timeout {args.agent_timeout} s")
    print(f"false drops: {sum(len(r['false_drops']) for r in results)}")
    untouched = [sum(r["socket_drops_untouched"].values()) for r in results]
    print(f"datagrams dropped at full receive buffers: at the victim "
          f"{sum(r['socket_drops_victim'] for r in results)}, at untouched processes "
          f"{sum(untouched)} (in {sum(n > 0 for n in untouched)} of {len(results)} runs)")
    print(f"finished: {sum(r['outcome'] == 'finished' for r in results)} of {len(results)}")
    if latencies:
        print(f"detection latency of killed agents: p50 {np.percentile(latencies, 50):.3f} s, "
              f"p99 {np.percentile(latencies, 99):.3f} s, max {max(latencies):.3f} s "
              f"(timeout {args.agent_timeout} s + heartbeat {HEARTBEAT_PERIOD} s = "
              f"{args.agent_timeout + HEARTBEAT_PERIOD} s)")
    print(
        "every surviving agent followed the law at every sample: "
        f"{not any(r['law_broken'] for r in results)} (steps the bag could not decide: "
        f"{sum(len(r['law_undecided']) for r in results)})"
    )
    healthy = all(not r["false_drops"] and not r["law_broken"] and r["outcome"] == "finished"
                  for r in results)
    return 0 if healthy else 1


if __name__ == "__main__":
    sys.exit(main())
