"""``uamp tune`` on the command line: bad input ends in one line naming what is wrong and what is
allowed, with nothing written; one tiny real trial end to end writes the tables and prints the
best settings as a ``uamp train`` command line that parses back to them; run again, the search
has nothing left to do."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest
import typer.main
import yaml
from typer.testing import CliRunner

from uamp.cli import app
from uamp.config import from_dict
from uamp.experiments.train import TrainConfig

SMALL_ARGS = ["--length-m", "300", "--num-avs", "3", "--warmup-s", "20", "--max-episode-s", "60",
              "--av-window-s", "30", "--speed-limit-mps", "20"]
TINY = ["--trials", "1", "--steps", "300", "--eval-every", "1", "--eval-episodes", "1", "--startup-trials", "1"]


def _one_line_error(result, text: str) -> None:
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit), result.exception
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and text in lines[0], result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize("args, text", [
    (["-m", "nope"], "invalid --method='nope': a learning method to tune: one of ippo, rmappo"),
    (["-m", "mvcm"], "invalid --method='mvcm': a learning method to tune: one of ippo, rmappo"),
    (["--trials", "0"], "invalid --trials=0: an integer >= 1"),
    (["--train-seeds", "0"], "invalid --train-seeds=0: an integer >= 1"),
    (["--timeout", "-5"], "invalid --timeout=-5.0: a positive duration in s"),
    (["--warmup-share", "1.5"], "invalid --warmup-share=1.5: a share of the budget"),
    (["-s", "9lane"], "9lane"),
    (["--lanes", "7"], "invalid --lanes=7"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, args, text):
    out = tmp_path / "search"
    result = CliRunner().invoke(app, ["tune", "-o", str(out), *args])
    _one_line_error(result, text)
    assert not out.exists()


def test_an_out_folder_that_cannot_be_one_is_refused(tmp_path):
    missing = tmp_path / "no" / "such" / "search"
    _one_line_error(CliRunner().invoke(app, ["tune", "-o", str(missing)]),
                    f"invalid --out='{missing}': a folder whose parent exists ({missing.parent} does not)")
    assert not (tmp_path / "no").exists()
    file = tmp_path / "file"
    file.write_text("x")
    _one_line_error(CliRunner().invoke(app, ["tune", "-o", str(file)]),
                    f"cannot write {file} (--out): it is a file; a folder is needed there")  # before the work
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "tune.db").write_text("not a database")
    _one_line_error(CliRunner().invoke(app, ["tune", "-o", str(junk)]), f"cannot read {junk / 'tune.db'}")


def test_one_tiny_trial_end_to_end_and_a_search_that_resumes_with_nothing_left(tmp_path):
    out = tmp_path / "search"
    runner = CliRunner()
    result = runner.invoke(app, ["tune", "-o", str(out), *TINY, *SMALL_ARGS, "--json", str(tmp_path / "t.json")],
                           env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    for name in ("tune.db", "tune.md", "trials.csv", "tune.json", "best.yaml"):
        assert (out / name).is_file(), name
    data = json.loads((out / "tune.json").read_text())
    assert data == json.loads((tmp_path / "t.json").read_text())
    (trial,) = data["trials"]
    assert trial["state"] == "complete" and trial["agent_steps"] >= 300
    assert all(trial[k] is not None for k in ("value", "R_success", "V_avg", "J_acc"))
    assert data["summary"]["finished"] == 1 and data["settings"]["total_steps"] == 300
    assert "1 of 1 trials finished" in (out / "tune.md").read_text()
    # best.yaml: uamp.train's settings (a TrainConfig), the collision weight among the overrides
    best = yaml.safe_load((out / "best.yaml").read_text())
    config = from_dict(TrainConfig, {k: v for k, v in best.items()})
    assert config.method == "rmappo" and config.total_steps == 300
    assert best["overrides"]["reward.collision"] == trial["reward.collision"]
    # the printed command line parses back to the best trial's settings
    line = next(line for line in result.output.splitlines() if line.startswith("uamp train "))
    args = shlex.split(line)[2:]
    ctx = typer.main.get_command(app).commands["train"].make_context("train", args)
    params = {k.split("__")[-1]: v for k, v in ctx.params.items()}
    for name, value in best["ppo"].items():
        assert params[name] == value, name  # a list: the repeated option
    assert params["episodes_per_iteration"] == best["episodes_per_iteration"] and params["length_m"] == 300.0
    assert "uamp train has no option for reward.collision" in result.output
    # the same command again: the search is done, nothing trains
    again = runner.invoke(app, ["tune", "-o", str(out), *TINY, *SMALL_ARGS])
    assert again.exit_code == 0, again.output
    assert "(0 this session" in again.output
    # another budget is refused, naming it
    _one_line_error(runner.invoke(app, ["tune", "-o", str(out), *TINY[:2], "--steps", "400", *TINY[4:], *SMALL_ARGS]),
                    "total_steps (stored 300, now 400)")
    assert Path(out / "tune.db").is_file()
