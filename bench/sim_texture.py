"""How much of the simulator's images is featureless: the share of pixels whose luma gradient,
after a 2 px Gaussian blur, is under 1 grey level per pixel, over the frames of a data set.

By default it generates a noise-free data set (sensor noise off: the figure is the surfaces',
not the sensor's) of ``--apartments`` x ``--frames`` at 341 x 192 in a temporary folder, walks
its bags and prints the share over all frames, per apartment (with its style) and per style;
``--data DIR`` measures an existing data set instead (noise-free ones compare). Generator 1's
builtin-textured apartments gave 76-80 %; real Kinect frames of indoor scenes (7-Scenes) at
the same angle per pixel about 29 %; the goal of issue 12 is at most 35 %.

    .venv/bin/python bench/sim_texture.py [--apartments 4] [--frames 150] [--seed 123] [--styles a,b]
    .venv/bin/python bench/sim_texture.py --data DIR
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def measure(root: Path, *, every: int = 1) -> dict[str, tuple[str, float, int]]:
    """Per apartment of the data set at ``root``: (style, mean flat share, frames measured)."""
    import numpy as np

    from cvo_ros.bagio import read_frames
    from cvo_ros.dataset import load_dataset
    from cvo_ros.sim.textures import flat_share

    data = load_dataset(root)
    out = {}
    for apt in data.apartments:
        shares = [flat_share(f.rgb) for k, f in enumerate(read_frames(data.bag_path(apt.id))) if k % every == 0]
        out[apt.id] = (apt.style or "-", float(np.mean(shares)), len(shares))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="an existing data set folder (default: generate a noise-free one)")
    parser.add_argument("--apartments", type=int, default=4)
    parser.add_argument("--frames", type=int, default=150, help="frames per apartment")
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--styles", default="", help="styles in blocks (default: each apartment draws one)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--every", type=int, default=1, help="measure every n-th frame")
    args = parser.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")

    tmp = None
    if args.data:
        root = Path(args.data)
    else:
        from cvo_ros.sim import generate_dataset

        tmp = Path(tempfile.mkdtemp(prefix="cvo_sim_texture_"))
        root = tmp / "ds"
        generate_dataset(root, apartments=args.apartments, frames_per_apartment=args.frames, seed=args.seed,
                         width=341, height=192, workers=args.workers, noise=False, progress=False,
                         styles=args.styles)
    try:
        per = measure(root, every=args.every)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    by_style: dict[str, list[tuple[float, int]]] = defaultdict(list)
    for name, (style, share, n) in per.items():
        print(f"{name}  {style:<11} {share:6.1%} of pixels under 1 grey level/px ({n} frames)")
        by_style[style].append((share, n))
    for style, rows in sorted(by_style.items()):
        total = sum(n for _, n in rows)
        print(f"style {style:<11} {sum(s * n for s, n in rows) / total:6.1%} ({total} frames)")
    frames = sum(n for _, _, n in per.values())
    overall = sum(s * n for _, s, n in per.values()) / frames
    print(f"all: {overall:.1%} of pixels have a gradient under 1 grey level per pixel after a 2 px blur "
          f"({frames} frames of {root if args.data else 'a noise-free data set'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
