"""Helpers of the node tests: tiny bags and checkpoints, node processes, a listening node."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from cvo_ros import geometry
from cvo_ros.bagio import BagWriter, write_frame, write_scene
from cvo_ros.types import Action, Intrinsics

W, H = 64, 48
ROOM_SIZE = (160, 120)
PERIOD = 100_000_000  # 10 Hz frames
REPO = Path(__file__).resolve().parents[2]
# The topics a test streams into the nodes, with their types (for Listener.connect).
STREAM_TOPICS = {"rgb/image": "sensor_msgs/msg/Image", "depth/image": "sensor_msgs/msg/Image",
                 "rgb/image/compressed": "sensor_msgs/msg/CompressedImage",
                 "depth/image/compressedDepth": "sensor_msgs/msg/CompressedImage",
                 "rgb/camera_info": "sensor_msgs/msg/CameraInfo", "action": "geometry_msgs/msg/TwistStamped",
                 "cvo/scene_change": "std_msgs/msg/String", "cvo/model_updated": "std_msgs/msg/String"}


def write_bag(path, *, scene: str, episodes=(6, 5), seed: int = 0, t0: int = 1_000_000_000,
              compressed: bool = False, extra=None, room: bool = False, blank=(), poses: bool = True) -> Path:
    """A simulator-layout bag: ``episodes`` lists frames per episode; textured noise images.

    ``room``: the depth is that of a walled room with a box (``scenes.room_depth``), seen along
    a walk that stays inside it, so that the frames align; ``blank``: frame numbers whose depth
    is all invalid; ``poses`` False: no ground_truth/pose at all. ``extra(writer, k, stamp)`` may
    write more messages after frame k (bad inputs).
    """
    from scenes import room_depth

    rng = np.random.default_rng(seed)
    w, h = ROOM_SIZE if room else (W, H)   # the alignment needs more pixels than the tiny network
    intr = Intrinsics.from_hfov(w, h, 70.0)
    pose = np.array([-1.0, -0.4, 0.3]) if room else np.zeros(3)
    stamp = t0
    k = 0
    with BagWriter(path) as writer:
        write_scene(writer, scene, stamp_ns=stamp - PERIOD // 2)
        for n in episodes:
            for i in range(n):
                action = None if i == 0 else Action(int(rng.integers(1, 4)))
                if action is not None:
                    lin, ang = action.command()
                    ahead = geometry.compose(pose, [0.6, 0.0, 0.0])
                    if room and action == Action.FORWARD and (abs(ahead[0]) > 2.2 or abs(ahead[1]) > 1.3):
                        action, (lin, ang) = Action.LEFT, Action.LEFT.command()   # turn away from the wall
                    pose = geometry.compose(pose, [lin + rng.normal(0, 0.01), rng.normal(0, 0.01), ang + rng.normal(0, 0.02)])
                rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
                depth = rng.uniform(0.5, 5.0, (h, w)).astype(np.float32)
                if room:
                    depth = room_depth(pose, intrinsics=intr)
                if k in blank:
                    depth = np.full((h, w), np.nan, np.float32)
                write_frame(writer, stamp_ns=stamp, rgb=rgb, depth_m=depth, period_ns=PERIOD, action=action,
                            intrinsics=intr, pose=pose.copy() if poses else None, collision=bool(rng.random() < 0.1),
                            compressed=compressed)
                if extra is not None:
                    extra(writer, k, stamp)
                stamp += PERIOD
                k += 1
            stamp += 10 * PERIOD  # episodes are separated by a time gap and no action
    return Path(path)


def tiny_checkpoint(path, *, seed: int = 0, rmse=(0.02, 0.03, 0.04), calibrated: bool = False) -> Path:
    """A small random network; ``calibrated``: with the calibration of a LoCoBot-like robot
    (each action's mean step and spread; the network uninformative), so that it can align."""
    import torch

    from cvo_ros.model import build_model, save_checkpoint
    from cvo_ros.model.calibration import Calibration

    torch.manual_seed(seed)
    model = build_model(W, H)
    with torch.no_grad():  # an untrained head outputs ~0 for everything: make estimates differ per pair
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.02)
    meta = {"val_rmse": list(rmse), "val_mae": list(rmse), "version": 0}
    if calibrated:
        mean = np.zeros((4, 3))
        mean[Action.FORWARD], mean[Action.LEFT], mean[Action.RIGHT] = (0.25, 0, 0), (0, 0, 0.52), (0, 0, -0.52)
        spread = np.full((4, 3), np.inf)
        spread[1:] = (0.03, 0.03, 0.05)
        meta["calibration"] = Calibration(np.full((4, 3), np.inf), mean, spread, np.ones(3), 0, "test").to_meta()
    return save_checkpoint(path, model, meta=meta)


def node_command(module: str, params: dict) -> list[str]:
    cmd = [sys.executable, "-m", module, "--ros-args"]
    for k, v in params.items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        cmd += ["-p", f"{k}:={v}"]
    return cmd


def spawn(cmd, env, log: Path) -> subprocess.Popen:
    out = open(log, "ab")
    env = dict(env, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    return subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, cwd=REPO, start_new_session=True)


def stop(proc: subprocess.Popen, *, sig=signal.SIGINT, timeout: float = 10.0) -> int:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
    return proc.returncode


def play(bags, env, log: Path, *, wait_nodes=(), rate: float = 1.0, timeout: float = 120.0) -> str:
    cmd = [sys.executable, "-m", "cvo_ros.nodes.player", *map(str, bags), "--rate", str(rate),
           "--wait-timeout", "30"]
    if wait_nodes:
        cmd += ["--wait-nodes", *wait_nodes]
    res = subprocess.run(cmd, env=dict(env, PYTHONUNBUFFERED="1"), cwd=REPO, capture_output=True, text=True,
                         timeout=timeout)
    Path(log).write_text(res.stdout + res.stderr)
    assert res.returncode == 0, res.stdout + res.stderr
    return res.stdout


class Listener:
    """A node in the test process recording displacements, diagnostics and model updates."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseWithCovarianceStamped
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import String

        from cvo_ros.nodes.qos import DIAGNOSTICS, LATCHED, STREAM

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("test_listener", context=self.context)
        self.displacements, self.odom, self.updates = [], [], []
        self.diagnostics: dict[str, dict] = {}
        self.lock = threading.Lock()
        self.node.create_subscription(PoseWithCovarianceStamped, "cvo/displacement", self._disp, STREAM)
        self.node.create_subscription(Odometry, "odom", lambda m: self.odom.append(m), STREAM)
        self.node.create_subscription(String, "cvo/model_updated", self._update, LATCHED)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, DIAGNOSTICS)
        self.scene_pub = self.node.create_publisher(String, "cvo/scene_change", STREAM)
        self._pubs: dict = {}
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def write(self, topic: str, msg, _log_time: int = 0) -> None:
        """Publish a rosbags message (any builder of cvo_ros.bagio.convert) or raw CDR bytes.

        The signature of ``BagWriter.write``, so that ``write_frame`` streams live into the graph.
        """
        from cvo_ros.bagio import convert

        typename, data = (msg if isinstance(msg, tuple) else (msg.__msgtype__, None))
        if data is None:
            data = convert.typestore().serialize_cdr(msg, typename)
        self._publisher(topic, typename).publish(bytes(data))

    def _publisher(self, topic: str, typename: str):
        from cvo_ros.nodes.player import message_class
        from cvo_ros.nodes.qos import profile_for

        if topic not in self._pubs:
            self._pubs[topic] = self.node.create_publisher(message_class(typename), topic, profile_for(topic, typename))
        return self._pubs[topic]

    def connect(self, topics: dict[str, str], procs=(), timeout: float = 30.0) -> None:
        """Publishers for ``{topic: typename}``, once each has a subscriber (nothing sent is lost)."""
        pubs = [self._publisher(t, typename) for t, typename in topics.items()]
        self.wait(lambda: all(p.get_subscription_count() > 0 for p in pubs), timeout, f"subscribers of {list(topics)}",
                  procs)


    def _spin(self):
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - shutting down
                return

    def _update(self, msg):
        try:
            self.updates.append(json.loads(msg.data))
        except ValueError:  # the tests send malformed announcements too
            self.updates.append({"unreadable": msg.data})

    def _disp(self, msg):
        from cvo_ros.geometry import quaternion_to_yaw

        q = msg.pose.pose.orientation
        d = (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
             np.array([msg.pose.pose.position.x, msg.pose.pose.position.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)]),
             np.array(msg.pose.covariance))
        with self.lock:
            self.displacements.append(d)

    def _diag(self, msg):
        for status in msg.status:
            with self.lock:
                self.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}

    def wait(self, predicate, timeout: float, what: str, procs=()):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return
            for p in procs:
                assert p.poll() is None, f"a node died while waiting for {what} (rc {p.returncode})"
            time.sleep(0.1)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}; diagnostics {self.diagnostics}")

    def close(self):
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(2)
