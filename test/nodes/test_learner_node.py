"""The learner node: a scene change leads to a model update the VO node switches to without
losing a pair; kill -9 and a restart lose no stored sample."""

from __future__ import annotations

import signal
import subprocess
import sys

import numpy as np
import pytest
import torch
from std_msgs.msg import String

from graph_tools import REPO, Listener, node_command, play, spawn, stop, tiny_checkpoint, write_bag

torch.set_num_threads(1)

# keep_initial off: every update changes the weights and is published (each estimate names its model).
LEARN = {"train.epochs": 2, "train.batch_size": 8, "train.patience": 2, "train.keep_initial": False,
         "diagnostics_period": 0.3}


def offline(bag, checkpoint):
    from cvo_ros.bagio import iter_pairs, read_frames
    from cvo_ros.model import Estimator

    est = Estimator.from_checkpoint(checkpoint)  # one torch thread: set for the whole module
    return {p.stamp: est.estimate(p.prev, p.curr, p.action).delta for p in iter_pairs(read_frames(bag))}


def test_scene_change_updates_the_model_and_the_vo_node_switches_without_losing_a_pair(tmp_path, ros_env):
    bags = [write_bag(tmp_path / name, scene=name, episodes=(5, 4, 4, 3), seed=i, t0=(i + 1) * 10**9)
            for i, name in enumerate(["apt_a", "apt_b", "apt_c"])]
    ckpt = tiny_checkpoint(tmp_path / "model.pt")
    listener = Listener()
    learner = spawn(node_command("cvo_ros.nodes.learner_node", {"checkpoint": ckpt, "state_dir": tmp_path / "state",
                                                               **LEARN}),
                    ros_env, tmp_path / "learner.log")
    # The VO node loads updates only from the learner's checkpoint folder, here under tmp_path.
    vo = spawn(node_command("cvo_ros.nodes.vo_node", {"checkpoint": ckpt, "diagnostics_period": 0.3,
                                                      "model_dir": tmp_path / "state" / "checkpoints"}), ros_env,
               tmp_path / "vo.log")
    procs = [learner, vo]
    try:
        listener.wait(lambda: {"vo_node", "learner_node"} <= set(listener.diagnostics), 60, "the nodes", procs)
        play(bags[:2], ros_env, tmp_path / "play1.log", wait_nodes=["vo_node", "learner_node"])
        # apt_b's scene change closed apt_a: version 1 is learned, announced and loaded.
        listener.wait(lambda: listener.diagnostics["vo_node"].get("model_version") == "1", 60, "VO on version 1", procs)
        play(bags[2:], ros_env, tmp_path / "play2.log", wait_nodes=["vo_node", "learner_node"])
        listener.scene_pub.publish(String(data=""))  # end of stream: apt_c becomes an experience
        listener.wait(lambda: listener.diagnostics["vo_node"].get("model_version") == "3", 90, "VO on version 3", procs)
        listener.wait(lambda: listener.diagnostics["vo_node"].get("estimates") == str(len(listener.displacements))
                      and len(listener.displacements) >= 3 * 12, 10, "every estimate", procs)
        updates = sorted(listener.updates, key=lambda u: u["version"])
        assert [u["version"] for u in updates][-1] == 3 and updates[-1]["scene"] == "apt_c"
        first = [u for u in updates if u["version"] == 1][0]
        assert first["scene"] == "apt_a" and first["strategy"] == "naive"
        pairs = first["metrics"]["pairs"]
        assert pairs["total"] == pairs["train"] + pairs["val"] + pairs["test"] == 12 and pairs["test"] > 0
        assert "apt_a" in first["metrics"]["test_loss_after"]
        third = updates[-1]["metrics"]
        assert set(third["forgetting"]) == {"apt_a", "apt_b"}   # measured on the earlier apartments
    finally:
        rcs = [stop(p) for p in procs]
        listener.close()
    assert rcs == [0, 0], (tmp_path / "learner.log").read_text() + (tmp_path / "vo.log").read_text()

    # Every pair got exactly one estimate, computed wholly by one model: the one in force, which only
    # moves forward (v0 until the switch, then v1, ...), never a half-loaded mix.
    models = {v: tmp_path / "model.pt" if v == 0 else tmp_path / "state" / "checkpoints" / f"model_v{v:03d}.pt"
              for v in range(3)}
    got = listener.displacements
    stamps = [s for s, _, _ in got]
    assert len(stamps) == len(set(stamps)) == 36
    expected = {v: {} for v in models}
    for bag in bags:
        for v, path in models.items():
            expected[v].update(offline(bag, path))
    assert set(stamps) == set(expected[0])
    versions = []
    for stamp, d, _ in got:
        match = [v for v in models if np.allclose(expected[v][stamp], d, atol=1e-5)]
        assert match, f"the estimate at {stamp} matches no model"
        versions.append(max(match))
    assert versions == sorted(versions) and versions[-1] >= 1, versions
    assert versions[0] == 0


def test_kill9_and_restart_lose_no_sample(tmp_path, ros_env):
    from cvo_ros.bagio import iter_pairs, read_frames
    from cvo_ros.nodes.samples import SampleStore

    bag_a = write_bag(tmp_path / "apt_a", scene="apt_a", episodes=(8, 8, 8), seed=3)
    bag_b = write_bag(tmp_path / "apt_b", scene="apt_b", episodes=(3,), seed=4, t0=10**11)
    ckpt = tiny_checkpoint(tmp_path / "model.pt")
    state = tmp_path / "state"
    params = {"checkpoint": ckpt, "state_dir": state, **LEARN}
    listener = Listener()
    learner = spawn(node_command("cvo_ros.nodes.learner_node", params), ros_env, tmp_path / "learner1.log")
    player = None
    try:
        listener.wait(lambda: "learner_node" in listener.diagnostics, 60, "the learner", [learner])
        player = subprocess.Popen([sys.executable, "-m", "cvo_ros.nodes.player", str(bag_a), "--wait-nodes",
                                   "learner_node"], env=ros_env, cwd=REPO, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        listener.wait(lambda: int(listener.diagnostics["learner_node"].get("frames_stored", 0)) >= 6, 60,
                      "frames stored", [learner])
        learner.send_signal(signal.SIGKILL)  # mid-stream, while frames are being written
        learner.wait(10)
        reported = int(listener.diagnostics["learner_node"]["frames_stored"])
        player.wait(60)
    finally:
        if player is not None and player.poll() is None:
            player.kill()
        stop(learner)
    store = SampleStore(state)
    frames = list(store.current.frames())    # every file whole and readable
    assert store.current.scene == "apt_a" and len(frames) >= reported
    stamps = [f.stamp for f in frames]
    all_frames = list(read_frames(bag_a, require_pose=True))
    assert stamps == [f.stamp for f in all_frames[:len(frames)]]  # a prefix of the stream, none lost or doubled
    kept = len(frames)

    # Restarted, the learner resumes apt_a; apt_b's scene change makes it an experience of every stored frame.
    learner = spawn(node_command("cvo_ros.nodes.learner_node", params), ros_env, tmp_path / "learner2.log")
    try:
        listener.wait(lambda: listener.diagnostics.get("learner_node", {}).get("current_apartment") == "apt_a"
                      and listener.diagnostics["learner_node"].get("frames_stored") == "0", 60,
                      "the restarted learner", [learner])
        play([bag_b], ros_env, tmp_path / "play.log", wait_nodes=["learner_node"])
        listener.wait(lambda: any(u["version"] == 1 for u in listener.updates), 60, "the update", [learner])
    finally:
        rc = stop(learner)
        listener.close()
    assert rc == 0
    apt = [a for a in SampleStore(state).apartments() if a.scene == "apt_a"][0]
    assert len(apt) == kept and apt.closed
    pairs = [p for p in iter_pairs(apt.frames()) if p.target is not None]
    info = apt.trained
    assert info["version"] == 1 and info["metrics"]["pairs"]["total"] == len(pairs)
    assert len(pairs) == len(list(iter_pairs(all_frames[:kept])))


def test_the_learner_learns_from_geometric_labels_with_no_pose_topic_at_all(tmp_path, ros_env):
    """A robot without ground truth: every frame is stored, the pairs are labelled by their own
    verified alignments, and the update is announced with its label statistics."""
    from cvo_ros.nodes.samples import SampleStore

    bags = [write_bag(tmp_path / name, scene=name, episodes=(6, 6, 5, 5), seed=i, t0=(i + 1) * 10**9, room=True,
                      poses=False) for i, name in enumerate(["apt_a", "apt_b"])]
    ckpt = tiny_checkpoint(tmp_path / "model.pt", calibrated=True)
    params = {"checkpoint": ckpt, "state_dir": tmp_path / "state", "train.supervision": "geometric", **LEARN}
    listener = Listener()
    learner = spawn(node_command("cvo_ros.nodes.learner_node", params), ros_env, tmp_path / "learner.log")
    try:
        listener.wait(lambda: "learner_node" in listener.diagnostics, 60, "the learner", [learner])
        play(bags, ros_env, tmp_path / "play.log", wait_nodes=["learner_node"])
        listener.wait(lambda: any(u["version"] == 1 for u in listener.updates), 90, "the update", [learner])
    finally:
        rc = stop(learner)
        listener.close()
    assert rc == 0, (tmp_path / "learner.log").read_text()
    apt = [a for a in SampleStore(tmp_path / "state").apartments() if a.scene == "apt_a"][0]
    assert len(apt) == 22 and all(f.pose is None for f in apt.frames(images=False))
    metrics = [u for u in listener.updates if u["version"] == 1][0]["metrics"]
    labels = metrics["labels"]
    assert metrics["supervision"] == "geometric" and metrics["pairs"]["total"] == 18
    assert sum(labels[n]["labelled"] for n in labels) >= 15 and metrics["pairs"]["train"] == labels["train"]["labelled"]


def _start_in_process(params: dict):
    """A ``LearnerNode`` built in this process with ``params`` as ``-p`` overrides (the caller shuts down)."""
    import rclpy

    from cvo_ros.nodes.learner_node import LearnerNode

    rclpy.init(args=node_command("unused", params)[3:])
    return LearnerNode()


def test_parameters_are_the_offline_sections_read_only_and_checked(tmp_path, ros_env):
    import rclpy
    from rclpy.parameter import Parameter

    from cvo_ros.config import StrategyConfig
    from cvo_ros.errors import ConfigError

    ckpt = tiny_checkpoint(tmp_path / "model.pt")
    base = {"checkpoint": ckpt, "state_dir": tmp_path / "state"}
    try:
        node = _start_in_process({**base, "strategy.name": "ewc", "strategy.ewc_lambda": 0.75, "train.lr": 1e-3,
                                  "strategy.lwf_alpha": 1,  # an integer where a float is declared
                                  "strategy.options": '"{fisher_batches: 2}"'})  # quoted: a string
        assert node.params.strategy == StrategyConfig(name="ewc", ewc_lambda=0.75, lwf_alpha=1.0,
                                                      options={"fisher_batches": 2})
        assert isinstance(node.params.strategy.lwf_alpha, float)
        assert node.lifelong.strategy == "ewc" and node.lifelong.learner.train_config.lr == 1e-3
        # Read once: a later set is refused rather than reported as done and ignored.
        result = node.set_parameters([Parameter("strategy.name", value="naive")])[0]
        assert not result.successful and "read-only" in result.reason
        assert node.get_parameter("strategy.name").value == "ewc"
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    # The old flat names (and any typo) are errors, not silently ignored; so are misspelt names.
    for params, message in (({"strategy": "ewc"}, r"unknown parameters \['strategy'\]"),
                            ({"train.epochs": 3, "epochs": 3}, r"unknown parameters \['epochs'\]"),
                            ({"strategy.name": "ewcc"}, r"strategy\.name: expected one of naive, ewc")):
        try:
            with pytest.raises(ConfigError, match=message):
                _start_in_process({**base, **params})
        finally:
            rclpy.try_shutdown()


def test_a_failed_experience_is_counted_and_logged_with_its_traceback(tmp_path, ros_env):
    """The worker survives a failure (here: the checkpoint folder is a file, so the export fails)
    and says where it happened, not only what."""
    state = tmp_path / "state"
    state.mkdir()
    (state / "checkpoints").write_text("not a folder")
    bags = [write_bag(tmp_path / name, scene=name, episodes=(5, 4, 4), seed=i, t0=(i + 1) * 10**9)
            for i, name in enumerate(["apt_a", "apt_b"])]
    ckpt = tiny_checkpoint(tmp_path / "model.pt")
    listener = Listener()
    learner = spawn(node_command("cvo_ros.nodes.learner_node", {"checkpoint": ckpt, "state_dir": state, **LEARN}),
                    ros_env, tmp_path / "learner.log")
    try:
        listener.wait(lambda: "learner_node" in listener.diagnostics, 60, "the learner", [learner])
        play(bags, ros_env, tmp_path / "play.log", wait_nodes=["learner_node"])
        listener.wait(lambda: listener.diagnostics["learner_node"].get("experiences_failed") == "1", 60,
                      "the failed experience", [learner])
        assert learner.poll() is None
    finally:
        rc = stop(learner)
        listener.close()
    log = (tmp_path / "learner.log").read_text()
    assert rc == 0, log
    assert "learning apartment apt_a failed" in log and "Traceback (most recent call last)" in log
    assert "in export_checkpoint" in log   # the frame where it failed


def test_stopped_while_training_it_exits_0_and_learns_the_apartment_after_a_restart(tmp_path, ros_env):
    """SIGINT during a long fit: the fit stops at its next batch and the worker ends before the
    process does (a worker left inside torch at exit aborted it: rc 134). Nothing of the
    stopped fit is kept, so a restart learns the apartment."""
    from cvo_ros.nodes.samples import SampleStore
    from cvo_ros.types import Action, Frame

    state, ckpt = tmp_path / "state", tiny_checkpoint(tmp_path / "model.pt")
    store, rng, t = SampleStore(state), np.random.default_rng(0), 10**9
    store.begin("apt_a")
    for episode in range(4):
        for k in range(6):
            t += 10**8
            store.append(Frame(stamp=t, rgb=rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
                               depth=rng.uniform(1, 3, (48, 64)).astype(np.float32),
                               action=None if k == 0 else Action.FORWARD, pose=np.array([0.25 * k, 0.0, 0.0]),
                               collision=False, scene="apt_a", episode=episode, index=k))
    store.close()
    listener = Listener()
    long_fit = {**LEARN, "train.epochs": 100000, "train.patience": 100000, "train.batch_size": 4}
    try:
        learner = spawn(node_command("cvo_ros.nodes.learner_node", {"checkpoint": ckpt, "state_dir": state,
                                                                    **long_fit}), ros_env, tmp_path / "a.log")
        listener.wait(lambda: listener.diagnostics.get("learner_node", {}).get("training") == "True", 60,
                      "the learner to train", [learner])
        assert stop(learner, sig=signal.SIGINT, timeout=30) == 0, (tmp_path / "a.log").read_text()[-3000:]
        assert "stopped learning apartment apt_a" in (tmp_path / "a.log").read_text()
        assert SampleStore(state).apartments()[0].trained is None
        learner = spawn(node_command("cvo_ros.nodes.learner_node", {"checkpoint": ckpt, "state_dir": state, **LEARN}),
                        ros_env, tmp_path / "b.log")
        listener.wait(lambda: listener.updates, 120, "the restarted learner's update", [learner])
        assert stop(learner) == 0
    finally:
        stop(learner)
        listener.close()
    assert SampleStore(state).apartments()[0].trained is not None


def test_a_disk_error_at_a_scene_change_is_counted_and_the_node_goes_on(tmp_path, ros_env):
    """Out of space when a scene change opens the next apartment: the callback raised into the
    executor, which ended the node. Now it is counted and logged, frames until the next scene
    change are not stored, and that one opens its apartment."""
    import errno

    import rclpy

    node = None
    try:
        node = _start_in_process({"checkpoint": tiny_checkpoint(tmp_path / "model.pt"), "state_dir": tmp_path / "s"})
        begin = node.store.begin

        def full(scene):
            raise OSError(errno.ENOSPC, "No space left on device")

        node.store.begin = full
        node.on_scene(String(data="apt_a"))
        assert node.health.counts["scene_changes_not_stored"] == 1 and node.store.current is None
        node.store.begin = begin
        node.on_scene(String(data="apt_b"))
        assert node.store.current is not None and node.store.current.scene == "apt_b"
        assert node.health.counts["scene_changes_not_stored"] == 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def test_a_second_learner_on_the_same_state_is_refused(tmp_path, ros_env):
    """Two learners on one state_dir would resume the same apartment and overwrite each other's
    frames: the second is refused at start, and the state is free again once the first stops."""
    import rclpy

    from cvo_ros.errors import ConfigError
    from cvo_ros.nodes.learner_node import LearnerNode

    params = {"checkpoint": tiny_checkpoint(tmp_path / "model.pt"), "state_dir": tmp_path / "state"}
    first = None
    try:
        first = _start_in_process(params)
        with pytest.raises(ConfigError, match="is in use by another learner"):
            LearnerNode()  # same arguments, same process: a second open of the lock conflicts as another process's
        first.destroy_node()
        first = LearnerNode()
    finally:
        if first is not None:
            first.destroy_node()
        rclpy.try_shutdown()
