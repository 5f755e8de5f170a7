"""One ``main()`` for every node: ``--help``, an ordered shutdown, and exit codes."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

from .params import defaults

_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def _usage(name: str, doc: str, params_cls) -> str:
    lines = [f"usage: {name} [-h] [--ros-args [--params-file FILE] [-p NAME:=VALUE ...] [-r FROM:=TO ...]]", "",
             (doc or "").strip(), "", "parameters (defaults; set with -p NAME:=VALUE or --params-file):"]
    lines += [f"  {key} = {value!r}" for key, value in defaults(params_cls).items()]
    return "\n".join(lines)


@contextlib.contextmanager
def sigterm_interrupts():
    """While inside, SIGTERM raises KeyboardInterrupt as Ctrl-C does, so that a command stopped
    by a service manager, ``timeout`` or a cancelled CI job cleans up as on Ctrl-C (the demo
    stops its nodes, the player its node) instead of dying where it stands. Signals reach the
    main thread only: elsewhere this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(_sig, _frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_node(node_cls, *, name: str, doc: str, params_cls, args=None) -> int:
    """Spin ``node_cls()`` until SIGINT or SIGTERM; returns the process exit code.

    ``--help`` (before any ``--ros-args``) prints the node's description and parameters
    without starting ROS. A node that cannot start says why and exits 1.

    Shutdown is ordered. rclpy's own signal handlers are not installed: they shut the context
    down at once, under the feet of a node's worker threads, which then publish into an invalid
    context or log after logging ended, and the process aborts. Here SIGINT and SIGTERM only
    ask the spin loop to end (also when they come while the node is being built); then
    ``destroy_node`` stops and joins the node's threads while the context is still valid, and
    only then is the context shut down.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    argv = sys.argv[1:] if args is None else list(args)
    own = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in own or "--help" in own:
        print(_usage(name, doc, params_cls))
        return 0
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda _sig, _frame: stop.set()) for sig in _STOP_SIGNALS}
    try:
        try:
            node = node_cls()
        except Exception as err:  # noqa: BLE001 - any start-up failure ends the process with its reason
            print(f"{name}: cannot start: {err}", file=sys.stderr, flush=True)
            return 1
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            while rclpy.ok() and not stop.is_set():
                executor.spin_once(timeout_sec=0.1)  # the timeout bounds how long a stop signal waits
        except ExternalShutdownException:
            pass
        finally:
            executor.remove_node(node)
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
