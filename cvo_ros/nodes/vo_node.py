"""vo_node: learned visual odometry on a live RGB-D stream, with hot model updates.

Subscribes to the colour and depth images (raw or compressed), the intrinsics, the actions and
the scene changes; pairs frames with the shared ``FrameSync`` / ``Pairer``; estimates each pair
with the shared ``Estimator`` in an inference thread; publishes ``cvo/displacement``
(PoseWithCovarianceStamped, frame k in frame k-1) and ``odom`` (integrated), and
``/diagnostics``. On ``cvo/model_updated`` it loads the announced checkpoint in a background
thread and swaps it in between two pairs.

    vo_node --ros-args --params-file config/vo.yaml -p checkpoint:=model.pt
"""

from __future__ import annotations

import collections
import json
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import String

from .. import geometry
from ..types import Pair
from . import health as h
from .estimates import ModelSlot, covariance6, load_active
from .ingest import Ingest
from .params import VoParams, declare
from .qos import DIAGNOSTICS, LATCHED, STREAM
from .runner import run_node

NODE_NAME = "vo_node"


def _stamp_msg(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def default_checkpoint() -> str:
    from ..model import pretrained_path

    return str(pretrained_path())


class VoNode(Node):
    def __init__(self):
        super().__init__(NODE_NAME)
        self.params = p = declare(self, VoParams)
        self.health = h.Health(NODE_NAME)
        for key in ("frames", "pairs", "estimates", "pairs_dropped", "scene_changes", "model_updates"):
            self.health.count(key, 0)  # present in /diagnostics from the start
        self.ingest = Ingest(health=self.health, pair_all=p.pair_all, max_invalid_depth=p.max_invalid_depth,
                             log=self.get_logger().warning)
        path = p.checkpoint or default_checkpoint()
        self.slot = ModelSlot(load_active(path, version=0, threads=p.threads or None,
                                          covariance_scale=p.covariance_scale),
                              threads=p.threads or None, covariance_scale=p.covariance_scale, done=self._model_loaded)
        self._set_model_values()

        self.pub_disp = self.create_publisher(PoseWithCovarianceStamped, p.topics.displacement, STREAM)
        self.pub_odom = self.create_publisher(Odometry, p.topics.odom, STREAM)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS)

        # Creation order is the executor's order among messages ready at once: the scene and the
        # action of a step are handled before that step's images.
        t = p.topics
        self.create_subscription(String, t.scene, self.on_scene, STREAM)
        self.create_subscription(TwistStamped, t.action, self.on_action, STREAM)
        self.create_subscription(CameraInfo, t.camera_info, self.on_camera_info, LATCHED)
        if p.compressed:
            self.create_subscription(CompressedImage, t.depth_compressed, self.on_depth, STREAM)
            self.create_subscription(CompressedImage, t.rgb_compressed, self.on_rgb, STREAM)
        else:
            self.create_subscription(Image, t.depth, self.on_depth, STREAM)
            self.create_subscription(Image, t.rgb, self.on_rgb, STREAM)
        self.create_subscription(String, t.model_updated, self.on_model_updated, LATCHED)
        self.create_timer(p.diagnostics_period, self.publish_diagnostics)

        self.odom_pose = np.zeros(3)
        self.odom_var = np.zeros(3)
        self._queue: collections.deque = collections.deque()
        self._wake = threading.Condition()
        self._stop = False
        self._worker = threading.Thread(target=self._run_inference, name="vo-inference", daemon=True)
        self._worker.start()
        self.get_logger().info(f"estimating with {path} (model version 0); topics {t.rgb}, {t.depth}, {t.action}")

    # -- input (executor thread) --------------------------------------------------------------
    def _frames(self, frames) -> None:
        received = time.perf_counter()
        for pair in self.ingest.pairs(frames):
            self.health.count("pairs")
            with self._wake:
                if len(self._queue) >= self.params.max_queue:
                    self._queue.popleft()
                    self.health.count("pairs_dropped")
                self._queue.append((pair, received))
                self._wake.notify()
        if frames:
            self.health.count("frames", len(frames))

    def on_rgb(self, msg):
        self._frames(self.ingest.on_rgb(msg, topic=self.params.topics.rgb, compressed=self.params.compressed))

    def on_depth(self, msg):
        self._frames(self.ingest.on_depth(msg, topic=self.params.topics.depth, compressed=self.params.compressed))

    def on_camera_info(self, msg):
        self._frames(self.ingest.on_camera_info(msg, topic=self.params.topics.camera_info))

    def on_action(self, msg):
        self._frames(self.ingest.on_action(msg, topic=self.params.topics.action))

    def on_scene(self, msg):
        self._frames(self.ingest.on_scene(msg, topic=self.params.topics.scene))
        self.health.count("scene_changes")
        self.health.set("scene", self.ingest.scene or "")

    def on_model_updated(self, msg):
        try:
            info = json.loads(msg.data)
            version, path = int(info["version"]), str(info["path"])
        except (ValueError, KeyError, TypeError) as err:
            self.health.reject(h.BAD_MESSAGE)
            self.get_logger().warning(f"ignored a model update that does not parse: {err!r}: {msg.data[:200]!r}")
            return
        if self.slot.request(path, version=version):
            self.health.count("model_updates_requested")

    def _model_loaded(self, active, err, path):
        if err is not None:
            self.health.count("model_update_failures")
            self.get_logger().error(f"model update {path} failed, keeping version {self.slot.active.version}: {err}")
        else:
            self.health.count("model_updates")
            self._set_model_values()
            self.get_logger().info(f"switched to model version {active.version} ({active.path})")

    def _set_model_values(self):
        active = self.slot.active
        self.health.set("model_version", active.version)
        self.health.set("model_path", active.path)

    # -- inference (its own thread) -----------------------------------------------------------
    def _run_inference(self):
        while True:
            with self._wake:
                while not self._queue and not self._stop:
                    self._wake.wait(0.5)
                if self._stop:
                    return
                pair, received = self._queue.popleft()
            self._estimate(pair, received)

    def _estimate(self, pair: Pair, received: float) -> None:
        active = self.slot.active  # read once: this pair is computed wholly by this model
        try:
            d = np.asarray(active.estimator.estimate(pair.prev, pair.curr, pair.action), dtype=np.float64).reshape(3)
        except Exception as err:  # noqa: BLE001 - one bad pair must not stop the odometry
            self.health.count("pairs_dropped")
            self.get_logger().error(f"inference failed on the pair at stamp {pair.stamp}: {err!r}")
            return
        self.publish_estimate(pair, d, active)
        self.health.count("estimates")
        self.health.count(f"estimates_v{active.version}")
        self.health.latency(time.perf_counter() - received)

    def publish_estimate(self, pair: Pair, d: np.ndarray, active) -> None:
        p = self.params
        stamp = _stamp_msg(pair.curr.stamp)
        msg = PoseWithCovarianceStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = p.base_frame
        msg.pose.pose.position.x, msg.pose.pose.position.y = float(d[0]), float(d[1])
        q = geometry.yaw_to_quaternion(d[2])
        o = msg.pose.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in q)
        msg.pose.covariance = covariance6(active.variance)
        self.pub_disp.publish(msg)

        self.odom_pose = geometry.compose(self.odom_pose, d)
        self.odom_var = self.odom_var + active.variance  # random-walk growth; yaw coupling ignored
        odom = Odometry()
        odom.header.stamp = stamp
        odom.header.frame_id = p.odom_frame
        odom.child_frame_id = p.base_frame
        odom.pose.pose.position.x, odom.pose.pose.position.y = float(self.odom_pose[0]), float(self.odom_pose[1])
        q = geometry.yaw_to_quaternion(self.odom_pose[2])
        o = odom.pose.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in q)
        odom.pose.covariance = covariance6(self.odom_var)
        dt = (pair.curr.stamp - pair.prev.stamp) * 1e-9
        if dt > 0:
            odom.twist.twist.linear.x, odom.twist.twist.linear.y = float(d[0] / dt), float(d[1] / dt)
            odom.twist.twist.angular.z = float(d[2] / dt)
            odom.twist.covariance = covariance6(active.variance / dt**2)
        self.pub_odom.publish(odom)

    # -- diagnostics -----------------------------------------------------------------------------
    def publish_diagnostics(self):
        with self._wake:
            self.health.set("queue", len(self._queue))
        self.health.set("frames_incomplete", self.ingest.frames_dropped)
        self.pub_diag.publish(h.to_diagnostics(self.health, self.get_clock().now().to_msg()))

    def destroy_node(self):
        with self._wake:
            self._stop = True
            self._wake.notify_all()
        self._worker.join(timeout=5.0)
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(VoNode, name=NODE_NAME, doc=__doc__, params_cls=VoParams, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
