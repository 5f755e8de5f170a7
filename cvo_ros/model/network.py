"""The visual odometry network of Zhao et al. (2021), the whole of it in one file.

Top down: ``VONet`` = ``Encoder`` (a GroupNorm ResNet at half width) -> ``Compression``
(3x3 conv to ``C`` channels, so that the flattened features stay near 2048 at any resolution)
-> ``Head`` (dropout, 512 hidden, dropout, 3 outputs). The action enters either as one more
constant input plane (``action="channel"``) or as a learned embedding concatenated to the
flattened features (``action="embedding"``). ``build_model`` is the one public factory.

``input="warped"`` adds frame k-1 re-projected into frame k's view (four planes: colour, depth)
as if the robot had moved exactly as commanded (through frame k's depth, ``warp_previous``), so
that the network sees what the step did differently, a few pixels, rather than the whole step (a
turn moves the image by about a third of its width). With the action, frame k-1 is warped by the
commanded step, and the network's output is added to that step: it says what the step did
differently, not the whole step. Without it, by each step the robot can be commanded (forward,
left, right: 12 planes), so that the network sees which one the frames agree with and then what
is left of it. It outputs the motion itself, or with ``mixture=True`` three scores, whose softmax
weighs the three steps, plus a correction to their weighted sum. The scores learn from their own
loss (``choice_loss``: a cross-entropy against the step nearest each true displacement, never
the action), which the trainer adds to eq. 1; through eq. 1 alone they never chose (softmax
weights about 0.4 / 0.25 / 0.35 on every action after three epochs). Such a model chooses the
step a robot took without being told (``choose``), for a model with the action to correct.
With ``refine=True`` as well, the step it chooses is handed, as if commanded, to a second warped
network with the action (``VONet.refiner``), which sees frame k-1 warped by that step alone and
corrects it: one network, run twice, that is never given the action. Choosing alone, the mixture's
correction still has to find which of three warps to read (1.02x dead reckoning), where a model
handed the one warp is at 0.21x. In training the second stage is handed the step nearest the true
displacement (the target the scores learn), in use the one they choose.
It needs the camera the model was trained for (``VONet.set_camera``; the checkpoint keeps it).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn

from ..types import FORWARD_STEP_M, TURN_STEP_RAD, Intrinsics

ACTION_MODES = ("none", "channel", "embedding")
INPUTS = ("frames", "warped")
BACKBONES = ("resnet18", "resnet50")
GROUPS = 16               # GroupNorm groups in the encoder
BASE_WIDTH = 32           # half of ResNet's 64
STRIDE = 32               # total stride of the encoder
FEATURES = 2048           # target size of the flattened features
HIDDEN = 512
DROPOUT = 0.2
EMBEDDING_ACTIONS = 5     # stop, forward, left, right, and one spare id for "unknown"
EMBEDDING_DIM = 32
IMAGE_CHANNELS = 8        # [rgb_{k-1}, depth_{k-1}, rgb_k, depth_k]
RESNET50_WIDTH = 64       # the paper's ResNet-50 runs at full width (see compression_channels)

# The constant input plane per action id: stop and forward 0, left -1, right +1 (the mapping of
# the paper's code, so that an action-channel model reads the action as that code fed it).
ACTION_PLANE = (0.0, 0.0, -1.0, 1.0)

# Each action id's commanded step (dx, dy, dyaw) for the warped input; the spare id moves not.
NOMINAL_STEP = ((0.0, 0.0, 0.0), (FORWARD_STEP_M, 0.0, 0.0), (0.0, 0.0, TURN_STEP_RAD), (0.0, 0.0, -TURN_STEP_RAD),
                (0.0, 0.0, 0.0))
WARPED_CHANNELS = 4       # [rgb, depth] of frame k-1 seen from frame k's commanded pose
HYPOTHESES = (1, 2, 3)    # the action ids a model without the action warps by: forward, left, right
# Each hypothesis' scale when choosing the one nearest a displacement (m, m, rad): a step, a turn.
CHOICE_SCALE = (FORWARD_STEP_M, FORWARD_STEP_M, TURN_STEP_RAD)
CHOICE_WEIGHT = 0.01      # the choice's cross-entropy against eq. 1 (about 1e-2 for these models)
DEPTH_MIN_M, DEPTH_SPAN_M = 0.1, 9.9  # the packed depth planes' normalisation (preprocess.NORMALISATION)


class Choice(NamedTuple):
    """What a mixture model's forward pass with ``with_scores`` gives besides its estimate."""

    scores: torch.Tensor          # (B, hypotheses): the steps' scores, for ``choice_loss``
    mixed: torch.Tensor           # (B, 3): the mixture's own estimate (a refining model's first stage)


def compression_channels(width: int, height: int) -> int:
    """C = round(2048 / cells): keeps the flattened features near 2048 at any resolution."""
    cells = math.ceil(width / STRIDE) * math.ceil(height / STRIDE)
    return max(1, int(round(FEATURES / cells)))


def feature_cells(width: int, height: int) -> int:
    return math.ceil(width / STRIDE) * math.ceil(height / STRIDE)


def _conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, cin: int, planes: int, stride: int = 1):
        super().__init__()
        cout = planes * self.expansion
        self.conv1 = _conv3x3(cin, planes, stride)
        self.norm1 = nn.GroupNorm(GROUPS, planes)
        self.conv2 = _conv3x3(planes, cout)
        self.norm2 = nn.GroupNorm(GROUPS, cout)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut = _shortcut(cin, cout, stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.norm1(self.conv1(x)))
        out = self.norm2(self.conv2(out))
        return self.relu(out + self.shortcut(x))


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin: int, planes: int, stride: int = 1):
        super().__init__()
        cout = planes * self.expansion
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.norm1 = nn.GroupNorm(GROUPS, planes)
        self.conv2 = _conv3x3(planes, planes, stride)
        self.norm2 = nn.GroupNorm(GROUPS, planes)
        self.conv3 = nn.Conv2d(planes, cout, 1, bias=False)
        self.norm3 = nn.GroupNorm(GROUPS, cout)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut = _shortcut(cin, cout, stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.norm1(self.conv1(x)))
        out = self.relu(self.norm2(self.conv2(out)))
        out = self.norm3(self.conv3(out))
        return self.relu(out + self.shortcut(x))


def _shortcut(cin: int, cout: int, stride: int) -> nn.Module:
    if stride == 1 and cin == cout:
        return nn.Identity()
    return nn.Sequential(nn.Conv2d(cin, cout, 1, stride=stride, bias=False), nn.GroupNorm(GROUPS, cout))


class Encoder(nn.Module):
    """GroupNorm ResNet: stem (7x7/2 conv, GN, ReLU, 3x3/2 max-pool) and four stages."""

    def __init__(self, in_channels: int, *, block: type[nn.Module], layers: tuple[int, ...], base: int):
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, base, 7, stride=2, padding=3, bias=False),
            nn.GroupNorm(GROUPS, base),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, stride=2, padding=1),
        )
        stages, cin = [], base
        for i, blocks in enumerate(layers):
            planes = base * 2**i
            stage = []
            for j in range(blocks):
                stage.append(block(cin, planes, 2 if (i > 0 and j == 0) else 1))
                cin = planes * block.expansion
            stages.append(nn.Sequential(*stage))
        self.stages = nn.Sequential(*stages)
        self.out_channels = cin

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, in, H, W) -> (B, out_channels, ceil(H/32), ceil(W/32))."""
        return self.stages(self.stem(x))


class Compression(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = _conv3x3(cin, cout)
        self.norm = nn.GroupNorm(1, cout)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, cin, h, w) -> (B, C * h * w) flattened."""
        return torch.flatten(self.relu(self.norm(self.conv(x))), 1)


class Head(nn.Module):
    def __init__(self, features: int, dropout: float = DROPOUT, outputs: int = 3):
        super().__init__()
        self.net = nn.Sequential(
            nn.Dropout(dropout), nn.Linear(features, HIDDEN), nn.ReLU(inplace=True),
            nn.Dropout(dropout), nn.Linear(HIDDEN, outputs),
        )
        # A small, well-conditioned start for the regression output (Zhao et al.).
        nn.init.orthogonal_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        """f: (B, features) -> (B, outputs): (dx, dy, dyaw) first, then any scores."""
        return self.net(f)


def warp_previous(x: torch.Tensor, step: torch.Tensor, camera: torch.Tensor) -> torch.Tensor:
    """Frame k-1's colour and depth planes of ``x`` (B, 8, H, W, packed) as frame k would see
    them had the robot moved by ``step`` (B, 3) (dx, dy, dyaw) -> (B, 4, H, W).

    Each pixel of frame k goes back to 3-D through its depth, moves by ``step`` into frame k-1
    (level camera on the robot's vertical axis, REP-103 axes) and reads frame k-1 there,
    bilinearly: the motion left over from the commanded step is a pixel or less at the model's
    resolution, and reading the nearest pixel would bury it in half a pixel of rounding. Its
    depth is given as frame k would measure it, so that a step done as commanded leaves colour
    and depth alike where the views overlap. A pixel with no depth, one that lands outside frame
    k-1 or next to its holes, or behind the camera, is 0 in all four planes (what an invalid
    depth is in the packed input). ``camera``: (fx, fy, cx, cy) in pixels.
    """
    _, _, h, w = x.shape
    fx, fy, cx, cy = camera[0], camera[1], camera[2], camera[3]
    z = x[:, 7] * DEPTH_SPAN_M + DEPTH_MIN_M
    j = torch.arange(w, dtype=x.dtype, device=x.device).view(1, 1, w)
    i = torch.arange(h, dtype=x.dtype, device=x.device).view(1, h, 1)
    left = -(j - cx) * z / fx   # the level frame: x forward (the depth), y left, z up
    up = -(i - cy) * z / fy
    dx, dy, yaw = (step[:, k].to(x.dtype).view(-1, 1, 1) for k in range(3))
    c, s = torch.cos(yaw), torch.sin(yaw)
    forward = c * z - s * left + dx
    lateral = s * z + c * left + dy
    seen = (x[:, 7] > 0) & (forward > DEPTH_MIN_M)
    forward = torch.where(seen, forward, torch.ones_like(forward))
    u = fx * (-lateral) / forward + cx
    v = fy * (-up) / forward + cy
    grid = torch.stack([2.0 * u / (w - 1) - 1.0, 2.0 * v / (h - 1) - 1.0], dim=-1)
    out = nn.functional.grid_sample(x[:, :4], grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    valid = nn.functional.grid_sample((x[:, 3:4] > 0).to(x.dtype), grid, mode="bilinear", padding_mode="zeros",
                                      align_corners=True)
    hit = seen & (valid[:, 0] > 0.999)  # all four neighbours have depth: a hole's 0 would pull it near
    depth = out[:, 3] * DEPTH_SPAN_M + DEPTH_MIN_M - (forward - z)
    out = torch.cat([out[:, :3], ((depth - DEPTH_MIN_M) / DEPTH_SPAN_M).clamp(0.0, 1.0).unsqueeze(1)], dim=1)
    return out * hit.unsqueeze(1).to(x.dtype)


class VONet(nn.Module):
    """Displacement of frame k in frame k-1 from an RGB-D pair (and the commanded action)."""

    def __init__(self, width: int, height: int, *, action: str = "none", backbone: str = "resnet18",
                 input: str = "frames", dropout: float = DROPOUT, mixture: bool = False, refine: bool = False):
        super().__init__()
        if action not in ACTION_MODES:
            raise ValueError(f"action must be one of {ACTION_MODES}, got {action!r}")
        if backbone not in BACKBONES:
            raise ValueError(f"backbone must be one of {BACKBONES}, got {backbone!r}")
        if input not in INPUTS:
            raise ValueError(f"input must be one of {INPUTS}, got {input!r}")
        if width < 1 or height < 1:
            raise ValueError(f"resolution must be positive, got {width}x{height}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout}")
        if mixture and not (input == "warped" and action == "none"):
            raise ValueError("a mixture of the steps is a warped-input model's without the action")
        if refine and not mixture:
            raise ValueError("only a mixture model refines the step it chooses")
        self.mixture, self.refine = bool(mixture), bool(refine)
        self.dropout = float(dropout)
        self.width, self.height, self.action_mode, self.backbone, self.input = width, height, action, backbone, input
        warps = 0 if input != "warped" else 1 if action != "none" else len(HYPOTHESES)
        self.in_channels = IMAGE_CHANNELS + WARPED_CHANNELS * warps + (1 if action == "channel" else 0)
        if backbone == "resnet18":
            self.encoder = Encoder(self.in_channels, block=BasicBlock, layers=(2, 2, 2, 2), base=BASE_WIDTH)
        else:
            self.encoder = Encoder(self.in_channels, block=Bottleneck, layers=(3, 4, 6, 3), base=RESNET50_WIDTH)
        channels = compression_channels(width, height)
        self.compression = Compression(self.encoder.out_channels, channels)
        features = channels * feature_cells(width, height)
        self.embedding = None
        if action == "embedding":
            self.embedding = nn.Embedding(EMBEDDING_ACTIONS, EMBEDDING_DIM)
            features += EMBEDDING_DIM
        self.head = Head(features, dropout, outputs=3 + (len(HYPOTHESES) if self.mixture else 0))
        self.register_buffer("action_plane", torch.tensor(ACTION_PLANE + (0.0,)), persistent=False)
        if input == "warped":
            self.register_buffer("nominal_step", torch.tensor(NOMINAL_STEP), persistent=False)
            self.register_buffer("camera", torch.zeros(4))  # (fx, fy, cx, cy): in the state dict
            self.register_buffer("hypothesis_step", torch.tensor([NOMINAL_STEP[h] for h in HYPOTHESES]),
                                 persistent=False)
            self.register_buffer("choice_scale", torch.tensor(CHOICE_SCALE), persistent=False)
        self.refiner = VONet(width, height, action="channel", input="warped", dropout=dropout) if refine else None

    def set_camera(self, intrinsics: Intrinsics) -> None:
        """The camera a warped-input model re-projects with, at the model's resolution."""
        k = intrinsics.resized(self.width, self.height)
        self.camera.copy_(torch.tensor([k.fx, k.fy, k.cx, k.cy]))
        if self.refiner is not None:
            self.refiner.set_camera(intrinsics)

    def forward(self, x: torch.Tensor, action: torch.Tensor | None = None, with_scores: bool = False,
                target: torch.Tensor | None = None):
        """x: float (B, 8, H, W); action: long (B,) action ids -> float (B, 3) (dx, dy, dyaw), and
        with ``with_scores`` a mixture model's ``Choice`` too (for ``choice_loss``). ``target``
        (B, 3), in training: a refining model's second stage is handed the step nearest each
        (finite) target instead of the one chosen."""
        if self.action_mode != "none" and action is None:
            raise ValueError(f"a model with action={self.action_mode!r} needs the action ids")
        commanded = None
        if self.input == "warped":
            if self.action_mode == "none":
                steps = [step.expand(x.shape[0], 3) for step in self.hypothesis_step]
            else:
                commanded = self.nominal_step[action.clamp(0, len(NOMINAL_STEP) - 1)]
                steps = [commanded]
            x = torch.cat([x, *(warp_previous(x, step, self.camera) for step in steps)], dim=1)
        if self.action_mode == "channel":
            plane = self.action_plane[action.clamp(0, len(ACTION_PLANE))]
            plane = plane.to(x.dtype).view(-1, 1, 1, 1).expand(-1, 1, x.shape[2], x.shape[3])
            x = torch.cat([x, plane], dim=1)
        f = self.compression(self.encoder(x))
        if self.embedding is not None:
            f = torch.cat([f, self.embedding(action.clamp(0, EMBEDDING_ACTIONS - 1))], dim=1)
        out = self.head(f)
        if commanded is not None:
            # It sees what the step did differently from the command: it says that, on top of the command.
            out = out + commanded.to(out.dtype)
        elif self.mixture:
            scores = out[:, 3:]
            mixed = out[:, :3] + torch.softmax(scores, dim=1) @ self.hypothesis_step.to(out.dtype)
            out = mixed
            if self.refiner is not None:
                pick = chosen_actions(scores)
                if target is not None:
                    known = torch.isfinite(target).all(dim=1)
                    nearest = hypothesis_actions(self.nearest(torch.nan_to_num(target)))
                    pick = torch.where(known, nearest, pick)
                out = self.refiner(x[:, :IMAGE_CHANNELS], pick)
            if with_scores:
                return out, Choice(scores, mixed)
        return out

    def nearest(self, target: torch.Tensor) -> torch.Tensor:
        """(B,) the index of the hypothesis nearest each displacement of ``target`` (B, 3), in
        units of a step and a turn."""
        steps = self.hypothesis_step.to(target.dtype)
        return (((target[:, None, :] - steps[None]) / self.choice_scale.to(target.dtype)) ** 2).sum(dim=2).argmin(dim=1)

    def choice_loss(self, scores: torch.Tensor, target: torch.Tensor, labelled: torch.Tensor | None = None):
        """A mixture model's scores (B, hypotheses) against the hypothesis nearest each ``target``
        displacement (B, 3), in units of a step and a turn: the weighted cross-entropy the trainer
        adds to eq. 1. The targets are the displacements themselves, never the action. ``labelled``
        (B,) bool leaves out pairs without a target."""
        loss = nn.functional.cross_entropy(scores, self.nearest(torch.nan_to_num(target)), reduction="none")
        if labelled is not None:
            loss = loss[labelled]
        return CHOICE_WEIGHT * (loss.mean() if len(loss) else scores.sum() * 0.0)

    def choose(self, x: torch.Tensor) -> torch.Tensor:
        """A mixture model's choice of the step each pair of ``x`` took -> long (B,) action ids."""
        if not self.mixture:
            raise ValueError("only a mixture model chooses a step")
        return chosen_actions(self.forward(x, with_scores=True)[1].scores)


def chosen_actions(scores: torch.Tensor) -> torch.Tensor:
    """A mixture model's scores (B, hypotheses) -> long (B,) the action ids of the steps they choose."""
    return hypothesis_actions(scores.argmax(dim=1))


def hypothesis_actions(index: torch.Tensor) -> torch.Tensor:
    """Indices into ``HYPOTHESES`` (B,) -> long (B,) their action ids."""
    return torch.tensor(HYPOTHESES, dtype=torch.long, device=index.device)[index]


def build_model(width: int, height: int, action: str = "none", backbone: str = "resnet18", *,
                input: str = "frames", camera: Intrinsics | None = None, seed: int | None = None,
                dropout: float = DROPOUT, mixture: bool = False, refine: bool = False) -> VONet:
    """The VO network for ``width`` x ``height`` inputs; see ``VONet.forward`` for shapes.

    ``input``: "frames" (the paper's) or "warped" (see the module doc), which needs ``camera``:
    the intrinsics of the frames it will see (at any resolution: they are scaled to the model's).
    ``seed``: the initial weights are those torch's generator seeded with it gives (the
    caller's generator state is left as it was); None draws from the current state. ``dropout``:
    the head's (the paper's 0.2 by default; it only acts in training). ``mixture``: a warped model
    without the action that chooses among the steps, and ``refine`` one that corrects the step it
    chooses with a second stage (module doc)."""
    if input == "warped" and camera is None:
        raise ValueError("input='warped' needs the camera's intrinsics")
    from contextlib import nullcontext

    from .seeding import torch_seeded

    with nullcontext() if seed is None else torch_seeded(seed):
        model = VONet(width, height, action=action, backbone=backbone, input=input, dropout=dropout,
                      mixture=mixture, refine=refine)
    if camera is not None and input == "warped":
        model.set_camera(camera)
    return model


def drop_action_plane(state: dict) -> dict:
    """An ``action="channel"`` model's state dict -> one for the same network with
    ``action="none"``: the stem's input weights for the action plane (its last input channel)
    are removed, everything else is kept. Exact for pairs whose plane is 0 (forward steps)."""
    key = "encoder.stem.0.weight"
    weight = state[key]
    if weight.shape[1] != IMAGE_CHANNELS + 1:
        raise ValueError(f"{key} takes {weight.shape[1]} input channels; an action-plane model takes "
                         f"{IMAGE_CHANNELS + 1}")
    out = dict(state)
    out[key] = weight[:, :IMAGE_CHANNELS].clone()
    return out


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
