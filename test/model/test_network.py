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
