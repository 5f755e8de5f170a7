"""The simulator's engine: apartments -> episodes -> bags -> a data set folder.

Each apartment is one job, seeded by ``(seed, index)`` alone, so a data set is the same
whichever worker made which apartment, and apartment k of a seed is the same whatever the
number of apartments. Three independent random streams per apartment (layout, motion, sensor
noise) keep the layout fixed when, e.g., ``--no-noise`` changes the walk.
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import dataset as ds
from ..config import DataConfig
from ..errors import DatasetError, SimError
from ..types import ApartmentInfo
from .record import JPEG_QUALITY, Recording, Timings, record_bag

log = logging.getLogger(__name__)

GENERATOR = "cvo_ros.sim 2 (procedural apartments and textures, styles, MuJoCo)"
SPLIT_STREAM = 7
LOOK_STREAM = 11  # materials, textures, pictures, clutter, lights: apart from the layout
WOBBLE_STREAM = 13  # a hand-held camera's height, roll and pitch (--motion handheld, handheld_bag)
MAPS_FOLDER = "maps"  # floor plans for RViz / nav2 (maps.py), beside the bags


@dataclass(frozen=True)
class ApartmentJob:
    index: int
    seed: int
    frames: int
    width: int
    height: int
    noise: bool
    compressed: bool
    out: str
    jpeg_quality: int = JPEG_QUALITY
    actuation_noise: bool | None = None  # None: as ``noise``
    style: str | None = None  # None: the style the apartment draws (styles.drawn_style)
    motion: str = "discrete"  # or "continuous" (velocity commands at the frame rate), "handheld" (episodes.MOTIONS)

    @property
    def noisy_motion(self) -> bool:
        return self.noise if self.actuation_noise is None else self.actuation_noise

    @property
    def apartment_id(self) -> str:
        return apartment_id(self.seed, self.index)


@dataclass(frozen=True)
class ApartmentResult:
    info: ApartmentInfo
    timings: Timings


def apartment_id(seed: int, index: int) -> str:
    """``apt_003_s2026``: the seed is part of the id, so apartments of different data sets
    (a pretrained model's and the demo's) never share a name."""
    return f"apt_{int(index):03d}_s{int(seed)}"


def apartment_streams(seed: int, index: int) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """The (layout, motion, sensor) random streams of apartment ``index`` of data set ``seed``."""
    children = np.random.SeedSequence([int(seed), int(index)]).spawn(3)
    return tuple(np.random.default_rng(c) for c in children)


def build_apartment(seed: int, index: int, *, name: str | None = None, style: str | None = None):
    """The apartment ``index`` of data set ``seed`` in ``style`` (default: the style it draws,
    ``styles.drawn_style``); cheap: textures are made when the scene is (``scenes.to_mjcf``).

    The layout depends on (seed, index) alone; the look on the style too, from a stream of its own.
    """
    from .scenes import generate_apartment
    from .styles import drawn_style

    layout, _, _ = apartment_streams(seed, index)
    look = np.random.default_rng([int(seed), int(index), LOOK_STREAM])
    return generate_apartment(layout, apartment_id=name or apartment_id(seed, index),
                              style=style or drawn_style(seed, index), look=look)


def _stats_dict(rec: Recording) -> dict:
    out = {name: {"steps": s.steps, "collisions": s.collisions} for name, s in rec.actions.items()}
    out["total"] = {"steps": sum(s.steps for s in rec.actions.values()),
                    "collisions": sum(s.collisions for s in rec.actions.values())}
    return out


def simulate_apartment(job: ApartmentJob, *, progress=None, gl=None) -> ApartmentResult:
    """Generate, walk, render and record one apartment; returns its dataset entry.

    ``progress()``, when given, is called after every frame written; ``gl``: the OpenGL context
    to render in (``render.gl_context``; default: one of its own).
    """
    from . import noise as sn
    from .episodes import plan_episodes
    from .maps import write_map
    from .render import Renderer, camera_intrinsics
    from .scenes import to_mjcf

    start = time.perf_counter()
    apt = build_apartment(job.seed, job.index, name=job.apartment_id, style=job.style)
    write_map(apt, Path(job.out) / MAPS_FOLDER)
    _, motion_rng, sensor_rng = apartment_streams(job.seed, job.index)
    episodes = plan_episodes(apt, motion_rng, frames=job.frames, noise=job.noisy_motion, motion=job.motion)
    intr = camera_intrinsics(job.width, job.height)
    bag = Path(job.out) / job.apartment_id
    if bag.exists():
        shutil.rmtree(bag)
    bank = sn.NoiseBank(sensor_rng)
    handheld = job.motion == "handheld"
    with Renderer(to_mjcf(apt, width=job.width, height=job.height), width=job.width, height=job.height,
                  gl=gl) as renderer:
        setup = time.perf_counter() - start
        rec = record_bag(
            bag, scene_id=job.apartment_id, episodes=episodes,
            render=_wobbling(renderer, job.seed, job.index, job.frames) if handheld else renderer.render,
            intrinsics=intr, rgb_noise=bank.rgb if job.noise else None,
            depth_noise=bank.depth if job.noise else None, compressed=job.compressed, jpeg_quality=job.jpeg_quality,
            on_frame=progress, actions=not handheld,
        )
    rec.timings.setup += setup
    rec.timings.apartments += 1
    # The split has its own stream, so that it does not depend on how many samples the walk drew.
    split_rng = np.random.default_rng([int(job.seed), int(job.index), SPLIT_STREAM])
    split = ds.split_episodes(rec.pairs_per_episode, split_rng)
    info = ApartmentInfo(id=job.apartment_id, bag=job.apartment_id, split=split, episodes=len(episodes),
                         frames=rec.frames, stats=_stats_dict(rec), style=apt.style)
    return ApartmentResult(info, rec.timings)


# A hand-held camera's wobble off the level mount, per frame: height (m), roll and pitch (rad),
# each a mean-reverting random walk (AR(1) with this coefficient) of this spread. Between
# frames that moves about 1.3 cm and 0.5 degree, as real hand-held RGB-D does at 6 Hz.
WOBBLE_SPREAD = (0.03, math.radians(1.2), math.radians(1.2))
WOBBLE_AR = 0.9


def wobble(rng: np.random.Generator, frames: int) -> np.ndarray:
    """``frames`` tilts ``(dz, roll, pitch)`` (``render.Renderer.render``) of a hand-held camera."""
    spread, a = np.asarray(WOBBLE_SPREAD), WOBBLE_AR
    out = np.empty((frames, 3))
    out[0] = rng.normal(0.0, spread)
    for k in range(1, frames):
        out[k] = a * out[k - 1] + rng.normal(0.0, spread * math.sqrt(1.0 - a * a))
    return out


def _wobbling(renderer, seed: int, index: int, frames: int):
    """``renderer.render`` with a hand-held camera's tilt, frame after frame (``record_bag``
    renders each frame once, in order), from a stream of its own: the walk and the sensor noise
    stay what they are without it."""
    tilts = iter(wobble(np.random.default_rng([int(seed), int(index), WOBBLE_STREAM]), frames))
    return lambda pose: renderer.render(pose, next(tilts))


def handheld_bag(path, *, seed: int, index: int = 0, frames: int = 60, width: int = 341, height: int = 192,
                 noise: bool = True, compressed: bool = False, wobble_camera: bool = False) -> Path:
    """A stream like a hand-held camera's, for action-free odometry: the oracle's walk in
    apartment ``index`` of data set ``seed``, subdivided into sub-steps of about 2.5 cm and
    1 degree, ``frames`` frames in all, written without actions (ground truth kept: the planar
    pose under the camera). ``wobble_camera``: the camera also moves in height, roll and pitch
    as a hand-held one does (``wobble``; the planar estimate must not mistake it for motion)."""
    from . import noise as sn
    from .episodes import plan_episodes, subdivided
    from .render import Renderer, camera_intrinsics
    from .scenes import to_mjcf

    apt = build_apartment(seed, index)
    _, motion_rng, sensor_rng = apartment_streams(seed, index)
    episodes, total = [], 0
    for ep in plan_episodes(apt, motion_rng, frames=max(frames // 8, 8)):
        fine = subdivided(ep)
        if total + fine.frames > frames:
            fine = fine.truncated(frames - total)
        if fine.frames >= 2:
            episodes.append(fine)
            total += fine.frames
        if total >= frames - 1:
            break
    bank = sn.NoiseBank(sensor_rng)
    path = Path(path)
    if path.exists():
        shutil.rmtree(path)
    with Renderer(to_mjcf(apt, width=width, height=height), width=width, height=height) as renderer:
        render = _wobbling(renderer, seed, index, total) if wobble_camera else renderer.render
        record_bag(path, scene_id=apt.id, episodes=episodes, render=render,
                   intrinsics=camera_intrinsics(width, height), rgb_noise=bank.rgb if noise else None,
                   depth_noise=bank.depth if noise else None, compressed=compressed, actions=False)
    return path


_PROGRESS = None  # a worker process's queue of finished-frame counts (set by _init_worker)
_CONTEXTS = None  # a worker process's OpenGL contexts, kept from apartment to apartment
_PROGRESS_EVERY = 10


def _init_worker(queue) -> None:
    global _PROGRESS, _CONTEXTS
    from .render import GLContexts

    _PROGRESS = queue
    _CONTEXTS = GLContexts()  # freed with the process
    # Mesa's llvmpipe keeps its own rasteriser threads even with one worker per core: measured
    # here, LP_NUM_THREADS=0 (none) used more CPU per frame, not less.


def _worker(job: ApartmentJob) -> ApartmentResult:
    done = [0]

    def tick() -> None:
        done[0] += 1
        if done[0] % _PROGRESS_EVERY == 0 and _PROGRESS is not None:
            _PROGRESS.put(_PROGRESS_EVERY)

    result = simulate_apartment(job, progress=tick, gl=_CONTEXTS.get(job.width, job.height))
    if _PROGRESS is not None and done[0] % _PROGRESS_EVERY:
        _PROGRESS.put(done[0] % _PROGRESS_EVERY)
    return result


def _run_parallel(jobs: list[ApartmentJob], workers: int, bar) -> list[ApartmentResult]:
    """Apartments in ``workers`` spawned processes; the bar advances as frames are rendered.

    A worker that dies (a crash in the OpenGL driver, say) breaks the pool: that is raised as
    SimError rather than waited on forever, as ``multiprocessing.Pool`` would.
    """
    import queue as queue_mod
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    def drain() -> None:
        while True:
            try:
                bar.update(progress.get_nowait())
            except queue_mod.Empty:
                return

    # spawn: each worker gets a fresh process for its own OpenGL context.
    ctx = mp.get_context("spawn")
    progress = ctx.Queue()
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(progress,))
    try:
        futures = [pool.submit(_worker, job) for job in jobs]
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            drain()
            for future in done:
                future.result()  # a worker's error is raised here, at once
        drain()
        return [f.result() for f in futures]
    except BrokenProcessPool as err:
        raise SimError(f"a simulator worker process died: {err}") from err
    except BaseException:
        # An error or Ctrl-C: stop the apartments in progress too. A worker would otherwise
        # finish its apartment, and take the one queued next (the executor queues one ahead,
        # beyond what cancel_futures reaches), before shutdown returned.
        for process in list((pool._processes or {}).values()):
            process.terminate()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def statistics_table(apartments: list[ApartmentInfo]) -> dict:
    """The paper's "Statistics of collected dataset": steps and collisions per action, with shares."""
    names = ("forward", "left", "right")
    steps = {n: sum(a.stats[n]["steps"] for a in apartments) for n in names}
    cols = {n: sum(a.stats[n]["collisions"] for a in apartments) for n in names}
    total, total_c = sum(steps.values()), sum(cols.values())
    table = {n: {"steps": steps[n], "share": round(steps[n] / max(total, 1), 4), "collisions": cols[n],
                 "collision_rate": round(cols[n] / max(steps[n], 1), 4)} for n in names}
    table["total"] = {"steps": total, "share": 1.0, "collisions": total_c,
                      "collision_rate": round(total_c / max(total, 1), 4)}
    table["frames"] = sum(a.frames for a in apartments)
    table["episodes"] = sum(a.episodes for a in apartments)
    return table


def generate_dataset(out, *, apartments: int, frames_per_apartment: int, seed: int, width: int = 341,
                     height: int = 192, workers: int = 1, noise: bool = True, compressed: bool = False,
                     held_out: int = 0, progress: bool = True, jpeg_quality: int = JPEG_QUALITY,
                     actuation_noise: bool | None = None, timings: Timings | None = None, styles=(),
                     motion: str = "discrete") -> ds.Dataset:
    """Write a data set folder at ``out``: one mcap bag per apartment plus dataset.yaml, and each
    apartment's floor plan in ``maps/`` (nav2 map_server format).

    ``held_out`` apartments (the last ones) are listed as held out: kept out of the continual
    sequence. ``noise`` False turns off sensor noise (RGB and depth) and, unless
    ``actuation_noise`` says otherwise, actuation noise too. ``styles`` (names, or a comma-separated
    string) lays those visual styles out in blocks over the sequence and cycles them over the
    held-out apartments (``styles.assign_styles``); empty: each apartment draws its own. ``motion``
    "continuous" drives with velocity commands at the frame rate instead of discrete steps;
    "handheld" records a hand-held camera's streams (sub-steps, a wobbling camera, no actions).
    ``compressed`` writes jpeg colour (``jpeg_quality``) and compressedDepth instead
    of raw images. ``workers`` > 1 renders apartments in parallel processes. ``timings``, when
    given, accumulates the seconds spent per stage over all apartments.
    """
    if apartments < 1 or frames_per_apartment < 2:
        raise SimError("need at least 1 apartment and 2 frames per apartment")
    if not 0 <= held_out < apartments:
        raise SimError(f"held_out must be in [0, {apartments - 1}], got {held_out}")
    if width < 8 or height < 8:
        raise SimError(f"image size {width}x{height} is too small")
    from .episodes import MOTIONS
    from .styles import assign_styles, parse_styles

    if motion not in MOTIONS:
        raise SimError(f"unknown motion {motion!r} (known: {', '.join(MOTIONS)})")
    names = parse_styles(styles) if isinstance(styles, str) else parse_styles(",".join(styles))
    assigned = assign_styles(names, apartments, held_out=held_out, seed=int(seed))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # The bags are rewritten one by one: until the new description is written at the end, the
    # folder is not a data set (an interrupted run must not leave the old one describing them).
    (out / ds.DATASET_FILE).unlink(missing_ok=True)
    jobs = [ApartmentJob(i, int(seed), int(frames_per_apartment), int(width), int(height), bool(noise),
                         bool(compressed), str(out), int(jpeg_quality), actuation_noise, assigned[i], motion)
            for i in range(apartments)]
    from tqdm import tqdm

    bar = tqdm(total=apartments * frames_per_apartment, unit="frame", desc="cvo sim", disable=not progress)
    results: dict[int, ApartmentResult] = {}
    try:
        if workers <= 1:
            from .render import GLContexts

            with GLContexts() as contexts:
                for job in jobs:
                    results[job.index] = simulate_apartment(job, progress=lambda: bar.update(1),
                                                            gl=contexts.get(job.width, job.height))
        else:
            for job, res in zip(jobs, _run_parallel(jobs, min(workers, apartments), bar)):
                results[job.index] = res
    finally:
        bar.close()
    infos = [results[i].info for i in range(apartments)]
    if timings is not None:
        for r in results.values():
            timings.add(r.timings)
    held = tuple(a.id for a in infos[apartments - held_out:]) if held_out else ()
    dataset = ds.Dataset(
        root=out, apartments=tuple(infos), held_out=held, seed=int(seed),
        generator=f"{GENERATOR}; sensor noise {'on' if noise else 'off'}, "
                  f"actuation noise {'on' if jobs[0].noisy_motion else 'off'}, {motion} motion", width=int(width), height=int(height), statistics=statistics_table(infos),
    )
    ds.save_dataset(dataset)
    return dataset


def ensure_dataset(data: DataConfig, *, progress: bool = True) -> ds.Dataset:
    """The data set at ``data.path``, generated first (on every core) if it is not there.

    The drivers (``cvo train``, ``cvo continual``) call this, so a configuration names its data
    and a fresh machine makes it; a folder that exists without a ``dataset.yaml`` is refused
    rather than written into.
    """
    root = Path(data.path)
    if (root / ds.DATASET_FILE).is_file():
        return ds.load_dataset(root)
    if root.exists() and any(root.iterdir()):
        raise DatasetError(f"{root}: exists but holds no {ds.DATASET_FILE}; refusing to generate into it")
    log.info("generating data set %s: %d apartments x %d frames, seed %d, %dx%d%s, styles %s, %s motion", root,
             data.apartments, data.frames_per_apartment, data.seed, data.width, data.height,
             ", compressed" if data.compressed else "", data.styles or "drawn", data.motion)
    # Workers change nothing in the output (each apartment has its own seed), only the wall time.
    workers = max(1, min(os.cpu_count() or 1, data.apartments))
    return generate_dataset(root, apartments=data.apartments, frames_per_apartment=data.frames_per_apartment,
                            seed=data.seed, width=data.width, height=data.height, noise=data.noise,
                            compressed=data.compressed, held_out=data.held_out, workers=workers,
                            progress=progress, styles=data.styles, motion=data.motion)
