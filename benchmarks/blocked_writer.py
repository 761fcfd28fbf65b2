"""
Whether a killed reader blocks its writers' publish calls, over shared memory and over UDP.

    python benchmarks/blocked_writer.py [--kills 15]

One writer process publishes a message every millisecond on the system's stream QoS (as agents
publish their states, on the calling thread) and prints the time every 20 ms; one reader takes
them throughout. Each trial starts a second reader, waits for its first message, SIGKILLs it at
a random instant and watches the writer for WATCH s: the row gives, over the trials, the
writer's longest gap between two prints in that window. A gap of about 1 s is Fast DDS's shared
memory port health check (what MIN_SHM_AGENT_TIMEOUT covers); a writer that stops printing for
the whole window is blocked (seen once in a loop of the process tests over shared memory: an
agent blocked in publish 13 s and more after a neighbour's SIGKILL). Neither has been seen with
this pattern (docs/reliability.md): what the lockstep's processes do besides (each writes and
reads, all to all) is not here. "udp" is the launcher's default on one host, UDP held to the
loopback.
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import threading
import time

READY_TIMEOUT = 60.0      # s for a reader's first message
PERIOD = 0.001            # s between the writer's messages
WATCH = 2.5               # s the writer is watched after each kill


def _writer() -> None:
    """Publish every PERIOD; print the time of every call that ended 20 ms after the last print."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import UInt64

    from sample_consensus.protocol import STREAM_QOS

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("blocked_writer_writer")
    writer = node.create_publisher(UInt64, "/blocked_writer/stream", STREAM_QOS)
    printed, sent = 0.0, 0
    while True:    # ended by SIGKILL, blocked or not
        writer.publish(UInt64(data=sent))
        sent += 1
        now = time.time()
        if now - printed >= 0.02:
            print(now, flush=True)
            printed = now
        time.sleep(PERIOD)


def _reader() -> None:
    """Take every message; print once the first has come."""
    import rclpy
    from std_msgs.msg import UInt64

    from sample_consensus.protocol import STREAM_READER_QOS

    rclpy.init()
    node = rclpy.create_node(f"blocked_writer_reader_{os.getpid()}")
    got = []

    def take(msg):
        if not got:
            print("ready", flush=True)
        got.append(msg.data)

    node.create_subscription(UInt64, "/blocked_writer/stream", take, STREAM_READER_QOS)
    rclpy.spin(node)


def _reader_process(me: list, env: dict) -> subprocess.Popen:
    """Start a reader; return it once it has taken a message (RuntimeError if it does not)."""
    reader = subprocess.Popen([*me, "--role", "reader"], env=env, stdout=subprocess.PIPE,
                              text=True, start_new_session=True)
    ready = threading.Event()
    threading.Thread(target=lambda: reader.stdout.readline() and ready.set(), daemon=True).start()
    if not ready.wait(READY_TIMEOUT):
        reader.kill()
        reader.wait(timeout=10)
        raise RuntimeError(f"a reader took nothing in {READY_TIMEOUT:.0f} s")
    return reader


def trials(env: dict, kills: int) -> list[float]:
    """Kill a reader ``kills`` times; return the writer's longest gap in the WATCH s after each."""
    me = [sys.executable, os.path.abspath(__file__)]
    writer = subprocess.Popen([*me, "--role", "writer"], env=env, stdout=subprocess.PIPE,
                              text=True, start_new_session=True)
    ticks: list[float] = []
    taker = threading.Thread(target=lambda: ticks.extend(float(t) for t in writer.stdout),
                             daemon=True)
    taker.start()
    processes, windows = [writer], []
    try:
        processes.append(_reader_process(me, env))   # the reader that stays
        for _ in range(kills):
            victim = _reader_process(me, env)
            processes.append(victim)
            time.sleep(random.uniform(0.2, 0.5))
            victim.kill()
            killed = time.time()
            victim.wait(timeout=10)
            time.sleep(WATCH)
            windows.append(killed)
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait(timeout=10)
        taker.join(timeout=10)
    gaps = []
    for killed in windows:
        inside = [killed] + [t for t in ticks if killed < t < killed + WATCH] + [killed + WATCH]
        gaps.append(max(b - a for a, b in zip(inside, inside[1:])))
    return gaps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--kills", type=int, default=15)
    parser.add_argument("--role", choices=("reader", "writer"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "reader":
        _reader()
        return 0
    if args.role == "writer":
        _writer()
        return 0

    from sample_consensus.launch import (RunOptions, child_environment,
                                         remove_stale_shared_memory, reserve_domain_id)
    from sample_consensus.lockstep import TRANSPORTS

    domain_id, lock = reserve_domain_id()
    try:
        print(f"the writer's longest gap in the {WATCH:.1f} s after each of {args.kills} kills")
        print(f"{'transport':>9} {'p50 s':>6} {'max s':>6}  over 0.5 s  blocked {WATCH:.1f} s")
        for transport in TRANSPORTS:
            env = child_environment(RunOptions(out=None, transport=transport), domain_id)
            gaps = sorted(trials(env, args.kills))
            remove_stale_shared_memory()   # the SIGKILLed processes' segments
            over = sum(gap > 0.5 for gap in gaps)
            blocked = sum(gap >= WATCH - 0.05 for gap in gaps)
            print(f"{transport:>9} {gaps[len(gaps) // 2]:6.3f} {gaps[-1]:6.3f}  {over:>9}  "
                  f"{blocked:>9}", flush=True)
    finally:
        lock.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
