"""The learner's peak memory over a long sequence of apartments: it must stay flat.

A bag-free stand-in for a robot's life: ``--apartments`` apartments of ``--frames`` camera
frames each (random 341 x 192 RGB-D, episodes of ``--episode`` frames, a random walk of poses),
each written frame by frame into a state directory as ``learner_node`` does
(``SampleStore.append``), then learned by the node's own learning core (``Lifelong.learn``:
streamed stores, one epoch, the forgetting measured on every earlier apartment's test set)
with a tiny model (ResNet-18 at 64 x 48, one torch thread). After each apartment it prints
the process's peak resident memory during that apartment (Linux ``VmHWM``, reset before it
through ``/proc/self/clear_refs``), the most so far, and the ratio of the last apartment's
peak to the first's.

    python bench/learner_memory.py                        # 16 apartments x 600 frames, 3-4 min on 2 cores
    python bench/learner_memory.py --frames 1500 --max-pairs 400   # apartments longer than the cap

It runs against the tree it sits in; copied into a checkout of an older commit (a ``git
worktree``), it measures that commit the same way (``--max-pairs`` is ignored where the
learner has no such parameter).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cvo_ros import geometry  # noqa: E402
from cvo_ros.types import Action, Frame  # noqa: E402

CAMERA = (341, 192)
MODEL = (64, 48)
PERIOD = 100_000_000  # 10 Hz


def peak_rss_mib(*, reset: bool = False) -> float:
    """The peak resident set since the last reset (``VmHWM``), in MiB; ``reset`` starts a new one."""
    with open("/proc/self/status") as f:
        kib = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
    if reset:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # resets VmHWM to the current resident set
    return kib / 1024.0


def apartment_frames(scene: str, n: int, *, episode: int, seed: int):
    """``n`` frames in episodes of ``episode``: noise images, a random walk of commanded steps."""
    rng = np.random.default_rng(seed)
    w, h = CAMERA
    pose, stamp = np.zeros(3), 10**9
    for k in range(n):
        first = k % episode == 0
        action = None if first else Action(int(rng.integers(1, 4)))
        if first:
            stamp += 10 * PERIOD  # a gap between episodes
        else:
            lin, ang = action.command()
            pose = geometry.compose(pose, [lin, 0.0, ang])
        depth = rng.uniform(0.3, 8.0, (h, w)).astype(np.float32)
        yield Frame(stamp=stamp, rgb=rng.integers(0, 256, (h, w, 3), dtype=np.uint8), depth=depth, action=action,
                    pose=pose.copy(), collision=False, scene=scene, episode=k // episode, index=k)
        stamp += PERIOD


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--apartments", type=int, default=16)
    ap.add_argument("--frames", type=int, default=600, help="camera frames per apartment")
    ap.add_argument("--episode", type=int, default=20, help="frames per episode")
    ap.add_argument("--max-pairs", type=int, default=None, help="the learner's max_pairs (default: its default)")
    ap.add_argument("--state-dir", type=Path, default=None, help="default: a temporary folder")
    args = ap.parse_args(argv)

    import torch

    from cvo_ros.config import TrainConfig
    from cvo_ros.model import build_model, save_checkpoint
    from cvo_ros.nodes.lifelong import Lifelong
    from cvo_ros.nodes.params import LearnerParams
    from cvo_ros.nodes.samples import SampleStore

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.state_dir or Path(tmp)
        ckpt = save_checkpoint(root / "tiny.pt", build_model(*MODEL, seed=0), meta={"version": 0})
        options = {"checkpoint": str(ckpt), "state_dir": str(root / "state"),
                   "train": TrainConfig(epochs=1, batch_size=16, eval_batch_size=32, threads=1, keep_initial=False)}
        known = {f.name for f in dataclasses.fields(LearnerParams)}
        if args.max_pairs is not None and "max_pairs" in known:
            options["max_pairs"] = args.max_pairs
        params = LearnerParams(**options)
        store = SampleStore(params.state_dir)
        life = Lifelong(params)
        cap = getattr(params, "max_pairs", None)
        print(f"{args.apartments} apartments x {args.frames} frames {CAMERA[0]}x{CAMERA[1]} (episodes of "
              f"{args.episode}), model {MODEL[0]}x{MODEL[1]}, max_pairs {cap if cap is not None else 'n/a'}; "
              f"start: {peak_rss_mib(reset=True):.0f} MiB")
        print(f"{'apartment':>9} {'train':>6} {'val':>4} {'test':>5} {'seconds':>8} {'peak MiB':>9} {'peak so far':>12}")
        peaks = []
        for i in range(args.apartments):
            t0 = time.perf_counter()
            scene = f"apt_{i:03d}"
            store.begin(scene)
            for frame in apartment_frames(scene, args.frames, episode=args.episode, seed=i):
                store.append(frame)
            info = life.learn(store.close()).info
            peaks.append(peak_rss_mib(reset=True))
            pairs = info["metrics"]["pairs"]
            print(f"{i:>9} {pairs['train']:>6} {pairs['val']:>4} {pairs['test']:>5} {time.perf_counter() - t0:>8.1f} "
                  f"{peaks[-1]:>9.0f} {max(peaks):>12.0f}", flush=True)
        print(f"peak RSS per apartment: first {peaks[0]:.0f} MiB, last {peaks[-1]:.0f} MiB, "
              f"last / first {peaks[-1] / peaks[0]:.3f}, most {max(peaks):.0f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
