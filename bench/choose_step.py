"""Odometry without the action: a mixture model chooses the step, a model with the action corrects it.

A warped model trained without the action and with ``model.mixture`` (``config/
train_joint_warped_mixture.yaml``) scores each step the robot can be commanded; the step it
chooses is handed, as if commanded, to a warped model trained with the action (the shipped
checkpoint by default), which outputs its correction. Neither is ever given the action. On the
test split of each apartment of a data set, printed per apartment and by held-out / training
apartments: how often the choice is the step commanded, the loss (eq. 1, x 1e-3) of that pipeline,
of the mixture model alone (its first stage's estimate, for a refining one), of its own output (for
a mixture alone the same; for ``model.refine``, its second stage correcting the step chosen), of
the corrector told the real action, and of dead reckoning (each action's mean displacement over
the apartments' training splits).

Goal (the simulator issue): at most 0.7x dead reckoning without the action.

    .venv/bin/python bench/choose_step.py [CHOOSER] [--corrector CKPT] [--data data/sim11_g2]
        [--apartments ID ...] [--threads 2] [--json FILE]

CHOOSER defaults to runs/joint_warped_mixture/model.pt, which `cvo train
config/train_joint_warped_mixture.yaml --out runs/joint_warped_mixture --in-memory` makes (about
40 minutes on 2 cores, with its data set); without it, or without the data set, the bench says
so and skips (``make bench`` runs every bench).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _losses(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    return ((pred - target) ** 2).sum(axis=1)


def main() -> int:
    import torch
    from tqdm import tqdm

    from cvo_ros.dataset import load_dataset
    from cvo_ros.model import load_checkpoint, pretrained_path
    from cvo_ros.model.data import load_apartment
    from cvo_ros.model.evaluate import action_prior
    from cvo_ros.model.network import chosen_actions

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("chooser", nargs="?", default=str(REPO / "runs" / "joint_warped_mixture" / "model.pt"),
                    help="a mixture model's checkpoint (model.mixture: true)")
    ap.add_argument("--corrector", default=str(pretrained_path()), help="a warped model with the action")
    ap.add_argument("--data", default=str(REPO / "data" / "sim11_g2"))
    ap.add_argument("--apartments", nargs="*", default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    for path, what in ((args.chooser, "the mixture model"), (Path(args.data) / "dataset.yaml", "the data set")):
        if not Path(path).exists():
            print(f"choose_step: skipped: {what} is not at {path} (see {Path(__file__).name} -h)")
            return 0
    torch.set_num_threads(args.threads)
    chooser, _ = load_checkpoint(args.chooser)
    corrector, meta = load_checkpoint(args.corrector)
    if not chooser.mixture:
        print(f"{args.chooser}: not a mixture model (train one with model.mixture: true)", file=sys.stderr)
        return 2
    if meta["action"] == "none" or (chooser.width, chooser.height) != (corrector.width, corrector.height):
        print(f"{args.corrector}: the corrector must take the action, at the chooser's resolution", file=sys.stderr)
        return 2
    dataset = load_dataset(args.data)
    held_out = set(dataset.held_out)
    ids = args.apartments or list(dataset.ids)
    # Per apartment only the outputs and labels are kept (not the frames) until the prior is known.
    rows, parts, train_labels = {}, {}, []
    for apt in tqdm(ids, desc="apartments", unit="apt"):
        stores = load_apartment(dataset, apt, width=chooser.width, height=chooser.height)
        test, train = stores["test"], stores["train"]
        n = len(test)
        chosen, given, pipeline = np.zeros(n, np.int64), np.zeros((n, 3)), np.zeros((n, 3))
        alone, refined = np.zeros((n, 3)), np.zeros((n, 3))
        with torch.inference_mode():
            for start in range(0, n, 64):
                idx = np.arange(start, min(start + 64, n))
                b = test.batch(idx)
                out, choice = chooser(b.x, with_scores=True)
                pick = chosen_actions(choice.scores)
                chosen[idx], alone[idx], refined[idx] = pick.numpy(), choice.mixed.numpy(), out.numpy()
                pipeline[idx] = corrector(b.x, pick).numpy()
                given[idx] = corrector(b.x, b.action).numpy()
        parts[apt] = {"action": test.action.astype(np.int64), "target": test.target, "chosen": chosen,
                      "given": given, "pipeline": pipeline, "alone": alone, "refined": refined}
        train_labels.append((train.action, train.target))
    # Dead reckoning: each action's mean displacement over the training splits of the apartments run
    # (action_prior reads only a store's actions and targets).
    prior = action_prior(SimpleNamespace(action=np.concatenate([a for a, _ in train_labels]),
                                         target=np.concatenate([t for _, t in train_labels])))
    groups: dict[str, dict[str, list]] = {}
    for apt, p in parts.items():
        action, target = p["action"], p["target"]
        row = {"pairs": len(action), "chosen_right": float((p["chosen"] == action).mean()) if len(action) else float("nan")}
        losses = {"pipeline": _losses(p["pipeline"], target), "mixture_alone": _losses(p["alone"], target),
                  "refined": _losses(p["refined"], target), "corrector_told": _losses(p["given"], target),
                  "dead_reckoning": _losses(prior[action], target)}
        row.update({k: float(v.mean() * 1e3) for k, v in losses.items()})
        rows[apt] = row
        group = groups.setdefault("held out" if apt in held_out else "training apartments",
                                  {"right": [], **{k: [] for k in losses}})
        group["right"].append(p["chosen"] == action)
        for k, v in losses.items():
            group[k].append(v)
    print(f"{'apartment':<16}{'pairs':>6}{'chosen':>9}{'pipeline':>10}{'mixture':>9}{'refined':>9}{'told':>8}{'DR':>8}")
    for apt, r in rows.items():
        print(f"{apt:<16}{r['pairs']:>6}{100 * r['chosen_right']:>8.1f}%{r['pipeline']:>10.3f}"
              f"{r['mixture_alone']:>9.3f}{r['refined']:>9.3f}{r['corrector_told']:>8.3f}{r['dead_reckoning']:>8.3f}")
    summary = {}
    for name, g in groups.items():
        s = {k: float(np.concatenate(v).mean() * (1 if k == "right" else 1e3)) for k, v in g.items()}
        s["ratio"] = s["pipeline"] / s["dead_reckoning"]
        s["refined_ratio"] = s["refined"] / s["dead_reckoning"]
        summary[name] = s
        print(f"{name}: chosen right {100 * s['right']:.1f} %, pipeline {s['pipeline']:.3f} "
              f"({s['ratio']:.2f}x dead reckoning's {s['dead_reckoning']:.3f}), mixture alone {s['mixture_alone']:.3f}, "
              f"corrector told the action {s['corrector_told']:.3f}  (this pipeline without the action <= 0.7x: "
              f"{'met' if s['ratio'] <= 0.7 else 'not met'})")
        if chooser.refine:
            print(f"{name}: the chooser's own output (its second stage correcting the step chosen) {s['refined']:.3f} "
                  f"({s['refined_ratio']:.2f}x; one network without the action <= 0.7x: "
                  f"{'met' if s['refined_ratio'] <= 0.7 else 'not met'})")
    if args.json:
        Path(args.json).write_text(json.dumps({"apartments": rows, "summary": summary}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
