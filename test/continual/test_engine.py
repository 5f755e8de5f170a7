import dataclasses

import numpy as np
import pytest
import torch

from conftest import H, W
from cvo_ros.config import StrategyConfig, TrainConfig
from cvo_ros.continual.engine import ContinualLearner, Experience
from cvo_ros.errors import CheckpointError
from cvo_ros.model import build_model, load_checkpoint
from cvo_ros.model.checkpoint import model_meta

CFG = TrainConfig(epochs=1, batch_size=8, eval_batch_size=16, seed=3)


def learner(name, **kw):
    torch.manual_seed(0)
    m = build_model(W, H)
    return ContinualLearner(m, model_meta(m), train=CFG, strategy=StrategyConfig(name=name, **kw))


def exp(apartments, i):
    apt = list(apartments)[i]
    s = apartments[apt]
    return Experience(apt, i, s["train"], s["val"], s["test"])


@pytest.mark.parametrize("name", ["replay", "ewc", "lwf", "derpp"])
def test_state_round_trip_continues_identically(apartments, tmp_path, name):
    a = learner(name, memory=10)
    r = a.learn(exp(apartments, 0))
    assert r.experience == "apt_000" and r.epochs == 1 and r.samples_seen == 32
    assert len(r.val_mae) == 3
    first = a.save_state(tmp_path / "state")
    a.learn(exp(apartments, 1))
    torn = tmp_path / "state" / ".tmp-state-0002-99999"  # what a run killed while saving leaves
    (torn / "strategy").mkdir(parents=True)
    (torn / "model.pt").write_bytes(b"half a model")
    second = a.save_state(tmp_path / "state")          # a second save replaces the first atomically
    assert second != first and not first.exists() and second.exists() and not torn.exists()
    b = ContinualLearner.load_state(tmp_path / "state")
    assert b.seen == ["apt_000", "apt_001"] and b.experiences == 2
    assert b.strategy.experiences == a.strategy.experiences == 2
    for p, q in zip(a.model.state_dict().values(), b.model.state_dict().values()):
        assert torch.equal(p, q)
    if name in ("replay", "derpp"):
        assert b.strategy.memory.counts() == a.strategy.memory.counts() == {"apt_000": 5, "apt_001": 5}
        np.testing.assert_array_equal(b.strategy.memory.store.rgb, a.strategy.memory.store.rgb)
        np.testing.assert_array_equal(b.strategy.memory.outputs, a.strategy.memory.outputs)
    # Learning the next apartment from the restored state gives exactly the same model.
    a.learn(exp(apartments, 2))
    b.learn(exp(apartments, 2))
    for p, q in zip(a.model.state_dict().values(), b.model.state_dict().values()):
        assert torch.equal(p, q)


def test_export_checkpoint_for_the_vo_node(apartments, tmp_path):
    a = learner("naive")
    a.learn(exp(apartments, 0))
    path = a.export_checkpoint(tmp_path / "model.pt", {"scene": "apt_000"})
    model, meta = load_checkpoint(path)
    assert meta["trained_on"] == ["apt_000"] and meta["version"] == 1 and meta["scene"] == "apt_000"
    assert len(meta["val_mae"]) == 3 and meta["strategy"] == "naive"
    assert (meta["width"], meta["height"]) == (W, H)
    ev = a.evaluate({"t": apartments["apt_000"]["test"]})["t"]
    assert np.isfinite(ev.loss) and ev.mae.shape == (3,)


def test_load_state_of_missing_folder_fails_clearly(tmp_path):
    with pytest.raises(CheckpointError, match="no saved learner state"):
        ContinualLearner.load_state(tmp_path)


def test_learner_changes_the_model(apartments):
    a = learner("naive")
    before = [p.detach().clone() for p in a.model.parameters()]
    a.learn(dataclasses.replace(exp(apartments, 0)))
    assert any(not torch.equal(p, q) for p, q in zip(before, a.model.parameters()))


def test_a_memory_kept_on_disk_learns_as_one_in_memory(apartments, tmp_path, name="derpp"):
    """The replay memory as a shard (the learner node's and the paper runs'): the same pairs in
    the same order, so the same training bit for bit; one shard on disk at a time; a state saved
    and loaded with it copies the shard into the memory folder."""
    from cvo_ros.model import PairStore

    a, b = learner(name, memory=20), learner(name, memory=20)
    b.keep_memory_in(tmp_path / "memory")
    for i in range(2):                       # DER++: replay's memory, and the outputs kept with it
        a.learn(exp(apartments, i))
        b.learn(exp(apartments, i))
        mem = b.strategy.memory
        assert mem.store.streamed and mem.store.resident_bytes < a.strategy.memory.store.resident_bytes / 4
        assert [p.name for p in (tmp_path / "memory").iterdir()] == [f"memory-{i + 1:04d}"]
        assert mem.counts() == a.strategy.memory.counts()
        np.testing.assert_array_equal(mem.outputs, a.strategy.memory.outputs)
        idx = np.arange(len(mem))
        assert torch.equal(mem.batch(idx).x, a.strategy.memory.batch(idx).x)
    sa, sb = a.model.state_dict(), b.model.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    b.save_state(tmp_path / "state")
    c = ContinualLearner.load_state(tmp_path / "state", memory_dir=tmp_path / "memory2")
    assert c.strategy.memory.store.streamed and (tmp_path / "memory2").is_dir()
    d = ContinualLearner.load_state(tmp_path / "state")                  # no folder: back in memory
    assert isinstance(d.strategy.memory.store, PairStore) and not d.strategy.memory.store.streamed
    idx = np.arange(len(c.strategy.memory))
    assert torch.equal(c.strategy.memory.batch(idx).x, a.strategy.memory.batch(idx).x)
