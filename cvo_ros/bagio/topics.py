"""Default topic names of the cvo_ros ROS interface; every one is remappable."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topics:
    """Topic names a bag or a live graph uses; build one with keyword overrides to remap."""

    rgb: str = "rgb/image"
    rgb_compressed: str = "rgb/image/compressed"
    depth: str = "depth/image"
    depth_compressed: str = "depth/image/compressedDepth"
    camera_info: str = "rgb/camera_info"
    action: str = "action"
    pose: str = "ground_truth/pose"
    scene: str = "cvo/scene_change"
    collision: str = "sim/collision"
    displacement: str = "cvo/displacement"
    odom: str = "odom"
    model_updated: str = "cvo/model_updated"


def names_one_of(topic: str, names) -> bool:
    """Whether ``topic`` is one of ``names`` as spelt, or under a namespace (``/robot1/cvo/model_updated``
    for ``cvo/model_updated``), with or without leading slashes."""
    topic = topic.lstrip("/")
    return any(topic == n or topic.endswith("/" + n) for n in (n.lstrip("/") for n in names))
