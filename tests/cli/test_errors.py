"""What goes wrong ends a command with one line naming it and what is allowed, never a traceback:
an output that cannot be written (uamp.cli.common.os_error_line), a bad seed or learning rate, a
checkpoint that would be ignored or dropped, a Ray address where nothing answers."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import socket
import subprocess
import sys
import typing
from pathlib import Path
from typing import Any

import pytest
import typer.main
from typer.testing import CliRunner

from uamp.algos.checkpoint import load_checkpoint, save_checkpoint
from uamp.algos.ppo import PPOConfig, PPOLearner
from uamp.algos.variants import VARIANTS
from uamp.cli import app
from uamp.config import ConfigError, EnvConfig, RewardConfig, ScenarioConfig, to_dict
from uamp.experiments.ray_backend import check_reachable
from uamp.experiments.train import TrainConfig, Trainer
from uamp.scenarios import env_config_for

SMALL_ARGS = ["--length-m", "300", "--num-avs", "3", "--warmup-s", "20", "--max-episode-s", "60",
              "--av-window-s", "30"]
TINY_TRAIN = ["--steps", "10", "--episodes-per-iteration", "1", "--eval-episodes", "1", "--eval-every", "0"]


def _one_line_error(result: Any, code: int, text: str) -> None:
    """The command ended through the one-line handler (not an exception typer would print) with ``text``."""
    assert result.exit_code == code, result.output
    assert isinstance(result.exception, SystemExit), result.exception
    assert f"error: {text}" in result.output, result.output
    assert "Traceback" not in result.output
    assert len([line for line in result.output.splitlines() if line.startswith("error:")]) == 1


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"<dir>")
            for p in sorted(folder.rglob("*"))} if folder.exists() else {}


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory) -> Path:
    """A run folder holding the checkpoint of one completed iteration (budget left to resume)."""
    folder = tmp_path_factory.mktemp("trained") / "run"
    overrides = {"length_m": 300.0, "num_avs": 3, "warmup_s": 20.0, "max_episode_s": 60.0, "av_window_s": 30.0}
    cfg = TrainConfig(method="ippo", overrides=overrides, total_steps=100_000, episodes_per_iteration=1,
                      eval_every=0, eval_episodes=1, ppo=PPOConfig(hidden=(16,), epochs=1, minibatches=1))
    Trainer(cfg, folder).run(stop_after_iterations=1)
    return folder


# -- files that cannot be written ----------------------------------------------------------------

def test_a_file_given_as_run_dir_is_one_line_and_left_untouched(tmp_path):
    """``uamp train --run-dir /etc/passwd`` ended in FileExistsError's traceback. A real process,
    so that stderr is exactly what the user sees."""
    victim = tmp_path / "passwd"
    victim.write_text("root:x:0:0:root:/root:/bin/bash\n")
    before = victim.stat()
    out = subprocess.run([sys.executable, "-m", "uamp.cli", "train", "--run-dir", str(victim), *TINY_TRAIN,
                          *SMALL_ARGS], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip() == f"error: cannot write {victim} (--run-dir): it is a file; a folder is needed there"
    assert victim.read_text() == "root:x:0:0:root:/root:/bin/bash\n"
    assert victim.stat().st_mtime_ns == before.st_mtime_ns
    assert sorted(p.name for p in tmp_path.iterdir()) == ["passwd"]


def _read_only_cases(tmp_path: Path, trained_run: Path) -> dict[str, tuple[list[str], Path]]:
    """Each output option on a read-only file system: (arguments, the path the message names)."""
    ro = tmp_path / "ro"
    store = tmp_path / "store"
    (store / "cells").mkdir(parents=True)
    return {
        "scenario --json": (["scenario", "--json", str(ro / "s.json")], ro / "s.json"),
        "scenario --write-routes": (["scenario", "--write-routes", str(ro / "d.rou.xml")], ro / "d.rou.xml"),
        "train --run-dir": (["train", "--run-dir", str(ro / "run"), *TINY_TRAIN, *SMALL_ARGS], ro / "run"),
        "grid run --store": (["grid", "run", "demo", "--store", str(ro / "store")], ro / "store"),
        "report --out": (["report", "demo", "--store", str(store), "--out", str(ro / "report")], ro / "report"),
        "intent record --out": (["intent", "record", "--episodes", "1", *SMALL_ARGS, "--out", str(ro / "x.npz")],
                                ro / "x.npz"),
        "train --resume": (["train", "--resume", str(trained_run)], trained_run),  # its first file written
    }


@pytest.mark.parametrize("case", ["scenario --json", "scenario --write-routes", "train --run-dir",
                                  "grid run --store", "report --out", "intent record --out", "train --resume"])
def test_an_output_on_a_read_only_file_system_is_one_line(case, tmp_path, trained_run, fs_faults):
    """Refused before the work (the path is tried: a file or folder made there and removed), as bad
    input: exit code 2, the path and the option named."""
    args, named = _read_only_cases(tmp_path, trained_run)[case]
    read_only = trained_run if case == "train --resume" else tmp_path / "ro"
    before = _snapshot(read_only)
    fs_faults.read_only(read_only)
    result = CliRunner().invoke(app, args)
    option = case.split()[-1]
    _one_line_error(result, 2, f"cannot write {named} ({option}): ")
    assert re.search(rf"cannot write {re.escape(str(named))} \({option}\): {re.escape(str(read_only))} "
                     rf"(takes no new file|cannot be made) \(Read-only file system\)$", result.output.strip()), \
        result.output
    assert _snapshot(read_only) == before  # nothing written, nothing removed


def test_a_read_only_scenario_cache_is_one_line_that_says_how_to_move_it(tmp_path, fs_faults, monkeypatch):
    monkeypatch.setenv("UAMP_CACHE_DIR", str(tmp_path / "cache"))
    fs_faults.read_only(tmp_path / "cache")
    result = CliRunner().invoke(app, ["scenario", "2lane", *SMALL_ARGS])
    _one_line_error(result, 1, f"cannot write {tmp_path / 'cache' / 'scenarios'}")
    assert "Read-only file system (the scenario cache: set UAMP_CACHE_DIR to a folder that can be written)" \
        in result.output
    assert not (tmp_path / "cache").exists()


def test_a_full_disk_while_saving_a_checkpoint_keeps_the_previous_one(trained_run, tmp_path, fs_faults):
    """The disk fills up while the second iteration's checkpoint is written: one line naming the
    checkpoint, exit code 1, and the first iteration's checkpoint intact, so that --resume works."""
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    latest = run / "checkpoints" / "latest.pt"
    before = latest.read_bytes()
    fs_faults.full(run / "checkpoints", free_bytes=len(before) // 2)  # room for half a checkpoint
    result = CliRunner().invoke(app, ["train", "--resume", str(run)])
    _one_line_error(result, 1, f"cannot write {latest}: No space left on device")
    assert latest.read_bytes() == before
    assert load_checkpoint(latest)["iteration"] == 1
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["latest.pt"]  # the half-written one is gone


# -- settings ------------------------------------------------------------------------------------

@pytest.mark.parametrize("args", [
    ["scenario"], ["eval", "-m", "keep", "--episodes", "1"], ["train"], ["render", "-m", "keep"],
    ["intent", "record", "--out", "x.npz"], ["intent", "train", "x.npz", "--out", "y.pt"], ["bench", "env"],
    ["bench", "infer"], ["bench", "train"], ["calibrate"],
], ids=lambda a: " ".join(a[:2]))
def test_a_negative_seed_is_one_line_naming_the_option(args, tmp_path, monkeypatch, sumo_children):
    monkeypatch.chdir(tmp_path)  # nothing may be written, but if it were, not into the repository
    result = CliRunner().invoke(app, [*args, "--seed", "-1"])
    _one_line_error(result, 2, "invalid --seed=")
    line = next(line for line in result.output.splitlines() if line.startswith("error:"))
    assert "-1" in line and ("integer >= 0" in line or "integer from 0 to" in line or "seeds >= 0" in line), line
    assert sumo_children() == [] and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, text", [
    (["train", "--lr", "inf"], "invalid --lr=inf: a positive learning rate"),
    (["train", "--lr", "nan"], "invalid --lr=nan: a positive learning rate"),
    (["train", "--steps", "0"], "invalid --steps=0: an integer >= 1"),
    (["intent", "train", "x.npz", "--out", "y.pt", "--lr", "inf"], "invalid --lr=inf: a positive number"),
])
def test_a_non_finite_rate_or_an_empty_budget_is_one_line(args, text, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _one_line_error(CliRunner().invoke(app, args), 2, text)
    assert list(tmp_path.iterdir()) == []


def test_a_resume_with_no_budget_or_no_workers_is_refused_not_turned_into_the_default(trained_run):
    """``--resume RUN --steps 0`` silently trained to the run's own budget (0 read as "not given")."""
    before = _snapshot(trained_run)
    runner = CliRunner()
    _one_line_error(runner.invoke(app, ["train", "--resume", str(trained_run), "--steps", "0"]), 2,
                    "invalid --steps=0: an integer >= 1")
    _one_line_error(runner.invoke(app, ["train", "--resume", str(trained_run), "--workers", "0"]), 2,
                    "invalid --workers=0: an integer from 1 to 64")
    with pytest.raises(ConfigError, match="invalid total_steps=0"):
        Trainer.resume_run(trained_run, total_steps=0)
    assert _snapshot(trained_run) == before


def _cli_dataclasses() -> set[type]:
    """Every dataclass a command takes settings from, and the configs below them."""
    found: set[type] = {ScenarioConfig, RewardConfig, EnvConfig, PPOConfig, TrainConfig}

    def walk(cmd: Any) -> None:
        for sub in getattr(cmd, "commands", {}).values():
            walk(sub)
        for d in getattr(getattr(cmd, "callback", None), "derived_options", ()):
            found.add(d.cls)

    walk(typer.main.get_command(app))
    return found


VALID = {"GridSettings": {"study": "demo"}, "EvalConfig": {"methods": ("keep",)}, "TuneConfig": {"out": Path("search")}}
"""values of the fields whose default does not pass (there is none, or it is empty), by class"""


def _number_fields() -> list[tuple[type, str]]:
    out = []
    for cls in sorted(_cli_dataclasses(), key=lambda c: c.__name__):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            arms = set(typing.get_args(hints[f.name])) - {type(None)} or {hints[f.name]}
            if arms & {int, float}:
                out.append((cls, f.name))
    return out


@pytest.mark.parametrize("cls, name", _number_fields(), ids=lambda x: getattr(x, "__name__", x))
def test_every_integer_or_number_setting_refuses_a_bool(cls, name):
    """True is 1 to Python: ``fps=True`` drew one frame per second, ``seed=False`` was seed 0."""
    valid = VALID.get(cls.__name__, {})
    repeats = typing.get_origin(typing.get_type_hints(cls)[name]) is tuple
    for flag in (True, False):
        with pytest.raises(ValueError, match=rf"invalid (ppo\.|reward\.)?{name}=\W*{flag}"):
            cls(**{**valid, name: (flag,) if repeats else flag})


# -- checkpoints ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def two_checkpoints(tmp_path_factory) -> dict[str, Path]:
    """Untrained checkpoints of two learning methods for the small scenario."""
    folder = tmp_path_factory.mktemp("checkpoints")
    cfg = env_config_for("3lane", {"length_m": 300.0, "num_avs": 3})
    ppo = PPOConfig(hidden=(16,))
    out = {}
    for method in ("ippo", "rmappo"):
        out[method] = save_checkpoint(folder / f"{method}.pt", PPOLearner.for_env(VARIANTS[method], cfg, ppo),
                                      method=method, env_config=to_dict(cfg), iteration=1, agent_steps=10)
    return out


def test_a_checkpoint_with_only_rule_based_methods_is_refused(two_checkpoints):
    result = CliRunner().invoke(app, ["eval", "-m", "keep", "-m", "mvcm", "--checkpoint",
                                      str(two_checkpoints["ippo"]), "--length-m", "300", "--num-avs", "3"])
    _one_line_error(result, 2, f"--checkpoint {two_checkpoints['ippo']} given, but only rule-based methods run")


def test_two_learned_methods_share_one_table_each_with_its_checkpoint(two_checkpoints, tmp_path):
    """``-m ippo --checkpoint A -m rmappo --checkpoint B`` kept only B and refused the command."""
    out = tmp_path / "e.json"
    a, b = str(two_checkpoints["ippo"]), str(two_checkpoints["rmappo"])
    runner = CliRunner()
    result = runner.invoke(app, ["eval", "-m", "ippo", "--checkpoint", a, "-m", "rmappo", "--checkpoint", b,
                                 "-m", "keep", "--episodes", "1", "--length-m", "300", "--num-avs", "3",
                                 "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert list(data["methods"]) == ["ippo", "rmappo", "keep"]
    assert all(s["av_trips"] == 3 for s in data["methods"].values())
    # paired in order: swapped, each method gets the other's checkpoint and says so
    swapped = runner.invoke(app, ["eval", "-m", "ippo", "-m", "rmappo", "--checkpoint", b, "--checkpoint", a,
                                  "--length-m", "300", "--num-avs", "3"])
    _one_line_error(swapped, 2, "checkpoint was trained with method 'rmappo', not 'ippo'")
    missing = runner.invoke(app, ["eval", "-m", "ippo", "-m", "rmappo", "--checkpoint", a,
                                  "--length-m", "300", "--num-avs", "3"])
    _one_line_error(missing, 2, "1 --checkpoint for 2 learning method(s) (ippo, rmappo): give one per learning "
                                "method, in the order of the methods")
    twice = runner.invoke(app, ["eval", "-m", "ippo", "-m", "ippo", "--checkpoint", a, "--checkpoint", a])
    _one_line_error(twice, 2, "invalid --method='ippo': given twice; each method once")


# -- Ray -----------------------------------------------------------------------------------------

def _port_nobody_listens_on() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_dead_ray_address_is_one_line_not_minutes_of_retries(tmp_path):
    port = _port_nobody_listens_on()
    result = CliRunner().invoke(app, ["grid", "run", "demo", "--store", str(tmp_path / "store"), "--backend", "ray",
                                      "--address", f"127.0.0.1:{port}"])
    _one_line_error(result, 2, f"invalid --address='127.0.0.1:{port}': the address of a running Ray cluster's head")
    assert "nothing accepted a connection there within 10 s (Connection refused)" in result.output
    for address in (f"ray://127.0.0.1:{port}", "127.0.0.1:notaport", ":6379"):
        with pytest.raises(ConfigError, match="invalid address="):
            check_reachable(address)
    check_reachable("auto")  # no host named: Ray finds its cluster itself
