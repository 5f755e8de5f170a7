"""VO node latency and rate at 341 x 192: end to end over ROS against the estimate pipeline's parts.

Three figures, measured in one run so that load from other processes hits all of them:

1. in this process, on the frames of a shipped bag: the bare forward pass (batch 1, 1 thread,
   eval, inference_mode, traced as the node's Estimator runs it), the alignment (``hybrid``:
   pyramid of the new frame, alignments, verification, colour refinement) and the whole
   Estimator in ``--mode`` as the node runs it (``hybrid``: the motion prior's alignment on a
   second thread during the forward pass), back to back; then the whole Estimator again,
   paced at --hz as the node is: on an otherwise idle virtual machine the same work measures
   slower when the core sleeps between frames, and the node's own overhead is its latency
   less this paced figure; and the bare forward pass four ways (back to back, paced with the
   core sleeping, paced with the core kept busy, beside the alignment on another thread), which
   say how much of the paced figure is the machine's;
2. the VO node as its own process in ``--mode``, fed those frames live at --hz (default 30)
   by a publisher here: the end-to-end latency from publishing a frame's last message
   (rgb/image) to receiving its cvo/displacement, and the sustained estimate rate;
3. the same while a learner node (another process) trains on an apartment it saw before.

Goals: sustained --hz (every pair estimated, at the rate pairs came: an episode's first frame
pairs with nothing) with p95 latency <= forward + alignment + 5 ms (medians, in-process);
>= 15 Hz while the learner trains. DDS stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
random domain).

    .venv/bin/python bench/node_latency.py [--mode hybrid] [--seconds 10] [--hz 30] [--json FILE]
        [--param KEY:=VALUE ...] [--no-learner]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


# The VO node's timing windows in /diagnostics: a pair's latency (frame complete -> estimate
# published) and its stages.
STAGES = ("latency", "queue_wait", "estimate", "publish")


def _ms(values):
    v = np.asarray(values, dtype=np.float64) * 1e3
    if not v.size:
        return {"n": 0}
    return {"n": int(v.size), "mean": float(v.mean()), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def bag_frames(bag, limit: int = 150):
    """The first ``limit`` frames of a bag (decoded; actions and intrinsics with them)."""
    from cvo_ros.bagio import read_frames

    frames = []
    for f in read_frames(bag):
        frames.append(f)
        if len(frames) >= limit:
            break
    return frames


def pipeline_timings(checkpoint, frames, mode, hz):
    """The bare forward, the alignment and the whole estimate back to back, and the whole
    estimate again paced at ``hz`` (the node's cadence), in this process."""
    from concurrent.futures import ThreadPoolExecutor

    import torch

    from cvo_ros.model import Estimator

    torch.set_num_threads(1)
    pool = ThreadPoolExecutor(1) if mode == "hybrid" else None
    est = Estimator.from_checkpoint(checkpoint, mode=mode)
    est.warm_up()  # as the node does: the forward below is then the one the node runs (traced)
    hybrid = Estimator(est.model, est.meta, mode="hybrid")
    pairs = [(a, b) for a, b in zip(frames, frames[1:]) if b.action is not None]
    x = torch.rand(1, 8, est.height, est.width)
    act = torch.ones(1, dtype=torch.long)
    bare, align, whole = [], [], []
    with torch.inference_mode():
        for _ in range(5):
            est.forward(x, act)
        for prev, curr in pairs:
            t = time.perf_counter()
            est.forward(x, act)
            bare.append(time.perf_counter() - t)
            net = hybrid.predict(prev, curr, curr.action)
            p = hybrid.pyramid(prev)
            t = time.perf_counter()
            # The alignment stage: the new frame's pyramid, the alignments, the colour refinement.
            hybrid.refine(net, curr.action, p, hybrid.pyramid_stored(_mm(curr.depth), curr.intrinsics),
                          photos=hybrid.photos(prev, curr))
            align.append(time.perf_counter() - t)
            t = time.perf_counter()
            est.estimate(prev, curr, curr.action, pool=pool)
            whole.append(time.perf_counter() - t)
        paced = []
        start = time.perf_counter()
        for k, (prev, curr) in enumerate(pairs):
            wait = start + k / hz - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            t = time.perf_counter()
            est.estimate(prev, curr, curr.action, pool=pool)
            paced.append(time.perf_counter() - t)
        machine = machine_probes(est, hybrid, pairs, x, act, hz)
    if pool is not None:
        pool.shutdown()
    return _ms(bare), _ms(align), _ms(whole), _ms(paced), machine


def machine_probes(est, hybrid, pairs, x, act, hz):
    """The bare forward pass four ways, to tell the machine's part in the paced figures from the
    pipeline's: back to back; paced at ``hz`` with the core sleeping between passes, as the
    node's does; paced with the core kept busy until each pass is due; and back to back while
    another thread runs the alignment, as the node's second thread does during the forward."""
    def forward_times(n, hz=None, busy=False):
        out = []
        start = time.perf_counter()
        for k in range(n):
            due = start + k / hz if hz else 0.0
            if busy:
                while time.perf_counter() < due:
                    pass
            elif due - time.perf_counter() > 0:
                time.sleep(due - time.perf_counter())
            t = time.perf_counter()
            est.forward(x, act)
            out.append(time.perf_counter() - t)
        return _ms(out)

    def align_loop(stop):
        while not stop.is_set():
            for prev, curr in pairs[:20]:
                if stop.is_set():
                    return
                hybrid.refine(None, curr.action, hybrid.pyramid(prev), hybrid.pyramid(curr),
                              photos=hybrid.photos(prev, curr))

    n = len(pairs)
    probes = {"back_to_back": forward_times(n), "paced_sleeping": forward_times(n, hz),
              "paced_busy": forward_times(n, hz, busy=True)}
    stop = threading.Event()
    other = threading.Thread(target=align_loop, args=(stop,), daemon=True)
    other.start()
    try:
        time.sleep(0.05)
        probes["beside_alignment"] = forward_times(n)
    finally:
        stop.set()
        other.join()
    return probes


def _mm(depth):
    from cvo_ros.types import metres_to_millimetres

    return metres_to_millimetres(depth)


class Feeder:
    """Publishes synthetic frames at a fixed rate and times their estimates."""

    def __init__(self, frames, hz):
        import rclpy
        from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TwistStamped
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import CameraInfo, Image
        from std_msgs.msg import Bool, String

        from cvo_ros.nodes.qos import LATCHED, STREAM

        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)  # not this script's own arguments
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
        from diagnostic_msgs.msg import DiagnosticArray

        from cvo_ros.nodes.qos import DIAGNOSTICS

        self.diagnostics: dict[str, dict[str, str]] = {}   # node name -> its latest key/values
        n.create_subscription(DiagnosticArray, "/diagnostics", self._diagnostics, DIAGNOSTICS)
        self.height, self.width = frames[0].depth.shape
        self.period = 1.0 / hz
        self.frames = frames
        self.images = [(np.ascontiguousarray(f.rgb).tobytes(), np.ascontiguousarray(f.depth, np.float32).tobytes())
                       for f in frames]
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

    def _diagnostics(self, msg):
        with self.lock:
            for status in msg.status:
                self.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}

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
        stamps, paired = [], []
        for k in range(n):
            due = start + k * self.period
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            self.stamp += period_ns
            s = self.stamp
            frame = self.frames[k % len(self.frames)]
            if k and frame.action is not None:   # the bag's own actions; its first frame starts an episode
                a = self.TwistStamped()
                a.header.stamp = t(s - period_ns // 2)
                a.twist.linear.x, a.twist.angular.z = frame.action.command()
                self.pub["action"].publish(a)
            K = frame.intrinsics
            info = self.CameraInfo(width=self.width, height=self.height, k=[K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1])
            info.header.stamp = t(s)
            self.pub["info"].publish(info)
            pose = self.PoseStamped()
            pose.header.stamp = t(s)
            pose.header.frame_id = "map"
            x, y, yaw = frame.pose if frame.pose is not None else (0.0, 0.0, 0.0)
            pose.pose.position.x, pose.pose.position.y = float(x), float(y)
            pose.pose.orientation.z, pose.pose.orientation.w = float(np.sin(yaw / 2)), float(np.cos(yaw / 2))
            self.pub["pose"].publish(pose)
            self.pub["collision"].publish(self.Bool(data=False))
            rgb, depth = self.images[k % len(self.images)]
            if k and frame.action is not None:
                paired.append(s)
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
        time.sleep(1.5)  # the last estimates, and a /diagnostics message after them
        with self.lock:
            vo = self.diagnostics.get("vo_node", {})
            inside = {stage: {s: float(vo.get(f"{stage}_{s}_ms", "nan")) for s in ("mean", "p95")} for stage in STAGES}
            lat = [self.got[s] - self.sent[s] for s in paired if s in self.got]
            arrived = [self.got[s] for s in paired if s in self.got]
        pairs = len(paired)
        span = (max(arrived) - self.sent[paired[0]]) if arrived else float("nan")
        # An episode's first frame pairs with nothing: pairs come slower than frames.
        return {"frames": len(stamps), "pairs": pairs, "estimates": len(lat), "publish_hz": len(stamps) / (end - start),
                "pair_hz": pairs / (end - start), "estimate_hz": len(lat) / span if arrived else 0.0,
                "latency_ms": _ms(lat), "in_node_ms": inside}

    def close(self):
        import rclpy

        rclpy.try_shutdown(context=self.context)
        # Join the spinning thread before the interpreter exits: a C++ thread torn down while
        # it still waits in the executor aborts the process ("terminate called ...").
        self.thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()


def _verdict(ok) -> str:
    return "not measured" if ok is None else "met" if ok else "NOT met"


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
    ap.add_argument("--mode", default="hybrid", choices=("learned", "hybrid", "geometric"))
    ap.add_argument("--bag", default=str(REPO / "bags" / "apt_000_s2026"), help="frames to stream (341 x 192)")
    ap.add_argument("--hz", type=float, default=30.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--json", default=None)
    ap.add_argument("--param", action="append", default=[], metavar="KEY:=VALUE",
                    help="a further VO node parameter (repeatable), e.g. switch_interval:=0.005")
    ap.add_argument("--no-learner", action="store_true", help="skip the run beside a training learner")
    args = ap.parse_args()
    extra = dict(item.split(":=", 1) for item in args.param)

    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(random.randint(100, 199)),
                      RMW_IMPLEMENTATION=os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"))
    env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    tmp = Path(tempfile.mkdtemp(prefix="cvo_node_latency_"))
    from cvo_ros.model import pretrained_path

    checkpoint = args.checkpoint or str(pretrained_path())
    frames = bag_frames(args.bag)
    bare, align, whole, paced, machine = pipeline_timings(checkpoint, frames, args.mode, args.hz)
    print(f"in-process, 1 thread, {bare['n']} pairs of {args.bag}: forward {bare['median']:.1f} ms median / "
          f"{bare['p95']:.1f} p95; alignment {align['median']:.1f} / {align['p95']:.1f} ms; "
          f"the {args.mode} Estimator {whole['median']:.1f} / {whole['p95']:.1f} ms back to back, "
          f"{paced['median']:.1f} / {paced['p95']:.1f} ms paced at {args.hz:g} Hz")
    m = {k: f"{v['median']:.1f} / {v['p95']:.1f}" for k, v in machine.items()}
    print(f"the machine, the bare forward (median / p95 ms): {m['back_to_back']} back to back, "
          f"{m['paced_sleeping']} paced at {args.hz:g} Hz sleeping between passes (as the node does), "
          f"{m['paced_busy']} paced with the core kept busy until each is due, {m['beside_alignment']} back to "
          f"back beside the alignment on another thread (as during the node's forward pass)")

    feeder = Feeder(frames, args.hz)
    vo = _spawn("cvo_ros.nodes.vo_node", {"checkpoint": checkpoint, "threads": 1, "mode": args.mode,
                                           "images": "raw", **extra}, env, tmp / "vo.log")
    learner = None
    results = {"checkpoint": checkpoint, "mode": args.mode, "bag": args.bag, "hz": args.hz,
               "forward_ms": bare, "alignment_ms": align, "estimate_ms": whole, "estimate_paced_ms": paced,
               "forward_machine_ms": machine}
    try:
        if not feeder.wait_for(1):
            raise RuntimeError("the VO node did not subscribe within 60 s")
        time.sleep(1.0)
        feeder.stream(1.0, "warmup")
        alone = feeder.stream(args.seconds, "bench_a")
        results["vo_alone"] = alone
        if not args.no_learner:
            learner = _spawn("cvo_ros.nodes.learner_node", {"checkpoint": checkpoint, "state_dir": tmp / "learner",
                                                            "train.epochs": 100, "train.patience": 100,
                                                            "train.threads": 1}, env,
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

    fwd = bare["median"] + (align["median"] if args.mode != "learned" else 0.0)
    goal = fwd + 5.0
    a, b = results["vo_alone"], results.get("vo_while_training")
    print(f"VO node alone at {a['publish_hz']:.1f} Hz published ({a['pair_hz']:.1f} Hz of pairs): {a['estimates']}/"
          f"{a['pairs']} pairs estimated, {a['estimate_hz']:.1f} Hz sustained; latency median {a['latency_ms'].get('median', float('nan')):.1f} ms, "
          f"p95 {a['latency_ms'].get('p95', float('nan')):.1f} ms (goal p95 <= {goal:.1f} ms = forward + alignment "
          f"{fwd:.1f} + 5)")
    lat = a["latency_ms"]
    if lat.get("n"):
        print(f"the node's own overhead (its latency less the same Estimator's time paced at {args.hz:g} Hz in this "
              f"process): median {lat['median'] - paced['median']:.1f} ms, p95 {lat['p95'] - paced['p95']:.1f} ms")
        results["node_overhead_ms"] = {"median": lat["median"] - paced["median"], "p95": lat["p95"] - paced["p95"]}
        inside = a["in_node_ms"]
        stages = ", ".join(f"{k.replace('_', ' ')} {v['mean']:.1f} / {v['p95']:.1f}" for k, v in inside.items())
        print(f"inside the node (its /diagnostics over its last 300 pairs, mean / p95 ms): {stages}; the rest of the "
              f"mean, {lat['mean'] - inside['latency']['mean']:.1f} ms, is DDS both ways, the image messages' "
              f"conversion and checks, and the executor's other messages")
    if b is not None:
        print(f"VO node while the learner trains: {b['estimates']}/{b['pairs']} pairs, {b['estimate_hz']:.1f} Hz; "
              f"latency median {b['latency_ms'].get('median', float('nan')):.1f} ms, p95 "
              f"{b['latency_ms'].get('p95', float('nan')):.1f} ms (goal >= 15 Hz; learner trained throughout: "
              f"{results['learner_trained_throughout']})")
    results["goal_p95_ms"] = goal
    results["sustains_rate"] = bool(a["estimates"] == a["pairs"] and a["estimate_hz"] >= 0.97 * a["pair_hz"])
    results["meets_latency_goal"] = bool(a["latency_ms"].get("p95", 1e9) <= goal and results["sustains_rate"])
    results["meets_training_goal"] = None if b is None else bool(b["estimate_hz"] >= 15.0)
    print(f"goals: {args.hz:g} Hz {'met' if results['sustains_rate'] else 'NOT met'} (every pair, as fast as they came); "
          f"p95 + rate {'met' if results['meets_latency_goal'] else 'NOT met'}; "
          f">= 15 Hz while training {_verdict(results['meets_training_goal'])} (timings under load "
          f"from other processes are noisy)")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
