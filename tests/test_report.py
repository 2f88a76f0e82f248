"""Reports: the paper's layout with intervals over seeds and the best marked, figures, provenance."""

from __future__ import annotations

import json

from uamp.experiments.grid import load_results, run_grid
from uamp.experiments.studies import Profile, Study
from uamp.metrics import mean_ci95
from uamp.report import write_report


def test_a_report_shows_every_method_and_condition_with_intervals_and_figures(small, tmp_path):
    study = Study("tiny", "Tiny study", (("A", "3lane", {}), ("B", "2lane", {})), ("mvcm", "ippo"))
    profile = Profile("tiny", steps=200, seeds=(0, 1), eval_episodes=1, episodes_per_iteration=1,
                      overrides=dict(small), ppo={"hidden": [16, 16], "epochs": 1})
    run_grid(study.cells(profile), tmp_path / "store", workers=1)
    data = write_report(study, tmp_path / "store", tmp_path / "out", profile=profile, command="uamp grid run tiny")
    assert data["missing"] == []
    md = (tmp_path / "out" / "report.md").read_text()
    assert "| Method | A: V_avg ↑ | A: T_travel ↓ | A: J_acc ↓ | A: R_success ↑ | B: V_avg ↑" in md
    rows = {line.split(" | ")[0].strip("| "): line for line in md.splitlines() if line.startswith("| ")}
    assert "MVCM" in rows and "IPPO" in rows
    # ippo has two seeds: mean ± half-width of the t interval of the per-seed values
    results = [r for r in load_results(tmp_path / "store") if r["cell"]["method"] == "ippo"
               and r["cell"]["scenario"] == "3lane"]
    mean, low, high = mean_ci95([r["metrics"]["J_acc"] for r in results])
    entry = data["table"]["A|ippo"]
    assert entry["seeds"] == 2 and abs(entry["mean"]["J_acc"] - mean) < 1e-12 and abs(entry["high"]["J_acc"] - high) < 1e-12
    assert f"{mean:.3f} ± {(high - low) / 2:.3f}" in rows["IPPO"]
    # the best of each column is bold: for J_acc (lower is better) the smaller mean
    mv = data["table"]["A|mvcm"]["mean"]["J_acc"]
    best = "MVCM" if mv < mean else "IPPO"
    assert "**" in rows[best].split(" | ")[3]
    assert "budget (agent steps)" in md and "curve flattened" in md
    html = (tmp_path / "out" / "report.html").read_text()
    assert html.count("<tr>") >= 3 and "<b>" in html
    for name in ("metrics", "learning_curves"):
        for ext in ("png", "pdf"):
            assert (tmp_path / "out" / "figures" / f"{name}.{ext}").stat().st_size > 1000
    assert json.loads((tmp_path / "out" / "table.json").read_text())["study"] == "tiny"


def test_a_metric_without_data_is_a_dash_not_a_crash(tmp_path):
    from uamp.experiments.grid import cell_dir
    from uamp.experiments.studies import PROFILES, STUDIES
    from uamp.atomic import write_json

    study = STUDIES["demo"]
    cells = study.cells(PROFILES["demo"])
    for c in cells:
        write_json(cell_dir(tmp_path, c) / "result.json", {
            "format": "uamp-grid-cell", "key": c.key(), "cell": c.record(), "versions": {}, "train": {},
            "train_wall_s": 0.0, "episodes": [],
            "metrics": {"V_avg": 10.0, "T_travel": None, "J_acc": 0.5, "R_success": 0.0, "collisions": 10,
                        "teleports": 0, "timeouts": 0, "av_trips": 10}})
    data = write_report(study, tmp_path, tmp_path / "out", profile="demo")
    md = (tmp_path / "out" / "report.md").read_text()
    # a tie is the best for every method in it
    assert data["missing"] == [] and "| UAMP | **10.000** | – | **0.500** | **0.000** |" in md
