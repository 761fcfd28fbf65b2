"""
A 10-agent run while a hostile process floods the team's state topic with unknown agents.

    python benchmarks/state_flood.py [--rates 0,2000,10000] [--steps 300] [--agents 10]
                                     [--flood-seconds 15]

For each rate, one run (10 agents in 11 processes, lockstep, unpaced, shared memory) with a
flooder process on the run's domain publishing sensor_msgs/JointState of `agent_99` (no such
agent) on /consensus/states at that many messages per second, for the run's first
``--flood-seconds`` (a flood beyond what the readers can take stalls the run; it must go on once
the flood ends). Printed per rate: the outcome, lost
agents, samples/s and its ratio to the run without flood measured in the same invocation, the
rate the flooder reached, whether the run equals the simulator (its final disagreement
against simulate's for the same schedule), the messages the supervisor refused and the floods it
reported (while flooded it judges no agent lost).
"""

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np

from sample_consensus.config import from_mapping
from sample_consensus.design import controller
from sample_consensus.launch import RunOptions, reserve_domain_id, run
from sample_consensus.simulate import simulate

FLOODER = textwrap.dedent("""
    import signal, sys, time
    import rclpy
    from sensor_msgs.msg import JointState
    rate, duration = float(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("flooder")
    from sample_consensus import protocol
    publisher = node.create_publisher(JointState, protocol.STATES_TOPIC, protocol.STREAM_QOS)
    msg = JointState(position=[0.0], velocity=[0.0])
    msg.header.frame_id = "agent_99"
    sent, start, stop = 0, time.monotonic(), []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    while not stop and time.monotonic() - start < duration:
        due = int((time.monotonic() - start) * rate)
        while sent < due:
            publisher.publish(msg)
            sent += 1
        time.sleep(0.0005)
    print(f"{sent / min(time.monotonic() - start, duration):.0f}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
""")


def one_run(config, rate: float, seconds: float) -> dict:
    domain, lock = reserve_domain_id()
    flooder = None
    try:
        if rate > 0:
            env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                       ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
            flooder = subprocess.Popen([sys.executable, "-c", FLOODER, str(rate), str(seconds)],
                                       env=env, stdout=subprocess.PIPE, text=True)
        with tempfile.TemporaryDirectory() as out:
            try:
                summary = run(config, RunOptions(out=Path(out), domain_id=domain))
            except RuntimeError as failure:    # the run failed: its reason, last line
                summary = {"outcome": f"failed ({str(failure).splitlines()[-1]})",
                           "lost_agents": "-", "samples_per_second": float("nan"),
                           "final_disagreement": float("nan"), "floods": "-",
                           "dropped_messages": {}}
    finally:
        reached = None
        if flooder is not None:
            flooder.terminate()
            try:
                reached = float(flooder.communicate(timeout=20)[0].strip() or "nan")
            except subprocess.TimeoutExpired:
                flooder.kill()
                flooder.wait()
        lock.close()
    summary["flooder_rate"] = reached
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--rates", default="0,2000,10000")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--agents", type=int, default=10)
    parser.add_argument("--flood-seconds", type=float, default=15.0)
    args = parser.parse_args()
    config = from_mapping(dict(agents=args.agents, dimensions=1, hmax=1.0, lambda_min=0.5,
                               lambda_max=8.0, switch_every=10, steps=args.steps, seed=5))
    gain, transform = controller(config.region)
    expected = simulate(config, gain, transform).disagreement[0, -1]
    baseline = None
    print("| flood (states/s asked) | reached | outcome | lost | samples/s | ratio | "
          "final disagreement / simulator's | refused by the supervisor | floods it reported |")
    print("|---|---|---|---|---|---|---|---|---|")
    for rate in (float(r) for r in args.rates.split(",")):
        summary = one_run(config, rate, args.flood_seconds)
        speed = summary["samples_per_second"]
        baseline = speed if baseline is None else baseline   # the first rate asked, 0 by default
        reached = summary["flooder_rate"]
        final = summary["final_disagreement"]
        print(f"| {rate:.0f} | {'-' if reached is None else f'{reached:.0f}'} | "
              f"{summary['outcome']} | {summary['lost_agents']} | {speed:.1f} | "
              f"{speed / baseline:.2f} | {final / expected:.12f} | "
              f"{sum(summary['dropped_messages'].values())} | {summary['floods']} |", flush=True)
    if not np.isfinite(expected):
        raise SystemExit("the simulator's disagreement is not finite")


if __name__ == "__main__":
    main()
