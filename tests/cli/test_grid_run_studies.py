"""`uamp grid run A B ...`: several studies as one grid, each study's cells seed-major, the studies in
the order given, a cell two of them share run once where the first one holds it."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from typer.testing import CliRunner

import uamp.experiments.grid as grid  # the command imports run_grid from here when it runs
from uamp.cli import app
from uamp.experiments.grid import GridReport


def _study(name: str, methods: list[str], seeds: str = "") -> str:
    return (f"name: {name}\ntitle: {name}\nconditions:\n  - {{label: 3-Lane, preset: 3lane{seeds}}}\n"
            f"methods: [{', '.join(methods)}]\n")


def test_two_studies_run_as_one_grid_with_their_shared_cell_once(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("a.yaml").write_text(_study("tiny-a", ["mvcm", "keep"]))
    Path("b.yaml").write_text(_study("tiny-b", ["keep", "max-speed"]))
    result = CliRunner().invoke(app, ["grid", "run", "a.yaml", "b.yaml", "--store", "st"])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "study tiny-b (tiny-b), profile smoke: 2 cells, 0 already done, 1 shared with a study before it" in text
    assert "3 cells run, 0 skipped (done before), 0 failed" in text
    with open("st/cells.csv", newline="") as f:
        assert sorted(r["method"] for r in csv.DictReader(f)) == ["keep", "max-speed", "mvcm"]
    # run again: every cell of both studies is done
    again = CliRunner().invoke(app, ["grid", "run", "b.yaml", "a.yaml", "--store", "st"])
    assert again.exit_code == 0 and "0 cells run, 3 skipped (done before)" in " ".join(again.output.split())


def test_the_grid_takes_each_study_seed_major_and_the_studies_in_the_order_given(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("a.yaml").write_text(_study("a", ["mvcm", "rmappo"], seeds=", seeds: {smoke: [0, 1]}"))
    Path("b.yaml").write_text(_study("b", ["rmappo", "ippo"], seeds=", seeds: {smoke: [0, 1]}"))
    seen: dict[str, object] = {}

    def fake_run_grid(cells, store, **kwargs):  # records what the CLI hands the grid, runs nothing
        seen["labels"] = [c.label() for c in cells]
        seen["seed_major"] = kwargs.get("seed_major", True)
        return GridReport([], [], [])

    monkeypatch.setattr(grid, "run_grid", fake_run_grid)
    result = CliRunner().invoke(app, ["grid", "run", "a.yaml", "b.yaml", "--store", "st", "--workers", "1"])
    assert result.exit_code == 0, result.output
    road = "3lane[num_avs=3]"
    # a's cells seed-major (rule-based MVCM has seed 0 only), then b's new ones; b's rMAPPO is a's
    assert seen["labels"] == [f"{road}/mvcm/s0", f"{road}/rmappo/s0", f"{road}/rmappo/s1",
                              f"{road}/ippo/s0", f"{road}/ippo/s1"]
    assert seen["seed_major"] is False  # the grid keeps that order instead of mixing the studies by seed


@pytest.mark.parametrize("args, message", [
    (["a.yaml", "nosuch.yaml"], "error: nosuch.yaml: no such file"),
    # a.yaml has a profile "quick", main has not: refused on main, before a.yaml's cell runs
    (["a.yaml", "main", "--profile", "quick"], "error: invalid --profile='quick': one of smoke, demo, paper"),
])
def test_a_bad_study_among_several_is_refused_before_anything_runs(tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    Path("a.yaml").write_text(_study("tiny-a", ["mvcm"]) + "profiles:\n  quick: {steps: 1000, seeds: [0], eval_episodes: 1, episodes_per_iteration: 1}\n")
    result = CliRunner().invoke(app, ["grid", "run", *args, "--store", "st"])
    assert result.exit_code == 2, result.output
    assert " ".join(result.output.split()).startswith(message)
    assert not Path("st").exists()  # not even a.yaml's cell ran
