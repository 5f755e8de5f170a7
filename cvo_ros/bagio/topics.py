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

