"""Peak memory of ``cvo train`` on today's joint set and on one ten times larger.

Today's joint set (config/train_joint.yaml) is 8 training apartments of 3,000 frames. This
bench builds data sets of that shape (``--apartments`` x ``--frames``) and of ``--scale`` times
as many apartments, then runs the real command, ``python -m cvo_ros.cli train``, on each, with
the shards streamed (the default) and read into memory (``--in-memory``), and reports each
run's peak RSS (``wait4``'s ``ru_maxrss``).

To keep the bench short: the frames are at a small resolution (``--size``, 64x36 by default),
the training stops after ``--steps`` optimiser steps (``--max-steps``: every epoch still
validates on the whole validation split, and the test splits of every apartment are
evaluated at the end), and the data set is made from one synthetic apartment: its bag is
written once, its shards built once from it by the store's own builder, and the other
apartments are copies of those shard files (each its own file, its scene renamed) beside a
link to the bag, so that no bag has to be decoded 80 times. ``cvo train`` then finds every
apartment's shards up to date and streams them.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cvo_ros.dataset import load_dataset, save_dataset  # noqa: E402
from cvo_ros.model.data import PAIRS_FILE, SPLITS, load_apartments, shard_folder  # noqa: E402
from cvo_ros.model.synthetic import write_synthetic_dataset  # noqa: E402


def base_apartment(work: Path, *, frames: int, width: int, height: int):
    """One synthetic apartment of ``frames`` pairs: its bag and its shards (built once)."""
    root = work / "base"
    if not (root / "dataset.yaml").exists():
        t0 = time.perf_counter()
        write_synthetic_dataset(root, apartments=1, pairs=frames, width=width, height=height, seed=0,
                                episode_length=50)
        print(f"base apartment: {frames} pairs at {width}x{height} written in {time.perf_counter() - t0:.0f} s")
    dataset = load_dataset(root)
    t0 = time.perf_counter()
    load_apartments(dataset, ["apt_000"], width=width, height=height, cache_dir=root / ".cache")
    print(f"base apartment's shards ready in {time.perf_counter() - t0:.1f} s")
    return dataset


def replicate(base, work: Path, name: str, apartments: int, *, width: int, height: int) -> Path:
    """A data set of ``apartments`` copies of the base apartment (shard files copied)."""
    import dataclasses

    root = work / name
    if (root / "dataset.yaml").exists() and len(load_dataset(root).apartments) == apartments:
        return root
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    src = shard_folder(base.root / ".cache", "apt_000", width=width, height=height)
    infos = []
    info = base.apartments[0]
    for a in range(apartments):
        apt = f"apt_{a:03d}"
        os.symlink(base.bag_path("apt_000"), root / apt)
        infos.append(dataclasses.replace(info, id=apt, bag=apt))
    save_dataset(dataclasses.replace(base, root=root, apartments=tuple(infos)))
    for a in range(apartments):
        apt = f"apt_{a:03d}"
        dst = shard_folder(root / ".cache", apt, width=width, height=height)
        for split in SPLITS:
            (dst / split).mkdir(parents=True)
            for f in ("rgb.u8", "depth.u16"):
                shutil.copyfile(src / split / f, dst / split / f)
            with np.load(src / split / PAIRS_FILE) as z:
                arrays = dict(z)
            arrays["scene"] = np.full(len(arrays["scene"]), apt)
            np.savez(dst / split / PAIRS_FILE, **arrays)   # written after the bag link and dataset.yaml: up to date
    return root


def run_train(data: Path, out: Path, *, width: int, height: int, steps: int, in_memory: bool,
              threads: int) -> tuple[float, float]:
    """Peak RSS (MB) and wall time (s) of one ``cvo train`` process."""
    config = out.with_suffix(".yaml")
    config.write_text(f"""name: train_memory
data: {{path: {data}, width: {width}, height: {height}}}
model: {{width: {width}, height: {height}, action: channel}}
train: {{batch_size: 32, epochs: 1, patience: 1, threads: {threads}, eval_batch_size: 64, max_steps: {steps}}}
""")
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "cvo_ros.cli", "train", str(config), "--out", str(out), "--no-progress"]
    if in_memory:
        cmd.append("--in-memory")
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t0
    stderr = proc.stderr.read().decode(errors="replace")
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"cvo train failed ({proc.returncode}):\n{stderr[-3000:]}")
    return usage.ru_maxrss / 1024, seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="/tmp/cvo_train_memory", help="where the data sets go (GBs at --scale 10)")
    ap.add_argument("--apartments", type=int, default=8, help="today's joint set: 8 training apartments")
    ap.add_argument("--frames", type=int, default=3000, help="pairs per apartment (today's: 3000 frames)")
    ap.add_argument("--scale", type=int, default=10)
    ap.add_argument("--size", default="64x36")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-memory-runs", action="store_true", help="skip the in-memory runs")
    args = ap.parse_args()
    w, h = map(int, args.size.split("x"))
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    base = base_apartment(work, frames=args.frames, width=w, height=h)
    sets = {1: replicate(base, work, "x1", args.apartments, width=w, height=h),
            args.scale: replicate(base, work, f"x{args.scale}", args.apartments * args.scale, width=w, height=h)}
    frame_bytes = w * h * 5
    print(f"cvo train, {args.steps} steps at batch 32, {w}x{h}, {args.threads} thread(s), {os.cpu_count()} cores")
    peaks = {}
    for streamed in (True, False):
        if not streamed and args.no_memory_runs:
            continue
        for scale, root in sets.items():
            n = args.apartments * scale
            peak, seconds = run_train(root, work / f"run_{'stream' if streamed else 'memory'}_x{scale}", width=w,
                                      height=h, steps=args.steps, in_memory=not streamed, threads=args.threads)
            peaks[(streamed, scale)] = peak
            print(f"  {'streamed ' if streamed else 'in memory'} x{scale:<3d} {n:3d} apartments, "
                  f"{n * args.frames * frame_bytes / 1e9:5.2f} GB of frames: peak RSS {peak:7.0f} MB, {seconds:5.0f} s")
    for streamed in (True, False):
        if (streamed, 1) in peaks and (streamed, args.scale) in peaks:
            ratio = peaks[(streamed, args.scale)] / peaks[(streamed, 1)]
            print(f"{'streamed' if streamed else 'in memory'}: peak at x{args.scale} / peak at x1 = {ratio:.2f}"
                  + ("  (goal: <= 1.20)" if streamed else ""))


if __name__ == "__main__":
    main()
