import numpy as np
import pytest

from cvo_ros.dataset import Dataset, load_dataset, save_dataset, split_episodes
from cvo_ros.errors import DatasetError
from cvo_ros.types import ApartmentInfo, Split


def test_split_follows_fractions_by_samples():
    rng = np.random.default_rng(0)
    sizes = rng.integers(10, 40, size=60)
    split = split_episodes(sizes, rng)
    every = sorted(split.train + split.val + split.test)
    assert every == list(range(60))
    share = [sum(sizes[list(s)]) / sizes.sum() for s in (split.train, split.val, split.test)]
    np.testing.assert_allclose(share, [0.82, 0.06, 0.12], atol=0.03)


def test_split_gives_every_part_an_episode():
    split = split_episodes([50, 50, 50], np.random.default_rng(1))
    assert split.train and split.val and split.test


def test_a_split_of_share_zero_gets_no_episode():
    split = split_episodes([50] * 12, np.random.default_rng(1), fractions=(1.0, 0.0, 0.0))
    assert split.train == tuple(range(12)) and not split.val and not split.test
    split = split_episodes([50] * 12, np.random.default_rng(1), fractions=(0.9, 0.1, 0.0))
    assert split.val and not split.test


def test_round_trip(tmp_path):
    ds = Dataset(root=tmp_path, apartments=(ApartmentInfo("apt_000", "apt_000", Split((0, 1), (2,), (3,)), 4, 100),),
                 held_out=("apt_000",), seed=3, generator="test", width=34, height=19)
    save_dataset(ds)
    back = load_dataset(tmp_path)
    assert back.apartments == ds.apartments and back.held_out == ds.held_out and back.seed == 3
    assert back.apartment("apt_000").split.of(2) == "val"
    with pytest.raises(DatasetError, match="no apartment"):
        back.apartment("nope")


def test_missing_folder_is_a_clear_error(tmp_path):
    with pytest.raises(DatasetError, match="not a data set"):
        load_dataset(tmp_path)


def test_held_out_names_apartments_as_their_ids_and_nothing_else(tmp_path):
    (tmp_path / "dataset.yaml").write_text("apartments:\n  - {id: 1}\n  - {id: 2}\n  - {id: 3}\nheld_out: [3]\n")
    data = load_dataset(tmp_path)
    assert data.held_out == ("3",) and data.sequence == ("1", "2")
    (tmp_path / "dataset.yaml").write_text("apartments:\n  - {id: apt1}\n  - {id: apt2}\nheld_out: apt2\n")
    assert load_dataset(tmp_path).held_out == ("apt2",)
    (tmp_path / "dataset.yaml").write_text("apartments:\n  - {id: apt1}\nheld_out: [apt9]\n")
    with pytest.raises(DatasetError, match="held_out names apt9"):
        load_dataset(tmp_path)
