"""Training throughput: the shared Trainer vs a bare PyTorch loop over the same tensors.

Both train the same network (same initial weights, Adam lr 2e-4, batch 32) on the same pairs
for the same number of epochs. The bare loop indexes a float tensor (N, 8, H, W) built once up
front; the Trainer builds each batch from the compact uint8 / uint16 PairStore (the real data
path). A third loop is the Trainer on the same store streamed from a shard on disk
(``PairStore.open``: the frames read per batch with pread, as ``cvo train`` reads its data
set; the shard was just written, so its pages are in the page cache, as a data set that fits
the machine's RAM is after the first epoch). Rounds alternate between the loops so that load
from other processes hits all of them.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

# Run from a checkout too (`python bench/train_throughput.py`), not only with the package installed.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cvo_ros.config import TrainConfig  # noqa: E402
from cvo_ros.continual.trainer import Trainer, pose_loss  # noqa: E402
from cvo_ros.model import PairStore, build_model  # noqa: E402
from cvo_ros.model.synthetic import synthetic_store  # noqa: E402


def bare_loop(model, x, action, target, *, epochs: int, batch_size: int, lr: float) -> float:
    """Samples per second of the plainest loop over ready tensors."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    n = len(x)
    g = torch.Generator().manual_seed(0)
    t0 = time.perf_counter()
    for _ in range(epochs):
        order = torch.randperm(n, generator=g)
        for s in range(0, n, batch_size):
            idx = order[s:s + batch_size]
            out = model(x[idx], action[idx])
            loss = pose_loss(out, target[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    return n * epochs / (time.perf_counter() - t0)


def trainer_loop(model, store, *, epochs: int, batch_size: int, lr: float) -> float:
    trainer = Trainer(model, config=TrainConfig(lr=lr, batch_size=batch_size, epochs=epochs), progress=False)
    result = trainer.fit(store, None)
    return result.samples_seen / result.seconds


def batch_ms(memory, streamed, *, batches: int = 200) -> tuple[float, float]:
    """Median milliseconds to build a random batch of 32 from each store (alternating)."""
    import numpy as np

    rng = np.random.default_rng(0)
    a, b = [], []
    for _ in range(batches):
        idx = rng.permutation(len(memory))[:32]
        for store, out in ((memory, a), (streamed, b)):
            t0 = time.perf_counter()
            store.batch(idx)
            out.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(a), statistics.median(b)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", nargs="+", default=["341x192", "128x72"])
    ap.add_argument("--pairs", type=int, nargs="+", default=[64, 256], help="pairs per size")
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--action", default="channel")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"training throughput, batch 32, action={args.action}, {args.threads} threads, "
          f"{args.epochs} epoch(s) x {args.rounds} rounds")
    shard_dir = tempfile.TemporaryDirectory(prefix="cvo_bench_")
    for size, n in zip(args.sizes, args.pairs):
        w, h = map(int, size.split("x"))
        store = synthetic_store(n, width=w, height=h, seed=0, episode_length=50)
        streamed = PairStore.open(store.save_shard(Path(shard_dir.name) / size))
        full = store.batch(range(len(store)))
        torch.manual_seed(0)
        init = build_model(w, h, args.action)
        bare, ours, stream = [], [], []
        # One short warm-up of each (allocator, thread pool), not counted.
        bare_loop(copy.deepcopy(init), full.x[:32], full.action[:32], full.target[:32], epochs=1, batch_size=32,
                  lr=2e-4)
        trainer_loop(copy.deepcopy(init), store.subset(range(32)), epochs=1, batch_size=32, lr=2e-4)
        for _ in range(args.rounds):
            bare.append(bare_loop(copy.deepcopy(init), full.x, full.action, full.target,
                                  epochs=args.epochs, batch_size=32, lr=2e-4))
            ours.append(trainer_loop(copy.deepcopy(init), store, epochs=args.epochs, batch_size=32, lr=2e-4))
            stream.append(trainer_loop(copy.deepcopy(init), streamed, epochs=args.epochs, batch_size=32, lr=2e-4))
        b, t, s = statistics.median(bare), statistics.median(ours), statistics.median(stream)
        print(f"{w}x{h}, {n} pairs: bare loop {b:7.1f} samples/s, Trainer {t:7.1f} samples/s, "
              f"overhead {100 * (b / t - 1):+5.1f} % (best {max(bare):.1f} / {max(ours):.1f}; store {store.nbytes / 1e6:.1f} MB vs tensors "
              f"{full.x.numel() * 4 / 1e6:.1f} MB)")
        print(f"{w}x{h}, {n} pairs: Trainer streamed from a shard {s:7.1f} samples/s: streaming costs "
              f"{100 * (1 - s / t):+5.1f} % of the in-memory throughput (best {max(stream):.1f} / {max(ours):.1f}; "
              f"{streamed.resident_bytes / 1e6:.2f} MB held vs {store.resident_bytes / 1e6:.1f} MB)")
        # What streaming adds is the reading of a batch's frames: timed alone (less noisy than
        # whole epochs on a loaded machine) and set against a training step.
        mem_ms, disk_ms = batch_ms(store, streamed)
        step_ms = 32 / t * 1e3
        print(f"{w}x{h}: a batch of 32 built in {mem_ms:.2f} ms from memory, {disk_ms:.2f} ms streamed: "
              f"+{disk_ms - mem_ms:.2f} ms, {100 * (disk_ms - mem_ms) / step_ms:.1f} % of a {step_ms:.0f} ms step")
    shard_dir.cleanup()


if __name__ == "__main__":
    main()
