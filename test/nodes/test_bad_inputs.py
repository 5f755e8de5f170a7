"""Bad input reaches both nodes: each message is counted under its reason and skipped, the
nodes keep running and every good pair is still estimated; scene changes during training queue."""

from __future__ import annotations

import numpy as np
import torch

from cvo_ros.bagio import convert
from graph_tools import PERIOD, Listener, H, W, node_command, play, spawn, stop, tiny_checkpoint, write_bag

torch.set_num_threads(1)

EXPECTED = {"unknown_encoding": 1, "size_mismatch": 2, "depth_nan": 1, "depth_negative": 1,
            "stamp_out_of_order": 1, "unknown_action": 1}


def inject(writer, k, stamp):
    """After frame 3, one message of each bad kind, stamped between frames 3 and 4."""
    if k != 3:
        return
    t = stamp + 1_000_000
    rgb = np.zeros((H, W, 3), np.uint8)
    bad = convert.image_msg(rgb, encoding="rgb8", stamp_ns=t, frame_id="c")
    bad.encoding = "yuv422"
    writer.write("rgb/image", bad, t)
    short = convert.image_msg(rgb, encoding="rgb8", stamp_ns=t + 1, frame_id="c")
    short.data = short.data[:-7]
    writer.write("rgb/image", short, t + 1)
    small = convert.image_msg(rgb[:, : W // 2].copy(), encoding="rgb8", stamp_ns=t + 2, frame_id="c")
    writer.write("rgb/image", small, t + 2)
    writer.write("depth/image", convert.image_msg(np.full((H, W), np.nan, np.float32), encoding="32FC1",
                                                  stamp_ns=t + 3, frame_id="c"), t + 3)
    writer.write("depth/image", convert.image_msg(np.full((H, W), -1.0, np.float32), encoding="32FC1",
                                                  stamp_ns=t + 4, frame_id="c"), t + 4)
    old = convert.image_msg(rgb, encoding="rgb8", stamp_ns=stamp - 3 * PERIOD, frame_id="c")
    writer.write("rgb/image", old, t + 5)
    writer.write("action", convert.twist_stamped_msg(-0.25, 0.0, stamp_ns=t + 6), t + 6)


def test_bad_inputs_are_counted_and_skipped(tmp_path, ros_env):
    from cvo_ros.bagio import iter_pairs, read_frames

    clean = write_bag(tmp_path / "clean", scene="apt_a", episodes=(8, 4, 4), seed=5)
    dirty = write_bag(tmp_path / "dirty", scene="apt_a", episodes=(8, 4, 4), seed=5, extra=inject)
    good = [p.stamp for p in iter_pairs(read_frames(clean))]
    ckpt = tiny_checkpoint(tmp_path / "model.pt")
    listener = Listener()
    vo = spawn(node_command("cvo_ros.nodes.vo_node", {"checkpoint": ckpt, "diagnostics_period": 0.3,
                                                      "model_dir": tmp_path / "state" / "checkpoints"}), ros_env,
               tmp_path / "vo.log")
    learner = spawn(node_command("cvo_ros.nodes.learner_node", {
        "checkpoint": ckpt, "state_dir": tmp_path / "state", "train.epochs": 30, "train.patience": 30,
        "train.batch_size": 2, "train.keep_initial": False,
        "diagnostics_period": 0.3}), ros_env, tmp_path / "learner.log")
    procs = [vo, learner]
    try:
        listener.wait(lambda: {"vo_node", "learner_node"} <= set(listener.diagnostics), 60, "the nodes", procs)
        play([dirty], ros_env, tmp_path / "play.log", wait_nodes=["vo_node", "learner_node"])
        listener.wait(lambda: len(listener.displacements) >= len(good), 30, "the good pairs' estimates", procs)
        listener.wait(lambda: int(listener.diagnostics["learner_node"].get("frames_stored", 0)) == 16, 30,
                      "the learner's frames", procs)
        # Three scene changes in a row: apt_a is being learned (30 epochs) while the next two close.
        from std_msgs.msg import String
        for scene in ("apt_x", "apt_y", ""):
            listener.scene_pub.publish(String(data=scene))
        listener.wait(lambda: listener.diagnostics["learner_node"].get("scene_change_during_training") == "2"
                      and listener.diagnostics["learner_node"].get("queued_experiences") == "0", 120,
                      "the queue to drain", procs)
        listener.wait(lambda: listener.diagnostics["vo_node"].get("scene_changes") == "4", 30, "VO scenes", procs)
        for name in ("vo_node", "learner_node"):
            diag = listener.diagnostics[name]
            counts = {k[4:]: int(v) for k, v in diag.items() if k.startswith("bad.") and k != "bad.total"}
            assert counts == EXPECTED, (name, diag)
        assert sorted(s for s, _, _ in listener.displacements) == good
        assert listener.diagnostics["learner_node"]["experiences_skipped"] == "2"  # the empty apartments
        assert any(u["version"] == 1 for u in listener.updates)
        assert all(p.poll() is None for p in procs)
    finally:
        rcs = [stop(p) for p in procs]
        listener.close()
    assert rcs == [0, 0]
