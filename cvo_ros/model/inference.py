"""The one estimate pipeline from a frame pair (and the commanded action) to a displacement.

``Estimator.estimate`` runs one of three modes and returns an ``Estimate`` (displacement,
covariance, whether the frames verified it):

- ``learned``: the network alone (the paper's model), with its calibrated per-action variance.
- ``hybrid``: network -> alignment -> verification. A planar RGB-D alignment (``cvo_ros.align``)
  starts from the action's expected motion, held by its spread, and is verified: it converged,
  enough of the image agrees, and it lies within its start's error. When the network's
  estimate agrees with it (within 2 sigma of the network's error for that action) it is
  published; otherwise a second alignment starts from the network's estimate, held and
  verified by the network's error, and of the two verified the one that explains the frames
  best is. The published alignment's translation is refined by the colour images
  (``align.photometric``). Failing verification, the network's estimate is published,
  unverified, with the network's variance. Where the network's error for the action was
  never measured (no action: hand-held and other action-free streams) it is not run at all.
- ``geometric``: the alignment from the action's expected motion (or from zero motion when
  there was no action), no network; unverified pairs get that expected motion and its spread.

Used by ``cvo eval`` and by the VO node alike; the node passes ``estimate`` a one-worker pool,
on which the alignment from the action's expected motion runs beside the network's forward
pass. Network inputs are prepared by ``preprocess`` (stored form at the model resolution, cached for the last two frames);
alignment inputs are the stored depth (uint16 mm) at the frame's own resolution, whose
pyramids are cached the same way, so each frame of a stream is prepared once.
"""

from __future__ import annotations

import threading
from concurrent.futures import Executor, wait
from dataclasses import dataclass, replace

import numpy as np

from ..align import (Alignment, AlignOptions, Prior, Pyramid, Verdict, VerifyOptions, align_pyramids, frame_costs,
                     mahalanobis2, verify, warm_up)
from ..align import photometric
from ..align.photometric import PhotoFrame, PhotoOptions, photo_frame, refine_translation
from ..config import ESTIMATE_MODES as MODES
from ..errors import CheckpointError, DatasetError
from ..types import Action, Frame, Intrinsics, metres_to_millimetres
from .calibration import Calibration
from .preprocess import pack, prepare_frame



@dataclass(frozen=True)
class Estimate:
    """One pair's displacement ``delta`` (3,) and ``covariance`` (3, 3) (inf where unknown).

    ``verified``: an alignment the frames confirmed; ``source``: ``alignment``, ``network``
    or ``prior`` (the action's expected motion, zero motion for no action). ``network`` is the
    network's own estimate when it ran; ``alignment`` / ``verdict`` the last alignment tried;
    ``photometric``: the colour images moved the verified alignment's translation.
    """

    delta: np.ndarray
    covariance: np.ndarray
    verified: bool
    source: str
    network: np.ndarray | None = None
    alignment: Alignment | None = None
    verdict: Verdict | None = None
    photometric: bool = False


@dataclass(frozen=True)
class _Tried:
    """One alignment tried: its truncated cost over the frames, the alignment, its verdict."""

    cost: float
    alignment: Alignment
    verdict: Verdict
    refined: tuple[np.ndarray, bool] | None = None  # refine_translation of its pose, when worked out ahead


def _diag(sigma) -> np.ndarray:
    return np.diag(np.asarray(sigma, np.float64) ** 2)


class _LastTwo:
    """A cache of the two most recently used frames' prepared forms, keyed by the frame object
    (a stream's pair k reuses pair k-1's newer frame; a pair that reuses the older one keeps it)."""

    def __init__(self):
        self._items: list[tuple[object, object]] = []

    def get(self, key, make):
        for i, (obj, value) in enumerate(self._items):
            if obj is key:
                self._items.append(self._items.pop(i))
                return value
        value = make()
        self._items = self._items[-1:] + [(key, value)]
        return value


class Estimator:
    """Displacements of frame k in frame k-1: ``estimate`` (the mode's pipeline) and ``predict``
    (the network alone). ``model`` may be None in ``geometric`` mode."""

    def __init__(self, model=None, meta: dict | None = None, *, mode: str = "learned",
                 calibration: Calibration | None = None, align_options: AlignOptions = AlignOptions(),
                 verify_options: VerifyOptions = VerifyOptions(), photo_options: PhotoOptions = PhotoOptions(),
                 device: str = "cpu"):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if model is None and mode != "geometric":
            raise CheckpointError(f"mode {mode!r} needs a model")
        self.mode = mode
        self.meta = dict(meta or {})
        self.calibration = calibration or Calibration.from_meta(self.meta)
        self.align_options = align_options
        self.verify_options = verify_options
        self.photo_options = photo_options
        self.device = device
        self.model = None if model is None else model.to(device).eval()
        self._forward = self.model
        if model is not None:
            self.width, self.height = int(self.meta["width"]), int(self.meta["height"])
            size = (getattr(model, "width", self.width), getattr(model, "height", self.height))
            if size != (self.width, self.height):
                raise CheckpointError(f"model is {size[0]}x{size[1]} but meta says {self.width}x{self.height}")
        self._prepared = _LastTwo()
        self._pyramids = _LastTwo()
        self._photos = _LastTwo()
        self._depths = _LastTwo()
        self._input = None
        self._lock = threading.Lock()

    @classmethod
    def from_checkpoint(cls, path, *, mode: str = "learned", device: str = "cpu", **expect) -> Estimator:
        """``expect`` (width=, height=, action=) is checked against the checkpoint; the
        estimator's options (align_options=, verify_options=, calibration=) pass through.

        The estimator owns this model, so on the CPU its weights are laid out channels-last:
        the convolutions then run about 20 % faster (8 against 10 ms a pair at 128 x 72 on one
        thread), with the same results to 1e-6. A model someone else trains keeps its layout.
        """
        import torch

        from .checkpoint import load_checkpoint

        options = {k: expect.pop(k) for k in ("align_options", "verify_options", "photo_options", "calibration")
                   if k in expect}
        model, meta = load_checkpoint(path, **expect)
        if device == "cpu":
            model = model.to(memory_format=torch.channels_last)
        return cls(model, meta, mode=mode, device=device, **options)

    def warm_up(self) -> None:
        """Pay now what a stream's first pair would: the network's first forward passes (and
        its tracing, see ``forward``) and the alignment's compiled kernels (a live node calls
        this before its first frame)."""
        if self.model is not None:
            self._forward = _traced(self.model, self.height, self.width, self.device)
            zeros_rgb = np.zeros((1, self.height, self.width, 3), np.uint8)
            zeros_depth = np.zeros((1, self.height, self.width), np.uint16)
            for _ in range(2):  # the graph executor optimises a traced forward on its second call
                self.predict_stored(zeros_rgb, zeros_depth, zeros_rgb, zeros_depth, np.ones(1, np.int64))
        if self.mode != "learned":
            warm_up()
            if self.photo_options.enabled:
                photometric.warm_up()

    def forward(self, x, action):
        """The network on a packed batch ``x`` (B, 8, h, w) and action ids (B,): after
        ``warm_up``, its traced forward (the same results to the bit, without the Python of
        each module's call: at batch 1 on one thread 7.3 against 10.7 ms), else the module."""
        return self._forward(x, action)

    @property
    def uses_action(self) -> bool:
        return self.meta.get("action", "none") != "none"

    # -- the pipeline ------------------------------------------------------------------------
    def estimate(self, prev: Frame, curr: Frame, action: Action | int | None = None, *,
                 pool: Executor | None = None) -> Estimate:
        """One pair through this estimator's mode. With a ``pool`` (one worker is enough), the
        alignment from the action's expected motion, which needs no network, runs there during
        the network's forward pass: the same estimate, sooner (torch and the alignment's kernels
        release the GIL). ``pool`` is the caller's: no estimator starts a thread of its own."""
        net = None
        wants_network = self.mode != "geometric" and self._network_applies(action)
        if self.mode == "learned":
            if not wants_network:
                raise ValueError(f"this model (action={self.meta.get('action')!r}) needs the commanded action")
            return self.network_estimate(self.predict(prev, curr, action), action)
        if pool is None or not wants_network:
            # In turn, on this thread. Handing another core only the new frame's pyramid (under a
            # millisecond) measured slower than doing it here (paced at 30 Hz: 19.9 against 17.6 ms a
            # pair: an idle core's wake-up on a virtual machine costs more than that work); the
            # motion prior's whole alignment is worth the hand-off (bench/node_latency.py).
            if wants_network:
                net = self.predict(prev, curr, action)
            return self.refine(net, action, self.pyramid(prev), self.pyramid(curr), photos=self.photos(prev, curr))
        for frame in (prev, curr):
            self._depth_mm(frame)  # made here, then only read by both threads
        # Only the worker touches the pyramid and photo caches, only this thread the network's.
        side = pool.submit(self._motion_side, prev, curr, action)
        try:
            net = self.predict(prev, curr, action)
        except BaseException:
            wait([side])  # no work of this pair outlives it
            raise
        curr_pyramid, photos, motion = side.result()
        return self.refine(net, action, self.pyramid(prev), curr_pyramid, photos=photos, motion=motion)

    def _motion_side(self, prev: Frame, curr: Frame, action) -> tuple[Pyramid, tuple | None, _Tried]:
        p, c = self.pyramid(prev), self.pyramid(curr)
        photos = self.photos(prev, curr)
        mean, spread = self.calibration.motion(action)
        tried = self._align_from(p, c, mean, spread, action)
        if tried.verdict.accepted and photos is not None:
            # Still within the forward pass (this thread's work ends well before it): the colour
            # refinement is then ready should this alignment be the one published, half the pairs.
            tried = replace(tried, refined=refine_translation(*photos, tried.alignment.pose, self.photo_options))
        return c, photos, tried

    def _network_applies(self, action) -> bool:
        if self.mode == "learned":
            return action is not None or not self.uses_action
        return self.calibration.informative(action) and (action is not None or not self.uses_action)

    def network_estimate(self, net: np.ndarray, action) -> Estimate:
        return Estimate(np.asarray(net, np.float64), _diag(self.calibration.network(action)), False, "network", net)

    def refine(self, net: np.ndarray | None, action, prev: Pyramid, curr: Pyramid,
               photos: tuple[PhotoFrame, PhotoFrame] | None = None, *, motion: _Tried | None = None) -> Estimate:
        """Align, verify, and choose what to publish (``hybrid`` / ``geometric``); ``photos``
        (the two frames' ``PhotoFrame``) refine the published alignment's translation;
        ``motion``: the alignment from the action's expected motion, already tried.

        The alignment runs from the action's mean motion, verified against it. When the network's
        estimate lies within ``agreement`` (2 sigma of its error) of that verified alignment, the
        frames and the network agree, and it is published. Otherwise a second alignment starts
        from the network's estimate, verified against it, and of the two verified the one that
        explains the frames best (the lowest truncated cost) is published. A network confidently
        wrong about a sideways slip (0.3 m, 7 sigma, on one forward step of the shipped bags)
        draws its alignment into a wrong minimum that still passes its gate, and the motion
        prior's wider search finds the slip; the other way round, the motion prior's alignment
        can settle in a minimum beside the truth that the network, 2 to 4 sigma away, avoids
        (on the training and validation pairs of the shipped bags, agreement up to 4 sigma
        doubled the loss). Where they agree, a second alignment costs time and wins nothing: on
        those pairs agreement at 2 sigma (4 of every 5 pairs) gave 0.0178e-3 against 0.0186e-3
        with both alignments always run, and 0.0109e-3 against 0.0140e-3 on the test pairs."""
        mean, spread = self.calibration.motion(action)
        motion = motion if motion is not None else self._align_from(prev, curr, mean, spread, action)
        tried = [motion]
        if net is not None:
            net = np.asarray(net, np.float64)
            sigma = self.calibration.network(action)
            if not (motion.verdict.accepted
                    and mahalanobis2(motion.alignment.delta, net, sigma) <= self.verify_options.agreement):
                tried.insert(0, self._align_from(prev, curr, net, sigma, action))  # first on a tie
        verified = [(t.cost, i, t) for i, t in enumerate(tried) if t.verdict.accepted]
        if verified:
            best = min(verified, key=lambda v: v[:2])[2]
            scale = np.diag(self.calibration.alignment_scale)
            delta, moved = best.alignment.delta, False
            if photos is not None:
                pose, moved = (best.refined if best.refined is not None else
                               refine_translation(*photos, best.alignment.pose, self.photo_options))
                delta = pose[:3]
            return Estimate(delta, scale @ best.alignment.covariance @ scale, True, "alignment", net, best.alignment,
                            best.verdict, moved)
        last = tried[-1]
        if net is not None:
            e = self.network_estimate(net, action)
            return Estimate(e.delta, e.covariance, False, "network", net, last.alignment, last.verdict)
        return Estimate(mean.copy(), _diag(spread), False, "prior", None, last.alignment, last.verdict)

    def _align_from(self, prev: Pyramid, curr: Pyramid, start: np.ndarray, sigma, action) -> _Tried:
        """One alignment from ``start``, held by a prior of ``sigma`` there and verified against it."""
        # A pair without an action (stored as STOP) is a hand-held camera's, or a robot's that says
        # nothing of its steps: its height, roll and pitch move too, and the alignment frees them.
        # A robot's camera is rigidly and level mounted: three more unknowns would only add variance.
        free_tilt = action is None or int(action) == Action.STOP
        alignment = align_pyramids(prev, curr, start, prior=Prior.from_sigma(start, sigma),
                                   options=self.align_options, free_tilt=free_tilt)
        # The start is judged at the alignment's tilt: the tilt is a nuisance, not its claim.
        costs = frame_costs(prev, curr, np.stack([alignment.pose, np.concatenate([start, alignment.tilt])]),
                            self.align_options)
        verdict = verify(alignment, start, sigma, costs=(float(costs[0]), float(costs[1])),
                         options=self.verify_options)
        return _Tried(float(costs[0]), alignment, verdict)

    # -- alignment inputs --------------------------------------------------------------------
    def pyramid(self, frame: Frame) -> Pyramid:
        """``frame``'s alignment pyramid (cached for the last two frames)."""
        return self._pyramids.get(frame, lambda: self.pyramid_stored(self._depth_mm(frame), _intrinsics(frame)))

    def _depth_mm(self, frame: Frame) -> np.ndarray:
        """``frame``'s depth in stored form (uint16 mm), made once for the network and the alignment."""
        return self._depths.get(frame, lambda: _depth_mm(frame.depth))

    def photos(self, prev: Frame, curr: Frame) -> tuple[PhotoFrame, PhotoFrame] | None:
        """The two frames' ``PhotoFrame`` (cached for the last two frames), None when the
        photometric refinement is off."""
        if not self.photo_options.enabled:
            return None
        return tuple(self._photos.get(f, lambda f=f: photo_frame(f.rgb, self._depth_mm(f), _intrinsics(f),
                                                                   self.photo_options)) for f in (prev, curr))

    def pyramid_stored(self, depth_mm: np.ndarray, intrinsics: Intrinsics) -> Pyramid:
        """A stored depth image (uint16 mm, at ``intrinsics``' resolution) -> its pyramid."""
        return self.align_options.pyramid(depth_mm, intrinsics)

    # -- the network -------------------------------------------------------------------------
    def prepare(self, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """``frame`` in stored form at the model resolution (cached for the last two frames)."""
        return self._prepared.get(frame, lambda: prepare_frame(frame.rgb, self._depth_mm(frame), width=self.width,
                                                               height=self.height))

    def predict(self, prev: Frame, curr: Frame, action: Action | int | None = None) -> np.ndarray:
        """The network's estimate for one pair -> float64 (3,) ``(dx, dy, dyaw)``."""
        return self.predict_batch([prev], [curr], [action])[0]

    def predict_batch(self, prevs, currs, actions=None) -> np.ndarray:
        """Lists of frames (and actions) -> float64 (B, 3)."""
        prevs, currs = list(prevs), list(currs)
        if len(prevs) != len(currs):
            raise ValueError(f"{len(prevs)} previous frames for {len(currs)} current frames")
        if not prevs:
            return np.zeros((0, 3))
        a = [self.prepare(f) for f in prevs]
        b = [self.prepare(f) for f in currs]
        return self.predict_stored(np.stack([r for r, _ in a]), np.stack([d for _, d in a]),
                                   np.stack([r for r, _ in b]), np.stack([d for _, d in b]),
                                   self._actions(actions, len(prevs)))

    def _actions(self, actions, n: int) -> np.ndarray:
        if actions is None:
            actions = [None] * n
        ids = np.array([Action.STOP if a is None else int(a) for a in actions], dtype=np.int64)
        if self.uses_action and any(a is None for a in actions):
            raise ValueError(f"this model (action={self.meta['action']!r}) needs the commanded action")
        return ids

    def predict_stored(self, rgb_prev, depth_prev, rgb_curr, depth_curr, action) -> np.ndarray:
        """Frames already in stored form: uint8 (B, h, w, 3), uint16 mm (B, h, w), action (B,)."""
        import torch

        if self.model is None:
            raise CheckpointError("this estimator has no network (geometric mode)")
        # The input tensor is reused between calls of one size: the model never keeps it, and a
        # fresh 2 MB allocation per frame measured about 1 ms at 341x192 with two threads.
        with self._lock:  # one caller at a time owns the reused input (pack makes a new one on a size change)
            x = pack(rgb_prev, depth_prev, rgb_curr, depth_curr, out=self._input)
            self._input = x
            act = torch.as_tensor(np.asarray(action, dtype=np.int64))
            with torch.inference_mode():
                if self.device != "cpu":
                    x, act = x.to(self.device), act.to(self.device)
                out = self._forward(x, act)
            return out.float().cpu().numpy().astype(np.float64)

    def predict_store(self, store, *, batch_size: int = 64, progress: bool = False) -> np.ndarray:
        """The network on every pair of a ``PairStore`` (at the model resolution) -> float64 (N, 3)."""
        if (store.width, store.height) != (self.width, self.height) and len(store):
            raise CheckpointError(f"store is {store.width}x{store.height}, the model takes {self.width}x{self.height}")
        out = np.zeros((len(store), 3))
        starts = range(0, len(store), batch_size)
        if progress:
            from tqdm import tqdm

            starts = tqdm(starts, desc="network", unit="batch", leave=False)
        for start in starts:
            sl = slice(start, start + batch_size)
            p, c = store.prev[sl], store.curr[sl]
            out[sl] = self.predict_stored(store.rgb[p], store.depth[p], store.rgb[c], store.depth[c],
                                          store.action[sl].astype(np.int64))
        return out

    def estimate_store(self, store, *, network: np.ndarray | None = None, align_store=None,
                       progress: bool = False) -> list[Estimate]:
        """Every pair of a store through this mode; ``align_store`` holds the same pairs at the
        alignment's resolution (default: ``store`` itself); ``network``: predictions already made."""
        align_store = store if align_store is None else align_store
        if len(align_store) != len(store):
            raise ValueError(f"alignment store has {len(align_store)} pairs for {len(store)}")
        if self.mode != "geometric" and network is None:
            network = self.predict_store(store, progress=progress)
        intr = align_store.intrinsics
        if self.mode != "learned" and intr is None and len(align_store):
            raise DatasetError("the alignment needs the frames' intrinsics, and these pairs have none "
                               "(no camera_info in their bag)")
        cache: dict[int, tuple[Pyramid, PhotoFrame | None]] = {}

        def inputs(k: int) -> tuple[Pyramid, PhotoFrame | None]:
            """Frame ``k``'s pyramid and grey levels (None with the refinement off), kept for the
            last few frames: consecutive pairs share one."""
            if k not in cache:
                if len(cache) > 2:
                    cache.clear()
                photo = (photo_frame(align_store.rgb[k], align_store.depth[k], intr, self.photo_options)
                         if self.photo_options.enabled else None)
                cache[k] = (self.pyramid_stored(align_store.depth[k], intr), photo)
            return cache[k]

        rows = range(len(store))
        if progress:
            from tqdm import tqdm

            rows = tqdm(rows, desc=self.mode, unit="pair", leave=False)
        out = []
        for i in rows:
            action = int(store.action[i])
            net = None if network is None or self.mode == "geometric" else network[i]
            if self.mode == "learned":
                out.append(self.network_estimate(net, action))
                continue
            if net is not None and not self.calibration.informative(action):
                net = None
            (p, p_photo), (c, c_photo) = inputs(int(align_store.prev[i])), inputs(int(align_store.curr[i]))
            out.append(self.refine(net, action, p, c, photos=(p_photo, c_photo) if self.photo_options.enabled else None))
        return out


def _traced(model, height: int, width: int, device: str):
    """``model``'s forward traced by TorchScript on batches at ``width`` x ``height``, or the
    model itself where tracing fails or gives anything but the module's own results (checked
    on every action id, in a batch and alone). The trace shares the module's parameters, so
    it follows their updates. ``torch.jit.trace`` is deprecated in favour of ``torch.compile``,
    which first generates and compiles C++ where a node wants to start in a second; torch is
    pinned, and a torch without the tracer leaves the module in place."""
    import warnings

    import torch

    gen = torch.Generator().manual_seed(0)
    x = torch.rand(4, 8, height, width, generator=gen).to(device)
    action = torch.arange(4).to(device)
    try:
        with warnings.catch_warnings(), torch.inference_mode():
            warnings.simplefilter("ignore")  # the deprecation, and GroupNorm's batch-size check
            traced = torch.jit.trace(model, (x, action))
            for _ in range(3):  # the checks run the executor's optimised graph too
                same = torch.equal(traced(x, action), model(x, action)) and torch.equal(
                    traced(x[:1], action[:1]), model(x[:1], action[:1]))
                if not same:
                    return model
    except Exception:  # noqa: BLE001 - the module itself is always right
        return model
    return traced


def _depth_mm(depth: np.ndarray) -> np.ndarray:
    return depth if depth.dtype == np.uint16 else metres_to_millimetres(depth)


def _intrinsics(frame: Frame) -> Intrinsics:
    intr = frame.intrinsics
    if intr is None:
        raise ValueError("the alignment needs the camera's intrinsics (camera_info) with the frames")
    h, w = frame.depth.shape
    return intr if (intr.width, intr.height) == (w, h) else intr.resized(w, h)
