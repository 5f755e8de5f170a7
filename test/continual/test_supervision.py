"""The offline study learns from geometric labels as the learner does, and compares with ground truth."""

import json

import pytest

from cvo_ros.cli import main
from cvo_ros.config import load_config
from test_experiment import TINY, check_contract


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The tiny configuration on apartments rendered large enough to align (the network still
    sees them at 64 x 32), learned from ground truth and from geometric labels."""
    from cvo_ros.sim import generate_dataset

    base = tmp_path_factory.mktemp("supervision")
    config = base / "tiny2.yaml"
    config.write_text(TINY.read_text().replace("apartments: 3", "apartments: 2").replace("epochs: 2", "epochs: 1")
                      .replace("width: 64                      # rendered", "width: 192                     # rendered")
                      .replace("height: 32\n  held_out", "height: 108\n  held_out"))
    d = load_config(config).data
    assert (d.apartments, d.width, d.height) == (2, 192, 108)
    generate_dataset(base / "data", apartments=d.apartments, frames_per_apartment=d.frames_per_apartment,
                     seed=d.seed, width=d.width, height=d.height, progress=False)
    out = {}
    for supervision in ("ground_truth", "geometric"):
        out[supervision] = base / supervision
        assert main(["continual", str(config), "--out", str(out[supervision]), "--data", str(base / "data"),
                     "--supervision", supervision, "--quiet", "--no-plots"]) == 0
    return base, out


def test_a_geometric_run_writes_the_contract_and_its_label_statistics(runs):
    _, out = runs
    r = json.loads((out["geometric"] / "results.json").read_text())
    check_contract(r, K=2)
    assert r["supervision"] == "geometric" and r["label"] == "Naive [geometric]"
    assert len(r["labels"]) == 2
    for stats in r["labels"]:
        for split in ("train", "val"):
            s = stats[split]
            assert s["share"] > 0.6 and s["compared"] == s["labelled"]
            assert s["dx"]["median"] < 0.01 and s["dyaw"]["median"] < 0.01
    truth = json.loads((out["ground_truth"] / "results.json").read_text())
    assert truth["supervision"] == "ground_truth" and "labels" not in truth
    # The same test pairs, measured against ground truth in both runs; trained on other targets.
    assert r["baselines"] == truth["baselines"] and r["loss_matrix"] != truth["loss_matrix"]


def test_compare_lays_both_supervisions_side_by_side(runs, capsys):
    base, out = runs
    assert main(["continual", "compare", str(out["ground_truth"]), str(out["geometric"])]) == 0
    text = capsys.readouterr().out
    assert "| Naive |" in text and "| Naive [geometric] |" in text


@pytest.mark.parametrize("dies", ["while learning", "before its row"])
def test_a_resumed_geometric_run_keeps_one_label_record_per_apartment_in_order(tmp_path, monkeypatch, dies):
    """Killed during its third apartment (in the fit, or between the learner's saved state and
    its row of losses), a run resumed on its folder reports the labels of every apartment once."""
    from conftest import make_apartments
    from cvo_ros.config import ExperimentConfig, ModelConfig, StrategyConfig, TrainConfig
    from cvo_ros.continual import experiment as E
    from cvo_ros.continual.engine import ContinualLearner

    apartments = make_apartments(3, train=16, val=4, test=4)
    data = E.SequenceData(ids=tuple(apartments), stores=apartments, align=apartments)
    cfg = ExperimentConfig(model=ModelConfig(width=32, height=16), scratch=False,
                           train=TrainConfig(epochs=1, batch_size=8, threads=1, supervision="geometric"),
                           strategy=StrategyConfig(name="naive"))
    # Only the statistics' bookkeeping is under test: each names the apartment it labelled.
    monkeypatch.setattr(E, "supervised", lambda config, model, meta, data, apt: (data.stores[apt], {"apartment": apt}))
    learn, save = ContinualLearner.learn, ContinualLearner.save_state

    def learn_dies(self, exp, **kwargs):
        if exp.index == 2:
            raise KeyboardInterrupt
        return learn(self, exp, **kwargs)

    def save_dies(self, directory):
        save(self, directory)
        if len(self.seen) == 3:
            raise KeyboardInterrupt

    if dies == "while learning":
        monkeypatch.setattr(ContinualLearner, "learn", learn_dies)
    else:
        monkeypatch.setattr(ContinualLearner, "save_state", save_dies)
    with pytest.raises(KeyboardInterrupt):
        E.run_sequence(cfg, data, progress=False, progress_dir=tmp_path)
    monkeypatch.setattr(ContinualLearner, "learn", learn)
    monkeypatch.setattr(ContinualLearner, "save_state", save)
    r = E.run_sequence(cfg, data, progress=False, progress_dir=tmp_path)
    assert r["labels"] == [{"apartment": apt} for apt in apartments]
    assert len(r["loss_matrix"]) == 3
