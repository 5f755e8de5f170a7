"""Inference latency per pair: the Estimator pipeline vs the same network's bare forward.

Batch 1 at 341 x 192 (``--width/--height``), eval mode under inference_mode, 1 and 2 torch
threads. The pipeline starts from a ``types.Frame`` pair at the camera resolution (uint8 RGB,
float32 metres depth) and includes preprocessing, packing and the forward; each new frame is
prepared once (the previous one is cached, as in a stream). The bare figure feeds a ready
float tensor to the forward the Estimator runs after ``warm_up`` (traced); the module's own
(eager) forward is timed beside it. The three alternate call by call so that load from other
processes hits them alike.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

# Run from a checkout too (`python bench/infer_latency.py`), not only with the package installed.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cvo_ros.model import Estimator, build_model  # noqa: E402
from cvo_ros.model.synthetic import synthetic_pairs  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--width", type=int, default=341)
    ap.add_argument("--height", type=int, default=192)
    ap.add_argument("--action", default="channel")
    ap.add_argument("--iters", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()

    w, h = args.width, args.height
    torch.manual_seed(0)
    model = build_model(w, h, args.action).eval()
    estimator = Estimator(model, {"width": w, "height": h, "action": args.action})
    pairs = synthetic_pairs(args.iters, width=w, height=h, seed=0, episode_length=args.iters)
    x = torch.rand(1, 8, h, w)
    a = torch.tensor([1])
    print(f"inference latency, batch 1, {w}x{h}, action={args.action}, {args.iters} pairs x {args.rounds} rounds")
    for threads in args.threads:
        torch.set_num_threads(threads)
        estimator.warm_up()
        with torch.inference_mode():
            for _ in range(5):
                model(x, a)
                estimator.forward(x, a)
        eager, bare, pipe = [], [], []
        for _ in range(args.rounds):
            te = tb = tp = 0.0
            # Interleaved call by call, so that load from other processes hits all alike.
            for p in pairs:
                t0 = time.perf_counter()
                with torch.inference_mode():
                    model(x, a)
                t1 = time.perf_counter()
                with torch.inference_mode():
                    estimator.forward(x, a)
                t2 = time.perf_counter()
                estimator.predict(p.prev, p.curr, p.action)
                t3 = time.perf_counter()
                te += t1 - t0
                tb += t2 - t1
                tp += t3 - t2
            eager.append(te / len(pairs) * 1e3)
            bare.append(tb / len(pairs) * 1e3)
            pipe.append(tp / len(pairs) * 1e3)
        e, b, q = statistics.median(eager), statistics.median(bare), statistics.median(pipe)
        print(f"threads {threads}: bare forward {b:6.2f} ms, Estimator {q:6.2f} ms per pair, "
              f"overhead {100 * (q / b - 1):+5.1f} % (min {min(bare):.2f} / {min(pipe):.2f} ms); "
              f"the module's eager forward {e:6.2f} ms")


if __name__ == "__main__":
    main()
