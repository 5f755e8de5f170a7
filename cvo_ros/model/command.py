"""``cvo train`` and ``cvo eval`` (argparse only at import; the work happens in run)."""

from __future__ import annotations

import argparse


def _train_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="experiment YAML (sections data, model, train)")
    p.add_argument("--out", required=True, help="output folder: model.pt, config.yaml, summary.json, train.log")
    p.add_argument("--action", choices=("none", "channel", "embedding"), help="override model.action")
    p.add_argument("--epochs", type=int, help="override train.epochs")
    p.add_argument("--threads", type=int, help="override train.threads")
    p.add_argument("--init", help="start from this checkpoint's weights instead of a random initialisation")
    p.add_argument("--drop-action-plane", action="store_true",
                   help="with --init and --action none: start from an action=channel checkpoint, its action "
                        "plane's input weights dropped")
    p.add_argument("--half", action="store_true", help="store the weights as float16 (half the file size)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _setup_logging(log_file=None):
    import logging
    import sys

    handlers = [logging.StreamHandler(sys.stderr)]
    if log_file is not None:
        handlers.append(logging.FileHandler(log_file, mode="w"))
    fmt = logging.Formatter("%(asctime)s %(name)s: %(message)s", "%H:%M:%S")
    root = logging.getLogger("cvo_ros")
    root.setLevel(logging.INFO)
    for h in handlers:
        h.setFormatter(fmt)
        root.addHandler(h)
    return handlers


def run_train(args) -> int:
    """Train the joint baseline: every training apartment of the data set, shuffled.

    Makes the data set first (cvo_ros.sim) when data.path does not exist. Writes OUT/model.pt
    (checkpoint with validation errors and the action prior), OUT/config.yaml, OUT/summary.json,
    OUT/test_table.txt and OUT/train.log.
    """
    from pathlib import Path

    from ..config import load_config, with_overrides
    from .joint import train_joint

    config = load_config(args.config)
    config = with_overrides(config, model={"action": args.action} if args.action else None,
                            train={k: v for k, v in (("epochs", args.epochs), ("threads", args.threads)) if v})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import logging

    handlers = _setup_logging(out / "train.log")
    try:
        result = train_joint(config, out, progress=not args.no_progress, half=args.half, init=args.init,
                             drop_action_plane=args.drop_action_plane)
    finally:
        for h in handlers:
            logging.getLogger("cvo_ros").removeHandler(h)
            h.close()
    s = result.summary
    print(f"trained {s['epochs']} epochs (best {s['best_epoch']}, val loss {s['best_val']:.4e}) "
          f"in {s['seconds']:.0f} s -> {result.checkpoint}")
    print((out / "test_table.txt").read_text())
    return 0


def _eval_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", help="model checkpoint (.pt)")
    p.add_argument("data", nargs="+", help="data set folders (with dataset.yaml)")
    p.add_argument("--split", default="test", choices=("train", "val", "test", "all"))
    p.add_argument("--apartments", nargs="*", help="only these apartment ids")
    p.add_argument("--json", help="write the figures as JSON to this file")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--threads", type=int)
    p.add_argument("--no-progress", action="store_true")


def run_eval(args) -> int:
    """Evaluate a checkpoint: loss (paper eq. 1) and MAE per apartment, by action and collision.

    Beside two baselines on the same samples: zero motion and the action prior (each action's
    mean displacement on the training split: dead reckoning).
    """
    import json
    from pathlib import Path

    from .evaluate import evaluate_checkpoint

    doc = evaluate_checkpoint(args.checkpoint, args.data, split=args.split, apartments=args.apartments,
                              batch_size=args.batch_size, threads=args.threads, progress=not args.no_progress)
    print(doc["table"])
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({k: v for k, v in doc.items() if k != "table"}, indent=2))
    return 0


COMMANDS = {
    "train": (_train_arguments, run_train),
    "eval": (_eval_arguments, run_eval),
}
