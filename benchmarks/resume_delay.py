"""
How long Fast DDS holds reliable streams back after their reader (or writer) resumes from a stall.

    python benchmarks/resume_delay.py [--trials 4] [--freezes 1.0,2.5,5.0] \
        [--frozen writer]

One writer process, one reader process, on the system's stream QoS and Fast DDS profiles (shared
memory and UDP): the writer sends a message a second on one topic and one every
HEARTBEAT_PERIOD on another, as an agent process sends its state and its heartbeat; the reader
is SIGSTOPped for the freeze, then resumed (``--frozen writer``: the writer, as when the
supervisor stalls and its agents wait for its next message). "held back" is, for every message
sent while it was frozen or after, how long after it could have arrived it did (arrival minus
the later of its sending and the resume); each row prints the worst of each trial. A judge that
counts this time as silence loses healthy agents: it is what lockstep.RESUME_RECOVERY must cover.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time

LOW_PERIOD = 1.0          # s between the writer's messages on the slow topic
READY_TIMEOUT = 60.0      # s for the reader to take a first message (matched)
AFTER = 6.0               # s the writer goes on after the resume


def _until_sigterm() -> threading.Event:
    """Init rclpy without its signal handlers: SIGTERM only ends the role's loop."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    return stop


def _reader() -> None:
    """Print every message taken, with its arrival time, until SIGTERM."""
    import rclpy
    from std_msgs.msg import UInt64

    from sample_consensus.protocol import STREAM_QOS

    stop = _until_sigterm()
    node = rclpy.create_node("resume_delay_reader")
    for topic in ("low", "beat"):
        node.create_subscription(
            UInt64, f"/resume_delay/{topic}",
            lambda msg, topic=topic: print(json.dumps([topic, msg.data, time.time()]), flush=True),
            STREAM_QOS)
    while not stop.is_set():
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()


def _writer(seconds: float) -> None:
    """Send on both topics for ``seconds`` (or until SIGTERM), printing what was sent when."""
    import rclpy
    from std_msgs.msg import UInt64

    from sample_consensus.lockstep import HEARTBEAT_PERIOD
    from sample_consensus.protocol import STREAM_QOS

    stop = _until_sigterm()
    node = rclpy.create_node("resume_delay_writer")
    writers = {topic: node.create_publisher(UInt64, f"/resume_delay/{topic}", STREAM_QOS)
               for topic in ("low", "beat")}
    periods = {"low": LOW_PERIOD, "beat": HEARTBEAT_PERIOD}
    sent = {"low": 0, "beat": 0}
    start = time.time()
    while time.time() < start + seconds and not stop.is_set():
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


def trial(env: dict, freeze: float, frozen: str = "reader") -> float:
    """Freeze one role ``freeze`` s; return the longest a message was held back past resume."""
    me = [sys.executable, os.path.abspath(__file__)]
    reader = subprocess.Popen([*me, "--role", "reader"], env=env, stdout=subprocess.PIPE,
                              text=True, start_new_session=True)
    writer = subprocess.Popen([*me, "--role", "writer", "--seconds", str(READY_TIMEOUT + freeze
                                                                         + AFTER)],
                              env=env, stdout=subprocess.PIPE, text=True, start_new_session=True)
    lines = []
    taker = threading.Thread(target=lambda: lines.extend(reader.stdout), daemon=True)
    taker.start()
    try:
        deadline = time.monotonic() + READY_TIMEOUT
        while not lines and time.monotonic() < deadline:   # matched: messages come in
            time.sleep(0.05)
        if not lines:
            raise RuntimeError(f"the reader took nothing in {READY_TIMEOUT} s")
        time.sleep(1.0)
        victim = reader if frozen == "reader" else writer
        os.kill(victim.pid, signal.SIGSTOP)
        stopped = time.time()
        time.sleep(freeze)
        os.kill(victim.pid, signal.SIGCONT)
        resumed = time.time()
        time.sleep(AFTER)
        writer.terminate()
        sent = _lines(writer.communicate(timeout=60)[0])
        time.sleep(1.0)
        reader.terminate()
        reader.wait(timeout=30)
        taker.join(timeout=10)
        got = _lines("".join(lines))
    finally:
        for process in (reader, writer):
            if process.poll() is None:
                os.kill(process.pid, signal.SIGCONT)
                process.kill()
                process.wait(timeout=10)
    judged = {key: at for key, at in sent.items() if stopped <= at <= resumed + AFTER - 1.0}
    missing = [key for key in judged if key not in got]
    if missing:
        raise RuntimeError(f"never delivered: {missing[:5]}")
    return max(got[key] - max(at, resumed) for key, at in judged.items())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--freezes", default="1.0,2.5,5.0")
    parser.add_argument("--frozen", choices=("reader", "writer"), default="reader")
    parser.add_argument("--role", choices=("reader", "writer"), help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "reader":
        _reader()
        return 0
    if args.role == "writer":
        _writer(args.seconds)
        return 0

    from sample_consensus.launch import RunOptions, child_environment, reserve_domain_id
    from sample_consensus.lockstep import RESUME_RECOVERY

    domain_id, lock = reserve_domain_id()
    try:
        print(f"{args.frozen} frozen")
        print(f"{'transport':>10} {'freeze s':>9}  worst held back per trial, s")
        worst = 0.0
        for transport in ("shm", "udp"):
            env = child_environment(RunOptions(out=None, transport=transport), domain_id)
            for freeze in [float(f) for f in args.freezes.split(",")]:
                held = [trial(env, freeze, args.frozen) for _ in range(args.trials)]
                worst = max(worst, *held)
                print(f"{transport:>10} {freeze:9.1f}  " + "  ".join(f"{h:6.3f}" for h in held),
                      flush=True)
        print(f"worst {worst:.3f} s; lockstep.RESUME_RECOVERY {RESUME_RECOVERY:.1f} s")
    finally:
        lock.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
