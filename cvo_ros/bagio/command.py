"""``cvo info``: what bags and data set folders hold (argparse only at import)."""

from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("paths", nargs="+", metavar="BAG", help="bag folders, .mcap / .db3 files or data set folders")
    parser.add_argument("--pair-all", action="store_true", default=None,
                        help="pair every consecutive frame (default: only for bags without actions, as cvo eval does)")
    parser.add_argument("--recover", action="store_true", help="describe what survives of a broken recording")


def run(args) -> int:
    """Describe bags: topics, counts, duration, frames, pairs per action, episodes, scenes.

    A data set folder (with dataset.yaml) is described bag by bag, in its order.
    """
    from pathlib import Path

    from ..dataset import DATASET_FILE, load_dataset
    from .summary import summary

    for path in map(Path, args.paths):
        if (path / DATASET_FILE).exists():
            data = load_dataset(path)
            print(f"data set {path}: {len(data.apartments)} apartments, held out: {', '.join(data.held_out) or '-'}")
            bags = [data.bag_path(i) for i in data.ids]
        else:
            bags = [path]
        for bag in bags:
            print("\n".join(summary(bag, pair_all=args.pair_all, recover=args.recover).lines()))
    return 0


COMMANDS = {"info": (add_arguments, run)}
