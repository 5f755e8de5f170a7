"""``cvo eval`` (argparse only at import; the work happens in run)."""

from __future__ import annotations

import argparse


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
    "eval": (_eval_arguments, run_eval),
}
