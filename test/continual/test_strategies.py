import numpy as np
import pytest
import torch

from conftest import H, W
from cvo_ros.config import StrategyConfig, TrainConfig
from cvo_ros.continual.engine import Experience
from cvo_ros.continual.strategies import STRATEGIES, make_strategy
from cvo_ros.continual.strategies.base import pose_loss
from cvo_ros.continual.trainer import Trainer
from cvo_ros.errors import ConfigError
from cvo_ros.model import Batch, build_model

CFG = TrainConfig(epochs=1, batch_size=8, eval_batch_size=16, seed=0)


def model():
    torch.manual_seed(0)
    return build_model(W, H)


def exp(apartments, apt, index=0):
    s = apartments[apt]
    return Experience(apt, index, s["train"], s["val"], s["test"])


def learn(strategy, m, e, config=CFG):
    trainer = Trainer(m, config=config, strategy=strategy, progress=False)
    strategy.before_experience(e, trainer)
    trainer.fit(e.train, e.val)
    strategy.after_experience(e, trainer)
    return trainer


def test_registry_and_unknown_name():
    assert set(STRATEGIES) == {"naive", "ewc", "lwf", "replay", "derpp"}
    with pytest.raises(ConfigError, match="unknown strategy"):
        make_strategy(StrategyConfig(name="nope"))


def test_ewc_penalty_zero_at_anchor_positive_away(apartments):
    m = model()
    ewc = make_strategy(StrategyConfig(name="ewc", ewc_lambda=0.25))
    trainer = learn(ewc, m, exp(apartments, "apt_000"))
    assert len(ewc.penalties) == 1
    fisher = ewc.penalties[0]["fisher"]
    assert all((f >= 0).all() for f in fisher.values())
    assert sum(float(f.sum()) for f in fisher.values()) > 0
    assert float(ewc.penalty(m).detach()) == 0.0
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.01)
    assert float(ewc.penalty(m).detach()) > 0
    ewc.before_experience(exp(apartments, "apt_001", 1), trainer)
    b = apartments["apt_001"]["train"].batch(np.arange(8))
    out = m(b.x, b.action)
    penalty = float(ewc.penalty(m).detach())
    assert float(ewc.loss(b, out).detach()) == pytest.approx(float(pose_loss(out, b.target).detach()) + 0.25 * penalty, rel=1e-6)
    # A second experience adds a second penalty, not a merged one.
    learn(ewc, m, exp(apartments, "apt_001", 1))
    assert len(ewc.penalties) == 2


def test_lwf_term_nonzero_and_changes_training(apartments):
    e0, e1 = exp(apartments, "apt_000"), exp(apartments, "apt_001", 1)
    states = {}
    for name, alpha in (("naive", 0.5), ("lwf", 0.0), ("lwf", 0.5)):
        m = model()
        s = make_strategy(StrategyConfig(name=name, lwf_alpha=alpha))
        learn(s, m, e0)
        if name == "lwf" and alpha > 0:
            trainer = Trainer(m, config=CFG, strategy=s, progress=False)
            s.before_experience(e1, trainer)
            # Perturb the student: right after the experience it equals its teacher.
            with torch.no_grad():
                for p in m.parameters():
                    p.add_(0.01 * torch.randn_like(p))
            b = e1.train.batch(np.arange(8))
            m.eval()
            term = s.distillation(b, m(b.x, b.action))
            assert float(term.detach()) > 0
            with torch.no_grad():
                for p, q in zip(m.parameters(), s.teacher.parameters()):
                    p.copy_(q)
        learn(s, m, e1)
        states[(name, alpha)] = [p.detach().clone() for p in m.parameters()]
    same = lambda a, b: all(torch.equal(x, y) for x, y in zip(states[a], states[b]))  # noqa: E731
    assert same(("naive", 0.5), ("lwf", 0.0))           # alpha 0 is naive finetuning exactly
    assert not same(("naive", 0.5), ("lwf", 0.5))       # the distillation term changes training


def test_replay_memory_balanced_per_apartment(apartments):
    replay = make_strategy(StrategyConfig(name="replay", memory=10))
    m = model()
    for i, apt in enumerate(apartments):
        learn(replay, m, exp(apartments, apt, i))
        counts = replay.memory.counts()
        assert sum(counts.values()) == 10
        assert max(counts.values()) - min(counts.values()) <= 1
        assert list(counts) == list(apartments)[: i + 1]
    store = replay.memory.store
    # Each stored pair is really from the apartment it is filed under, and none twice.
    assert list(store.scene) == list(replay.memory.owner)
    assert replay.memory.store.rgb.dtype == np.uint8 and replay.memory.store.depth.dtype == np.uint16
    pairs = {store.rgb[p].tobytes() + store.rgb[c].tobytes() for p, c in zip(store.prev, store.curr)}
    assert len(pairs) == len(store)


def test_replay_fraction_and_batches_mixed(apartments):
    replay = make_strategy(StrategyConfig(name="replay", memory=0.5))
    m = model()
    learn(replay, m, exp(apartments, "apt_000"))
    assert len(replay.memory) == 16                       # half of 32 training pairs
    e1 = exp(apartments, "apt_001", 1)
    replay.before_experience(e1, Trainer(m, config=CFG, progress=False))
    drawn = []
    for start in range(0, 32, 8):
        b = replay.extra_batch(e1.train.batch(np.arange(start, start + 8)))
        assert len(b) == 8 + 4                            # 16 memory / 32 current = 0.5 per row
        assert b.is_memory.tolist() == [False] * 8 + [True] * 4
        drawn.append(b.index[8:])
    # Over one pass every memory pair came back exactly once.
    assert sorted(torch.cat(drawn).tolist()) == list(range(16))


def test_replay_draws_follow_the_run_s_seed_unless_pinned(apartments):
    e0, e1 = exp(apartments, "apt_000"), exp(apartments, "apt_001", 1)

    def draws(run_seed, **options):
        replay = make_strategy(StrategyConfig(name="replay", memory=8, options=options), seed=run_seed)
        replay.after_experience(e0, None)  # fills the memory; no training needed for the draws
        store = replay.memory.store
        chosen = [store.rgb[c].tobytes() for c in store.curr]
        replay.before_experience(e1, None)
        order = [replay.extra_batch(e1.train.batch(np.arange(s, s + 8))).index[8:].tolist() for s in range(0, 32, 8)]
        return chosen, order

    assert draws(0) == draws(0)
    seed0, seed1 = draws(0), draws(1)
    assert seed0[0] != seed1[0] and seed0[1] != seed1[1]  # another memory and another replay order
    assert draws(0, seed=5) == draws(1, seed=5)
    # The continual learner hands its strategy the run's seed.
    from cvo_ros.continual.engine import ContinualLearner

    learner = ContinualLearner(model(), {}, train=TrainConfig(seed=3), strategy=StrategyConfig(name="replay"))
    assert learner.strategy.seed == 3


def test_ranks_of_a_distributed_run_replay_what_one_process_would(apartments):
    from cvo_ros.continual.distributed import World, shares

    e0, e1 = exp(apartments, "apt_000"), exp(apartments, "apt_001", 1)

    def replay():
        r = make_strategy(StrategyConfig(name="replay", memory=16))
        r.after_experience(e0, None)
        r.before_experience(e1, None)
        return r

    alone, ranks = replay(), [replay(), replay()]
    worlds = [World(rank=r, size=2) for r in range(2)]
    for start in range(0, 32, 8):
        want = alone.extra_batch(e1.train.batch(np.arange(start, start + 8))).index[8:].tolist()
        got = []
        for strategy, world in zip(ranks, worlds):
            lo, hi = shares(8, world)[world.rank]
            share = e1.train.batch(np.arange(start + lo, start + hi))
            got += strategy.extra_batch(share, world=world, rows=8).index[hi - lo:].tolist()
        assert got == want  # the ranks' memory rows together: one process's, none twice


def test_derpp_stores_outputs_and_weights_terms(apartments):
    derpp = make_strategy(StrategyConfig(name="derpp", memory=8, derpp_alpha=0.3, derpp_beta=0.7))
    m = model()
    learn(derpp, m, exp(apartments, "apt_000"))
    mem = derpp.memory
    assert np.isfinite(mem.outputs).all() and mem.outputs.shape == (8, 3)
    m.eval()
    with torch.no_grad():
        b = mem.store.batch(np.arange(8))
        np.testing.assert_allclose(mem.outputs, m(b.x, b.action).numpy(), rtol=1e-5, atol=1e-6)
    e1 = exp(apartments, "apt_001", 1)
    derpp.before_experience(e1, Trainer(m, config=CFG, progress=False))
    batch = derpp.extra_batch(e1.train.batch(np.arange(8)))
    assert len(batch) == 8 + 2 + 2                        # two draws of 8 / 32 * 8 memory rows
    out = m(batch.x, batch.action)
    want = (pose_loss(out[:8], batch.target[:8]) + 0.3 * pose_loss(out[8:10], batch.stored[8:10])
            + 0.7 * pose_loss(out[10:], batch.target[10:]))
    assert float(derpp.loss(batch, out).detach()) == pytest.approx(float(want.detach()), rel=1e-6)


def test_batch_cat_marks_memory():
    from cvo_ros.continual.memory import quotas, resolve_capacity

    assert quotas(["a", "b", "c"], 10) == {"a": 4, "b": 3, "c": 3}
    assert resolve_capacity(0.1, 13888) == 1389 and resolve_capacity(1024, 13888) == 1024
    with pytest.raises(ValueError):
        resolve_capacity(-1, 10)
    a = Batch(x=torch.zeros(2, 8, H, W), action=torch.zeros(2, dtype=torch.long), target=torch.zeros(2, 3))
    assert float(make_strategy(StrategyConfig()).loss(a, torch.ones(2, 3))) == pytest.approx(3.0)
