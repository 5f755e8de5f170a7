"""Hand-held streams: the alignment on a camera that moves in height, roll and pitch too.

Simulated hand-held streams (``handheld_bag``: the oracle's walk in sub-steps of about 2.5 cm
and 1 degree, no actions), rendered with the camera level and with it wobbling as a hand-held
one does (``wobble``: about 1.3 cm and half a degree between frames). Every pair is aligned as
``geometric`` and ``hybrid`` align a pair without an action (from zero motion, the action-free
motion prior of the checkpoint's calibration, the same gate): held level (the robot's three
unknowns), with the tilt free (the relative height, roll and pitch as unknowns too), and with
the tilt free and the translation refined by the colour images (``align.photometric``): what the
Estimator does for such pairs.
Printed per stream and method: the loss (paper eq. 1, x 1e-3) against zero motion's, the
median pair, the verified share, and the time per pair (each frame's pyramid and colour made once).

Goal (the verified-odometry issue): action-free streams at least as good as zero motion.

    .venv/bin/python bench/handheld.py [--seed 3] [--frames 150] [--size 341x192] [--json FILE]

About a minute on one core of a quiet 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main() -> int:
    from tqdm import tqdm

    from cvo_ros.align import AlignOptions, Prior, VerifyOptions, align_pyramids, frame_costs, verify, warm_up
    from cvo_ros.align.photometric import PhotoOptions, photo_frame, refine_translation
    from cvo_ros.model import load_checkpoint, pretrained_path
    from cvo_ros.model.calibration import Calibration
    from cvo_ros.model.evaluate import pair_sources
    from cvo_ros.sim.generate import handheld_bag

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="whose calibration (default: the shipped model's)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--size", default="341x192")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))

    warm_up()
    options, gate, colour = AlignOptions(), VerifyOptions(), PhotoOptions()
    _, meta = load_checkpoint(args.checkpoint or pretrained_path())
    start, spread = Calibration.from_meta(meta).motion(None)
    prior = Prior.from_sigma(start, spread)
    results = {}
    print(f"hand-held streams: seed {args.seed}, {args.frames} frames at {width} x {height}; prior: zero motion "
          f"+- {np.round(spread, 3)} (m, m, rad); losses x 1e-3")
    print(f"{'stream':<10}{'method':<14}{'loss':>9}{'zero':>9}{'ratio':>8}{'median':>10}{'verified':>10}{'ms/pair':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for stream, wobble in (("level", False), ("wobbling", True)):
            bag = handheld_bag(Path(tmp) / stream, seed=args.seed, frames=args.frames, width=width, height=height,
                               wobble_camera=wobble)
            (_, _, stores, _), = pair_sources([bag], split="all", sizes=[(width, height)])
            store = stores[(width, height)]
            frames = np.unique(np.concatenate([store.prev, store.curr]))
            pyramids = {i: options.pyramid(store.depth[i], store.intrinsics) for i in frames}
            photos = {i: photo_frame(store.rgb[i], store.depth[i], store.intrinsics, colour) for i in frames}
            truth = store.target.astype(np.float64)
            zero = (truth ** 2).sum(axis=1) * 1e3
            for method, free_tilt, refine in (("held level", False, False), ("tilt free", True, False),
                                              ("+ colour", True, True)):
                deltas, verified, seconds = [], [], 0.0
                for i in tqdm(range(len(store)), desc=f"{stream}, {method}", unit="pair", leave=False):
                    prev, curr = pyramids[int(store.prev[i])], pyramids[int(store.curr[i])]
                    t0 = time.perf_counter()
                    a = align_pyramids(prev, curr, start, prior=prior, options=options, free_tilt=free_tilt)
                    costs = frame_costs(prev, curr, np.stack([a.pose, np.concatenate([start, a.tilt])]), options)
                    ok = verify(a, start, spread, costs=(float(costs[0]), float(costs[1])), options=gate).accepted
                    delta = a.delta
                    if ok and refine:
                        p, c = int(store.prev[i]), int(store.curr[i])
                        delta = refine_translation(photos[p], photos[c], a.pose, colour)[0][:3]
                    seconds += time.perf_counter() - t0
                    deltas.append(delta if ok else start)   # unverified: the prior's mean goes out
                    verified.append(ok)
                loss = ((np.asarray(deltas) - truth) ** 2).sum(axis=1) * 1e3
                row = {"pairs": len(store), "loss": float(loss.mean()), "zero": float(zero.mean()),
                       "median": float(np.median(loss)), "verified": float(np.mean(verified)),
                       "ms_per_pair": seconds / len(store) * 1e3}
                results[f"{stream}/{method}"] = row
                print(f"{stream:<10}{method:<14}{row['loss']:>9.4f}{row['zero']:>9.4f}"
                      f"{row['loss'] / row['zero']:>7.3f}x{row['median']:>10.5f}{row['verified']:>9.1%}"
                      f"{row['ms_per_pair']:>9.2f}")
    met = all(r["loss"] <= r["zero"] for k, r in results.items() if k.endswith("+ colour"))
    print(f"goal (as the Estimator aligns, every stream at least as good as zero motion): {'met' if met else 'not met'}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
