"""Checkpoints: one file with the weights and everything needed to run them.

The file is a ``torch.save`` of ``{"format": "cvo_ros.checkpoint", "version": N, "meta": {...},
"state_dict": {...}}`` holding only tensors, numbers, strings, lists and dicts, so that it
loads with ``torch.load(weights_only=True)``. ``meta`` holds: width, height, action, backbone,
channels, normalisation, dropout, input (and a warped input's camera and output), trained_on,
version (the model's own version, e.g. a learner's update counter), val_mae / val_rmse per
component, action_prior, and anything a caller adds.
Weights may be stored as float16 (``half=True``) to halve the file; they load back as float32.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..errors import CheckpointError
from ..types import Intrinsics
from .network import ACTION_MODES, BACKBONES, DROPOUT, build_model
from .shards import fsync_dir

FORMAT = "cvo_ros.checkpoint"
FORMAT_VERSION = 1
REQUIRED_META = ("width", "height", "action", "backbone")
# meta["output"] of a warped-input model with the action: it outputs the correction to the
# commanded step (the step is added inside the network). Earlier ones output the whole step.
CORRECTION = "step_correction"
# meta["output"] of a warped-input model without the action that chooses among the steps: a
# mixture of them plus a correction (network.VONet, ``mixture=True``).
MIXTURE = "step_mixture"
# ... whose chosen step a second stage corrects (``refine=True``).
REFINED = "step_mixture_refined"


def plain(value):
    """``value`` made of plain JSON types (checkpoint meta: weights_only=True refuses arbitrary
    objects; learner state files: JSON)."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise CheckpointError(f"checkpoint meta: cannot store {type(value).__name__} {value!r}")


def model_meta(model) -> dict:
    """The meta a checkpoint needs to rebuild ``model`` (a ``VONet``)."""
    from .preprocess import NORMALISATION

    meta = {"width": model.width, "height": model.height, "action": model.action_mode,
            "backbone": model.backbone, "input": model.input, "channels": model.in_channels,
            "normalisation": NORMALISATION}
    if model.input == "warped":
        meta["camera"] = [float(v) for v in model.camera]  # fx, fy, cx, cy at the model's resolution
        if model.action_mode != "none":
            meta["output"] = CORRECTION
        elif model.mixture:
            meta["output"] = REFINED if model.refine else MIXTURE
    meta["dropout"] = model.dropout
    return meta


def save_checkpoint(path, model, *, meta: dict | None = None, half: bool = False) -> Path:
    """Write ``model`` and ``meta`` to ``path`` atomically (temp file + os.replace), on the disk
    when this returns: the learner marks an apartment learned with the checkpoint's path next,
    and a power cut must not leave that mark naming a torn file."""
    import torch

    path = Path(path)
    full = {**model_meta(model), **(meta or {})}
    state = {k: (v.detach().cpu().half() if half and v.is_floating_point() else v.detach().cpu().clone())
             for k, v in model.state_dict().items()}
    doc = {"format": FORMAT, "version": FORMAT_VERSION, "meta": plain(full), "state_dict": state}
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(doc, f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a checkpoint is meant to be shared
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _load_reason(err: Exception) -> str:
    """``torch.load``'s reason in one line. A refusal of its weights-only unpickler comes
    wrapped in advice to load the file with arbitrary code execution allowed: a checkpoint of
    this project never needs that, and a file that needs it is not one."""
    text = str(err).split("WeightsUnpickler error:", 1)[-1]
    line = next((line.strip() for line in text.splitlines() if line.strip()), type(err).__name__)
    return line.split(". ", 1)[0]  # the reason; what follows is advice


def checkpoint_file(path) -> Path:
    """``path`` as a Path; CheckpointError when no file is there."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    return path


def _read(path):
    import pickle
    import zipfile

    import torch

    path = checkpoint_file(path)
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, zipfile.BadZipFile, ValueError) as err:
        raise CheckpointError(f"{path}: not a readable checkpoint ({_load_reason(err)})") from err
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a cvo_ros checkpoint (no {FORMAT!r} header)")
    version = doc.get("version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format version {version} is newer than this "
                              f"cvo_ros reads ({FORMAT_VERSION}); update cvo_ros")
    meta = doc.get("meta")
    missing = [k for k in REQUIRED_META if not isinstance(meta, dict) or k not in meta]
    if missing:
        raise CheckpointError(f"{path}: checkpoint meta lacks {missing}")
    if meta["action"] not in ACTION_MODES or meta["backbone"] not in BACKBONES:
        raise CheckpointError(f"{path}: unknown action mode {meta['action']!r} or backbone {meta['backbone']!r}")
    return doc


def read_meta(path) -> dict:
    """A checkpoint's meta, checked, without building the model."""
    return dict(_read(path)["meta"])


def load_checkpoint(path, *, width: int | None = None, height: int | None = None,
                    action: str | None = None, backbone: str | None = None):
    """``(model, meta)`` from ``path``; the model is float32, on the CPU, in eval mode.

    ``width`` / ``height`` / ``action`` / ``backbone``, when given, are the use the caller has in mind: a
    checkpoint made for another raises ``CheckpointError`` saying so.
    """
    doc = _read(path)
    meta = dict(doc["meta"])
    wanted = {"width": width, "height": height, "action": action, "backbone": backbone}
    for key, value in wanted.items():
        if value is not None and meta[key] != value:
            raise CheckpointError(f"{path}: checkpoint has {key}={meta[key]!r}, but {value!r} was requested "
                                  f"(it was trained at {meta['width']}x{meta['height']}, action={meta['action']!r})")
    try:
        width, height = int(meta["width"]), int(meta["height"])
        camera = meta.get("camera")
        if camera is not None:
            camera = Intrinsics(width, height, *(float(v) for v in camera))
        if meta.get("input") == "warped" and meta["action"] != "none" and meta.get("output") != CORRECTION:
            raise ValueError("a warped-input model with the action now adds its output to the commanded step, "
                             "and this one was trained before it did: train it again")
        model = build_model(width, height, meta["action"], meta["backbone"], input=meta.get("input", "frames"),
                            camera=camera, dropout=float(meta.get("dropout", DROPOUT)),
                            mixture=meta.get("output") in (MIXTURE, REFINED), refine=meta.get("output") == REFINED)
    except (ValueError, TypeError) as err:
        raise CheckpointError(f"{path}: cannot build the model its meta describes: {err}") from err
    if "channels" in meta and int(meta["channels"]) != model.in_channels:
        raise CheckpointError(f"{path}: meta says {meta['channels']} input channels, the model takes {model.in_channels}")
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in doc["state_dict"].items()}
    try:
        model.load_state_dict(state)
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit a {meta['backbone']} model at "
                              f"{meta['width']}x{meta['height']} with action={meta['action']!r}: {err}") from err
    model.eval()
    return model, meta


def load_initial(model, path, *, drop_action_plane: bool = False) -> tuple[dict, str]:
    """Start ``model`` (a fresh ``VONet``) from the weights of checkpoint ``path`` -> (the
    checkpoint's meta, a description of the start for logs and results).

    The checkpoint must match the model's resolution, backbone, input, output and action mode,
    except that with ``drop_action_plane`` an ``action="channel"`` checkpoint may start an
    ``action="none"`` model: every weight is taken but the stem's input weights for the action
    plane (``network.drop_action_plane``), so the network starts from what the action model
    learnt about motion and only has to learn to tell the action from the frames. A checkpoint
    that already has no action starts such a model as it is.
    """
    from .network import drop_action_plane as without_plane

    start, meta = load_checkpoint(path, width=model.width, height=model.height, backbone=model.backbone)
    dropping = drop_action_plane and model.action_mode == "none" and meta["action"] == "channel"
    if dropping and model.input != "frames":
        raise CheckpointError(f"{path}: the action plane can be dropped only from a frames-input model (a warped "
                              "model without the action warps by every step: its stem takes other planes)")
    if not dropping and meta["action"] != model.action_mode:
        raise CheckpointError(f"{path}: checkpoint has action={meta['action']!r}, the model to start has "
                              f"action={model.action_mode!r}")
    if meta.get("input", "frames") != model.input:
        raise CheckpointError(f"{path}: checkpoint has input={meta.get('input', 'frames')!r}, the model to start "
                              f"has input={model.input!r}")
    # The weights, not the camera: a warped-input model re-projects with the camera of the data
    # it is built for (its buffers ``camera``, the refining stage's too), not the checkpoint's.
    own = model.state_dict()
    state = {k: own[k] if k.split(".")[-1] == "camera" and k in own else v for k, v in start.state_dict().items()}
    try:
        model.load_state_dict(without_plane(state) if dropping else state)
    except RuntimeError as err:  # another output (mixture, refining second stage) or width
        raise CheckpointError(f"{path}: its weights do not fit the model to start (output "
                              f"{meta.get('output', 'motion')!r}): {err}") from err
    return meta, str(path) + (" (action plane dropped)" if dropping else "")


def pretrained_path() -> Path:
    """The pretrained checkpoint shipped with the package (``cvo_ros/data/pretrained.pt``)."""
    from importlib.resources import files

    path = Path(str(files("cvo_ros").joinpath("data", "pretrained.pt")))
    if not path.is_file():
        raise CheckpointError(f"{path}: the pretrained checkpoint is not installed")
    return path
