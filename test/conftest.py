"""Shared fixtures. Every test that touches ROS uses ``ros_env``: DDS stays on loopback."""

from __future__ import annotations

import os
import random

import pytest

# Set before anything imports rclpy, so that even a test that forgets the fixture stays local.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(100, 199)))
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture
def ros_env(monkeypatch):
    """Environment for a ROS test: localhost-only discovery and a domain id of its own.

    Returns the environment dict to hand to spawned node processes.
    """
    domain = str(random.randint(100, 199))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", domain)
    monkeypatch.setenv("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    return dict(os.environ)
