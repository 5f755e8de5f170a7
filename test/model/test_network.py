"""The network: pinned parameter counts, any resolution, action modes, ResNet-50 size."""

from __future__ import annotations

import pytest
import torch

from cvo_ros.model import build_model, count_parameters
from cvo_ros.model.network import compression_channels


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.mark.parametrize("action, count", [("none", 3_927_809), ("channel", 3_929_377), ("embedding", 3_944_353)])
def test_parameter_counts_at_341x192(action, count):
    assert count_parameters(build_model(341, 192, action)) == count


def test_compression_width_follows_resolution():
    assert compression_channels(341, 192) == 31
    assert compression_channels(64, 32) == 1024
    assert compression_channels(128, 72) == round(2048 / 12)


def test_resnet50_has_more_than_six_times_the_parameters():
    r18 = count_parameters(build_model(341, 192))
    r50 = count_parameters(build_model(341, 192, backbone="resnet50"))
    assert r50 > 6 * r18


@pytest.mark.parametrize("action", ["none", "channel", "embedding"])
@pytest.mark.parametrize("size", [(64, 32), (50, 30), (128, 72)])
def test_forward_any_resolution(action, size):
    w, h = size
    model = build_model(w, h, action).eval()
    out = model(torch.rand(2, 8, h, w), torch.tensor([1, 2]))
    assert out.shape == (2, 3)


def test_action_input_changes_the_output():
    torch.manual_seed(0)
    for action in ("channel", "embedding"):
        model = build_model(64, 32, action).eval()
        x = torch.rand(1, 8, 32, 64)
        left, right = model(x, torch.tensor([2])), model(x, torch.tensor([3]))
        assert not torch.allclose(left, right)
    plain = build_model(64, 32).eval()
    x = torch.rand(1, 8, 32, 64)
    assert torch.equal(plain(x, torch.tensor([2])), plain(x, torch.tensor([3])))


def test_action_model_requires_actions():
    with pytest.raises(ValueError, match="needs the action"):
        build_model(64, 32, "channel")(torch.rand(1, 8, 32, 64))


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match="action"):
        build_model(64, 32, "plane")
    with pytest.raises(ValueError, match="backbone"):
        build_model(64, 32, backbone="vgg")
    with pytest.raises(ValueError, match="dropout"):
        build_model(64, 32, dropout=1.0)


def test_dropout_acts_in_training_only_and_zero_turns_it_off():
    x, action = torch.rand(4, 8, 32, 64), torch.tensor([1, 2, 3, 1])
    for dropout, differs in ((0.2, True), (0.0, False)):
        model = build_model(64, 32, "channel", seed=0, dropout=dropout).train()
        with torch.no_grad():
            a, b = model(x, action), model(x, action)
        assert bool((a != b).any()) == differs
        model.eval()
        with torch.no_grad():
            torch.testing.assert_close(model(x, action), model(x, action), rtol=0, atol=0)


def test_last_layer_starts_orthogonal_with_zero_bias():
    last = build_model(64, 32).head.net[-1]
    w = last.weight.detach()
    torch.testing.assert_close(w @ w.T, torch.eye(3), atol=1e-5, rtol=0)
    assert torch.count_nonzero(last.bias) == 0


def test_drop_action_plane_keeps_what_the_forward_plane_computed():
    from cvo_ros.model.network import drop_action_plane

    torch.manual_seed(0)
    channel = build_model(64, 48, "channel").eval()
    none = build_model(64, 48, "none").eval()
    none.load_state_dict(drop_action_plane(channel.state_dict()))
    x = torch.rand(3, 8, 48, 64)
    forward = torch.ones(3, dtype=torch.long)  # Action.FORWARD: the plane is 0
    with torch.no_grad():
        torch.testing.assert_close(none(x), channel(x, forward))
    with pytest.raises(ValueError, match="input channels"):
        drop_action_plane(none.state_dict())


# -- the warped input -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def rendered_steps():
    """Noise-free renders at 128 x 72: (camera, [(prev, curr, action id)]) for a forward step and
    both turns, each from three poses of a walk, taken exactly as commanded."""
    import math

    import numpy as np

    from cvo_ros import geometry
    from cvo_ros.model.preprocess import prepare_frame
    from cvo_ros.sim.episodes import plan_episodes
    from cvo_ros.sim.generate import apartment_streams, build_apartment
    from cvo_ros.sim.noise import clip_depth
    from cvo_ros.sim.render import Renderer, camera_intrinsics
    from cvo_ros.sim.scenes import to_mjcf

    apt = build_apartment(5, 0)
    _, motion, _ = apartment_streams(5, 0)
    poses = np.concatenate([ep.poses for ep in plan_episodes(apt, motion, frames=40, noise=False)])
    w, h = 128, 72
    steps = {1: (0.25, 0.0, 0.0), 2: (0.0, 0.0, math.radians(30)), 3: (0.0, 0.0, -math.radians(30))}
    with Renderer(to_mjcf(apt, width=w, height=h), width=w, height=h) as renderer:
        def frame(pose):
            rgb, depth = renderer.render(pose)
            return prepare_frame(rgb, clip_depth(depth), width=w, height=h)

        pairs = [(frame(start), frame(geometry.compose(start, d)), a) for start in poses[[3, 17, 31]]
                 for a, d in steps.items()]
    return camera_intrinsics(w, h), pairs


def test_warped_previous_frame_matches_the_current_one_after_the_commanded_step(rendered_steps):
    from cvo_ros.model.network import NOMINAL_STEP, warp_previous
    from cvo_ros.model.preprocess import pack

    camera, pairs = rendered_steps
    cam = torch.tensor([camera.fx, camera.fy, camera.cx, camera.cy])
    for (rgb0, d0), (rgb1, d1), action in pairs:
        x = pack(rgb0[None], d0[None], rgb1[None], d1[None])
        for step, should_match in ((NOMINAL_STEP[action], True), ((0.0, 0.0, 0.0), False)):
            warped = warp_previous(x, torch.tensor([step]), cam)[0]
            hit = warped[3] > 0
            colour = (warped[:3] - x[0, 4:7]).abs().mean(0)[hit]
            depth = (warped[3] - x[0, 7]).abs()[hit] * 9.9  # metres
            share = float(hit.float().mean())
            if should_match:  # a turn keeps about half the view, a step forward most of it
                assert share > (0.7 if action == 1 else 0.35), (action, share)
                assert float(colour.median()) < 0.02 and float(depth.median()) < 0.03, (action, colour.median())
            else:
                assert float(colour.median()) > 0.04 or float(depth.median()) > 0.05, action
        # No depth in frame k: nothing to re-project.
        blind = x.clone()
        blind[:, 7] = 0
        assert not warp_previous(blind, torch.tensor([NOMINAL_STEP[action]]), cam).any()


@pytest.mark.parametrize("pixels", [0.3, 0.6])
def test_the_warp_resolves_motion_below_a_pixel(pixels):
    """What is left of a step after the commanded one is about a pixel at the model's size: a
    turn by a fraction of a pixel must move the warped image by that fraction, not by 0 or 1."""
    from cvo_ros.model.network import DEPTH_MIN_M, DEPTH_SPAN_M, warp_previous

    h, w, f = 36, 64, 50.0
    cam = torch.tensor([f, f, (w - 1) / 2, (h - 1) / 2])
    ramp = torch.linspace(0.0, 1.0, w).expand(h, w)   # frame k-1's colour: one grey level a column
    x = torch.zeros(1, 8, h, w)
    x[0, :3] = ramp
    x[0, 3] = x[0, 7] = (2.0 - DEPTH_MIN_M) / DEPTH_SPAN_M  # a wall 2 m away, depth everywhere
    warped = warp_previous(x, torch.tensor([[0.0, 0.0, pixels / f]]), cam)[0]
    centre = warped[0, :, w // 2 - 8: w // 2 + 8]     # a turn shifts the image centre by f * yaw
    shift = (centre - ramp[:, w // 2 - 8: w // 2 + 8]).abs() * (w - 1)
    assert float(shift.median()) == pytest.approx(pixels, abs=0.03)


def test_a_warped_input_model_needs_the_camera_and_keeps_it(tmp_path):
    from cvo_ros.errors import CheckpointError
    from cvo_ros.model import load_checkpoint, save_checkpoint
    from cvo_ros.model.checkpoint import load_initial
    from cvo_ros.types import Intrinsics

    camera = Intrinsics.from_hfov(341, 192, 79.0)
    with pytest.raises(ValueError, match="camera"):
        build_model(64, 32, "channel", input="warped")
    model = build_model(64, 32, "channel", input="warped", camera=camera, seed=0).eval()
    assert model.in_channels == 8 + 4 + 1
    k = camera.resized(64, 32)
    assert model.camera.tolist() == pytest.approx([k.fx, k.fy, k.cx, k.cy])
    x, action = torch.rand(2, 8, 32, 64), torch.tensor([1, 3])
    path = save_checkpoint(tmp_path / "warped.pt", model)
    back, meta = load_checkpoint(path)
    assert meta["input"] == "warped" and meta["camera"] == pytest.approx([k.fx, k.fy, k.cx, k.cy])
    with torch.no_grad():
        torch.testing.assert_close(back(x, action), model(x, action), rtol=0, atol=0)
    frames = build_model(64, 32, "channel")
    with pytest.raises(CheckpointError, match="input='warped'"):
        load_initial(frames, path)
    blind = build_model(64, 32, "none", input="warped", camera=camera)
    with pytest.raises(CheckpointError, match="frames-input"):
        load_initial(blind, path, drop_action_plane=True)
    # A checkpoint without the action starts a model like it as it is, with drop_action_plane
    # too (a continual run from a model without the action asks for it); another output not.
    chooser = build_model(64, 32, "none", input="warped", camera=camera, mixture=True, refine=True, seed=1)
    chooser_path = save_checkpoint(tmp_path / "chooser.pt", chooser)
    fresh = build_model(64, 32, "none", input="warped", camera=camera, mixture=True, refine=True, seed=2)
    meta, started = load_initial(fresh, chooser_path, drop_action_plane=True)
    assert meta["action"] == "none" and "dropped" not in started
    for (name, a), b in zip(fresh.state_dict().items(), chooser.state_dict().values()):
        assert torch.equal(a, b), name
    with pytest.raises(CheckpointError, match="do not fit"):
        load_initial(blind, chooser_path, drop_action_plane=True)
    with pytest.raises(CheckpointError, match="action='none'"):
        load_initial(model, chooser_path)
    # Started from a checkpoint of another camera, a model keeps the camera of its own data (its
    # refining stage's too) and takes every weight.
    wide = Intrinsics.from_hfov(341, 192, 100.0)
    other = build_model(64, 32, "none", input="warped", camera=wide, mixture=True, refine=True, seed=2)
    load_initial(other, chooser_path)
    for name, value in other.state_dict().items():
        if name.split(".")[-1] == "camera":
            w = wide.resized(64, 32)
            assert value.tolist() == pytest.approx([w.fx, w.fy, w.cx, w.cy]), name
        else:
            assert torch.equal(value, chooser.state_dict()[name]), name


def test_a_warped_input_model_with_the_action_outputs_the_correction_to_the_commanded_step(tmp_path):
    from cvo_ros.errors import CheckpointError
    from cvo_ros.model import load_checkpoint, save_checkpoint
    from cvo_ros.model.network import NOMINAL_STEP
    from cvo_ros.types import Intrinsics

    camera = Intrinsics.from_hfov(64, 32, 79.0)
    x, action = torch.rand(4, 8, 32, 64), torch.tensor([0, 1, 2, 3])
    for input, added in (("warped", torch.tensor([NOMINAL_STEP[a] for a in action.tolist()])), ("frames", 0.0)):
        model = build_model(64, 32, "channel", input=input, camera=camera, seed=0).eval()
        with torch.no_grad():
            model.head.net[-1].weight.zero_()
            model.head.net[-1].bias.copy_(torch.tensor([0.01, -0.02, 0.03]))
            torch.testing.assert_close(model(x, action), torch.tensor([0.01, -0.02, 0.03]).expand(4, 3) + added)
    # A warped checkpoint from before (its output was the whole step) is refused, not misread.
    path = save_checkpoint(tmp_path / "warped.pt", model := build_model(64, 32, "channel", input="warped",
                                                                          camera=camera, seed=0))
    doc = torch.load(path, weights_only=True)
    del doc["meta"]["output"]
    torch.save(doc, path)
    with pytest.raises(CheckpointError, match="train it again"):
        load_checkpoint(path)


def test_a_mixture_model_outputs_the_chosen_step_plus_a_correction_and_chooses(tmp_path):
    from cvo_ros.model import load_checkpoint, save_checkpoint
    from cvo_ros.model.network import HYPOTHESES, NOMINAL_STEP
    from cvo_ros.types import Intrinsics

    camera = Intrinsics.from_hfov(64, 32, 79.0)
    model = build_model(64, 32, "none", input="warped", camera=camera, seed=0, mixture=True).eval()
    correction = torch.tensor([0.01, -0.02, 0.03])
    steps = torch.tensor([NOMINAL_STEP[h] for h in HYPOTHESES])
    x = torch.rand(2, 8, 32, 64)
    with torch.no_grad():
        model.head.net[-1].weight.zero_()
        for i, h in enumerate(HYPOTHESES):   # sure of hypothesis i: its step, plus the correction
            scores = torch.full((len(HYPOTHESES),), -30.0)
            scores[i] = 30.0
            model.head.net[-1].bias.copy_(torch.cat([correction, scores]))
            out, seen = model(x, with_scores=True)
            torch.testing.assert_close(out, (correction + steps[i]).expand(2, 3))
            torch.testing.assert_close(seen.scores, scores.expand(2, -1))
            torch.testing.assert_close(seen.mixed, out)
            torch.testing.assert_close(model(x), out)
            assert model.choose(x).tolist() == [h, h]
        model.head.net[-1].bias.copy_(torch.cat([correction, torch.zeros(len(HYPOTHESES))]))
        torch.testing.assert_close(model(x), (correction + steps.mean(dim=0)).expand(2, 3))   # undecided: the mean
    # The checkpoint says what it is, and builds the same network again.
    loaded, meta = load_checkpoint(save_checkpoint(tmp_path / "mixture.pt", model))
    assert meta["output"] == "step_mixture" and loaded.mixture
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), model(x))
    with pytest.raises(ValueError, match="only a mixture"):
        build_model(64, 32, "none", input="warped", camera=camera).choose(x)
    for action, input in (("channel", "warped"), ("none", "frames")):
        with pytest.raises(ValueError, match="mixture"):
            build_model(64, 32, action, input=input, camera=camera, mixture=True)


def test_a_refining_model_hands_the_step_it_chooses_to_its_second_stage(tmp_path):
    from cvo_ros.model import load_checkpoint, save_checkpoint
    from cvo_ros.model.network import HYPOTHESES
    from cvo_ros.types import Intrinsics

    camera = Intrinsics.from_hfov(64, 32, 79.0)
    model = build_model(64, 32, "none", input="warped", camera=camera, seed=0, mixture=True, refine=True).eval()
    assert model.refiner.action_mode == "channel" and model.refiner.input == "warped"
    torch.testing.assert_close(model.refiner.camera, model.camera)
    handed = []
    model.refiner.register_forward_pre_hook(lambda module, args: handed.append((args[0], args[1].tolist())))
    x = torch.rand(3, 8, 32, 64)
    with torch.no_grad():
        model.head.net[-1].weight.zero_()
        for i, h in enumerate(HYPOTHESES):
            scores = torch.full((len(HYPOTHESES),), -30.0)
            scores[i] = 30.0
            model.head.net[-1].bias.copy_(torch.cat([torch.zeros(3), scores]))
            out, choice = model(x, with_scores=True)
            frames, ids = handed.pop()
            assert ids == [h] * 3 and model.choose(x).tolist() == [h] * 3
            torch.testing.assert_close(frames, x, rtol=0, atol=0)       # the frames alone: it warps them itself
            torch.testing.assert_close(out, model.refiner(x, torch.full((3,), h)))
            torch.testing.assert_close(choice.mixed, choice.mixed[:1].expand(3, 3))
            handed.clear()   # choose and the direct call above went through the hook too
        # In training it is handed the step nearest each target (a pair without one: the chosen step).
        target = torch.tensor([[0.24, 0.05, 0.1], [0.0, 0.01, 0.45], [float("nan")] * 3])
        model(x, target=target)
        assert handed.pop()[1] == [1, 2, HYPOTHESES[-1]]
    loaded, meta = load_checkpoint(save_checkpoint(tmp_path / "refined.pt", model))
    assert meta["output"] == "step_mixture_refined" and loaded.refine and loaded.mixture
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), model(x))
    with pytest.raises(ValueError, match="only a mixture model refines"):
        build_model(64, 32, "none", input="warped", camera=camera, refine=True)


def test_the_mixture_learns_its_choice_from_the_displacements_not_the_actions():
    from cvo_ros.model.network import CHOICE_WEIGHT
    from cvo_ros.types import Intrinsics

    model = build_model(64, 32, "none", input="warped", camera=Intrinsics.from_hfov(64, 32, 79.0), seed=0,
                        mixture=True)
    # A step forward with a slip, a short left turn, a right turn cut short, a step forward turning.
    target = torch.tensor([[0.24, 0.06, 0.1], [0.0, 0.01, 0.4], [0.02, 0.0, -0.3], [0.26, 0.0, -0.02]])
    nearest = torch.tensor([0, 1, 2, 0])
    sure = torch.full((4, 3), -20.0)
    sure[torch.arange(4), nearest] = 20.0
    assert float(model.choice_loss(sure, target)) < 1e-6
    wrong = sure.roll(1, dims=1)
    torch.testing.assert_close(model.choice_loss(wrong, target),
                               CHOICE_WEIGHT * torch.nn.functional.cross_entropy(wrong, nearest))
    # Pairs without a target (an unverified geometric label) teach nothing.
    labelled = torch.tensor([True, False, True, False])
    torch.testing.assert_close(model.choice_loss(wrong, target, labelled),
                               CHOICE_WEIGHT * torch.nn.functional.cross_entropy(wrong[labelled], nearest[labelled]))
    assert float(model.choice_loss(wrong, target, torch.zeros(4, dtype=torch.bool))) == 0.0


def test_a_warped_input_model_without_the_action_sees_frame_k_minus_1_moved_by_every_step():
    from cvo_ros.model.network import HYPOTHESES, NOMINAL_STEP, warp_previous
    from cvo_ros.types import Intrinsics

    camera = Intrinsics.from_hfov(64, 32, 79.0)
    model = build_model(64, 32, "none", input="warped", camera=camera, seed=0).eval()
    assert model.in_channels == 8 + 4 * 3
    seen = []
    model.encoder.stem[0].register_forward_hook(lambda module, args, out: seen.append(args[0]))
    x = torch.rand(2, 8, 32, 64)
    x[:, [3, 7]] = 0.2 + 0.1 * x[:, [3, 7]]  # depth everywhere
    with torch.no_grad():
        model(x)
    stem_input = seen[0]
    torch.testing.assert_close(stem_input[:, :8], x, rtol=0, atol=0)
    for i, h in enumerate(HYPOTHESES):
        step = torch.tensor([NOMINAL_STEP[h]] * 2)
        torch.testing.assert_close(stem_input[:, 8 + 4 * i: 12 + 4 * i], warp_previous(x, step, model.camera),
                                   rtol=0, atol=0)
