"""The VO node stops cleanly, every time, with an inference and a model load in flight."""

from __future__ import annotations

import json
import signal
import time

import numpy as np
import torch

from cvo_ros.bagio import convert, write_frame
from cvo_ros.nodes.announce import file_sha256
from cvo_ros.types import Action, Intrinsics
from graph_tools import PERIOD, STREAM_TOPICS, H, Listener, W, node_command, spawn, stop, tiny_checkpoint

torch.set_num_threads(1)

CYCLES = 8
RAW = ("rgb/image", "depth/image", "rgb/camera_info", "action", "cvo/model_updated")  # what this test sends


def test_stop_under_load_with_updates_in_flight_exits_0_every_time(tmp_path, ros_env):
    """Frames stream in and a new model version is announced every third frame, up to the very
    stop signal (SIGINT or SIGTERM, in turn): the inference thread is busy and a load is under
    way when it comes. Each cycle must exit 0 (it aborted with -6 when the context went down
    under the threads' feet)."""
    models = tmp_path / "models"
    ckpts = [tiny_checkpoint(models / f"m{i}.pt", seed=i) for i in range(2)]
    digests = [file_sha256(c) for c in ckpts]
    intr = Intrinsics.from_hfov(W, H, 70.0)
    rng = np.random.default_rng(0)
    listener = Listener()
    version, rcs, seen = 0, [], []
    try:
        for cycle in range(CYCLES):
            log = tmp_path / f"vo{cycle}.log"
            vo = spawn(node_command("cvo_ros.nodes.vo_node", {"checkpoint": ckpts[0], "model_dir": models,
                                                              "diagnostics_period": 0.2}), ros_env, log)
            listener.diagnostics.pop("vo_node", None)
            listener.wait(lambda: "vo_node" in listener.diagnostics, 60, "the VO node to start", [vo])
            listener.connect({t: STREAM_TOPICS[t] for t in RAW}, [vo])
            stamp, k = 10**9 + cycle * 10**11, 0

            def busy():
                diag = listener.diagnostics["vo_node"]
                return int(diag["estimates"]) >= 5 and int(diag["model_updates"]) >= 1

            def step():
                nonlocal stamp, k, version
                rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
                depth = rng.uniform(0.5, 5.0, (H, W)).astype(np.float32)
                write_frame(listener, stamp_ns=stamp, rgb=rgb, depth_m=depth, period_ns=PERIOD,
                            action=Action.FORWARD if k else None, intrinsics=intr)
                if k % 3 == 0:
                    version += 1
                    i = version % 2
                    listener.write("cvo/model_updated", convert.string_msg(json.dumps(
                        {"version": version, "path": str(ckpts[i]), "sha256": digests[i]})))
                stamp, k = stamp + PERIOD, k + 1

            while not busy():
                assert vo.poll() is None, log.read_text()
                step()
                time.sleep(0.03)
            for _ in range(3):
                step()  # the last announcement goes out just before the signal
            seen.append(dict(listener.diagnostics["vo_node"]))
            rcs.append(stop(vo, sig=signal.SIGINT if cycle % 2 == 0 else signal.SIGTERM, timeout=30))
            assert rcs[-1] == 0, log.read_text()[-3000:]
    finally:
        listener.close()
    assert rcs == [0] * CYCLES
    bad = [{k: v for k, v in d.items() if k.startswith("bad.") and v != "0"} for d in seen]
    assert bad == [{}] * CYCLES  # every message and announcement was acceptable


def test_sigterm_to_the_demo_stops_its_nodes(tmp_path, ros_env):
    """The demo's nodes run in sessions of their own, out of reach of a signal to the demo's
    process group: SIGTERM to the demo (a service manager, `timeout`, a cancelled CI job) must
    stop them as Ctrl-C does. Here the nodes are long sleeps, so only the demo's cleanup ends them."""
    import os
    import subprocess
    import sys

    from graph_tools import REPO

    children = tmp_path / "children.txt"
    script = f"""
import subprocess, sys
from cvo_ros.nodes import demo

def spawn(args, env, log):
    proc = subprocess.Popen(["sleep", "300"], stdout=open(log, "wb"), stderr=subprocess.STDOUT, start_new_session=True)
    with open({str(children)!r}, "a") as f:
        f.write(f"{{proc.pid}}\\n")
    return proc

demo._spawn = spawn
from cvo_ros.cli import main
sys.exit(main(["demo", "--bags", {str(REPO / "bags")!r}, "--out", {str(tmp_path / "out")!r},
               "--domain", {ros_env["ROS_DOMAIN_ID"]!r}]))
"""
    proc = subprocess.Popen([sys.executable, "-c", script], env=ros_env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    pids = []
    try:
        deadline = time.monotonic() + 120
        while len(pids) < 2:  # both nodes started: the demo now waits for them to come up
            assert proc.poll() is None and time.monotonic() < deadline, "the demo did not start its nodes"
            time.sleep(0.1)
            pids = [int(p) for p in children.read_text().split()] if children.exists() else []
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=60)
    finally:
        proc.kill()
        for pid in pids:
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    assert proc.returncode == 130 and "interrupted" in out, out
    for pid in pids:
        assert not os.path.exists(f"/proc/{pid}") or "zombie" in open(f"/proc/{pid}/status").read().lower(), pid
