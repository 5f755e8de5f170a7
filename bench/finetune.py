"""What learning one apartment does to a trained model: the learner's update, measured offline.

For each apartment of a data set, the checkpoint is finetuned on the apartment's training split
(ground truth: the geometric labels are within a millimetre of it) with the learner node's own
training settings (``LearnerParams().train``: batch 16, 5 epochs, early stopping on the
validation split, ``keep_initial``), once per learning rate, each from the checkpoint itself;
then once more without ``keep_initial``, to measure the update the guard refuses. Printed per
apartment and learning rate: the bar (the checkpoint's validation loss), the first epoch's
validation loss (what one pass does), the guard's verdict (the epoch published, or kept), the
test loss before and after it, and the forced update's best epoch and test loss; then per
learning rate the updates published, the mean test ratio of those, and of every forced one.
Losses are eq. 1 means x 1e-3, with the median pair beside the forced test loss, since a few
pairs (sideways slips the network does not see) carry much of each mean.

Goal (the lifelong-learning issue, on the demo's apartments): at least 3 of 4 updates
published, their test loss at most 0.8x what it was before.

    .venv/bin/python bench/finetune.py [DATA] [--checkpoint CKPT] [--lr 1e-5 5e-5 2e-4]
        [--apartments ID ...] [--only PREFIX] [--threads 1] [--json FILE]

DATA defaults to ``bags`` (the demo's apartments, their episodes split as ``dataset.yaml`` says;
the learner node splits them by its own fractions). About 2.5 minutes on ``bags`` with the three default
rates, one thread, on a quiet 2-core machine; about 15 minutes for three apartments of
``data/sim_shift_init`` at two rates.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _losses(model, store) -> np.ndarray:
    from cvo_ros.model.metrics import predict

    return ((predict(model, store).astype(np.float64) - store.target) ** 2).sum(axis=1) * 1e3


def main() -> int:
    import torch
    from tqdm import tqdm

    from cvo_ros.continual.trainer import Trainer
    from cvo_ros.dataset import load_dataset
    from cvo_ros.model import load_checkpoint, pretrained_path
    from cvo_ros.model.data import load_apartment
    from cvo_ros.nodes.params import LearnerParams

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", default=str(REPO / "bags"))
    ap.add_argument("--checkpoint", default=str(pretrained_path()))
    ap.add_argument("--lr", type=float, nargs="+", default=[1e-5, 5e-5, 2e-4],
                    help="learning rates to try, each from the checkpoint")
    ap.add_argument("--apartments", nargs="*", default=None)
    ap.add_argument("--only", default="", metavar="PREFIX",
                    help="train only the parameters whose names start with PREFIX (e.g. head, head.net.4), the "
                         "rest frozen: fewer weights to throw off the optimum")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    base, meta = load_checkpoint(args.checkpoint)
    dataset = load_dataset(args.data)
    learner = LearnerParams().train
    rows = []
    print(f"{args.checkpoint} on {args.data}; the learner's training: batch {learner.batch_size}, "
          f"{learner.epochs} epochs, patience {learner.patience} (its default lr: {learner.lr:g})"
          + (f"; only the parameters {args.only}* trained" if args.only else ""))
    print(f"{'apartment':<16}{'pairs':>13}{'lr':>8}{'val bar':>9}{'1st':>7}{'guard':>9}{'test before':>13}"
          f"{'published':>11}{'forced (best epoch, median)':>32}")
    for apt in tqdm(args.apartments or list(dataset.ids), desc="apartments", unit="apt", leave=False):
        stores = load_apartment(dataset, apt, width=int(meta["width"]), height=int(meta["height"]))
        train, val, test = stores["train"], stores["val"], stores["test"]
        test0 = _losses(base, test)
        for lr in args.lr:
            # The learner's own fit decides (keep_initial: early stopping counts from the model in
            # force, which competes as epoch 0); the same fit forced through, from the same seed and
            # so the same batches, measures on test the update the guard refuses.
            fits = {}
            for name, keep in (("guarded", True), ("forced", False)):
                model = copy.deepcopy(base)
                for name_, param in model.named_parameters():
                    param.requires_grad_(name_.startswith(args.only))  # Adam skips a parameter with no gradient
                config = dataclasses.replace(learner, lr=lr, keep_initial=keep, threads=args.threads)
                fits[name] = (Trainer(model, config=config, progress=False).fit(train, val), _losses(model, test))
            (guarded, test1), (forced, test2) = fits["guarded"], fits["forced"]
            row = {"apartment": apt, "lr": lr, "pairs": [len(train), len(val), len(test)],
                   "val_before": guarded.initial_val * 1e3, "val_first_epoch": forced.history[0].val_loss * 1e3,
                   "best_epoch": guarded.best_epoch, "published": guarded.best_epoch > 0,
                   "forced_best_epoch": forced.best_epoch, "val_forced": forced.best_val * 1e3,
                   "test_before": float(test0.mean()), "test_after": float(test1.mean()),
                   "test_forced": float(test2.mean()),
                   "test_median_before": float(np.median(test0)), "test_median_forced": float(np.median(test2))}
            rows.append(row)
            pairs = "/".join(str(n) for n in row["pairs"])
            guard = f"epoch {guarded.best_epoch}" if row["published"] else "kept"
            tqdm.write(f"{apt:<16}{pairs:>13}{lr:>8.0e}{row['val_before']:>9.2f}{row['val_first_epoch']:>7.2f}"
                       f"{guard:>9}{row['test_before']:>13.2f}{row['test_after']:>11.2f}"
                       f"{row['test_forced']:>14.2f} ({forced.best_epoch}, {row['test_median_before']:.2f} -> "
                       f"{row['test_median_forced']:.2f})")
    summary = {}
    for lr in args.lr:
        mine = [r for r in rows if r["lr"] == lr]
        published = [r for r in mine if r["published"]]
        ratio = float(np.mean([r["test_after"] / r["test_before"] for r in published])) if published else None
        met = len(published) >= 3 * len(mine) / 4 and ratio is not None and ratio <= 0.8
        summary[f"{lr:g}"] = {"apartments": len(mine), "published": len(published), "test_ratio_published": ratio,
                              "test_ratio_all": float(np.mean([r["test_forced"] / r["test_before"] for r in mine]))}
        print(f"lr {lr:g}: {len(published)} of {len(mine)} updates published, test after / before "
              f"{'-' if ratio is None else f'{ratio:.2f}x'} over those (every update, forced: "
              f"{summary[f'{lr:g}']['test_ratio_all']:.2f}x)  (goal >= 3 of 4 at <= 0.8x: "
              f"{'met' if met else 'not met'})")
    if args.json:
        Path(args.json).write_text(json.dumps({"checkpoint": args.checkpoint, "data": args.data, "rows": rows,
                                               "summary": summary}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
