"""Typed configuration: every value is checked against its field's type when it is loaded."""

from __future__ import annotations

import pytest

from cvo_ros.config import (ACTION_MODES, BACKBONES, LR_SCHEDULES, STRATEGY_NAMES, ExperimentConfig, load_config,
                            parse_settings, save_config, with_overrides)
from cvo_ros.errors import ConfigError


def write(tmp_path, text: str):
    path = tmp_path / "experiment.yaml"
    path.write_text(text)
    return path


def test_an_exponent_without_a_dot_loads_as_a_float(tmp_path):
    # YAML 1.1 (PyYAML) reads 2e-4 as the string '2e-4'; a float field takes it as the number.
    config = load_config(write(tmp_path, "train:\n  lr: 2e-4\nstrategy:\n  memory: 160\n"))
    assert config.train.lr == pytest.approx(2e-4) and isinstance(config.train.lr, float)
    assert config.strategy.memory == 160.0 and isinstance(config.strategy.memory, float)


@pytest.mark.parametrize("text,message", [
    ("train:\n  lr: fast\n", r"experiment.yaml: train\.lr: expected a number, got 'fast'"),
    ("train:\n  epochs: 2.5\n", r"train\.epochs: expected an integer, got 2\.5"),
    ("train:\n  epochs: '40'\n", r"train\.epochs: expected an integer, got '40'"),
    ("train:\n  augment: 1\n", r"train\.augment: expected true or false, got 1"),
    ("train:\n  threads: many\n", r"train\.threads: expected an integer or null, got 'many'"),
    ("data:\n  path: 3\n", r"data\.path: expected a string, got 3"),
    ("strategy:\n  options: [1, 2]\n", r"strategy\.options: expected a mapping, got list"),
    ("train: 3\n", r"train: expected a mapping, got int"),
    ("train:\n  lr_rate: 0.1\n", r"train: unknown keys \['lr_rate'\]"),
])
def test_a_wrong_type_is_refused_with_the_keys_path(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, text))


@pytest.mark.parametrize("text,message", [
    ("train:\n  batch_size: 0\n", r"train\.batch_size: expected at least 1, got 0"),
    ("train:\n  epochs: 0\n", r"train\.epochs: expected at least 1, got 0"),
    ("train:\n  eval_batch_size: -4\n", r"train\.eval_batch_size: expected at least 1, got -4"),
    ("train:\n  patience: 0\n", r"train\.patience: expected at least 1, got 0"),
    ("train:\n  threads: -1\n", r"train\.threads: expected 0 \(torch's default\) or more, got -1"),
    ("train:\n  max_steps: 0\n", r"train\.max_steps: expected at least 1 \(none: no limit\), got 0"),
    ("train:\n  lr: -1.0e-4\n", r"train\.lr: expected a learning rate >= 0, got -0\.0001"),
    ("train:\n  lr: .nan\n", r"train\.lr: expected a learning rate >= 0, got nan"),
    ("strategy:\n  memory: -5\n", r"strategy\.memory: expected a number >= 0, got -5\.0"),
    ("strategy:\n  ewc_lambda: -1.0\n", r"strategy\.ewc_lambda: expected a number >= 0"),
    ("train:\n  device: gpu\n", r"train\.device: expected cpu, cuda, cuda:N or mps, got 'gpu'"),
])
def test_a_value_out_of_range_is_refused_at_load(tmp_path, text, message):
    """Caught where the configuration is read: in a fit it failed every apartment (no batches) or
    learned nothing and used the apartment up (no epoch)."""
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, text))


def test_a_configuration_that_is_no_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read the configuration"):
        load_config(tmp_path)
    assert load_config(write(tmp_path, "train:\n  device: cuda:1\n")).train.device == "cuda:1"


def test_node_parameters_out_of_range_are_refused():
    from cvo_ros.nodes.params import LearnerParams, VoParams, build

    for cls, values, message in (
            (LearnerParams, {"train.batch_size": 0}, r"train\.batch_size: expected at least 1, got 0"),
            (LearnerParams, {"val_fraction": 0.5, "test_fraction": 0.5}, r"val_fraction \+ test_fraction: expected less"),
            (LearnerParams, {"test_fraction": -0.1}, r"test_fraction: expected a share in \[0, 1\)"),
            (LearnerParams, {"diagnostics_period": 0.0}, r"diagnostics_period: expected seconds > 0, got 0\.0"),
            (VoParams, {"max_invalid_depth": 1.5}, r"max_invalid_depth: expected a share in \[0, 1\], got 1\.5"),
            (VoParams, {"max_queue": 0}, r"max_queue: expected at least 1 pair, got 0")):
        with pytest.raises(ConfigError, match=message):
            build(cls, values)
    assert build(LearnerParams, {}) == LearnerParams() and build(VoParams, {}) == VoParams()


@pytest.mark.parametrize("section,key,value", [
    ("strategy", "name", "ewcc"), ("model", "action", "embeding"), ("model", "backbone", "resnet34"),
    ("train", "lr_schedule", "linear"),
])
def test_a_misspelt_name_is_refused_at_load_and_at_override(tmp_path, section, key, value):
    with pytest.raises(ConfigError, match=rf"{section}\.{key}: expected one of .*, got '{value}'"):
        load_config(write(tmp_path, f"{section}:\n  {key}: {value}\n"))
    with pytest.raises(ConfigError, match=rf"{section}\.{key}: expected one of"):
        with_overrides(ExperimentConfig(), **{section: {key: value}})


def test_overrides_are_checked_and_converted_like_the_file():
    config = with_overrides(ExperimentConfig(), train={"lr": "1e-3", "threads": None}, strategy={"name": "ewc"})
    assert config.train.lr == 1e-3 and config.train.threads is None and config.strategy.name == "ewc"
    with pytest.raises(ConfigError, match=r"train\.seed: expected an integer"):
        with_overrides(config, train={"seed": "x"})


def test_command_line_settings_are_read_as_yaml_and_checked_like_the_file():
    sections = parse_settings(["train.lr=2e-5", "strategy.options={replay_batch: 8}", "train.threads=null",
                               "model.init=", "train.lr=3e-5"])
    assert sections == {"train": {"lr": "3e-5", "threads": None},  # a later setting wins; YAML 1.1 reads 3e-5 as text
                        "strategy": {"options": {"replay_batch": 8}}, "model": {"init": None}}
    config = with_overrides(ExperimentConfig(), **sections)
    assert config.train.lr == 3e-5 and config.strategy.options == {"replay_batch": 8} and config.model.init is None
    with pytest.raises(ConfigError, match=r"train: unknown keys \['lrr'\]"):
        with_overrides(ExperimentConfig(), **parse_settings(["train.lrr=1"]))
    with pytest.raises(ConfigError, match=r"train\.epochs: expected an integer, got 'many'"):
        with_overrides(ExperimentConfig(), **parse_settings(["train.epochs=many"]))


@pytest.mark.parametrize("item,message", [
    ("train.lr", "expected SECTION.KEY=VALUE"), ("lr=1", "expected SECTION.KEY=VALUE"),
    ("train.a.b=1", "expected SECTION.KEY=VALUE"), ("training.lr=1", "no section 'training'"),
    ("train.lr=[", "invalid YAML value"),
])
def test_a_malformed_setting_is_refused(item, message):
    with pytest.raises(ConfigError, match=message):
        parse_settings([item])


def test_a_saved_config_loads_back_equal(tmp_path):
    config = with_overrides(ExperimentConfig(), train={"lr": 3e-5, "threads": 2},
                            strategy={"name": "derpp", "memory": 0.5, "options": {"replay_batch": 8}})
    save_config(config, tmp_path / "saved.yaml")
    assert load_config(tmp_path / "saved.yaml") == config


def test_the_names_are_the_ones_the_code_accepts():
    from cvo_ros.continual.command import STRATEGY_NAMES as CLI_NAMES
    from cvo_ros.continual.strategies import STRATEGIES
    from cvo_ros.model import network

    assert set(STRATEGY_NAMES) == set(STRATEGIES) | {"joint"} == set(CLI_NAMES)
    assert ACTION_MODES == network.ACTION_MODES and BACKBONES == network.BACKBONES
    assert LR_SCHEDULES == ("constant", "cosine")
