"""
How long Fast DDS holds reliable streams back after their reader resumes from a stall.

    python benchmarks/resume_delay.py [--trials 4] [--freezes 1.0,2.5,5.0]

One writer process, one reader process, on the system's stream QoS and Fast DDS profiles (shared
memory and UDP): the writer sends a message a second on one topic and one every
HEARTBEAT_PERIOD on another, as an agent process sends its state and its heartbeat; the reader
is SIGSTOPped for the freeze, then resumed. "held back" is, for every message sent while it
was frozen or after, how long after it could have arrived it did (arrival minus the later of its
sending and the resume); each row prints the worst of each trial. A judge that counts this time
as silence loses healthy agents: it is what lockstep.RESUME_RECOVERY must cover.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time

LOW_PERIOD = 1.0          # s between the writer's messages on the slow topic
WARM_UP = 4.2             # s from the writer's start to the freeze: discovery done
AFTER = 6.0               # s the writer goes on after the resume


def _reader(seconds: float) -> None:
    import rclpy
    from std_msgs.msg import UInt64

    from sample_consensus.protocol import STREAM_QOS

    rclpy.init()
    node = rclpy.create_node("resume_delay_reader")
    for topic in ("low", "beat"):
        node.create_subscription(
            UInt64, f"/resume_delay/{topic}",
            lambda msg, topic=topic: print(json.dumps([topic, msg.data, time.time()]), flush=True),
            STREAM_QOS)
    end = time.time() + seconds
    while time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()


def _writer(seconds: float) -> None:
    import rclpy
    from std_msgs.msg import UInt64

    from sample_consensus.lockstep import HEARTBEAT_PERIOD
    from sample_consensus.protocol import STREAM_QOS

    rclpy.init()
    node = rclpy.create_node("resume_delay_writer")
    writers = {topic: node.create_publisher(UInt64, f"/resume_delay/{topic}", STREAM_QOS)
               for topic in ("low", "beat")}
    periods = {"low": LOW_PERIOD, "beat": HEARTBEAT_PERIOD}
    sent = {"low": 0, "beat": 0}
    start = time.time()
    while time.time() < start + seconds:
        for topic, writer in writers.items():
            if time.time() - start >= sent[topic] * periods[topic]:
                writer.publish(UInt64(data=sent[topic]))
                print(json.dumps([topic, sent[topic], time.time()]), flush=True)
                sent[topic] += 1
        rclpy.spin_once(node, timeout_sec=0.005)
    node.destroy_node()
    rclpy.try_shutdown()


def _lines(text: str) -> dict:
    """{(topic, seq): time} of a role's JSON lines (the first time each was seen)."""
    seen = {}
    for line in text.splitlines():
        if line.startswith("["):
            topic, seq, at = json.loads(line)
            seen.setdefault((topic, seq), at)
    return seen


def trial(env: dict, freeze: float) -> float:
    """Freeze the reader ``freeze`` s; return the longest a message was held back past resume."""
    me = [sys.executable, os.path.abspath(__file__)]
    seconds = WARM_UP + freeze + AFTER
    reader = subprocess.Popen([*me, "--role", "reader", "--seconds", str(seconds + 6)],
                              env=env, stdout=subprocess.PIPE, text=True, start_new_session=True)
    time.sleep(2.0)
    writer = subprocess.Popen([*me, "--role", "writer", "--seconds", str(seconds)],
                              env=env, stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        time.sleep(WARM_UP)
        os.kill(reader.pid, signal.SIGSTOP)
        stopped = time.time()
        time.sleep(freeze)
        os.kill(reader.pid, signal.SIGCONT)
        resumed = time.time()
        sent = _lines(writer.communicate(timeout=60)[0])
        got = _lines(reader.communicate(timeout=60)[0])
    finally:
        for process in (reader, writer):
            if process.poll() is None:
                os.kill(process.pid, signal.SIGCONT)
                process.kill()
                process.wait(timeout=10)
    late = [got[key] - max(at, resumed) for key, at in sent.items()
            if at >= stopped and key in got]
    missing = [key for key, at in sent.items() if at >= stopped and key not in got]
    if missing:
        raise RuntimeError(f"never delivered: {missing[:5]}")
    return max(late)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--freezes", default="1.0,2.5,5.0")
    parser.add_argument("--role", choices=("reader", "writer"), help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        (_reader if args.role == "reader" else _writer)(args.seconds)
        return 0

    from sample_consensus.launch import RunOptions, child_environment, reserve_domain_id
    from sample_consensus.lockstep import RESUME_RECOVERY

    domain_id, lock = reserve_domain_id()
    try:
        print(f"{'transport':>10} {'freeze s':>9}  worst held back per trial, s")
        worst = 0.0
        for transport in ("default", "udp"):
            env = child_environment(RunOptions(out=None, transport=transport), domain_id)
            for freeze in [float(f) for f in args.freezes.split(",")]:
                held = [trial(env, freeze) for _ in range(args.trials)]
                worst = max(worst, *held)
                print(f"{transport:>10} {freeze:9.1f}  " + "  ".join(f"{h:6.3f}" for h in held),
                      flush=True)
        print(f"worst {worst:.3f} s; lockstep.RESUME_RECOVERY {RESUME_RECOVERY:.1f} s")
    finally:
        lock.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
