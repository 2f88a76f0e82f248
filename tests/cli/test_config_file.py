"""`uamp train --config FILE`: the settings of the options, by their names without the dashes; an option
typed beside it overrides the file; `--print-config` writes the same format and trains nothing."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from typer.testing import CliRunner

import uamp.experiments.train as train_module
from uamp.algos.ppo import PPOConfig
from uamp.cli import app
from uamp.experiments.train import TrainConfig


class Trained(Exception):
    """Raised by the fake trainer: the command got as far as training, with these settings."""


@pytest.fixture
def trained(monkeypatch) -> list[TrainConfig]:
    """The settings every `uamp train` would train with (the trainer is replaced: nothing runs)."""
    seen: list[TrainConfig] = []

    def fake_trainer(cfg: TrainConfig, folder: Path) -> None:
        seen.append(cfg)
        raise Trained

    monkeypatch.setattr(train_module, "Trainer", fake_trainer)
    return seen


def _print_config(*args: str) -> str:
    result = CliRunner().invoke(app, ["train", *args, "--print-config"])
    assert result.exit_code == 0, result.output
    return result.output


FLAGS = ["-m", "uamp", "--steps", "3000", "--lr", "0.001", "--no-lr-anneal", "--hidden", "64", "--hidden", "32",
         "--ucvl-horizon-s", "2.5", "--lanes", "2", "--density", "high", "--role-gap-features"]


def test_print_config_fed_back_through_config_gives_the_same_settings(tmp_path, trained):
    text = _print_config(*FLAGS)
    assert "steps: 3000\n" in text and "hidden: [64, 32]\n" in text and "lanes: 2\n" in text
    assert "num_avs: null\n" in text  # a scenario field left to the preset
    assert not trained  # printed, not trained
    path = tmp_path / "run.yaml"
    path.write_text(text)
    assert _print_config("--config", str(path)) == text
    for args in (FLAGS, ["--config", str(path)]):
        result = CliRunner().invoke(app, ["train", *args, "--run-dir", str(tmp_path / "r")])
        assert isinstance(result.exception, Trained), result.output
    assert trained[0] == trained[1] == dataclasses.replace(
        TrainConfig(), method="uamp", total_steps=3000, overrides={"lanes": 2, "density_vph": "high",
                                                                   "role_gap_features": True},
        ppo=dataclasses.replace(PPOConfig(), lr=0.001, lr_anneal=False, hidden=(64, 32), ucvl_horizon_s=2.5))


def test_an_option_typed_beside_the_file_overrides_it(tmp_path, trained):
    path = tmp_path / "run.yaml"
    path.write_text("method: ippo\nsteps: 5000\nlanes: 2\nepisodes-per-iteration: 4\nseed: 7\n")
    result = CliRunner().invoke(app, ["train", "--config", str(path), "--steps", "100", "--seed", "0",
                                      "--run-dir", str(tmp_path / "r")])
    assert isinstance(result.exception, Trained), result.output
    cfg = trained[-1]
    assert (cfg.method, cfg.total_steps, cfg.seed, cfg.episodes_per_iteration, cfg.overrides) == \
        ("ippo", 100, 0, 4, {"lanes": 2})  # --seed 0 is the default's value, typed: it still wins


@pytest.mark.parametrize("text, message", [
    ("stpes: 100\n", "run.yaml: unknown key 'stpes': did you mean 'steps'? the keys are the command's options "
                     "without their dashes: method, scenario, steps,"),
    ("total_steps: 100\n", "run.yaml: unknown key 'total_steps': "),  # the field's name, not the option's
    ("steps: lots\n", "run.yaml: invalid steps='lots': an integer"),
    ("hidden: [64, x]\n", "run.yaml: invalid hidden='x': an integer, or a list of them"),
    ("lr: null\n", "run.yaml: invalid lr=null: a number"),
    ("- steps\n", "run.yaml: key: value lines are needed"),
    ("steps: [100\n", "run.yaml: line 2, column 1: not valid YAML"),
    ("lr: -1\n", "invalid --lr=-1.0: a positive learning rate"),  # the settings' own check
])
def test_a_bad_settings_file_is_refused_in_one_line_naming_what_is_wrong(tmp_path, monkeypatch, trained, text,
                                                                          message):
    monkeypatch.chdir(tmp_path)
    Path("run.yaml").write_text(text)
    result = CliRunner().invoke(app, ["train", "--config", "run.yaml"])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {message}"), result.output
    assert not trained


def test_a_missing_settings_file_is_one_line(tmp_path, trained):
    result = CliRunner().invoke(app, ["train", "--config", str(tmp_path / "nosuch.yaml")])
    assert result.exit_code == 2
    assert result.output.strip() == f"error: cannot read settings file {tmp_path / 'nosuch.yaml'}: No such file or " \
                                    f"directory"
