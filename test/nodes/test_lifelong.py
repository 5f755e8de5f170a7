"""The learner's learning side without ROS: splits by episode, announcements, crash recovery."""

from __future__ import annotations

import dataclasses

import torch

from cvo_ros.bagio import read_frames
from cvo_ros.nodes.lifelong import Lifelong
from cvo_ros.nodes.params import LearnerParams
from cvo_ros.nodes.samples import SampleStore
from graph_tools import tiny_checkpoint, write_bag

torch.set_num_threads(1)


def stored_apartment(tmp_path, store, scene, seed):
    bag = write_bag(tmp_path / scene, scene=scene, episodes=(4, 4, 3, 3, 3), seed=seed)
    store.begin(scene)
    for frame in read_frames(bag, require_pose=True):
        store.append(frame)
    return store.close()


def test_learn_splits_by_episode_and_a_crash_before_marking_is_recovered(tmp_path):
    params = LearnerParams(checkpoint=str(tiny_checkpoint(tmp_path / "m.pt")), state_dir=str(tmp_path / "state"),
                           epochs=1, batch_size=4, threads=1)
    store = SampleStore(params.state_dir)
    a = stored_apartment(tmp_path, store, "apt_a", 1)
    life = Lifelong(params)
    stores = life.stores(a)
    episodes = {name: set(stores[name].episode.tolist()) for name in ("train", "val", "test")}
    assert all(episodes.values()) and not (episodes["train"] & episodes["test"]) and not (episodes["val"] & episodes["test"])
    assert stores["total"] == 3 + 3 + 2 + 2 + 2 == len(stores["train"]) + len(stores["val"]) + len(stores["test"])

    info = life.learn(a)
    assert info["version"] == 1 and a.trained["version"] == 1
    assert set(info["metrics"]["test_loss_after"]) == {"apt_a"} and info["metrics"]["forgetting"] == {}

    b = stored_apartment(tmp_path, store, "apt_b", 2)
    info = life.learn(b)
    assert info["version"] == 2 and set(info["metrics"]["forgetting"]) == {"apt_a"}
    # Simulate a kill after the learner state was saved but before the apartment was marked.
    (b.path / "trained.json").unlink()
    (tmp_path / "state" / "checkpoints" / "model_v002.pt").unlink()
    again = Lifelong(dataclasses.replace(params))
    assert again.version == 2
    last = again.last_announcement(SampleStore(params.state_dir))
    assert last["version"] == 2 and last["scene"] == "apt_b" and b.trained["metrics"]["recovered"]
    assert (tmp_path / "state" / "checkpoints" / "model_v002.pt").exists()
    assert set(again.tests) == {"apt_a", "apt_b"}  # held-out sets rebuilt for the next forgetting figures


def test_too_few_pairs_is_skipped(tmp_path):
    params = LearnerParams(checkpoint=str(tiny_checkpoint(tmp_path / "m.pt")), state_dir=str(tmp_path / "state"))
    store = SampleStore(params.state_dir)
    bag = write_bag(tmp_path / "tiny", scene="tiny", episodes=(2, 1), seed=3)
    store.begin("tiny")
    for frame in read_frames(bag, require_pose=True):
        store.append(frame)
    apt = store.close()
    assert Lifelong(params).learn(apt) is None and apt.trained["skipped"]
