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


def test_a_request_made_while_the_loader_ends_is_loaded(monkeypatch):
    """The loader thread gives up when nothing newer is wanted; a request that comes while that
    thread is still on its way out (alive, past its last look) must start a loader of its own."""
    import cvo_ros.nodes.estimates as estimates

    class Warm:
        def warm_up(self):
            pass

    monkeypatch.setattr(estimates, "load_active",
                        lambda path, *, version, mode="learned": estimates.ActiveModel(Warm(), {}, version, str(path)))
    leaving, release = threading.Event(), threading.Event()

    def tracer(frame, event, arg):
        if frame.f_code.co_name != "_run" or leaving.is_set():
            return None

        def on_return(frame, event, arg):
            if event == "return" and not leaving.is_set():
                leaving.set()        # the first loader has given up and is returning ...
                release.wait(30)     # ... held here, alive, until the next request is made
            return on_return
        return on_return

    slot = ModelSlot(estimates.load_active("v0", version=0))
    threading.settrace(tracer)
    try:
        assert slot.request("v1", version=1)
        assert leaving.wait(30) and slot.active.version == 1
        assert slot.request("v2", version=2)
    finally:
        threading.settrace(None)
        release.set()
    deadline = time.monotonic() + 30
    while slot.active.version != 2 and time.monotonic() < deadline:
        slot.join(1)
    assert slot.active.version == 2
    slot.close()
