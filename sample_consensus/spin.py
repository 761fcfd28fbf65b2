"""Spinning nodes and the shared `main` of the node entry points."""

from __future__ import annotations

import sys
from typing import Callable

import rclpy

from .errors import InputError

#: s of one spin of the executor between checks of whether to end.
SLICE = 0.1


def run_nodes(nodes, context, done: Callable[[], bool]) -> None:
    """
    Spin ``nodes`` on one EventsExecutor until ``done()`` or shutdown, in 0.1 s slices.

    The EventsExecutor is about 10x faster than the SingleThreadedExecutor here, but spun without
    a timeout it ignores SIGTERM; short slices keep the process responsive to signals. Its
    timeout counts only once its queue is empty: a process with more work than it can do would
    never return from a slice, so a steady-clock timer among the events ends each one.
    """
    from rclpy.clock import Clock, ClockType
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future

    executor = EventsExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    slice_end = Future()

    def end_slice():
        if not slice_end.done():
            slice_end.set_result(None)

    steady = Clock(clock_type=ClockType.STEADY_TIME)
    timer = nodes[0].create_timer(SLICE, end_slice, clock=steady) if nodes else None
    try:
        while context.ok() and not done():
            executor.spin_until_future_complete(slice_end, timeout_sec=SLICE)
            slice_end = Future()
    finally:
        if timer is not None:
            nodes[0].destroy_timer(timer)
        executor.shutdown()


def node_arguments(prog: str, description: str, argv, *flags):
    """
    Parse the arguments besides --ros-args; ``flags`` are (name, help) pairs.

    So ``--help`` says how to pass parameters, and an unknown argument is refused before any node
    starts.
    """
    import argparse

    from rclpy.utilities import remove_ros_args

    parser = argparse.ArgumentParser(
        prog=prog, description=description,
        epilog="ROS arguments follow --ros-args: -p NAME:=VALUE, --params-file FILE, "
               "-r __ns:=/NAMESPACE, -r __node:=NAME (the config keys are the parameters)")
    for name, text in flags:
        parser.add_argument(name, help=text)
    return parser.parse_args(remove_ros_args(argv)[1:])


def node_main(prog: str, argv, build) -> int:
    """
    Init a private context, ``build(context)`` -> (nodes, done, outcome), spin, clean up.

    ``outcome()`` runs after spinning and returns the exit status; bad parameters exit 2 with one
    line, SIGINT and SIGTERM exit 130, and the nodes and the context are always destroyed.
    The signals only set a flag that ends the spin loop: no exception lands inside a callback
    half-way through (a recorder's bag stays consistent, a supervisor writes its report).
    """
    import faulthandler
    import signal

    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    faulthandler.register(signal.SIGUSR1, all_threads=True)   # the launcher's "where are you?"
    stop = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda number, frame: stop.append(number))
    context = rclpy.Context()
    rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    status = [1]
    try:
        nodes, done, outcome = build(context)
        run_nodes(nodes, context, lambda: bool(stop) or done())
        status[0] = 130 if stop else outcome()
    except InputError as error:
        print(f"{prog}: error: {error}", file=sys.stderr)
        status[0] = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        status[0] = 130
    finally:
        watchdog = _shutdown_watchdog(prog, status)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        watchdog.cancel()
        # Done: a signal now (ros2 launch ending a finished agent) must not turn the outcome into
        # a death by signal, which it would once Python's finalization restores SIGINT's default.
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)
    return status[0]


#: s the nodes and the context may take to be destroyed before the process ends without them.
SHUTDOWN_TIMEOUT = 5.0


def _shutdown_watchdog(prog: str, status: list):
    """
    End the process with ``status`` if destroying its nodes hangs, saying where it hung.

    A signal cannot end it then (the handlers only set a flag, and a native call does not return
    to run them): without this the launcher had to SIGKILL it, and its log said nothing.
    """
    import faulthandler
    import os
    import threading

    def hung() -> None:
        print(f"{prog}: shutdown did not end within {SHUTDOWN_TIMEOUT:.0f} s; ending without it. "
              "Where it hung:", file=sys.stderr, flush=True)
        faulthandler.dump_traceback(all_threads=True)
        os._exit(status[0])

    watchdog = threading.Timer(SHUTDOWN_TIMEOUT, hung)
    watchdog.daemon = True
    watchdog.start()
    return watchdog
