"""VO node latency and rate at 341 x 192: end to end over ROS against the bare forward pass.

Three figures, measured in one run so that load from other processes hits all of them:

1. the bare forward pass (batch 1, 1 thread, eval, inference_mode) and the Estimator pipeline
   (preprocess + pack + forward) on the same checkpoint, in this process;
2. the VO node as its own process, fed live at --hz (default 30) by a publisher here: the
   end-to-end latency from publishing a frame's last message (rgb/image) to receiving its
   cvo/displacement, and the sustained estimate rate;
3. the same while a learner node (another process) trains on an apartment it saw before.

Goal (issue 6): sustained --hz with p95 latency <= 1.25 x forward + 5 ms; >= 15 Hz while the
learner trains. DDS stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, random domain).

    .venv/bin/python bench/node_latency.py [--seconds 10] [--hz 30] [--checkpoint PATH] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _ms(values):
    v = np.asarray(values, dtype=np.float64) * 1e3
    if not v.size:
        return {"n": 0}
    return {"n": int(v.size), "mean": float(v.mean()), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def forward_timings(checkpoint, width, height, iters=60):
    import torch

    from cvo_ros.model import Estimator, load_checkpoint
    from cvo_ros.types import Action, Frame

    torch.set_num_threads(1)
    model, meta = load_checkpoint(checkpoint)
    est = Estimator(model, meta, threads=1)
    rng = np.random.default_rng(0)
    frames = [Frame(stamp=i, rgb=rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
                    depth=rng.uniform(0.3, 8, (height, width)).astype(np.float32)) for i in range(iters + 1)]
    x = torch.rand(1, 8, est.height, est.width)  # the packed pair; the action plane is built inside
    act = torch.ones(1, dtype=torch.long)
    bare, pipe = [], []
    with torch.inference_mode():
        for _ in range(5):
            model(x, act)
        for i in range(iters):
            t = time.perf_counter()
            model(x, act)
            bare.append(time.perf_counter() - t)
            t = time.perf_counter()
            est.estimate(frames[i], frames[i + 1], Action.FORWARD)
            pipe.append(time.perf_counter() - t)
    return _ms(bare), _ms(pipe)


class Feeder:
    """Publishes synthetic frames at a fixed rate and times their estimates."""

    def __init__(self, width, height, hz):
        import rclpy
        from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TwistStamped
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import CameraInfo, Image
        from std_msgs.msg import Bool, String

        from cvo_ros.nodes.qos import LATCHED, STREAM

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("bench_feeder", context=self.context)
        n = self.node
        self.pub = {
            "scene": n.create_publisher(String, "cvo/scene_change", STREAM),
            "action": n.create_publisher(TwistStamped, "action", STREAM),
            "info": n.create_publisher(CameraInfo, "rgb/camera_info", LATCHED),
            "pose": n.create_publisher(PoseStamped, "ground_truth/pose", STREAM),
            "collision": n.create_publisher(Bool, "sim/collision", STREAM),
            "depth": n.create_publisher(Image, "depth/image", STREAM),
            "rgb": n.create_publisher(Image, "rgb/image", STREAM),
        }
        self.sent: dict[int, float] = {}
        self.got: dict[int, float] = {}
        self.lock = threading.Lock()
        n.create_subscription(PoseWithCovarianceStamped, "cvo/displacement", self._got, STREAM)
        self.width, self.height, self.period = width, height, 1.0 / hz
        rng = np.random.default_rng(1)
        self.images = [(rng.integers(0, 256, (height, width, 3), dtype=np.uint8).tobytes(),
                        rng.uniform(0.3, 8, (height, width)).astype(np.float32).tobytes()) for _ in range(16)]
        self.Image, self.TwistStamped, self.PoseStamped, self.Bool, self.String, self.CameraInfo = (
            Image, TwistStamped, PoseStamped, Bool, String, CameraInfo)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self.stamp = 10**9

    def _spin(self):
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down
                return

    def _got(self, msg):
        now = time.perf_counter()
        with self.lock:
            self.got[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = now

    def wait_for(self, subscribers: int, timeout=60.0) -> bool:
        """Until ``subscribers`` subscriptions match the image topics."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if min(self.pub["rgb"].get_subscription_count(), self.pub["depth"].get_subscription_count()) >= subscribers:
                return True
            time.sleep(0.1)
        return False

    def stream(self, seconds, scene):
        from builtin_interfaces.msg import Time

        def t(ns):
            return Time(sec=ns // 10**9, nanosec=ns % 10**9)

        self.pub["scene"].publish(self.String(data=scene))
        time.sleep(0.2)
        start = time.perf_counter()
        n = int(seconds / self.period)
        period_ns = int(self.period * 1e9)
        stamps = []
        for k in range(n):
            due = start + k * self.period
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            self.stamp += period_ns
            s = self.stamp
            if k:
                a = self.TwistStamped()
                a.header.stamp = t(s - period_ns // 2)
                a.twist.linear.x = 0.25
                self.pub["action"].publish(a)
            info = self.CameraInfo(width=self.width, height=self.height, k=[200.0, 0, self.width / 2, 0, 200.0,
                                                                            self.height / 2, 0, 0, 1])
            info.header.stamp = t(s)
            self.pub["info"].publish(info)
            pose = self.PoseStamped()
            pose.header.stamp = t(s)
            pose.header.frame_id = "map"
            pose.pose.position.x = 0.25 * k
            pose.pose.orientation.w = 1.0
            self.pub["pose"].publish(pose)
            self.pub["collision"].publish(self.Bool(data=False))
            rgb, depth = self.images[k % len(self.images)]
            d = self.Image(height=self.height, width=self.width, encoding="32FC1", step=self.width * 4, data=depth)
            d.header.stamp = t(s)
            self.pub["depth"].publish(d)
            c = self.Image(height=self.height, width=self.width, encoding="rgb8", step=self.width * 3, data=rgb)
            c.header.stamp = t(s)
            sent = time.perf_counter()
            self.pub["rgb"].publish(c)
            with self.lock:
                self.sent[s] = sent
            stamps.append(s)
        end = time.perf_counter()
        time.sleep(1.0)  # the last estimates
        with self.lock:
            lat = [self.got[s] - self.sent[s] for s in stamps[1:] if s in self.got]
            arrived = [self.got[s] for s in stamps[1:] if s in self.got]
        pairs = len(stamps) - 1
        span = (max(arrived) - self.sent[stamps[1]]) if arrived else float("nan")
        return {"frames": len(stamps), "pairs": pairs, "estimates": len(lat), "publish_hz": len(stamps) / (end - start),
                "estimate_hz": len(lat) / span if arrived else 0.0, "latency_ms": _ms(lat)}

    def close(self):
        import rclpy

        rclpy.try_shutdown(context=self.context)
        # Join the spinning thread before the interpreter exits: a C++ thread torn down while
        # it still waits in the executor aborts the process ("terminate called ...").
        self.thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()


def _spawn(module, params, env, log):
    cmd = [sys.executable, "-m", module, "--ros-args"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={v}"]
    return subprocess.Popen(cmd, env=env, cwd=REPO, stdout=open(log, "wb"), stderr=subprocess.STDOUT,
                            start_new_session=True)


def _stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="", help="default: the shipped pretrained one, else a random model")
    ap.add_argument("--width", type=int, default=341)
    ap.add_argument("--height", type=int, default=192)
    ap.add_argument("--hz", type=float, default=30.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(random.randint(100, 199)),
                      RMW_IMPLEMENTATION=os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"))
    env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    tmp = Path(tempfile.mkdtemp(prefix="cvo_node_latency_"))
    checkpoint = args.checkpoint
    if not checkpoint:
        from cvo_ros.errors import CheckpointError
        from cvo_ros.model import pretrained_path

        try:
            checkpoint = str(pretrained_path())
        except CheckpointError:
            import torch

            from cvo_ros.model import build_model, save_checkpoint

            torch.manual_seed(0)
            checkpoint = str(save_checkpoint(tmp / "random.pt", build_model(args.width, args.height)))
            print(f"no shipped checkpoint: a random {args.width}x{args.height} model stands in")
    bare, pipe = forward_timings(checkpoint, args.width, args.height)
    print(f"forward (batch 1, 1 thread): bare {bare['median']:.1f} ms median / {bare['p95']:.1f} p95; "
          f"Estimator pipeline {pipe['median']:.1f} / {pipe['p95']:.1f} ms")

    feeder = Feeder(args.width, args.height, args.hz)
    vo = _spawn("cvo_ros.nodes.vo_node", {"checkpoint": checkpoint, "threads": 1}, env, tmp / "vo.log")
    learner = None
    results = {"checkpoint": checkpoint, "width": args.width, "height": args.height, "hz": args.hz,
               "forward_ms": bare, "pipeline_ms": pipe}
    try:
        if not feeder.wait_for(1):
            raise RuntimeError("the VO node did not subscribe within 60 s")
        time.sleep(1.0)
        feeder.stream(1.0, "warmup")
        alone = feeder.stream(args.seconds, "bench_a")
        results["vo_alone"] = alone
        learner = _spawn("cvo_ros.nodes.learner_node", {"checkpoint": checkpoint, "state_dir": tmp / "learner",
                                                        "epochs": 100, "patience": 100, "threads": 1}, env,
                         tmp / "learner.log")
        if not feeder.wait_for(2):
            raise RuntimeError("the learner node did not subscribe within 60 s")
        time.sleep(1.0)
        feeder.stream(4.0, "learn_me")               # the learner stores an apartment ...
        training = feeder.stream(args.seconds, "bench_b")  # ... and trains on it while this one streams
        log = (tmp / "learner.log").read_text()
        results["vo_while_training"] = training
        # The learner logs "model version 1 learned" when done: absent, it trained through the whole stream.
        results["learner_trained_throughout"] = "model version 1 learned" not in log
    finally:
        _stop(vo)
        if learner is not None:
            _stop(learner)
        feeder.close()

    fwd = bare["median"]
    goal = 1.25 * fwd + 5.0
    a, b = results["vo_alone"], results["vo_while_training"]
    print(f"VO node alone at {a['publish_hz']:.1f} Hz published: {a['estimates']}/{a['pairs']} pairs estimated, "
          f"{a['estimate_hz']:.1f} Hz sustained; latency median {a['latency_ms'].get('median', float('nan')):.1f} ms, "
          f"p95 {a['latency_ms'].get('p95', float('nan')):.1f} ms (goal p95 <= {goal:.1f} ms = 1.25 x {fwd:.1f} + 5)")
    print(f"VO node while the learner trains: {b['estimates']}/{b['pairs']} pairs, {b['estimate_hz']:.1f} Hz; "
          f"latency median {b['latency_ms'].get('median', float('nan')):.1f} ms, p95 "
          f"{b['latency_ms'].get('p95', float('nan')):.1f} ms (goal >= 15 Hz; learner trained throughout: "
          f"{results['learner_trained_throughout']})")
    results["goal_p95_ms"] = goal
    results["meets_latency_goal"] = bool(a["latency_ms"].get("p95", 1e9) <= goal and a["estimate_hz"] >= 0.97 * args.hz)
    results["meets_training_goal"] = bool(b["estimate_hz"] >= 15.0)
    print(f"goals: 30 Hz + p95 {'met' if results['meets_latency_goal'] else 'NOT met'}; "
          f">= 15 Hz while training {'met' if results['meets_training_goal'] else 'NOT met'} (timings under load "
          f"from other processes are noisy)")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
