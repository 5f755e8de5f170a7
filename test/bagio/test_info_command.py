from pathlib import Path

from cvo_ros.cli import main
from cvo_ros.dataset import load_dataset

BAGS = Path(__file__).resolve().parents[2] / "bags"


def test_info_describes_every_bag_of_a_data_set(capsys):
    assert main(["info", str(BAGS)]) == 0
    out = capsys.readouterr().out
    data = load_dataset(BAGS)
    for apt in data.apartments:
        assert f"bag {BAGS / apt.bag}:" in out
        assert f"frames {apt.frames}," in out


def test_info_on_a_missing_bag_is_an_error_exit(tmp_path, capsys):
    assert main(["info", str(tmp_path / "nope")]) == 1
    assert "error" in capsys.readouterr().err
