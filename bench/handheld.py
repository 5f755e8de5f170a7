"""Hand-held streams: the alignment on a camera that moves in height, roll and pitch too.

Simulated hand-held streams (``handheld_bag``: the oracle's walk in sub-steps of about 2.5 cm
and 1 degree, no actions), rendered with the camera level and with it wobbling as a hand-held
one does (``wobble``: about 1.3 cm and half a degree between frames). Every pair is aligned
from zero motion with no prior (what ``geometric`` and ``hybrid`` do without an action), held
level (the robot's three unknowns) and with the tilt free (the relative height, roll and pitch
as unknowns too, what the Estimator does for action-free pairs), and checked by the same gate.
Printed per stream and method: the loss (paper eq. 1, x 1e-3) against zero motion's, the
median pair, the verified share, and the time per pair (both frames' pyramids made once).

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

    from cvo_ros.align import AlignOptions, VerifyOptions, align_pyramids, frame_costs, verify, warm_up
    from cvo_ros.model.evaluate import pair_sources
    from cvo_ros.sim.generate import handheld_bag

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--size", default="341x192")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))

    warm_up()
    options, gate = AlignOptions(), VerifyOptions()
    free_sigma = np.full(3, np.inf)  # no action: no prior, every gate open but the frames' own
    results = {}
    print(f"hand-held streams: seed {args.seed}, {args.frames} frames at {width} x {height}; losses x 1e-3")
    print(f"{'stream':<10}{'method':<14}{'loss':>9}{'zero':>9}{'ratio':>8}{'median':>10}{'verified':>10}{'ms/pair':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for stream, wobble in (("level", False), ("wobbling", True)):
            bag = handheld_bag(Path(tmp) / stream, seed=args.seed, frames=args.frames, width=width, height=height,
                               wobble_camera=wobble)
            (_, _, stores, _), = pair_sources([bag], split="all", sizes=[(width, height)])
            store = stores[(width, height)]
            pyramids = {i: options.pyramid(store.depth[i], store.intrinsics)
                        for i in np.unique(np.concatenate([store.prev, store.curr]))}
            truth = store.target.astype(np.float64)
            zero = (truth ** 2).sum(axis=1) * 1e3
            for method, free_tilt in (("held level", False), ("tilt free", True)):
                deltas, verified, seconds = [], [], 0.0
                for i in tqdm(range(len(store)), desc=f"{stream}, {method}", unit="pair", leave=False):
                    prev, curr = pyramids[int(store.prev[i])], pyramids[int(store.curr[i])]
                    t0 = time.perf_counter()
                    a = align_pyramids(prev, curr, np.zeros(3), options=options, free_tilt=free_tilt)
                    costs = frame_costs(prev, curr, np.stack([a.pose, np.concatenate([np.zeros(3), a.tilt])]),
                                        options)
                    ok = verify(a, np.zeros(3), free_sigma, costs=(float(costs[0]), float(costs[1])),
                                options=gate).accepted
                    seconds += time.perf_counter() - t0
                    deltas.append(a.delta if ok else np.zeros(3))   # unverified: zero motion goes out
                    verified.append(ok)
                loss = ((np.asarray(deltas) - truth) ** 2).sum(axis=1) * 1e3
                row = {"pairs": len(store), "loss": float(loss.mean()), "zero": float(zero.mean()),
                       "median": float(np.median(loss)), "verified": float(np.mean(verified)),
                       "ms_per_pair": seconds / len(store) * 1e3}
                results[f"{stream}/{method}"] = row
                print(f"{stream:<10}{method:<14}{row['loss']:>9.4f}{row['zero']:>9.4f}"
                      f"{row['loss'] / row['zero']:>7.3f}x{row['median']:>10.5f}{row['verified']:>9.1%}"
                      f"{row['ms_per_pair']:>9.2f}")
    met = all(r["loss"] <= r["zero"] for k, r in results.items() if k.endswith("tilt free"))
    print(f"goal (tilt free, every stream at least as good as zero motion): {'met' if met else 'not met'}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
