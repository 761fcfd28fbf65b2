"""Spinning nodes: a process must keep checking when to end, however loaded its executor."""

import signal
import subprocess
import sys
import textwrap
import time

import pytest
from processes import finish

pytestmark = pytest.mark.processes

# Five timers every 5 ms whose callbacks each take 2 ms: twice the work one core can do, so the
# executor's queue never drains. Spun as a node entry point spins (signals set a flag that the
# spin loop checks), ending END_AFTER s after it started.
OVERLOADED = textwrap.dedent("""
    import sys
    import time
    from sample_consensus.spin import node_main

    def busy():
        started = time.monotonic()
        while time.monotonic() - started < 0.002:
            pass

    def build(context):
        import rclpy
        nodes = [rclpy.create_node(f"busy_{i}", context=context) for i in range(5)]
        for node in nodes:
            node.create_timer(0.005, busy)
        started = time.monotonic()
        print("spinning", flush=True)

        def outcome():
            print(f"ended after {time.monotonic() - started:.2f} s", flush=True)
            return 0
        return nodes, lambda: time.monotonic() - started > END_AFTER, outcome

    sys.exit(node_main("busy", sys.argv, build))
""")


def overloaded(end_after: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", OVERLOADED.replace("END_AFTER", repr(end_after))],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_an_overloaded_executor_still_ends_when_done():
    """
    The EventsExecutor returns at its timeout only once its queue is empty; a slice must not.

    Found as a run's test that never saw the run in progress: under load one 0.1 s slice lasted
    the whole run. A process whose queue never drains would never check that it is done.
    """
    (code, out, err), = finish([overloaded(0.5)], timeout=30)
    assert code == 0, err
    ended = float(out.split("ended after ")[1].split()[0])
    assert ended < 2.0, out   # 0.5 s, then at most one slice (0.1 s) and a callback


def test_an_overloaded_executor_ends_on_sigterm():
    """SIGTERM ends a node entry point (exit 130) even with work queued: the flag is checked."""
    process = overloaded(3600.0)
    try:
        assert process.stdout.readline().strip() == "spinning"
        time.sleep(0.5)
        process.send_signal(signal.SIGTERM)
        (code, out, err), = finish([process], timeout=20)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(10)
    assert code == 130, (code, out, err)


def test_a_second_run_of_the_same_nodes_handles_what_the_first_left_queued():
    """
    Messages that came while the first run still had work queued are handled by the second.

    Found as a robot team's test that saw a stale command last: its run_nodes made a new
    executor per phase, and the events of the messages the old one had queued died with it,
    so the subscriber lagged behind its topic from then on (the robot's "stand still" unread).
    """
    import rclpy
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Int64

    from sample_consensus.spin import Spinner

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        sender = rclpy.create_node("sender", context=context)
        receiver = rclpy.create_node("receiver", context=context)
        handled, sent = [], []

        def handle(msg):   # 5 ms each, while 20 come every 20 ms: the queue grows
            handled.append(msg.data)
            time.sleep(0.005)
        receiver.create_subscription(Int64, "numbers", handle, QoSProfile(depth=10000))
        publisher = sender.create_publisher(Int64, "numbers", QoSProfile(depth=10000))

        def burst():
            for _ in range(20):
                sent.append(len(sent))
                publisher.publish(Int64(data=sent[-1]))
        sender.create_timer(0.02, burst)
        with Spinner(context, [sender, receiver]) as spinner:
            # until a backlog is seen at the end of a slice (a loaded machine once handled all
            # that had been sent by the first check, and left nothing to test)
            deadline = time.monotonic() + 20.0
            spinner.run(lambda: (len(handled) >= 20 and len(sent) - len(handled) >= 20)
                        or time.monotonic() > deadline)
            assert len(sent) - len(handled) >= 20, "the first run left nothing queued: no test"
            spinner.remove(sender)
            sender.destroy_node()
            deadline = time.monotonic() + 20.0
            spinner.run(lambda: len(handled) == len(sent) or time.monotonic() > deadline)
        receiver.destroy_node()
        assert handled == sent
    finally:
        rclpy.try_shutdown(context=context)
