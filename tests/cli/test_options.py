"""Every command-line default is its config dataclass field's default: nothing is typed twice."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Iterator

import pytest
import typer
from rich.markup import escape
import typer.main
from typer.testing import CliRunner

from uamp.algos.ppo import PPOConfig
from uamp.cli import app
from uamp.cli.options import Group, Settings, with_settings
from uamp.config import ScenarioConfig, field_docs
from uamp.experiments.evaluate import EvalConfig
from uamp.experiments.settings import LearnBench
from uamp.experiments.train import TrainConfig

NO_SETTING_DEFAULTS = (None, False)
"""what an option that is no config field may default to: nothing"""
HOLDS_NO_SETTING = {"grid compare"}
"""commands whose options are only paths and flags"""


def _commands(cmd: Any = None, path: tuple[str, ...] = ()) -> Iterator[tuple[str, Any]]:
    cmd = cmd or typer.main.get_command(app)
    if hasattr(cmd, "commands"):
        for name, sub in cmd.commands.items():
            yield from _commands(sub, (*path, name))
    else:
        yield " ".join(path), cmd


COMMANDS = dict(_commands())


def test_every_command_is_seen():
    # the commands the README documents; a new one must be added here and to the README
    assert set(COMMANDS) == {"scenario", "eval", "train", "calibrate", "report", "claims", "render", "bench env",
                             "bench train", "bench infer", "bench learn", "intent record", "intent train", "intent eval",
                             "grid run", "grid status", "grid compare", "grid plan", "grid tables", "tune"}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_each_default_is_its_dataclass_fields(name):
    cmd = COMMANDS[name]
    derived = {d.param: d for d in getattr(cmd.callback, "derived_options", [])}
    assert derived or name in HOLDS_NO_SETTING, f"{name} derives no option from a config dataclass"
    for param in cmd.params:
        d = derived.get(param.name)
        if d is None:  # a path or a flag that is no setting: it must not carry a default of its own
            assert param.default in NO_SETTING_DEFAULTS, f"{name} {param.opts}: default {param.default!r} typed here"
            continue
        field = {f.name: f for f in dataclasses.fields(d.cls)}[d.field]
        if d.override:
            expected = None
        elif field.default is not dataclasses.MISSING:
            expected = field.default
        elif field.default_factory is not dataclasses.MISSING:
            expected = field.default_factory()
        else:
            assert param.required, f"{name} {param.opts}: {d.cls.__name__}.{d.field} has no default"
            continue
        if isinstance(expected, tuple):
            expected = list(expected)
        assert param.default == expected, f"{name} {param.opts}: {param.default!r} != {d.cls.__name__}.{d.field}"
        assert escape(field_docs(d.cls)[d.field]) in (param.help or ""), \
            f"{name} {param.opts}: help not the field's docstring"


def test_help_shows_units_and_the_preset_default():
    """Units in square brackets are text: rich markup must not swallow them."""
    out = " ".join(CliRunner().invoke(app, ["train", "--help"], env={"COLUMNS": "250"}).output.split())
    assert "road length from the entry to the AVs' goal [m]" in out
    assert "[veh/h]" in out and "[default: the preset's]" in out


def test_known_defaults_reach_the_options():
    """Hand-picked figures (the dataclasses' documented defaults) as the options show them."""
    def default(cmd: str, flag: str) -> Any:
        return next(p.default for p in COMMANDS[cmd].params if flag in p.opts)

    assert default("train", "--lr") == 5e-4 == PPOConfig().lr
    assert default("train", "--steps") == 200_000 == TrainConfig().total_steps
    assert default("train", "--ucvl-samples") == 16
    assert default("eval", "--episodes") == 20 == EvalConfig(methods=("mvcm",)).episodes
    assert default("eval", "--seed") == [0]
    assert default("intent train", "--hidden") == 32 == PPOConfig().predictor_hidden
    assert default("intent eval", "--alpha-per-m") == 0.05 == PPOConfig().uncertainty_alpha_per_m
    assert default("train", "--lanes") is None and default("eval", "--density") is None  # overrides of the preset
    # bench learn: the three calibrated layouts, rMAPPO and IPPO with 3 seeds, 20 held-out episodes, 2 workers;
    # its layouts, methods, seeds, budget and held-out episodes are the bench-learn study's (filled in when the
    # settings are built: the study is read with the method table, which --help does not import), and every
    # scenario option keeps the preset's value
    study_s = ("--layouts", "--methods", "--seeds", "--eval-episodes", "--steps")
    assert [default("bench learn", flag) for flag in study_s] == [None] * 5
    built = LearnBench()
    assert (built.layouts, built.methods, built.seeds, built.eval_episodes, built.steps) == (
        ("2lane", "3lane", "4lane"), ("rmappo", "ippo"), (0, 1, 2), 20, 300_000)
    assert default("bench learn", "--workers") == 2
    assert default("bench learn", "--store") == Path("results/bench-learn-store")
    assert default("bench learn", "--num-avs") is None and default("bench learn", "--density") is None
    assert not any("--lanes" in p.opts for p in COMMANDS["bench learn"].params)  # a layout is its lanes


def test_no_options_build_the_default_configs(monkeypatch):
    """`uamp train` with nothing typed trains exactly TrainConfig(); the options typed change only themselves."""
    import uamp.experiments.train as train  # the command imports its Trainer from here when it runs

    seen: list[TrainConfig] = []

    class Stop(Exception):
        pass

    def fake_trainer(cfg: TrainConfig, folder: Path) -> None:
        seen.append(cfg)
        raise Stop

    monkeypatch.setattr(train, "Trainer", fake_trainer)
    result = CliRunner().invoke(app, ["train"])
    assert isinstance(result.exception, Stop), result.output
    assert seen[-1] == TrainConfig()
    result = CliRunner().invoke(app, ["train", "--lr", "0.001", "--lanes", "2", "-m", "ippo", "--no-lr-anneal"])
    assert isinstance(result.exception, Stop), result.output
    assert seen[-1] == dataclasses.replace(TrainConfig(), method="ippo", overrides={"lanes": 2},
                                           ppo=dataclasses.replace(PPOConfig(), lr=0.001, lr_anneal=False))


def test_settings_know_what_was_typed():
    @dataclasses.dataclass(frozen=True)
    class Demo:
        size: int = 3
        """a size"""
        name: str = "x"
        """a name"""

    got: dict[str, Settings] = {}

    def cmd(demo: Settings, scenario: Settings) -> None:
        got["demo"], got["scenario"] = demo, scenario

    probe = typer.Typer()
    probe.command()(with_settings(demo=Group(Demo), scenario=Group(ScenarioConfig, override=True, only=("lanes",)))(
        cmd))
    result = CliRunner().invoke(probe, ["--size", "3", "--lanes", "2"])
    assert result.exit_code == 0, result.output
    assert got["demo"].values == {"size": 3, "name": "x"} and got["demo"].given == {"size"}
    assert got["scenario"].overrides() == {"lanes": 2} and got["scenario"].given == {"lanes"}
    assert "a size" in CliRunner().invoke(probe, ["--help"]).output
