"""The VO node's model slot: background loads, atomic swaps, failures keep the old model."""

from __future__ import annotations

import threading
import time

import numpy as np
import torch

from cvo_ros.nodes.estimates import ModelSlot, load_active
from cvo_ros.types import Action, Frame
from graph_tools import H, W, tiny_checkpoint

torch.set_num_threads(1)


def test_swaps_whole_models_between_estimates_and_survives_a_bad_update(tmp_path):
    a = tiny_checkpoint(tmp_path / "a.pt", seed=1)
    b = tiny_checkpoint(tmp_path / "b.pt", seed=2, rmse=(0.1, 0.2, 0.3))
    events = []
    done = threading.Event()

    def on_done(active, err, path):
        events.append((active.version if active else None, type(err).__name__ if err else None, str(path)))
        if active is not None:
            done.set()

    slot = ModelSlot(load_active(a, version=0), done=on_done)
    rng = np.random.default_rng(0)
    f0, f1 = (Frame(stamp=i, rgb=rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
                    depth=rng.uniform(0.5, 5, (H, W)).astype(np.float32)) for i in range(2))
    ref = {v: load_active(p, version=v).estimator.estimate(f0, f1, Action.LEFT).delta
           for v, p in ((0, a), (1, b))}
    assert not np.allclose(ref[0], ref[1])

    assert slot.request(str(tmp_path / "missing.pt"), version=1)
    slot.join(30)
    assert events[-1][:2] == (None, "CheckpointError") and slot.active.version == 0

    results = []
    stop = threading.Event()

    def estimate_forever():
        while not stop.is_set():
            active = slot.active
            results.append((active.version, active.estimator.estimate(f0, f1, Action.LEFT).delta))

    worker = threading.Thread(target=estimate_forever)
    worker.start()
    try:
        assert slot.request(str(b), version=1)
        assert done.wait(30)
        deadline = time.monotonic() + 30
        while not any(v == 1 for v, _ in results) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        stop.set()
        worker.join(30)
    assert slot.active.version == 1 and not slot.request(str(a), version=1)  # not newer: ignored
    for version, d in results:  # every estimate is wholly one model's
        np.testing.assert_allclose(d, ref[version], atol=1e-6)
    # The new model brings its own error figures (an uncalibrated checkpoint: its validation RMSE).
    np.testing.assert_allclose(slot.active.estimator.calibration.network(Action.LEFT), [0.1, 0.2, 0.3])
