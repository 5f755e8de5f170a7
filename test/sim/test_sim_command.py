"""``cvo sim`` on the command line."""

from __future__ import annotations

from cvo_ros.cli import main
from cvo_ros.dataset import load_dataset


def test_cvo_sim_writes_a_data_set_and_prints_the_statistics(tmp_path, capsys):
    out = tmp_path / "ds"
    rc = main(["sim", "--apartments", "2", "--frames-per-apartment", "15", "--seed", "9", "--width", "48",
               "--height", "27", "--held-out", "1", "--no-noise", "--out", str(out), "--quiet"])
    assert rc == 0
    data = load_dataset(out)
    assert len(data.apartments) == 2 and len(data.held_out) == 1 and data.width == 48
    printed = capsys.readouterr().out
    assert "30 frames" in printed
    for name in ("forward", "left", "right", "total"):
        assert name in printed
    assert f"{data.statistics['total']['steps']:>7}" in printed


def test_cvo_sim_reports_bad_arguments_as_errors(tmp_path, capsys):
    rc = main(["sim", "--apartments", "1", "--frames-per-apartment", "1", "--out", str(tmp_path), "--quiet"])
    assert rc == 1
    assert "cvo sim: error" in capsys.readouterr().err
