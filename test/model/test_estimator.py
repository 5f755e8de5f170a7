"""The Estimator's modes: what each publishes, verified or not, and with which covariance."""

from __future__ import annotations

import numpy as np
import pytest

from cvo_ros.model import Estimator, build_model
from cvo_ros.model.calibration import Calibration
from cvo_ros.types import Action
from scenes import K, bags_pair, bags_slip, pair

NET_SIGMA = (0.05, 0.06, 0.04)
MOTION = np.array([0.25, 0.0, 0.0])
MOTION_SIGMA = (0.05, 0.07, 0.08)


def calibration(scale=(0.5, 0.5, 0.5)) -> Calibration:
    net = np.full((4, 3), np.inf)
    net[1:] = NET_SIGMA
    mean = np.zeros((4, 3))
    mean[Action.FORWARD] = MOTION
    spread = np.full((4, 3), np.inf)
    spread[1:] = MOTION_SIGMA
    return Calibration(net, mean, spread, np.asarray(scale, float), 100, "test")


@pytest.fixture(scope="module")
def scene():
    delta = np.array([0.23, -0.03, 0.05])
    prev, curr = pair((-1.2, -0.5, 0.3), delta)
    return delta, prev, curr


def estimator(mode):
    model = build_model(40, 20, "channel") if mode != "geometric" else None
    return Estimator(model, {"width": 40, "height": 20, "action": "channel"}, mode=mode, calibration=calibration())


def test_hybrid_publishes_the_verified_alignment_with_its_calibrated_covariance(scene):
    delta, prev, curr = scene
    est = estimator("hybrid")
    out = est.refine(delta + (0.02, 0.03, -0.02), Action.FORWARD, est.pyramid_stored(_mm(prev), K),
                     est.pyramid_stored(_mm(curr), K))
    assert out.verified and out.source == "alignment"
    assert np.all(np.abs(out.delta - delta) < 3e-3)
    np.testing.assert_allclose(out.covariance, 0.25 * out.alignment.covariance)   # sigma scale 0.5


def test_a_network_far_off_gets_a_second_opinion_from_the_motion_prior(scene):
    delta, prev, curr = scene
    est = estimator("hybrid")
    p, c = est.pyramid_stored(_mm(prev), K), est.pyramid_stored(_mm(curr), K)
    out = est.refine(delta + (0.0, 0.4, 0.3), Action.FORWARD, p, c)
    assert out.verified and out.source == "alignment" and np.all(np.abs(out.delta - delta) < 3e-3)
    assert not out.verdict.refuted


def test_frames_that_refute_both_starts_are_published_beyond_the_gate(scene):
    # Neither start near the truth (a left turn commanded: its mean is no motion here), but the
    # alignment finds the motion and explains the frames far better than either start does.
    delta, prev, curr = scene
    est = estimator("hybrid")
    p, c = est.pyramid_stored(_mm(prev), K), est.pyramid_stored(_mm(curr), K)
    out = est.refine(delta + (0.0, 0.4, 0.3), Action.LEFT, p, c)
    assert out.verified and out.verdict.refuted and out.verdict.mahalanobis2 > est.verify_options.gate
    assert np.all(np.abs(out.delta - delta) < 3e-3)
    # With the refutation switched off the gate has the last word: the network's estimate,
    # unverified, with the network's variance.
    from dataclasses import replace

    est.verify_options = replace(est.verify_options, refute_ratio=0.0)
    lost = est.refine(delta + (0.0, 0.4, 0.3), Action.LEFT, p, c)
    assert not lost.verified and lost.source == "network"
    np.testing.assert_allclose(lost.delta, delta + (0.0, 0.4, 0.3))
    np.testing.assert_allclose(np.diag(lost.covariance), np.square(NET_SIGMA))


def test_frames_that_do_not_overlap_publish_the_networks_estimate(scene):
    delta, prev, _ = scene
    _, away = pair((-1.2, -0.5, 0.3 + np.pi), delta)     # frame k looks the other way
    est = estimator("hybrid")
    out = est.refine(delta, Action.FORWARD, est.pyramid_stored(_mm(prev), K), est.pyramid_stored(_mm(away), K))
    assert not out.verified and out.source == "network"
    np.testing.assert_allclose(out.delta, delta)
    np.testing.assert_allclose(np.diag(out.covariance), np.square(NET_SIGMA))


def test_of_both_starts_verified_the_alignment_that_explains_the_frames_best_is_published():
    # A forward step of the shipped bags that ended 0.2 m to the side. A network sure it slid
    # 0.1 m the other way (7 sigma off, as a warped-input model was) draws its alignment into a
    # wrong minimum that still passes its gate; from the action's mean motion, with its wider
    # spread, the alignment finds the slip, and the frames say which of the two is right.
    prev, curr, intrinsics, truth = bags_slip()
    net_sigma = np.full((4, 3), np.inf)
    net_sigma[1:] = (0.035, 0.042, 0.023)
    mean, spread = np.zeros((4, 3)), np.full((4, 3), np.inf)
    mean[Action.FORWARD], spread[1:] = (0.248, -0.022, 0.016), (0.053, 0.071, 0.076)
    est = Estimator(build_model(40, 20, "channel"), {"width": 40, "height": 20, "action": "channel"}, mode="hybrid",
                    calibration=Calibration(net_sigma, mean, spread, np.ones(3), 100, "test"))
    p, c = est.pyramid_stored(prev, intrinsics), est.pyramid_stored(curr, intrinsics)
    net = np.array([0.195, 0.104, -0.005])
    out = est.refine(net, Action.FORWARD, p, c)
    assert out.verified and np.all(np.abs(out.delta - truth) < (0.01, 0.025, 0.005)), out.delta
    # The network's start alone: verified, and wrong by 0.3 m.
    from cvo_ros.align import Prior, align_pyramids, verify

    alone = align_pyramids(p, c, net, prior=Prior.from_sigma(net, net_sigma[1]), options=est.align_options)
    assert verify(alone, net, net_sigma[1]).accepted and alone.delta[1] - truth[1] > 0.25


def test_a_network_that_agrees_with_the_motion_prior_s_alignment_costs_no_second_alignment(scene, monkeypatch):
    delta, prev, curr = scene
    est = estimator("hybrid")
    p, c = est.pyramid_stored(_mm(prev), K), est.pyramid_stored(_mm(curr), K)
    starts = []
    align_from = est._align_from
    monkeypatch.setattr(est, "_align_from", lambda *a: starts.append(np.array(a[2])) or align_from(*a))
    out = est.refine(delta + (0.02, -0.03, 0.02), Action.FORWARD, p, c)      # 0.8 sigma of the network's error
    assert [s.tolist() for s in starts] == [MOTION.tolist()]
    assert out.verified and np.all(np.abs(out.delta - delta) < 3e-3)
    starts.clear()
    out = est.refine(delta + (0.12, 0.0, 0.0), Action.FORWARD, p, c)         # 2.4 sigma: a second opinion
    assert len(starts) == 2 and out.verified and np.all(np.abs(out.delta - delta) < 3e-3)


def test_a_motion_prior_alignment_the_network_contradicts_gets_the_network_s_own():
    # A forward step of the shipped bags that hit something: 1 cm forward, 6 degrees of yaw.
    # From the action's 0.25 m, the alignment settles 0.2 m off, in a minimum its own gate
    # accepts; the network (0.14 m, itself 0.13 m off) is 4 sigma from that, and its own
    # alignment finds the step. Counted as agreeing up to its gate, the wrong one was published.
    from dataclasses import replace

    from cvo_ros.model import pretrained_path

    prev, curr, intrinsics, truth, action = bags_pair("apt_003_s2026", "train", 52)
    assert action == Action.FORWARD and truth[0] < 0.02
    net = np.array([0.1398, -0.0138, -0.0804])         # the shipped network's estimate for it
    est = Estimator.from_checkpoint(pretrained_path(), mode="hybrid")
    p, c = est.pyramid_stored(prev, intrinsics), est.pyramid_stored(curr, intrinsics)
    out = est.refine(net, action, p, c)
    assert out.verified and np.all(np.abs(out.delta - truth) < (0.01, 0.01, 0.005)), out.delta
    lenient = Estimator(est.model, est.meta, mode="hybrid",
                        verify_options=replace(est.verify_options, agreement=est.verify_options.gate))
    wrong = lenient.refine(net, action, p, c)
    assert wrong.verified and np.abs(wrong.delta - truth)[:2].max() > 0.1, wrong.delta


def test_geometric_aligns_from_the_motion_prior_or_from_zero(scene):
    delta, prev, curr = scene
    est = estimator("geometric")
    p, c = est.pyramid_stored(_mm(prev), K), est.pyramid_stored(_mm(curr), K)
    forward = est.refine(None, Action.FORWARD, p, c)
    assert forward.verified and forward.network is None and np.all(np.abs(forward.delta - delta) < 3e-3)
    small = pair((-1.2, -0.5, 0.3), (0.02, 0.005, 0.015))
    free = est.refine(None, None, est.pyramid_stored(_mm(small[0]), K), est.pyramid_stored(_mm(small[1]), K))
    assert free.verified and np.all(np.abs(free.delta - (0.02, 0.005, 0.015)) < 2e-3)


def test_learned_is_the_network_alone():
    from cvo_ros.model.synthetic import synthetic_pairs

    p = synthetic_pairs(1, width=40, height=20)[0]
    est = estimator("learned")
    out = est.estimate(p.prev, p.curr, p.action)
    assert out.source == "network" and not out.verified and out.alignment is None
    np.testing.assert_allclose(out.delta, est.predict(p.prev, p.curr, p.action))
    np.testing.assert_allclose(np.diag(out.covariance), np.square(NET_SIGMA))


@pytest.mark.parametrize("action, input", [("channel", "frames"), ("none", "frames"), ("embedding", "frames"),
                                           ("channel", "warped"), ("none", "warped")])
def test_warm_up_traces_the_forward_and_changes_no_estimate(action, input):
    import torch

    from cvo_ros.types import Intrinsics

    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 255, (6, 20, 40, 3), dtype=np.uint8)
    depth = rng.integers(300, 5000, (6, 20, 40), dtype=np.uint16)
    ids = np.array([0, 1, 2, 3, 1, 2])
    model = build_model(40, 20, action, input=input, camera=Intrinsics.from_hfov(40, 20, 79.0), seed=0)
    est = Estimator(model, {"width": 40, "height": 20, "action": action})
    before = est.predict_stored(rgb[:3], depth[:3], rgb[3:], depth[3:], ids[:3])
    alone = est.predict_stored(rgb[:1], depth[:1], rgb[3:4], depth[3:4], ids[:1])
    est.warm_up()
    assert isinstance(est._forward, torch.jit.ScriptModule)
    np.testing.assert_array_equal(est.predict_stored(rgb[:3], depth[:3], rgb[3:], depth[3:], ids[:3]), before)
    np.testing.assert_array_equal(est.predict_stored(rgb[:1], depth[:1], rgb[3:4], depth[3:4], ids[:1]), alone)
    # The trace shares the module's weights: an update to them is an update to it.
    with torch.no_grad():
        next(est.model.parameters()).add_(0.5)
    assert not np.array_equal(est.predict_stored(rgb[:3], depth[:3], rgb[3:], depth[3:], ids[:3]), before)


def test_modes_are_checked():
    with pytest.raises(ValueError, match="mode"):
        Estimator(None, {}, mode="magic")
    from cvo_ros.errors import CheckpointError

    with pytest.raises(CheckpointError, match="needs a model"):
        Estimator(None, {}, mode="hybrid")


def test_calibration_round_trips_through_checkpoint_meta():
    c = calibration()
    back = Calibration.from_meta({"calibration": c.to_meta()})
    np.testing.assert_array_equal(back.network_sigma, c.network_sigma)
    np.testing.assert_array_equal(back.motion_sigma, c.motion_sigma)
    np.testing.assert_array_equal(back.alignment_scale, c.alignment_scale)
    old = Calibration.from_meta({"val_rmse": {"dx": 0.1, "dy": 0.2, "dyaw": 0.3}})
    assert old.informative(Action.LEFT) and not old.informative(None)
    assert np.isinf(old.motion_sigma).all()


def test_no_action_has_a_hand_held_camera_s_motion_prior_unless_one_was_measured():
    from cvo_ros.model.calibration import ACTION_FREE_SPREAD

    for c in (calibration(), Calibration.from_meta({"val_rmse": {"dx": 0.1, "dy": 0.2, "dyaw": 0.3}})):
        mean, sigma = c.motion(None)
        np.testing.assert_array_equal(mean, 0.0)
        np.testing.assert_array_equal(sigma, ACTION_FREE_SPREAD)
        assert np.array_equal(c.motion(Action.STOP)[1], sigma)
        assert np.isinf(c.motion_sigma[Action.STOP]).all()   # what the calibration itself says: unmeasured
    measured = calibration()
    measured.motion_sigma[Action.STOP] = (0.01, 0.02, 0.03)
    np.testing.assert_array_equal(measured.motion(None)[1], (0.01, 0.02, 0.03))


def _mm(depth):
    from cvo_ros.types import metres_to_millimetres

    return metres_to_millimetres(depth)


@pytest.mark.parametrize("seed, wobble", [(3, False), (5, True)])
def test_an_action_free_stream_comes_out_better_than_zero_motion(tmp_path, seed, wobble):
    """Hand-held-like motion (2.5 cm / 1 degree sub-steps, no actions): the network trained on
    0.25 m / 30 degree steps is not asked, the alignment starts from zero motion. With the
    camera wobbling in height, roll and pitch as a hand-held one does, the alignment frees the
    tilt: held level, this stream came out 3x worse than zero motion (0.92e-3 against 0.30e-3)."""
    from cvo_ros.model import pretrained_path
    from cvo_ros.model.evaluate import evaluate_checkpoint
    from cvo_ros.sim.generate import handheld_bag

    bag = handheld_bag(tmp_path / "handheld", seed=seed, frames=60, width=170, height=96, wobble_camera=wobble)
    doc = evaluate_checkpoint(pretrained_path(), [bag], modes=("learned", "hybrid", "geometric"))
    overall = doc["overall"]
    assert overall["count"] == 59 and set(overall["learned"]["by_action"]) == {"stop"}
    for mode in ("hybrid", "geometric"):
        assert overall[mode]["loss"] < 0.5 * overall["zero"]["loss"], mode
        assert overall["verification"][mode]["share"] > 0.8



def test_hybrid_on_a_stream_equals_its_steps_done_one_after_the_other():
    # estimate() caches each frame's stored depth, network input and pyramid for the next pair:
    # the result must be what the steps give done one by one on fresh inputs, and the same
    # again with the motion prior's alignment on a worker thread during the forward pass.
    from concurrent.futures import ThreadPoolExecutor

    from cvo_ros import geometry
    from cvo_ros.types import Frame

    rng = np.random.default_rng(0)
    poses = [np.array([-1.2, -0.5, 0.3])]
    steps = [(0.25, 0.0, 0.0), (0.0, 0.0, 0.5), (0.25, 0.0, 0.0), (0.0, 0.0, -0.5)]
    for step in steps:
        poses.append(geometry.compose(poses[-1], np.asarray(step) + rng.normal(0, (0.01, 0.01, 0.02))))
    frames = []
    for k, pose in enumerate(poses):
        depth = pair(pose, (0.0, 0.0, 0.0))[0]
        rgb = rng.integers(0, 255, depth.shape + (3,), dtype=np.uint8)
        action = None if k == 0 else (Action.FORWARD if steps[k - 1][0] else
                                      Action.LEFT if steps[k - 1][2] > 0 else Action.RIGHT)
        frames.append(Frame(stamp=k, rgb=rgb, depth=depth, intrinsics=K, action=action, index=k))
    streamed, stepwise, pooled = estimator("hybrid"), estimator("hybrid"), estimator("hybrid")
    stepwise.model.load_state_dict(streamed.model.state_dict())
    pooled.model.load_state_dict(streamed.model.state_dict())
    pool = ThreadPoolExecutor(1)
    for prev, curr in zip(frames, frames[1:]):
        out = streamed.estimate(prev, curr, curr.action)
        overlapped = pooled.estimate(prev, curr, curr.action, pool=pool)
        np.testing.assert_array_equal(overlapped.delta, out.delta)
        np.testing.assert_array_equal(overlapped.covariance, out.covariance)
        assert (overlapped.source, overlapped.photometric) == (out.source, out.photometric)
        net = stepwise.predict(prev, curr, curr.action)
        ref = stepwise.refine(net, curr.action, stepwise.pyramid_stored(_mm(prev.depth), K),
                              stepwise.pyramid_stored(_mm(curr.depth), K))
        np.testing.assert_array_equal(out.network, net)
        np.testing.assert_array_equal(out.delta, ref.delta)
        np.testing.assert_array_equal(out.covariance, ref.covariance)
        assert out.source == ref.source
    pool.shutdown()


def test_pairs_without_intrinsics_are_a_clear_error_for_the_alignment():
    import dataclasses

    from cvo_ros.errors import DatasetError
    from cvo_ros.model.data import PairStore
    from cvo_ros.model.synthetic import synthetic_pairs

    est = estimator("geometric")
    assert est.estimate_store(PairStore.empty(width=40, height=20)) == []   # no pairs: nothing to align
    store = dataclasses.replace(PairStore.from_pairs(synthetic_pairs(3, width=40, height=20), width=40, height=20),
                                intrinsics=None)
    with pytest.raises(DatasetError, match="intrinsics"):
        est.estimate_store(store)


def test_the_frame_cache_keeps_the_two_most_recently_used_frames():
    from cvo_ros.model.inference import _LastTwo

    made = []
    cache = _LastTwo()
    a, b, c = object(), object(), object()

    def get(frame):
        return cache.get(frame, lambda: made.append(frame) or id(frame))

    assert [get(a), get(b)] == [id(a), id(b)]
    assert get(a) == id(a)  # a hit: a is now the newer of the two
    get(c)                  # evicts b, not a
    get(a)
    assert made == [a, b, c]
    get(b)
    assert made == [a, b, c, b]
