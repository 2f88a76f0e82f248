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


def test_a_report_shows_collision_causes_and_degenerate_flags_per_method_and_condition(tmp_path):
    from uamp.atomic import write_json
    from uamp.experiments.grid import cell_dir
    from uamp.experiments.studies import PROFILES

    study = Study("flags", "Flags", (("A", "3lane", {}), ("B", "2lane", {})), ("mvcm", "max-speed", "ippo"))
    profile = PROFILES["demo"]
    causes = {  # (condition, method) -> rear-end, struck-from-behind, own-lane-change, cut-in
        ("A", "mvcm"): (0, 0, 0, 0), ("A", "max-speed"): (5, 0, 0, 1), ("A", "ippo"): (1, 2, 3, 4),
        ("B", "mvcm"): (0, 1, 0, 0), ("B", "max-speed"): (7, 0, 0, 0)}
    flags = {"A": "keep", "B": None}  # ippo's flag per condition
    for c in study.cells(profile):
        condition = study.condition_of(c)
        result = {"format": "uamp-grid-cell", "key": c.key(), "cell": c.record(), "versions": {}, "train": {},
                  "train_wall_s": 0.0, "episodes": [],
                  "metrics": {"V_avg": 10.0, "T_travel": 20.0, "J_acc": 0.5, "R_success": 0.5, "collisions": 10,
                              "teleports": 0, "timeouts": 0, "av_trips": 20}}
        if (condition, c.method) in causes:  # ippo on B was stored before causes and flags existed
            result["collision_causes"] = dict(zip(("rear-end", "struck-from-behind", "own-lane-change", "cut-in"),
                                                  causes[(condition, c.method)]))
            result["behaviour"] = {"decisions": 100,
                                   "action_histogram": {"keep": 50, "accelerate": 25, "decelerate": 25, "left": 0,
                                                        "right": 0},
                                   "reference_match": {"keep": 0.93, "max-speed": 0.4, "safe-follow": None},
                                   "degenerate": flags[condition] if c.method == "ippo" else None}
        write_json(cell_dir(tmp_path, c) / "result.json", result)
    data = write_report(study, tmp_path, tmp_path / "out", profile=profile)
    md = (tmp_path / "out" / "report.md").read_text()
    section = md.split("## Collision causes and degenerate policies")[1].split("## ")[0]
    rows = {tuple(cell.strip() for cell in line.strip("|").split("|")[:2]): line
            for line in section.splitlines() if line.startswith("| ") and "Condition" not in line}
    assert "| A | MVCM | 10/20 | 0 | 0 | 0 | 0 | – (rule-based) | keep 0.93 | 50 / 25 / 25 / 0 / 0 |" in section
    assert "| A | Max-speed | 10/20 | 5 | 0 | 0 | 1 | – (rule-based) |" in rows[("A", "Max-speed")]
    assert "| A | IPPO | 10/20 | 1 | 2 | 3 | 4 | **keep** (1/1 seeds) |" in rows[("A", "IPPO")]
    assert "| B | MVCM | 10/20 | 0 | 1 | 0 | 0 | – (rule-based) |" in rows[("B", "MVCM")]
    assert rows[("B", "IPPO")].count("not recorded") == 7
    assert data["table"]["A|ippo"]["collision_causes"] == {"rear-end": 1, "struck-from-behind": 2,
                                                         "own-lane-change": 3, "cut-in": 4}
    assert data["table"]["A|ippo"]["degenerate"] == ["keep"] and data["table"]["B|ippo"]["degenerate"] is None
    html = (tmp_path / "out" / "report.html").read_text()
    assert "Collision causes and degenerate policies" in html and "struck-from-behind" in html


def test_learning_curves_draw_the_rule_based_rows_as_dashed_levels(tmp_path, monkeypatch):
    import matplotlib.figure

    from uamp.atomic import write_json
    from uamp.experiments.grid import cell_dir
    from uamp.experiments.studies import PROFILES

    study = Study("levels", "Levels", (("A", "3lane", {}), ("B", "2lane", {})), ("mvcm", "keep", "ippo"))
    success = {("A", "mvcm"): 1.0, ("A", "keep"): 0.25, ("B", "mvcm"): 0.9, ("B", "keep"): 0.5, ("A", "ippo"): 0.7,
               ("B", "ippo"): 0.6}
    for c in study.cells(PROFILES["demo"]):
        condition = study.condition_of(c)
        train = {"curve": [{"agent_steps": 1000, "eval_success": 0.1, "av_trips": 200},
                           {"agent_steps": 2000, "eval_success": 0.6, "av_trips": 200}]} if c.learned else {}
        write_json(cell_dir(tmp_path, c) / "result.json", {
            "format": "uamp-grid-cell", "key": c.key(), "cell": c.record(), "versions": {}, "train": train,
            "train_wall_s": 0.0, "episodes": [],
            "metrics": {"V_avg": 10.0, "T_travel": 20.0, "J_acc": 0.5, "R_success": success[(condition, c.method)],
                        "collisions": 0, "teleports": 0, "timeouts": 0, "av_trips": 20}})
    saved = []
    original = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda fig, *a, **k: (saved.append(fig), original(fig, *a, **k))[1])
    write_report(study, tmp_path, tmp_path / "out", profile="demo")
    fig = next(f for f in saved if "learning curves" in f._suptitle.get_text())
    for ax, condition in zip(fig.axes, ("A", "B")):
        dashed = {line.get_label(): line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == "--"}
        assert dashed == {"MVCM (rule-based)": success[(condition, "mvcm")],
                          "Keep (rule-based)": success[(condition, "keep")]}
    assert "200 AV trips per point" in fig.axes[0].get_ylabel()
