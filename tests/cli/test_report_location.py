"""`uamp report`: a study file's report goes into its store (not ./docs/results of wherever it runs), and
the report's "Regenerate" line is a command that works; a built-in study's report stays in docs/results."""

from __future__ import annotations

import re
from pathlib import Path

from typer.testing import CliRunner

import uamp.report
from uamp.cli import app

STUDY = "name: my-study\ntitle: My study\nconditions:\n  - {label: 3-Lane, preset: 3lane}\nmethods: [keep]\n"


def test_a_study_files_report_goes_into_its_store_and_says_how_to_regenerate_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("studies").mkdir()
    Path("studies/my.yaml").write_text(STUDY)
    ran = CliRunner().invoke(app, ["grid", "run", "studies/my.yaml", "--store", "st"])
    assert ran.exit_code == 0, ran.output
    result = CliRunner().invoke(app, ["report", "studies/my.yaml", "--store", "st"], env={"COLUMNS": "60"})
    assert result.exit_code == 0, result.output
    folder = Path("st/reports/my-study-smoke")
    assert (folder / "report.md").is_file() and (folder / "report.html").is_file()
    assert not Path("docs").exists()  # nothing written into the working folder
    assert f"report: {folder / 'report.md'} and {folder / 'report.html'}" in result.output.splitlines()
    text = " ".join((folder / "report.md").read_text().split())
    assert ("Regenerate: `uamp grid run studies/my.yaml --profile smoke --store st` then "
            "`uamp report studies/my.yaml --profile smoke --store st`") in text
    again = re.search(r"then `uamp (report [^`]+)`", text).group(1).split()  # the command it names works
    before = (folder / "table.json").read_text()
    rerun = CliRunner().invoke(app, again)
    assert rerun.exit_code == 0, rerun.output
    assert (folder / "table.json").read_text() == before


def test_a_built_in_studys_report_stays_in_docs_results(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("st/cells").mkdir(parents=True)
    written: dict[str, object] = {}

    def fake_write_report(study, store, out, *, profile, command="", report_command=""):
        written.update(out=out, command=command, report_command=report_command)
        return {"table": {}, "missing": [], "missing_seeds": []}

    monkeypatch.setattr(uamp.report, "write_report", fake_write_report)
    result = CliRunner().invoke(app, ["report", "demo", "--store", "st"])
    assert result.exit_code == 0, result.output
    assert written == {"out": Path("docs/results/demo-smoke"),
                       "command": "uamp grid run demo --profile smoke --store st",
                       "report_command": "uamp report demo --profile smoke --store st"}
    CliRunner().invoke(app, ["report", "demo", "--store", "st", "--out", "elsewhere"])
    assert written["out"] == Path("elsewhere")
    assert written["report_command"] == "uamp report demo --profile smoke --store st --out elsewhere"
