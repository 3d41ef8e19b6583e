"""The ``main`` shared by the ftquad nodes: init, build the node, spin, clean up.

Every node executable accepts, before ``--ros-args``, ``--executor events`` (default: rclpy's
C++ ``EventsExecutor``, two to three times faster per callback than the Python one: a lockstep run
is mostly callbacks) or ``--executor single`` (rclpy's ``SingleThreadedExecutor``); the
environment variable ``FTQUAD_EXECUTOR`` sets the default. A node whose parameters are invalid prints the reason
and exits with status 2.
"""

from __future__ import annotations

import argparse
import atexit
import faulthandler
import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Callable

__all__ = ["EXECUTORS", "SHUTDOWN_GRACE", "freeze_startup_objects", "make_executor", "run_node", "spin_slice"]

EXECUTORS = ("single", "events")
#: Wall time a node may take to tear down after it was asked to stop, s.
SHUTDOWN_GRACE = 5.0


def make_executor(kind: str | None = None, context=None):
    """An executor by name ("events" or "single"; None: ``$FTQUAD_EXECUTOR`` or "events")."""
    kind = kind or os.environ.get("FTQUAD_EXECUTOR") or "events"
    if kind not in EXECUTORS:
        raise ValueError(f"executor: expected one of {', '.join(EXECUTORS)}, got {kind!r}")
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        # It calls faulthandler.enable(), which needs a real stderr (pytest's capture has none).
        saved = sys.stderr
        try:
            sys.stderr.fileno()
        except (AttributeError, OSError, ValueError):
            sys.stderr = sys.__stderr__
        try:
            return EventsExecutor(context=context)
        finally:
            sys.stderr = saved
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)


def spin_slice(executor, seconds: float) -> None:
    """Run callbacks for ``seconds`` of wall time, then return (the caller checks its conditions
    between slices, so a stop or an end is seen within a slice).

    The EventsExecutor spins the whole slice in C++ (until a future that never completes times
    out); its spin_once returns to Python after every callback, and that round trip, per
    callback, cost a lockstep run in one process 4-6 % of its real-time factor. Other executors
    take one spin_once (their spin loop is Python either way)."""
    from rclpy.executors import Executor

    if not isinstance(executor, Executor):  # the EventsExecutor: a pybind11 class, not rclpy's Python base
        from rclpy.task import Future

        executor.spin_until_future_complete(Future(), timeout_sec=seconds)
    else:
        executor.spin_once(timeout_sec=seconds)


def run_node(name: str, factory: Callable[[], object],
             parameter_error: type[Exception] | tuple[type[Exception], ...],
             args: list[str] | None = None, done: Callable[[object], bool] | None = None,
             exit_code: Callable[[object], int] | None = None, error_label: str = "invalid parameters",
             description: str | None = None) -> int:
    """Run one node (or several in one executor) until Ctrl-C / SIGTERM (or until ``done(node)``);
    return the exit status.

    Args:
        name: executable name, for messages.
        factory: builds the node (after ``rclpy.init``), or a list of nodes spun by one executor
            (``done`` and ``exit_code`` are then given the first).
        description: the ``--help`` text (default: "ftquad <name> node").
        parameter_error: the exception type(s) meaning "invalid parameters" (exit status 2).
        error_label: how the message printed for those begins.
        args: command line (default ``sys.argv``).
        done: optional predicate; the node is spun until it holds.
        exit_code: status when ``done`` ended the spin (default 0).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(
        prog=name, description=f"{description or f'ftquad {name} node'} (ROS 2 arguments after --ros-args)")
    parser.add_argument("--executor", choices=EXECUTORS, default=None,
                        help="events (EventsExecutor, default) or single (SingleThreadedExecutor)")
    own = parser.parse_args(remove_ros_args(args=argv)[1:])
    # `kill -USR1 <pid>` prints every thread's stack: the runner does it to a node that does not
    # stop when asked, so its log says where it hung.
    if hasattr(signal, "SIGUSR1"):
        try:
            faulthandler.register(signal.SIGUSR1, file=sys.__stderr__, all_threads=True)
        except (AttributeError, OSError, ValueError):
            pass
    stop = _StopRequest()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, stop.on_signal)
    # rclpy's own handlers would shut the context down from its signal thread while a callback runs
    # (see _StopRequest): this loop stops the spin itself, between callbacks.
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    nodes: list = []
    code = 0
    executor = None
    try:
        executor = make_executor(own.executor)
        built = factory()
        nodes = list(built) if isinstance(built, (list, tuple)) else [built]
        node = nodes[0]
        for each in nodes:
            executor.add_node(each)
        freeze_startup_objects()
        stop.spinning = True
        # Slices in a loop rather than spin(): the EventsExecutor's spin() of this rclpy
        # does not return on SIGINT and never ran callbacks in a separate process.
        while rclpy.ok() and not stop.requested and not (done is not None and done(node)):
            spin_slice(executor, 0.05)
        if done is not None and rclpy.ok() and not stop.requested:
            deadline = time.monotonic() + 0.5  # let latched messages reach late subscribers
            while rclpy.ok() and not stop.requested and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            code = exit_code(node) if exit_code else 0
    except parameter_error as exc:
        print(f"{name}: {error_label}: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # A context shut down from outside (another thread, an external shutdown) can still race a
        # take or publish: that is a clean stop, anything else is not.
        if rclpy.ok() and not stop.requested:
            raise
    finally:
        failing = sys.exc_info()[0] not in (None, KeyboardInterrupt, ExternalShutdownException)
        status = 1 if failing else code
        _arm_shutdown_watchdog(status)
        if executor is not None:
            try:
                executor.shutdown()
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
        for each in nodes:
            each.destroy_node()
        rclpy.try_shutdown()
        _disarm_shutdown_watchdog()
        # The interpreter's own exit destroys what is left of DDS: watched the same way.
        atexit.register(_arm_shutdown_watchdog, status)
        if stop.requested:
            # Asked to stop and stopping: a repeated request changes nothing. Python's finalization
            # puts the default handlers back (not an ignored one), and a second Ctrl-C then (as
            # ``ros2 launch`` sends one after the terminal's) would kill the node mid-teardown.
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, signal.SIG_IGN)
    return code


def freeze_startup_objects() -> None:
    """Move every object alive now (the imports: numpy, numba, sympy, rclpy; the node as built) out of
    the cyclic garbage collector's reach (``gc.freeze``). A node holds ~170 000 such objects, and a
    full collection, which the interpreter starts on its own once enough objects have survived the
    younger generations, walks them all: 89 ms in the path follower, measured here, 45 ticks of a
    paced 500 Hz run (issue 13). Frozen, a full collection walks only what the loop allocated since.
    (In a 20 s paced in-process run none happened after start-up, with or without the freeze: it is
    insurance for long runs, not a measured cut in late commands.) Frozen objects are never
    collected; these live until the process exits anyway."""
    gc.collect()
    gc.freeze()


class _StopRequest:
    """SIGINT (Ctrl-C) or SIGTERM while spinning: a flag the spin loop checks between callbacks; the
    node then tears down and exits 0. Python's default handler would raise KeyboardInterrupt wherever
    the main thread happens to be, inside rclpy's message conversion or executor bookkeeping
    included, which turned clean stops into tracebacks (status 1) about once in 20 multi-process
    runs. rclpy's own handler shuts the context down from its signal thread instead, and a callback
    running then fails in its publish: the EventsExecutor logged ``[FATAL] Exception in
    'subscriptions' callback: Failed to publish: publisher's context is invalid`` on most mid-run
    Ctrl-Cs of a lockstep run. And under ``ros2 launch`` Ctrl-C reaches a node twice (the terminal's,
    then launch's own SIGINT): the second one, arriving while the interpreter finalized (which puts
    the default handlers back), killed the node (``process has died``, exit code -2). Once a stop was
    requested run_node ignores both signals for the rest of the teardown, so a repeated signal
    changes nothing (the shutdown watchdog ends a teardown that hangs). Before the node spins (a long
    path setup), either signal still interrupts at once."""

    def __init__(self) -> None:
        self.requested = False
        self.spinning = False

    def on_signal(self, signum, frame) -> None:
        self.requested = True
        if not self.spinning:
            raise KeyboardInterrupt


_watchdog: threading.Timer | None = None


def _arm_shutdown_watchdog(status: int = 1) -> None:
    """Tearing down DDS can, rarely, block (seen under load after a peer process was SIGKILLed),
    and a node asked to stop must stop. If the process is still alive ``SHUTDOWN_GRACE`` s from now,
    a timer thread prints every thread's stack to stderr and exits with ``status``: the node's own
    result, because a teardown stuck after a completed run does not make the run a failure.
    faulthandler's watchdog (a C thread that needs no GIL) backs it up ``SHUTDOWN_GRACE`` s later
    with status 1, for a teardown that holds the GIL."""
    global _watchdog
    _disarm_shutdown_watchdog()
    _watchdog = threading.Timer(SHUTDOWN_GRACE, _exit_stuck, args=(status,))
    _watchdog.daemon = True
    _watchdog.start()
    try:
        faulthandler.dump_traceback_later(2 * SHUTDOWN_GRACE, exit=True, file=sys.__stderr__)
    except (AttributeError, OSError, ValueError):
        pass


def _disarm_shutdown_watchdog() -> None:
    global _watchdog
    if _watchdog is not None:
        _watchdog.cancel()
        _watchdog = None
    faulthandler.cancel_dump_traceback_later()


def _exit_stuck(status: int) -> None:
    print(f"teardown blocked for {SHUTDOWN_GRACE:g} s; exiting with status {status}", file=sys.__stderr__, flush=True)
    faulthandler.dump_traceback(file=sys.__stderr__, all_threads=True)
    os._exit(status)
