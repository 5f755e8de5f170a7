"""``cvo play`` and ``cvo demo``: argparse only here; rclpy and torch are imported when they run."""

from __future__ import annotations

import argparse


def _add_play(parser: argparse.ArgumentParser) -> None:
    from .player import add_arguments

    add_arguments(parser)


def _run_play(args) -> int:
    """Replay bags (or data set folders, in dataset.yaml's order) into the live graph as raw CDR.

    Messages are paced by their log times (divided by --rate) and sent only once the
    subscribers are matched (--wait-nodes, else one on each image topic, or on any topic of a
    bag without images), with the design's QoS per topic. Prints what it sent.
    """
    from .player import run_player

    return run_player(args, say=lambda line: print(line, flush=True))


def _add_demo(parser: argparse.ArgumentParser) -> None:
    from .demo import add_arguments

    add_arguments(parser)


def _run_demo(args) -> int:
    """The live system on bags/: player, VO node and learner node as separate processes.

    Localhost-only DDS on a random domain; the VO node starts from the shipped pretrained
    checkpoint and switches to each model the learner announces. At the end it prints, per
    apartment, the VO error before and after each lifelong update and the forgetting on the
    earlier apartments, and writes plots and a report into --out (default runs/demo).
    """
    from .demo import run_demo
    from .runner import sigterm_interrupts

    with sigterm_interrupts():  # its nodes run in sessions of their own: SIGTERM must stop them too
        return run_demo(args, say=lambda line: print(line, flush=True))


COMMANDS = {"play": (_add_play, _run_play), "demo": (_add_demo, _run_demo)}
