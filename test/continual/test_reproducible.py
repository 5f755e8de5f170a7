"""A seeded ``cvo continual`` run repeats bit for bit on one machine; another seed does not.

The published continual figures are single runs of a configuration and a seed, so a rerun
must give the same loss matrix and the same weights, whatever ran before it in the process
(torch's and numpy's global random state, torch's thread count) and in a fresh process alike.
EWC is the strategy run: it draws batch orders, dropout masks and its Fisher pass's batches.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cvo_ros.config import load_config, save_config, with_overrides
from cvo_ros.continual.engine import STATE_POINTER
from cvo_ros.continual.experiment import run_experiment
from cvo_ros.model import load_checkpoint

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "config" / "experiment_tiny.yaml"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny data set and a configuration on it: EWC on two apartments, no scratch models, state saved."""
    from cvo_ros.sim import generate_dataset

    base = tmp_path_factory.mktemp("reproducible")
    cfg = load_config(TINY)
    d = cfg.data
    generate_dataset(base / "data", apartments=d.apartments, frames_per_apartment=d.frames_per_apartment,
                     seed=d.seed, width=d.width, height=d.height, progress=False)
    # Two apartments: the second experience trains against the first one's EWC penalty.
    cfg = with_overrides(cfg, data={"path": str(base / "data"), "limit": 2},
                         strategy={"name": "ewc", "options": {**cfg.strategy.options, "save_state": True}})
    cfg = dataclasses.replace(cfg, scratch=False)   # scratch models go through the same fit
    save_config(cfg, base / "config.yaml")
    return base, cfg


def _loss_matrix(run: Path) -> list:
    return json.loads((run / "results.json").read_text())["loss_matrix"]


def _weights(run: Path) -> dict:
    state = run / "state" / (run / "state" / STATE_POINTER).read_text().strip()
    model, _ = load_checkpoint(state / "model.pt")
    return model.state_dict()


def _same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_seeded_run_repeats_bit_for_bit_and_another_seed_differs(tiny, tmp_path):
    base, cfg = tiny
    # Run 1: a fresh process, through the command.
    fresh = tmp_path / "fresh"
    subprocess.run([sys.executable, "-m", "cvo_ros.cli", "continual", str(base / "config.yaml"), "--out", str(fresh),
                    "--cache", str(tmp_path / "cache_fresh"), "--quiet", "--no-plots"],
                   check=True, cwd=ROOT, capture_output=True, timeout=120)

    # Run 2: this process, after disturbing everything global a run could read by mistake.
    torch.manual_seed(12345)
    np.random.seed(12345)
    torch.rand(7)
    torch.set_num_threads(2)
    here = tmp_path / "here"
    run_experiment(cfg, here, cache_dir=tmp_path / "cache_here", progress=False, plots=False)
    assert torch.get_num_threads() == cfg.train.threads == 1

    assert _loss_matrix(here) == _loss_matrix(fresh)        # JSON floats round-trip exactly
    assert _same_weights(_weights(here), _weights(fresh))

    # Another seed: another initialisation and batch order, so other numbers.
    other = tmp_path / "seed1"
    run_experiment(with_overrides(cfg, train={"seed": 1}), other, cache_dir=tmp_path / "cache_here",
                   progress=False, plots=False)
    assert all(a != b for ra, rb in zip(_loss_matrix(other), _loss_matrix(fresh)) for a, b in zip(ra, rb))
    assert not _same_weights(_weights(other), _weights(fresh))
