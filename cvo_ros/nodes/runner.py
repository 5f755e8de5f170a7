"""One ``main()`` for every node: ``--help``, Jazzy's shutdown pattern, and exit codes."""

from __future__ import annotations

import sys

from .params import defaults


def _usage(name: str, doc: str, params_cls) -> str:
    lines = [f"usage: {name} [-h] [--ros-args [--params-file FILE] [-p NAME:=VALUE ...] [-r FROM:=TO ...]]", "",
             (doc or "").strip(), "", "parameters (defaults; set with -p NAME:=VALUE or --params-file):"]
    lines += [f"  {key} = {value!r}" for key, value in defaults(params_cls).items()]
    return "\n".join(lines)


def run_node(node_cls, *, name: str, doc: str, params_cls, args=None) -> int:
    """Spin ``node_cls()`` until shutdown; returns the process exit code.

    ``--help`` (before any ``--ros-args``) prints the node's description and parameters
    without starting ROS. A node that cannot start says why and exits 1. The node is built
    outside the ``try`` whose ``finally`` destroys it, so a failed start destroys nothing.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    argv = sys.argv[1:] if args is None else list(args)
    own = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in own or "--help" in own:
        print(_usage(name, doc, params_cls))
        return 0
    rclpy.init(args=args)
    try:
        node = node_cls()
    except Exception as err:  # noqa: BLE001 - any start-up failure ends the process with its reason
        print(f"{name}: cannot start: {err}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 1
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
