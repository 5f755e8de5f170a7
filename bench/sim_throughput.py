"""Simulator throughput at 341 x 192: frames per second with 1 and 2 workers, and where time goes.

Prints render-only milliseconds per frame (one large apartment), then full generation
(walk, render, noise, encode, mcap+zstd write) with 1 and 2 worker processes, with the
per-stage milliseconds per frame, each apartment's scene set-up (layout, walk plan, textures,
scene upload) and the CPU time per frame (what the frame rate would be on idle cores: 1000 /
CPU ms per core). Timings on a shared machine are noisy: compare ratios measured within one
run.

    .venv/bin/python bench/sim_throughput.py [--apartments 4] [--frames 500] [--width 341 --height 192]

The defaults are `cvo sim`'s own (4 apartments x 500 frames).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _cpu_seconds() -> float:
    """CPU seconds of this process and its finished children (the workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def render_only(width: int, height: int, frames: int) -> tuple[float, float, int, int, float]:
    """Wall and CPU milliseconds per frame rendering the largest of a few apartments, its room
    and box counts (CPU time counts llvmpipe's rasteriser threads too), and the seconds its
    scene took to set up (textures made, model compiled, context made), once per apartment."""
    import numpy as np

    from cvo_ros.sim.generate import build_apartment
    from cvo_ros.sim.planner import OccupancyGrid
    from cvo_ros.sim.render import Renderer
    from cvo_ros.sim.scenes import to_mjcf

    apt = max((build_apartment(99, i) for i in range(6)), key=lambda a: len(a.boxes))
    grid = OccupancyGrid.build(apt.footprints, apt.size)
    cells = np.argwhere(grid.largest_component())
    rng = np.random.default_rng(0)
    poses = [(*grid.centre(cells[rng.integers(len(cells))]), rng.uniform(-np.pi, np.pi)) for _ in range(frames)]
    t_setup = time.perf_counter()
    with Renderer(to_mjcf(apt, width=width, height=height), width=width, height=height) as r:
        r.render(poses[0])
        setup = time.perf_counter() - t_setup
        t0, c0 = time.perf_counter(), time.process_time()
        for p in poses:
            r.render(p)
        ms = 1e3 * (time.perf_counter() - t0) / frames
        cpu_ms = 1e3 * (time.process_time() - c0) / frames
    return ms, cpu_ms, len(apt.rooms), len(apt.boxes), setup


def main(argv=None) -> int:
    from cvo_ros.sim.command import add_arguments as add_sim_arguments

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # By default the data set `cvo sim` makes when given no sizes: what a user gets.
    sim = argparse.ArgumentParser(add_help=False)
    add_sim_arguments(sim)
    parser.add_argument("--apartments", type=int, default=sim.get_default("apartments"))
    parser.add_argument("--frames", type=int, default=sim.get_default("frames_per_apartment"),
                        help="frames per apartment")
    parser.add_argument("--width", type=int, default=sim.get_default("width"))
    parser.add_argument("--height", type=int, default=sim.get_default("height"))
    parser.add_argument("--compressed", action="store_true")
    args = parser.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")

    from cvo_ros.sim import generate_dataset
    from cvo_ros.sim.record import Timings

    ms, cpu_ms, rooms, boxes, setup = render_only(args.width, args.height, 200)
    print(f"render only: {ms:.2f} ms/frame, {cpu_ms:.2f} CPU ms/frame ({rooms} rooms, {boxes} boxes, "
          f"{args.width}x{args.height}); scene set-up {setup:.2f} s (textures, model, context)")
    # Two renderers at once, in two processes (the frames/s two workers could reach if only rendering).
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing as mp

    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        both = list(pool.map(render_only, [args.width] * 2, [args.height] * 2, [300] * 2))
    rate = sum(1e3 / b[0] for b in both)
    print(f"render only, 2 processes: {', '.join(f'{b[0]:.2f}' for b in both)} ms/frame = {rate:.0f} frames/s together")
    results = {}
    for workers in (1, 2):
        out = Path(tempfile.mkdtemp(prefix="cvo_sim_bench_"))
        try:
            timings = Timings()
            cpu0 = _cpu_seconds()
            t0 = time.perf_counter()
            generate_dataset(out, apartments=args.apartments, frames_per_apartment=args.frames, seed=123,
                             width=args.width, height=args.height, workers=workers, compressed=args.compressed,
                             progress=False, timings=timings)
            seconds = time.perf_counter() - t0
            cpu = _cpu_seconds() - cpu0
            size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
        finally:
            shutil.rmtree(out, ignore_errors=True)
        frames = args.apartments * args.frames
        results[workers] = frames / seconds
        stages = ", ".join(f"{k} {v:.2f}" for k, v in timings.per_frame_ms().items())
        print(f"workers {workers}: {frames} frames in {seconds:.1f} s = {frames / seconds:.0f} frames/s; "
              f"{cpu:.1f} CPU s = {1e3 * cpu / frames:.2f} CPU ms/frame, {cpu / seconds:.2f} cores busy "
              f"({size / frames / 1e3:.0f} kB/frame on disk; ms/frame per worker: {stages}; scene set-up "
              f"{timings.setup_per_apartment_s():.2f} s per apartment)")
    print(f"speed-up with 2 workers: {results[2] / results[1]:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
