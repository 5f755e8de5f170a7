"""The one inference path from a frame pair (and the commanded action) to a displacement.

Used by ``cvo eval`` (through the same ``preprocess`` functions the stores use) and by the VO
node: frames are brought to the stored form (``prepare_frame``: resize, uint8 / uint16 mm),
packed (``pack``), and run in eval mode under ``torch.inference_mode``. The last prepared frame
is cached, so that a stream of pairs (k-1, k), (k, k+1) resizes each frame once.
"""

from __future__ import annotations

import threading

import numpy as np

from ..errors import CheckpointError
from ..types import Action, Frame
from .preprocess import pack, prepare_frame


class Estimator:
    """Displacements ``(dx, dy, dyaw)`` of frame k in frame k-1 from a model and its meta."""

    def __init__(self, model, meta: dict, *, threads: int | None = None, device: str = "cpu"):
        import torch

        if threads:
            torch.set_num_threads(int(threads))
        self.model = model.to(device).eval()
        self.meta = dict(meta)
        self.device = device
        self.width, self.height = int(meta["width"]), int(meta["height"])
        if (getattr(model, "width", self.width), getattr(model, "height", self.height)) != (self.width, self.height):
            raise CheckpointError(f"model is {model.width}x{model.height} but meta says {self.width}x{self.height}")
        self._cache: list[tuple[object, tuple[np.ndarray, np.ndarray]]] = []
        self._input = None
        self._lock = threading.Lock()

    @classmethod
    def from_checkpoint(cls, path, *, threads: int | None = None, device: str = "cpu", **expect) -> Estimator:
        """``expect`` (width=, height=, action=) is checked against the checkpoint."""
        from .checkpoint import load_checkpoint

        model, meta = load_checkpoint(path, **expect)
        return cls(model, meta, threads=threads, device=device)

    @property
    def uses_action(self) -> bool:
        return self.meta.get("action", "none") != "none"

    def prepare(self, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """``frame`` in stored form at the model resolution (cached for the last two frames)."""
        for obj, prepared in self._cache:
            if obj is frame:
                return prepared
        prepared = prepare_frame(frame.rgb, frame.depth, width=self.width, height=self.height)
        self._cache = [self._cache[-1], (frame, prepared)] if self._cache else [(frame, prepared)]
        return prepared

    def estimate(self, prev: Frame, curr: Frame, action: Action | int | None = None) -> np.ndarray:
        """One pair -> float64 (3,) ``(dx, dy, dyaw)``."""
        return self.estimate_batch([prev], [curr], [action])[0]

    def estimate_batch(self, prevs, currs, actions=None) -> np.ndarray:
        """Lists of frames (and actions) -> float64 (B, 3)."""
        prevs, currs = list(prevs), list(currs)
        if len(prevs) != len(currs):
            raise ValueError(f"{len(prevs)} previous frames for {len(currs)} current frames")
        if not prevs:
            return np.zeros((0, 3))
        a = [self.prepare(f) for f in prevs]
        b = [self.prepare(f) for f in currs]
        return self.estimate_stored(np.stack([r for r, _ in a]), np.stack([d for _, d in a]),
                                    np.stack([r for r, _ in b]), np.stack([d for _, d in b]),
                                    self._actions(actions, len(prevs)))

    def _actions(self, actions, n: int) -> np.ndarray:
        if actions is None:
            actions = [None] * n
        ids = np.array([Action.STOP if a is None else int(a) for a in actions], dtype=np.int64)
        if self.uses_action and any(a is None for a in actions):
            raise ValueError(f"this model (action={self.meta['action']!r}) needs the commanded action")
        return ids

    def estimate_stored(self, rgb_prev, depth_prev, rgb_curr, depth_curr, action) -> np.ndarray:
        """Frames already in stored form: uint8 (B, h, w, 3), uint16 mm (B, h, w), action (B,)."""
        import torch

        # The input tensor is reused between calls of one size: the model never keeps it, and a
        # fresh 2 MB allocation per frame measured about 1 ms at 341x192 with two threads.
        with self._lock:  # one caller at a time owns the reused input (pack makes a new one on a size change)
            x = pack(rgb_prev, depth_prev, rgb_curr, depth_curr, out=self._input)
            self._input = x
            act = torch.as_tensor(np.asarray(action, dtype=np.int64))
            with torch.inference_mode():
                if self.device != "cpu":
                    x, act = x.to(self.device), act.to(self.device)
                out = self.model(x, act)
            return out.float().cpu().numpy().astype(np.float64)

    def estimate_store(self, store, *, batch_size: int = 64, progress: bool = False) -> np.ndarray:
        """Every pair of a ``PairStore`` (at the model resolution) -> float64 (N, 3)."""
        if (store.width, store.height) != (self.width, self.height) and len(store):
            raise CheckpointError(f"store is {store.width}x{store.height}, the model takes {self.width}x{self.height}")
        out = np.zeros((len(store), 3))
        starts = range(0, len(store), batch_size)
        if progress:
            from tqdm import tqdm

            starts = tqdm(starts, desc="estimate", unit="batch", leave=False)
        for start in starts:
            sl = slice(start, start + batch_size)
            p, c = store.prev[sl], store.curr[sl]
            out[sl] = self.estimate_stored(store.rgb[p], store.depth[p], store.rgb[c], store.depth[c],
                                           store.action[sl].astype(np.int64))
        return out

    def covariance(self) -> np.ndarray:
        """Diagonal variances (3,) from the checkpoint's validation RMSE (NaN when unknown)."""
        rmse = self.meta.get("val_rmse")
        if isinstance(rmse, dict):
            rmse = [rmse.get(k, np.nan) for k in ("dx", "dy", "dyaw")]
        if rmse is None:
            return np.full(3, np.nan)
        return np.asarray(rmse, np.float64) ** 2
