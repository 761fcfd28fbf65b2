"""Spinning nodes and the shared `main` of the node entry points."""

from __future__ import annotations

import sys
from typing import Callable

import rclpy

from .blas import one_blas_thread
from .errors import InputError

#: s of one spin of the executor between checks of whether to end.
SLICE = 0.1


class Spinner:
    """
    One EventsExecutor for a context's nodes, spun in 0.1 s slices until ``done()``.

    Spin the same nodes again with the same Spinner, never with a new executor: the messages
    that came while an executor still had work queued stay unread by the next one (their events
    die with the old queue), so a subscriber would lag behind its topic from then on.
    The EventsExecutor is about 10x faster than the SingleThreadedExecutor here, but spun without
    a timeout it ignores SIGTERM; short slices keep the process responsive to signals. Its
    timeout counts only once its queue is empty: a process with more work than it can do would
    never return from a slice, so a steady-clock timer among the events ends each one.
    """

    def __init__(self, context, nodes=()):
        from rclpy.experimental import EventsExecutor

        self.context = context
        self.executor = EventsExecutor(context=context)
        self.nodes = []
        self._timer = None       # (node, timer): the slice's end, on one of the nodes
        self._slice_end = None
        self.add(*nodes)

    def add(self, *nodes) -> None:
        for node in nodes:
            self.executor.add_node(node)
            self.nodes.append(node)
        self._place_timer()

    def remove(self, node) -> None:
        """Stop spinning ``node`` (before it is destroyed); the others keep their queued work."""
        if self._timer is not None and self._timer[0] is node:
            node.destroy_timer(self._timer[1])
            self._timer = None
        self.executor.remove_node(node)
        self.nodes.remove(node)
        # The executor applies a removal in turn, after the work queued before it; until then the
        # node's timers still fire (on a node about to be destroyed: its publishers gone).
        applied = self.executor.create_task(lambda: None)
        while self.context.ok() and not applied.done():
            self.executor.spin_until_future_complete(applied, timeout_sec=SLICE)
        self._place_timer()

    def _place_timer(self) -> None:
        from rclpy.clock import Clock, ClockType

        if self._timer is None and self.nodes:
            node = self.nodes[0]
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self._timer = (node, node.create_timer(SLICE, self._end_slice, clock=steady))

    def _end_slice(self) -> None:
        if self._slice_end is not None and not self._slice_end.done():
            self._slice_end.set_result(None)

    def run(self, done: Callable[[], bool]) -> None:
        """Spin until ``done()`` or the context's shutdown."""
        from rclpy.task import Future

        while self.context.ok() and not done():
            self._slice_end = Future()
            self.executor.spin_until_future_complete(self._slice_end, timeout_sec=SLICE)

    def close(self) -> None:
        if self._timer is not None:
            self._timer[0].destroy_timer(self._timer[1])
            self._timer = None
        self.executor.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run_nodes(nodes, context, done: Callable[[], bool]) -> None:
    """Spin ``nodes`` until ``done()`` or shutdown, once (see Spinner)."""
    with Spinner(context, nodes) as spinner:
        spinner.run(done)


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


#: s the nodes and the context may take to be destroyed before the process ends without them.
SHUTDOWN_TIMEOUT = 5.0


def node_main(prog: str, argv, build, shutdown_timeout: float = SHUTDOWN_TIMEOUT) -> int:
    """
    Init a private context, ``build(context)`` -> (nodes, done, outcome), spin, clean up.

    ``outcome()`` runs after spinning and returns the exit status; bad parameters exit 2 with one
    line, SIGINT and SIGTERM exit 130, and the nodes and the context are destroyed, or given up
    on after ``shutdown_timeout`` s (see ShutdownWatchdog).
    The signals only set a flag that ends the spin loop: no exception lands inside a callback
    half-way through (a recorder's bag stays consistent, a supervisor writes its report).
    """
    import faulthandler
    import signal

    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    faulthandler.register(signal.SIGUSR1, all_threads=True)   # the launcher's "where are you?"
    one_blas_thread()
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
        watchdog = ShutdownWatchdog(prog, status[0], shutdown_timeout)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        watchdog.cancel()
        # Done: a signal now (ros2 launch ending a finished agent) must not turn the outcome into
        # a death by signal, which it would once Python's finalization restores SIGINT's default.
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)
    return status[0]


class ShutdownWatchdog:
    """
    End the process with its status if destroying its nodes hangs, saying where it hung.

    A signal cannot end it then (the handlers only set a flag, and a native call does not return
    to run them): without this the launcher had to SIGKILL it, and its log said nothing. A native
    call that hangs holding the GIL stops the Python timer too; faulthandler's own thread, which
    needs no GIL, then dumps the stacks, and a POSIX timer's libc thread ends the process with its
    status a little later (faulthandler's own exit would say 1: a finished run reported failed).
    """

    def __init__(self, prog: str, status: int, timeout: float):
        import faulthandler
        import threading

        self.prog, self.status, self.timeout = prog, status, timeout
        self.timer = threading.Timer(timeout, self.hung)
        self.timer.daemon = True
        self.timer.start()
        self.native_exit = NativeExit(latest_shutdown_end(timeout), status)
        faulthandler.dump_traceback_later(timeout + GIL_HELD_GRACE,
                                          exit=not self.native_exit.armed)

    def hung(self) -> None:
        import faulthandler
        import os

        print(f"{self.prog}: shutdown did not end within {self.timeout:g} s; ending without "
              "it. Where it hung:", file=sys.stderr, flush=True)
        faulthandler.dump_traceback(all_threads=True)
        os._exit(self.status)

    def cancel(self) -> None:
        import faulthandler

        self.timer.cancel()
        faulthandler.cancel_dump_traceback_later()
        self.native_exit.cancel()


#: s after the shutdown timeout before faulthandler dumps the stacks of a process whose Python
#: timer cannot run; s after that before the process ends.
GIL_HELD_GRACE = 0.5
DUMP_TIME = 0.5


def latest_shutdown_end(timeout: float) -> float:
    """Return the s after which a ShutdownWatchdog of ``timeout`` has ended its process."""
    return timeout + GIL_HELD_GRACE + DUMP_TIME


class NativeExit:
    """
    ``_exit(status)`` after ``seconds``, called by libc on a thread of its own (SIGEV_THREAD).

    Nothing of it needs the GIL, so it ends a process whose main thread hangs in a native call
    that holds it. Linux x86_64 (glibc): the layout of struct sigevent and the passing of the
    sigval union in a register, as _exit's int argument, are those of that ABI.
    """

    def __init__(self, seconds: float, status: int):
        import ctypes

        class SigEvent(ctypes.Structure):
            _fields_ = [("value", ctypes.c_void_p), ("signo", ctypes.c_int),
                        ("notify", ctypes.c_int), ("function", ctypes.c_void_p),
                        ("attribute", ctypes.c_void_p), ("padding", ctypes.c_int * 8)]

        class TimerSpec(ctypes.Structure):
            _fields_ = [("interval", ctypes.c_long * 2), ("value", ctypes.c_long * 2)]

        sigev_thread, clock_monotonic = 2, 1
        self.libc = ctypes.CDLL(None)
        self.timer = ctypes.c_void_p()
        event = SigEvent(value=status, notify=sigev_thread,
                         function=ctypes.cast(self.libc._exit, ctypes.c_void_p).value)
        created = self.libc.timer_create(clock_monotonic, ctypes.byref(event),
                                         ctypes.byref(self.timer)) == 0
        whole = int(seconds)
        spec = TimerSpec(value=(whole, int((seconds - whole) * 1e9)))
        self.armed = created and self.libc.timer_settime(self.timer, 0, ctypes.byref(spec),
                                                         None) == 0
        if created and not self.armed:
            self.libc.timer_delete(self.timer)

    def cancel(self) -> None:
        if self.armed:
            self.libc.timer_delete(self.timer)
            self.armed = False
