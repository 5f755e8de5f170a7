"""Visual styles: assigned in blocks, recorded in dataset.yaml, honoured by the look, not the layout."""

from __future__ import annotations

import numpy as np
import pytest

from cvo_ros.cli import main
from cvo_ros.dataset import load_dataset
from cvo_ros.errors import SimError
from cvo_ros.sim.generate import build_apartment
from cvo_ros.sim.styles import STYLE_NAMES, STYLES, assign_styles, drawn_style, kelvin_to_rgb, parse_styles


def test_styles_in_blocks_over_the_sequence_and_cycled_over_the_held_out():
    assert assign_styles(("a", "b", "c"), 6) == ("a", "a", "b", "b", "c", "c")
    assert assign_styles(("a", "b"), 7, held_out=2) == ("a", "a", "a", "b", "b", "a", "b")
    drawn = assign_styles((), 40, seed=3)
    assert drawn == tuple(drawn_style(3, i) for i in range(40)) and set(drawn) == set(STYLE_NAMES)
    assert assign_styles((), 5, seed=3) == drawn[:5]  # apartment i's style does not depend on the count
    assert parse_styles(" scandi, retro ") == ("scandi", "retro") and parse_styles("") == ()
    with pytest.raises(SimError, match="unknown style 'gothic'"):
        parse_styles("scandi,gothic")


def test_a_style_changes_the_look_and_keeps_the_layout():
    a, b = build_apartment(5, 2, style="scandi"), build_apartment(5, 2, style="industrial")
    assert a.style == "scandi" and b.style == "industrial"
    np.testing.assert_array_equal(a.footprints, b.footprints)  # same walls and furniture: same walks
    assert a.rooms == b.rooms and a.furniture == b.furniture
    for apt in (a, b):
        st = STYLES[apt.style]
        families = {m.name.rstrip("0123456789"): set() for m in apt.materials}
        for m in apt.materials:
            families[m.name.rstrip("0123456789")].add(m.family)
        assert families["wall"] <= set(st.walls) and families["floor"] <= set(st.floors)
        assert families["picture"] <= set(st.art)
    # Colour temperature: the scandi lights are cool (blue >= red * 0.8), the classic ones warm.
    warm = build_apartment(5, 2, style="classic")
    assert all(l.diffuse[2] < 0.7 * l.diffuse[0] for l in warm.lights)
    assert all(l.diffuse[2] > 0.8 * l.diffuse[0] for l in a.lights)
    # Clutter density: the classic apartment stands fuller than the scandi one.
    assert sum(m.startswith("clutter") for m in (x.material for x in warm.boxes)) > \
        sum(m.startswith("clutter") for m in (x.material for x in a.boxes))
    with pytest.raises(SimError, match="unknown style"):
        build_apartment(5, 2, style="gothic")


def test_kelvin_colours():
    assert kelvin_to_rgb(6600) == pytest.approx((1.0, 1.0, 1.0), abs=0.03)
    r, g, b = kelvin_to_rgb(2700)
    assert r == 1.0 and b < g < r
    r, g, b = kelvin_to_rgb(9000)
    assert b == 1.0 and r < b


def test_cvo_sim_styles_are_recorded_in_dataset_yaml(tmp_path, capsys):
    out = tmp_path / "ds"
    rc = main(["sim", "--apartments", "3", "--frames-per-apartment", "12", "--seed", "4", "--width", "48",
               "--height", "27", "--held-out", "1", "--styles", "retro,classic", "--out", str(out), "--quiet"])
    assert rc == 0
    data = load_dataset(out)
    assert [a.style for a in data.apartments] == ["retro", "classic", "retro"]
    assert "styles: " in capsys.readouterr().out
    assert "retro" in (out / "dataset.yaml").read_text()
    rc = main(["sim", "--apartments", "1", "--frames-per-apartment", "12", "--styles", "gothic",
               "--out", str(tmp_path / "bad"), "--quiet"])
    assert rc == 1 and "unknown style 'gothic'" in capsys.readouterr().err


def test_the_style_shift_configuration_mirrors_the_small_budget():
    from pathlib import Path

    from cvo_ros.config import load_config

    config_dir = Path(__file__).resolve().parents[2] / "config"
    shift, small = load_config(config_dir / "experiment_shift.yaml"), load_config(config_dir / "experiment_small.yaml")
    assert (shift.model, shift.train, shift.strategy) == (small.model, small.train, small.strategy)
    for key in ("apartments", "frames_per_apartment", "width", "height", "held_out", "noise"):
        assert getattr(shift.data, key) == getattr(small.data, key), key
    blocks = assign_styles(parse_styles(shift.data.styles), shift.data.apartments, held_out=shift.data.held_out)
    assert blocks == ("scandi", "scandi", "classic", "classic", "industrial", "industrial")


def test_a_configuration_names_its_styles_and_motion(tmp_path):
    from cvo_ros.config import DataConfig
    from cvo_ros.sim import ensure_dataset

    data = ensure_dataset(DataConfig(path=str(tmp_path / "ds"), apartments=2, frames_per_apartment=10, width=32,
                                     height=18, styles="retro,scandi", motion="continuous"), progress=False)
    assert [a.style for a in data.apartments] == ["retro", "scandi"] and "continuous motion" in data.generator
