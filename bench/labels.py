"""Geometric labels against ground truth: what the learner could learn from without any pose.

Every pair of each apartment (all splits, as the learner sees them) gets the verified hybrid
alignment started from the checkpoint's network, or no label when verification fails. Printed
per apartment and overall: the labelled share and the median / p95 of |label - truth| per
component, beside dead reckoning's (each action's calibrated mean motion) median error.

Goals: labelled share >= 90 %; label median error <= 1/10 of dead reckoning's, per component.

    .venv/bin/python bench/labels.py [DATA...] [--checkpoint CKPT] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main() -> int:
    from cvo_ros.model import Estimator, pretrained_path
    from cvo_ros.model.evaluate import native_size, pair_sources
    from cvo_ros.model.labels import COMPONENTS, Labels, geometric_labels

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="*", default=[str(REPO / "bags")])
    ap.add_argument("--checkpoint", default=str(pretrained_path()))
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    est = Estimator.from_checkpoint(args.checkpoint, mode="hybrid")
    model_size, native = (est.width, est.height), native_size(args.data)
    rows, all_labels, all_truth, all_dr = {}, [], [], []
    for apt, _, stores, _ in pair_sources(args.data, split="all", sizes=list(dict.fromkeys([model_size, native])),
                                          progress=True):
        store, fine = stores[model_size], stores[native]
        labels = geometric_labels(est, store, align_store=fine, progress=True)
        truth = store.target.astype(np.float64)
        dead = np.stack([est.calibration.motion(int(a))[0] for a in store.action])
        rows[apt] = _row(labels, truth, dead)
        all_labels.append(labels)
        all_truth.append(truth)
        all_dr.append(dead)
    overall = Labels(np.concatenate([x.delta for x in all_labels]), np.concatenate([x.covariance for x in all_labels]))
    rows["overall"] = _row(overall, np.concatenate(all_truth), np.concatenate(all_dr))

    print(f"geometric labels ({args.checkpoint}, hybrid), |label - truth| in mm / mrad:")
    print(f"{'apartment':>16} {'pairs':>6} {'labelled':>9} " + " ".join(
        f"{c + ' med':>9} {c + ' p95':>9} {'DR med':>7} {'ratio':>6}" for c in COMPONENTS))
    for apt, r in rows.items():
        cells = " ".join(f"{r[c]['median'] * 1e3:9.2f} {r[c]['p95'] * 1e3:9.2f} {r[c]['dead_reckoning'] * 1e3:7.1f} "
                         f"{r[c]['ratio']:6.3f}" for c in COMPONENTS)
        print(f"{apt:>16} {r['pairs']:6d} {r['share']:9.1%} {cells}")
    o = rows["overall"]
    share_ok = o["share"] >= 0.9
    ratio_ok = all(o[c]["ratio"] <= 0.1 for c in COMPONENTS)
    ratios = " / ".join(f"{o[c]['ratio']:.3f}" for c in COMPONENTS)
    print(f"goals: labelled share >= 90 % {'met' if share_ok else 'NOT met'} ({o['share']:.1%}); median error <= "
          f"0.1x dead reckoning per component {'met' if ratio_ok else 'NOT met'} ({ratios})")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


def _row(labels, truth, dead) -> dict:
    from cvo_ros.model.labels import COMPONENTS

    doc = labels.errors(truth)
    known = np.all(np.isfinite(truth), axis=1)
    for i, c in enumerate(COMPONENTS):
        dr = float(np.median(np.abs(dead[known, i] - truth[known, i]))) if known.any() else float("nan")
        doc[c]["dead_reckoning"] = dr
        doc[c]["ratio"] = doc[c]["median"] / dr if dr > 0 else float("nan")
    return doc


if __name__ == "__main__":
    raise SystemExit(main())
