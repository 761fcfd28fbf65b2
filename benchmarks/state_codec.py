"""
Microseconds a state message and a sample cost to write and to read, this CDR code against rclpy.

    python benchmarks/state_codec.py [--agents 1,10] [--repeat 20000]

For a message of one agent (what a process of one agent publishes) and of a process of ten
(``batch_message``): writing it as the agents do (``protocol.serialized_states``: bytes from
``cdr.encode_joint_state``) against building the JointState and serializing it with rclpy, as
``Publisher.publish`` of a message object does; reading it as the agents and the supervisor do
(``protocol.decode_serialized_states``) against rclpy's ``deserialize_message`` alone (before any
check). Then the sample the supervisor publishes each t_k, written (``protocol.serialized_sample``)
and read (``protocol.decode_serialized_sample``) against rclpy's serialization of
``protocol.sample_message`` and its deserialization with ``protocol.decode_sample``. Each is the
best of five timings of ``--repeat`` calls, all in this process.
"""

import argparse
import timeit

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt64MultiArray

from sample_consensus import protocol
from sample_consensus.state_layout import StateLayout


def best_us(call, repeat: int) -> float:
    return 1e6 * min(timeit.repeat(call, number=repeat, repeat=5)) / repeat


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--agents", default="1,10", help="agents a message carries")
    parser.add_argument("--repeat", type=int, default=20000)
    args = parser.parse_args()
    layout = StateLayout(2, 2, 1)
    rng = np.random.default_rng(0)
    print(f"{'agents':>6} {'write us':>9} {'rclpy write us':>14} {'ratio':>6} "
          f"{'read us':>8} {'rclpy read us':>13} {'ratio':>6}")
    for count in (int(value) for value in args.agents.split(",")):
        parts = [(i, rng.normal(size=(2, 2)), rng.normal(size=(2, 1))) for i in range(count)]
        host = None if count == 1 else "agent_host_0"
        stamp_ns = 1_234_567_890

        def write():
            return protocol.serialized_states(host, stamp_ns, parts, layout)

        def rclpy_write():
            msg = (protocol.state_message(*parts[0][:1], stamp_ns, *parts[0][1:], layout)
                   if host is None else protocol.batch_message(host, stamp_ns, parts, layout))
            return serialize_message(msg)

        data = write()
        ours = best_us(write, args.repeat)
        theirs = best_us(rclpy_write, args.repeat)
        read = best_us(lambda: protocol.decode_serialized_states(data, count, layout), args.repeat)
        rclpy_read = best_us(lambda: deserialize_message(data, JointState), args.repeat)
        print(f"{count:>6} {ours:>9.1f} {theirs:>14.1f} {theirs / ours:>5.1f}x "
              f"{read:>8.1f} {rclpy_read:>13.1f} {rclpy_read / read:>5.1f}x")
    sample = (12, 3_456_789_012, 4)
    data = protocol.serialized_sample(*sample)
    ours = best_us(lambda: protocol.serialized_sample(*sample), args.repeat)
    theirs = best_us(lambda: serialize_message(protocol.sample_message(*sample)), args.repeat)
    read = best_us(lambda: protocol.decode_serialized_sample(data), args.repeat)
    rclpy_read = best_us(
        lambda: protocol.decode_sample(deserialize_message(data, UInt64MultiArray)), args.repeat)
    print(f"{'sample':>6} {ours:>9.1f} {theirs:>14.1f} {theirs / ours:>5.1f}x "
          f"{read:>8.1f} {rclpy_read:>13.1f} {rclpy_read / read:>5.1f}x")


if __name__ == "__main__":
    main()
