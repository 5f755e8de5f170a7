"""``cvo sim``: generate a data set of procedural apartments (argparse only at import)."""

from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("--apartments", type=int, default=4, help="apartments to generate (default 4)")
    parser.add_argument("--frames-per-apartment", type=int, default=500, help="frames per apartment (default 500)")
    parser.add_argument("--seed", type=int, default=0, help="data set seed (default 0)")
    parser.add_argument("--out", required=True, help="data set folder to write")
    parser.add_argument("--width", type=int, default=341, help="image width (default 341)")
    parser.add_argument("--height", type=int, default=192, help="image height (default 192)")
    parser.add_argument("--workers", type=int, default=1, help="parallel processes, one apartment each (default 1)")
    parser.add_argument("--held-out", type=int, default=0, help="last N apartments held out of the sequence")
    parser.add_argument("--no-noise", dest="noise", action="store_false",
                        help="no sensor noise (RGB, depth) and, unless --actuation-noise, no actuation noise")
    parser.add_argument("--actuation-noise", dest="actuation_noise", action="store_true", default=None,
                        help="keep the actuation noise with --no-noise")
    parser.add_argument("--no-actuation-noise", dest="actuation_noise", action="store_false",
                        help="exact motion, sensor noise kept")
    parser.add_argument("--compressed", action="store_true",
                        help="write rgb/image/compressed (jpeg) and depth/image/compressedDepth (png)")
    parser.add_argument("--jpeg-quality", type=int, default=75, help="jpeg quality with --compressed (default 75)")
    from .styles import STYLE_NAMES

    parser.add_argument("--styles", default="",
                        help="visual styles in blocks over the sequence, e.g. scandi,classic (held-out apartments "
                             "cycle through them); default: each apartment draws one. Known: "
                             + ", ".join(STYLE_NAMES))
    parser.add_argument("--motion", choices=("discrete", "continuous", "handheld"), default="discrete",
                        help="discrete 0.25 m / 30 degree steps (default), velocity commands at the frame rate "
                             "(their step per frame on `action`), or a hand-held camera: the walk in 2.5 cm / "
                             "1 degree sub-steps, the camera wobbling in height, roll and pitch, no actions")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    """Generate a data set: one mcap bag per procedural apartment plus dataset.yaml.

    Each apartment has its own floor plan, furniture, procedural textures and lighting (from
    the seed), in a named visual style; an oracle follower walks shortest paths between random
    points with LoCoBot actuation noise (or drives them with velocity commands), collisions stop
    the agent, and MuJoCo renders RGB and depth at every step.
    """
    import time

    from .generate import generate_dataset
    from .record import Timings

    timings = Timings()
    t0 = time.perf_counter()
    data = generate_dataset(args.out, apartments=args.apartments, frames_per_apartment=args.frames_per_apartment,
                            seed=args.seed, width=args.width, height=args.height, workers=args.workers,
                            noise=args.noise, compressed=args.compressed, held_out=args.held_out,
                            progress=not args.quiet, jpeg_quality=args.jpeg_quality,
                            actuation_noise=args.actuation_noise, timings=timings, styles=args.styles,
                            motion=args.motion)
    seconds = time.perf_counter() - t0
    st = data.statistics
    print(f"wrote {data.root}: {len(data.apartments)} apartments, {st['frames']} frames, {st['episodes']} episodes "
          f"in {seconds:.1f} s ({st['frames'] / seconds:.0f} frames/s)")
    print("styles: " + ", ".join(f"{a.id} {a.style}" for a in data.apartments))
    if st["total"]["steps"]:
        print(f"{'action':<8} {'steps':>7} {'share':>7} {'collisions':>10} {'rate':>6}")
        for name in ("forward", "left", "right", "total"):
            row = st[name]
            print(f"{name:<8} {row['steps']:>7} {row['share']:>7.1%} {row['collisions']:>10} "
                  f"{row['collision_rate']:>6.1%}")
    else:
        print(f"no actions: a hand-held camera's streams, {st['frames'] - st['episodes']} consecutive pairs")
    per = timings.per_frame_ms()
    print("ms per frame (per worker): " + ", ".join(f"{k} {v:.2f}" for k, v in per.items()))
    return 0


COMMANDS = {"sim": (add_arguments, run)}
