"""
The middleware's ceiling for the distributed system's message pattern, with no consensus in it.

    python benchmarks/message_ceiling.py [--agents 10] [--rounds 1500] [--converted]
                                         [--neighbours P] [--barrier agents]

One coordinator process and N worker processes, on the system's own topics, types, QoS, executor
and Fast DDS profile: each round the coordinator publishes a sample (UInt64MultiArray) to all
workers, every worker answers with one JointState on the shared states topic, which every worker
and the coordinator read (N (N + 1) deliveries), and the coordinator starts the next round once
it has all N. This is what a lockstep sample of `sample-consensus run` costs in messages, without
stepping, checking or computing anything: the rate no implementation of this protocol on rclpy
can beat on the machine. States and samples are sent and taken as bytes, as the system does;
``--converted`` takes them as message objects instead, to show what that conversion costs.
``--neighbours P`` measures the pattern the system does not use, for comparison: a topic per
worker, each worker reading only its neighbours in a fixed random graph with edge probability P
(the coordinator reads all), N + 2|E| + N deliveries a round. ``--barrier agents`` measures the
barrier the system does not use either: no sample after the first, each worker sends its state of
round k + 1 as soon as it holds all N states of round k (the schedule known ahead), and the
coordinator only reads: N (N + 1) deliveries, one hop a round instead of two. The clock starts
after WARM_UP rounds. `distributed_speed.py` prints both barriers' ceilings next to the system's
rate.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

READY_TIMEOUT = 60.0
#: Rounds before the clock starts: every worker's writer has matched every reader by then.
WARM_UP = 200
#: s without a round ending after which the coordinator gives up (a round lasts milliseconds).
STALL_TIMEOUT = 20.0


def _neighbours(agents: int, density: float) -> list[list[int]]:
    import numpy as np

    upper = np.triu(np.random.default_rng(0).random((agents, agents)) < density, 1)
    adjacency = upper | upper.T
    return [np.flatnonzero(row).tolist() for row in adjacency]


def _node_loop(
    role: str, index: int, agents: int, rounds: int, raw: bool, density: float | None,
    barrier: str = "supervisor",
) -> int:
    import numpy as np
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    from sensor_msgs.msg import JointState
    from std_msgs.msg import UInt64MultiArray

    from sample_consensus import protocol
    from sample_consensus.state_layout import StateLayout

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f"{role}_{index}", context=context)
    layout = StateLayout(1, 2, 1)
    received = {"states": 0, "round": -1}
    of_round: dict[int, int] = {}       # agent barrier: states held of each round
    sample_pub = state_pub = None
    done, start_at = [], []

    def send(k):
        state_pub.publish(protocol.serialized_states(
            None, k, [(index, np.zeros((1, 2)), np.zeros((1, 1)))], layout))

    def on_sample(msg):
        k = protocol.decode_serialized_sample(msg)[0] if raw else int(msg.data[0])
        if k >= rounds:
            done.append(True)
        elif barrier == "agents" or k == 0:
            # sent once this worker's writer has matched every reader: a reliable volatile
            # writer sends nothing to a reader it has not matched yet, and the round would wait
            # for that state for ever
            start_at.append(k)
        else:
            send(k)

    def on_state(msg):
        if barrier == "agents":
            # a state's stamp is its round here: header.stamp.nanosec, after the CDR header and
            # the seconds, read in place so that this barrier costs no more than the other's
            k = int.from_bytes(msg[8:12], "little") if raw else msg.header.stamp.nanosec
            of_round[k] = of_round.get(k, 0) + 1
            if of_round[k] < agents:
                return
            del of_round[k]
            if role != "coordinator":
                if k + 1 < rounds:
                    send(k + 1)
                return
        elif role != "coordinator":
            return
        received["states"] += 1
        if received["states"] == agents or barrier == "agents":
            received["states"] = 0
            received["round"] += 1
            if barrier != "agents":
                sample_pub.publish(protocol.serialized_sample(received["round"] + 1, 0, 0))
            if received["round"] + 1 == rounds:
                done.append(time.perf_counter())

    def state_topic(i):
        return protocol.STATES_TOPIC if density is None else f"{protocol.STATES_TOPIC}/agent_{i}"

    if density is None or role == "coordinator":
        read = [None] if density is None else list(range(agents))
    else:
        read = _neighbours(agents, density)[index]
    for i in read:
        node.create_subscription(
            JointState, state_topic(i), on_state, protocol.STREAM_READER_QOS, raw=raw
        )
    if role == "coordinator":
        sample_pub = node.create_publisher(
            UInt64MultiArray, protocol.SAMPLE_TOPIC, protocol.STREAM_QOS
        )
    else:
        state_pub = node.create_publisher(JointState, state_topic(index), protocol.STREAM_QOS)
        node.create_subscription(
            UInt64MultiArray, protocol.SAMPLE_TOPIC, on_sample, protocol.STREAM_READER_QOS,
            raw=raw)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    never = Future()

    def spin_rounds(finished) -> bool:
        """Spin the coordinator until ``finished()``; False if no round ends in STALL_TIMEOUT."""
        last, since = received["round"], time.monotonic()
        while not finished():
            executor.spin_until_future_complete(never, timeout_sec=0.1)
            if received["round"] != last:
                last, since = received["round"], time.monotonic()
            elif time.monotonic() - since > STALL_TIMEOUT:
                print(f"coordinator: round {last + 1} stalled for {STALL_TIMEOUT:.0f} s with "
                      f"{received['states']} of {agents} states", file=sys.stderr)
                return False
        return True
    try:
        deadline = time.monotonic() + READY_TIMEOUT
        if role == "coordinator":  # every match on both sides, as the supervisor waits for
            while not (
                sample_pub.get_subscription_count() >= agents
                and sum(node.count_publishers(state_topic(i)) for i in read) >= agents
            ):
                if time.monotonic() > deadline:
                    print("coordinator: workers not matched in time", file=sys.stderr)
                    return 1
                executor.spin_until_future_complete(never, timeout_sec=0.05)
            sample_pub.publish(protocol.serialized_sample(0, 0, 0))
            if not spin_rounds(lambda: received["round"] >= WARM_UP):
                return 1
            # the workers' matches have settled
            start, first = time.perf_counter(), received["round"]
            if not spin_rounds(lambda: bool(done)):
                return 1
            sample_pub.publish(protocol.serialized_sample(rounds, 0, 0))
            sample_pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
            print(f"{(rounds - 1 - first) / (done[0] - start):.1f}" if done else "nan", flush=True)
        else:
            while not done and time.monotonic() < deadline + 600:
                executor.spin_until_future_complete(never, timeout_sec=0.05)
                if start_at and state_pub.get_subscription_count() >= agents + 1 and sum(
                        node.count_publishers(state_topic(i)) for i in read) >= agents:
                    time.sleep(0.5)   # and the others have matched this one (no ack of that)
                    send(start_at.pop())
        return 0
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def ceiling(
    agents: int, rounds: int = 1500, raw: bool = True, density: float | None = None,
    barrier: str = "supervisor", transport: str = "udp",
) -> float:
    """Measure rounds per second of the bare message pattern with ``agents`` worker processes."""
    from sample_consensus.launch import RunOptions, child_environment, reserve_domain_id

    domain_id, lock = reserve_domain_id()
    env = child_environment(RunOptions(out=None, transport=transport), domain_id)
    argv = [
        sys.executable,
        os.path.abspath(__file__),
        "--rounds",
        str(rounds),
        "--agents",
        str(agents),
        *([] if raw else ["--converted"]),
        *([] if density is None else ["--neighbours", str(density)]),
        "--barrier",
        barrier,
    ]
    workers = [
        subprocess.Popen(
            [*argv, "--role", "worker", "--index", str(i)],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        for i in range(agents)
    ]
    coordinator = subprocess.Popen(
        [*argv, "--role", "coordinator"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = coordinator.communicate(timeout=READY_TIMEOUT + 600)
        if coordinator.returncode != 0:
            raise RuntimeError(f"message ceiling: coordinator failed: {err.strip()}")
        return float(out.strip().splitlines()[-1])
    finally:
        for process in [coordinator, *workers]:
            if process.poll() is None:
                process.terminate()
        for process in [coordinator, *workers]:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=10)
        lock.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=10)
    parser.add_argument("--rounds", type=int, default=1500)
    parser.add_argument(
        "--converted", action="store_true",
        help="take states and samples as message objects, not bytes"
    )
    parser.add_argument(
        "--neighbours", type=float, metavar="P", help="each worker reads only its neighbours"
    )
    parser.add_argument(
        "--barrier", choices=("supervisor", "agents"), default="supervisor",
        help="who waits for a round's states: the coordinator (as the system) or every worker",
    )
    parser.add_argument("--role", choices=("coordinator", "worker"), help=argparse.SUPPRESS)
    parser.add_argument("--index", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        return _node_loop(args.role, args.index, args.agents, args.rounds, not args.converted,
                          args.neighbours, args.barrier)
    rate = ceiling(args.agents, args.rounds, not args.converted, args.neighbours, args.barrier)
    per_round = args.agents * (args.agents + (1 if args.barrier == "agents" else 2))
    if args.neighbours is not None:
        per_round = 2 * args.agents + sum(map(len, _neighbours(args.agents, args.neighbours)))
    print(
        f"{args.agents} workers + 1 coordinator, states taken "
        f"{'as messages' if args.converted else 'as bytes'}"
        f"{'' if args.neighbours is None else f', neighbours only (P = {args.neighbours})'}"
        f"{', the workers barrier' if args.barrier == 'agents' else ''}: "
        f"{rate:.1f} rounds/s ({per_round} deliveries a round, {rate * per_round:.0f}/s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
