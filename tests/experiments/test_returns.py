"""The return in the results store (uamp/experiments/returns.py): a cell records it per episode and
pooled, the CSV tables and the report show it, and a store written before it was recorded still
reads, is still found done and compares identical, its Return empty (a dash), never an error."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from uamp.cli import app
from uamp.experiments.grid import is_done, load_results, read_csv, write_tables
from uamp.experiments.returns import RETURNS, cell_return, cell_returns, episode_returns
from uamp.experiments.studies import study
from uamp.metrics import RETURN_KEYS

STUDY = """\
name: tiny-returns
title: Two rule-based cells
conditions:
  - {label: 3-Lane, preset: 3lane}
methods: [mvcm, keep]
"""


@pytest.fixture(scope="module")
def new_store(tmp_path_factory) -> tuple[Path, Path]:
    """(a study file of two cheap cells, a store where both are done, recording the return), made once."""
    root = tmp_path_factory.mktemp("returns")
    study_file = root / "tiny.yaml"
    study_file.write_text(STUDY)
    result = CliRunner().invoke(app, ["grid", "run", str(study_file), "--store", str(root / "store")])
    assert result.exit_code == 0, result.output
    return study_file, root / "store"


def _as_written_before(store: Path, methods: tuple[str, ...]) -> None:
    """The cells of ``methods`` as a store written before the return: their result without it."""
    for path in (store / "cells").glob("*/result.json"):
        data = json.loads(path.read_text())
        if data["cell"]["method"] in methods:
            del data[RETURNS]
            path.write_text(json.dumps(data))
    write_tables(store)


def _report_row(md: str, method: str) -> dict[str, str]:
    """The main table's row of ``method`` (its printed name), header -> cell, bold marks removed."""
    lines = [line for line in md.splitlines() if line.startswith("| ")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    row = next([c.strip().strip("*") for c in line.strip("|").split("|")] for line in lines
               if line.startswith(f"| {method} |"))
    return dict(zip(header, row))


def test_a_cell_records_its_return_per_episode_and_the_tables_show_it(new_store):
    _, store = new_store
    for r in load_results(store):
        assert set(r["metrics"]) == {"V_avg", "T_travel", "J_acc", "R_success", "collisions", "teleports",
                                     "timeouts", "av_trips"}  # store format 1's, without the return
        assert [set(e) for e in r["episodes"]] == [set(r["episodes"][0])] * 2 and "Return" not in r["episodes"][0]
        per_episode = episode_returns(r)
        # pooled over trips: the episodes' returns weighted by their trips
        trips = [e["av_trips"] for e in r["episodes"]]
        pooled = sum(e["Return"] * n for e, n in zip(per_episode, trips)) / sum(trips)
        assert cell_return(r) == pytest.approx(pooled)
        assert sum(cell_returns(r)[k] for k in RETURN_KEYS[1:]) == pytest.approx(cell_return(r))
    cells = {row["method"]: row for row in read_csv(store / "cells.csv")}
    by_method = {r["cell"]["method"]: r for r in load_results(store)}
    for method, row in cells.items():
        assert [float(row[k]) for k in RETURN_KEYS] == pytest.approx([cell_returns(by_method[method])[k]
                                                                      for k in RETURN_KEYS])
    episodes = read_csv(store / "episodes.csv")
    assert len(episodes) == 4 and all(row["Return"] and row["Return_efficiency"] for row in episodes)


def test_a_store_written_before_the_return_reads_is_done_and_shows_a_dash(new_store, tmp_path):
    study_file, original = new_store
    old = tmp_path / "old"
    shutil.copytree(original, old)
    _as_written_before(old, ("mvcm", "keep"))
    # its tables are the ones it had: no return column
    assert not any(k in read_csv(old / "cells.csv")[0] for k in RETURN_KEYS)
    assert not any(k in read_csv(old / "episodes.csv")[0] for k in RETURN_KEYS)
    assert all(math.isnan(cell_return(r)) and set(cell_returns(r).values()) == {None} for r in load_results(old))
    runner = CliRunner()
    # every cell keeps its key: found done, nothing runs
    run = runner.invoke(app, ["grid", "run", str(study_file), "--store", str(old)])
    assert run.exit_code == 0 and "Traceback" not in run.output, run.output
    assert "0cellsrun,2skipped" in "".join(run.output.split())
    # the report's Return column is a dash, and it compares identical with the store that records it
    report = runner.invoke(app, ["report", str(study_file), "--store", str(old), "--out", str(tmp_path / "r")])
    assert report.exit_code == 0 and "Traceback" not in report.output, report.output
    row = _report_row((tmp_path / "r" / "report.md").read_text(), "MVCM")
    assert row["3-Lane: Return [reward per trip] ↑"] == "–" and row["3-Lane: V_avg [m/s] ↑"] != "–"
    assert json.loads((tmp_path / "r" / "table.json").read_text())["table"]["3-Lane|mvcm"]["return_seeds"] == 0
    compare = runner.invoke(app, ["grid", "compare", str(original), str(old)])
    assert compare.exit_code == 0 and "2 identical, 0 different" in " ".join(compare.output.split()), compare.output


def test_a_store_of_cells_from_before_and_after_the_return_leaves_the_old_ones_empty(new_store, tmp_path):
    study_file, original = new_store
    mixed = tmp_path / "mixed"
    shutil.copytree(original, mixed)
    _as_written_before(mixed, ("keep",))
    cells = {row["method"]: row for row in read_csv(mixed / "cells.csv")}
    assert cells["keep"]["Return"] == "" and float(cells["mvcm"]["Return"]) == pytest.approx(
        cell_return(next(r for r in load_results(original) if r["cell"]["method"] == "mvcm")))
    episodes = read_csv(mixed / "episodes.csv")
    assert {row["method"] for row in episodes if row["Return"] == ""} == {"keep"}
    report = CliRunner().invoke(app, ["report", str(study_file), "--store", str(mixed), "--out", str(tmp_path / "r")])
    assert report.exit_code == 0, report.output
    md = (tmp_path / "r" / "report.md").read_text()
    assert _report_row(md, "Keep")["3-Lane: Return [reward per trip] ↑"] == "–"
    mvcm = next(r for r in load_results(mixed) if r["cell"]["method"] == "mvcm")
    assert _report_row(md, "MVCM")["3-Lane: Return [reward per trip] ↑"] == f"{cell_return(mvcm):.2f}"
    # and the terminal's table says the same
    assert f"{cell_return(mvcm):.2f}" in report.output and "Return" in report.output


def test_the_committed_paper_store_is_found_complete_and_reads_without_the_return():
    """docs/results/paper-store was written before the return: every cell of the paper's studies is
    still found done under its key (the return feeds no key), and reads."""
    store = Path(__file__).resolve().parents[2] / "docs" / "results" / "paper-store"
    if not (store / "cells").is_dir():
        pytest.skip("no committed paper store in this checkout")
    for name in ("main", "ablation", "density", "penetration", "styles"):
        st = study(name)
        missing = [c.label() for c in st.cells(st.profile("paper")) if not is_done(store, c)]
        assert missing == [], (name, missing)
    results = load_results(store)
    assert len(results) >= 139 and all(len(episode_returns(r)) == len(r["episodes"]) for r in results)
