"""Hand-held data sets (`cvo sim --motion handheld`): sub-steps, no actions, a wobbling camera;
they pair by episode and evaluate like any data set."""

from __future__ import annotations

import numpy as np
import pytest

from cvo_ros.bagio import BagReader, Topics, has_actions
from cvo_ros.dataset import load_dataset
from cvo_ros.model.data import load_apartment
from cvo_ros.sim import generate_dataset
from cvo_ros.sim.episodes import MAX_STEPS

W, H = 96, 54
FRAMES = 200


@pytest.fixture(scope="module")
def handheld(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "handheld"
    generate_dataset(out, apartments=2, frames_per_apartment=FRAMES, seed=4, width=W, height=H, progress=False,
                     motion="handheld")
    return load_dataset(out)


def test_a_hand_held_data_set_has_no_actions_and_short_clips(handheld):
    for apt in handheld.ids:
        info = handheld.apartment(apt)
        bag = handheld.bag_path(apt)
        assert not has_actions(bag) and info.frames == FRAMES
        with BagReader(bag) as reader:
            assert reader.topics[Topics().pose].count == FRAMES
        assert info.episodes >= FRAMES // MAX_STEPS  # clips no longer than a walk's steps
    assert "handheld motion" in handheld.generator


def test_its_pairs_stay_within_episodes_and_are_a_hand_held_camera_s_steps(handheld):
    for apt in handheld.ids:
        info = handheld.apartment(apt)
        stores = load_apartment(handheld, apt, width=W, height=H)
        assert sum(len(s) for s in stores.values()) == FRAMES - info.episodes  # every pair, none across a gap
        target = np.concatenate([s.target for s in stores.values()])
        assert np.abs(target[:, :2]).max() < 0.03 and np.abs(target[:, 2]).max() < 0.02  # 2.5 cm, 1 degree
        assert len(stores["train"]) and {int(a) for s in stores.values() for a in s.action} == {0}  # STOP: none


def test_cvo_info_pairs_it_as_cvo_eval_does(handheld):
    from cvo_ros.bagio import summary

    for apt in handheld.ids:
        info, bag = handheld.apartment(apt), handheld.bag_path(apt)
        described = summary(bag)
        assert described.pairs == FRAMES - info.episodes and described.episodes == info.episodes
        assert summary(bag, pair_all=False).pairs == 0      # by actions, as a robot's bag: none


def test_cvo_eval_on_it_beats_zero_motion(handheld):
    from cvo_ros.model import pretrained_path
    from cvo_ros.model.evaluate import evaluate_checkpoint

    overall = evaluate_checkpoint(pretrained_path(), [handheld.root], split="all",
                                  modes=("hybrid", "geometric"))["overall"]
    for mode in ("hybrid", "geometric"):
        assert overall[mode]["loss"] < 0.3 * overall["zero"]["loss"], (mode, overall[mode]["loss"])
