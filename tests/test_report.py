"""Reports: the paper's layout with intervals over seeds and the best marked, figures, provenance."""

from __future__ import annotations

import json
import math
import re
import time
from html.parser import HTMLParser

import numpy as np
import pytest
from scipy import stats

from uamp.atomic import write_json
from uamp.experiments.grid import cell_dir, load_results, run_grid
from uamp.experiments.studies import PROFILES, Profile, Study
from uamp.metrics import mean_ci95
from uamp.report import figure_text, write_report

UNITS = {"V_avg": "[m/s]", "T_travel": "[decision steps]", "J_acc": "[m/s²]", "R_success": "[share]"}
PAPER_UNITS = {"V_avg": "[m/s]", "T_travel": "[time steps]", "J_acc": "[m/s²]", "R_success": "[share of episodes]"}
"""the paper's units (its §4.1): time steps of a length it never states, a share of episodes"""
"""docs/design.md, "Definitions": the unit of each metric (T_travel counts decisions)"""


def _store(tmp_path, study, profile, metrics_of, curve_of=lambda cell: []):
    """Result files of every cell of ``study``: metrics_of(cell) -> the four metrics."""
    for c in study.cells(profile):
        write_json(cell_dir(tmp_path, c) / "result.json", {
            "format": "uamp-grid-cell", "key": c.key(), "cell": c.record(), "versions": {"uamp": "test"},
            "train": {"curve": curve_of(c)} if c.learned else {}, "train_wall_s": 0.0, "episodes": [],
            "metrics": {**metrics_of(c), "collisions": 1, "teleports": 0, "timeouts": 0, "av_trips": 20}})
    return tmp_path



def _md_tables(md: str) -> list[tuple[list[str], list[list[str]]]]:
    """Each Markdown table as (header, rows), bold marks removed."""
    tables, block = [], []
    for line in md.splitlines() + [""]:
        if line.startswith("|"):
            block.append([c.strip().replace("**", "") for c in line.strip().strip("|").split("|")])
        elif block:
            tables.append((block[0], [r for r in block[2:]]))
            block = []
    return tables


SEEDS = {"R_success": (1.0, 1.0, 0.8), "J_acc": (0.01, 0.02, 0.5), "V_avg": (10.0, 11.0, 12.0),
         "T_travel": (20.0, 21.0, 22.0)}
"""IPPO's three seeds: wide t-intervals (t = 4.30 for 2 degrees of freedom) that reach past 1 and below 0"""


def _main_like(tmp_path):
    study = Study("fig", "Figures", (("2-Lane", "2lane", {}), ("3-Lane", "3lane", {}), ("4-Lane", "4lane", {})),
                  ("mvcm", "rmappo", "ippo"), paper_table="main")
    profile = PROFILES["paper"]

    def metrics(c):
        if c.method == "ippo":
            return {m: v[c.seed] for m, v in SEEDS.items()}
        return {"V_avg": 15.0 + c.seed, "T_travel": 30.0, "J_acc": 0.3 + 0.1 * c.seed, "R_success": 0.9}

    def curve(c):  # the main study's 2-Lane steps: 25,000 to 150,000
        return [{"agent_steps": s, "eval_success": 0.5 + s / 1e6, "av_trips": 200}
                for s in range(25_000, 150_001, 25_000)]
    return study, profile, _store(tmp_path / "store", study, profile, metrics, curve)


def test_a_report_shows_every_method_and_condition_with_intervals_and_figures(small, tmp_path):
    study = Study("tiny", "Tiny study", (("A", "3lane", {}), ("B", "2lane", {})), ("mvcm", "ippo"))
    profile = Profile("tiny", steps=200, seeds=(0, 1), eval_episodes=1, episodes_per_iteration=1,
                      overrides=dict(small), ppo={"hidden": [16, 16], "epochs": 1})
    run_grid(study.cells(profile), tmp_path / "store", workers=1)
    data = write_report(study, tmp_path / "store", tmp_path / "out", profile=profile, command="uamp grid run tiny")
    assert data["missing"] == []
    md = (tmp_path / "out" / "report.md").read_text()
    assert ("| Method | A: V_avg [m/s] ↑ | A: T_travel [decision steps] ↓ | A: J_acc [m/s²] ↓ | "
            "A: R_success [share] ↑ | A: Return [reward per trip] ↑ | B: V_avg [m/s] ↑") in md
    rows = {line.split(" | ")[0].strip("| "): line for line in md.splitlines() if line.startswith("| ")}
    assert "MVCM" in rows and "IPPO" in rows
    # ippo has two seeds: mean ± half-width of the t interval of the per-seed values
    results = [r for r in load_results(tmp_path / "store") if r["cell"]["method"] == "ippo"
               and r["cell"]["scenario"] == "3lane"]
    mean, low, high = mean_ci95([r["metrics"]["J_acc"] for r in results])
    entry = data["table"]["A|ippo"]
    assert entry["seeds"] == 2 and abs(entry["mean"]["J_acc"] - mean) < 1e-12 and abs(entry["high"]["J_acc"] - high) < 1e-12
    # a J_acc interval reaching below 0 is cut there and shown by its bounds
    assert f"{mean:.3f} ± {(high - low) / 2:.3f}" in rows["IPPO"] if low >= 0 else \
        f"{mean:.3f} [0.000, {high:.3f}]" in rows["IPPO"]
    # so is the Return, over the returns each cell recorded of its evaluation
    mean_r, low_r, high_r = mean_ci95([r["returns"]["metrics"]["Return"] for r in results])
    assert entry["return_seeds"] == 2 and entry["mean"]["Return"] == pytest.approx(mean_r)
    assert rows["IPPO"].split(" | ")[5].strip("* ") == f"{mean_r:.2f} ± {(high_r - low_r) / 2:.2f}"
    # the best of each column is bold: for J_acc (lower is better) the smaller mean of the methods whose success
    # clears the bar
    a = {name: data["table"][f"A|{m}"]["mean"] for m, name in (("mvcm", "MVCM"), ("ippo", "IPPO"))}
    cleared = {name: mean["J_acc"] for name, mean in a.items() if mean["R_success"] >= data["bold"]["success_bar"]["A"]}
    assert "**" in rows[min(cleared, key=cleared.get)].split(" | ")[3]
    assert "budget [agent steps]" in md and "curve flattened" in md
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


def test_learning_curves_draw_the_rule_based_rows_as_dashed_or_dotted_levels(tmp_path, monkeypatch):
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
        dashed = {line.get_label(): line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() != "-"}
        assert dashed == {"MVCM (rule-based)": success[(condition, "mvcm")],
                          "Keep (rule-based)": success[(condition, "keep")]}
        levels = {line.get_gid() for line in ax.get_lines() if line.get_linestyle() != "-"}
        assert levels == {"level mvcm", "level keep"}
    assert "200 AV trips per point" in fig.axes[0].get_ylabel()


def test_intervals_are_clipped_to_the_metrics_range_in_the_table_its_text_and_the_figure(tmp_path, saved_figures):
    study, profile, store = _main_like(tmp_path)
    saved = saved_figures
    data = write_report(study, store, tmp_path / "out", profile=profile)
    t975 = stats.t.ppf(0.975, 2)
    expected = {}
    for m, values in SEEDS.items():
        mean, half = np.mean(values), t975 * np.std(values, ddof=1) / math.sqrt(3)
        hi = min(mean + half, 1.0) if m == "R_success" else mean + half
        expected[m] = (mean, max(mean - half, 0.0), hi)
    assert expected["R_success"][2] == 1.0 and expected["J_acc"][1] == 0.0  # the raw intervals do reach past
    entry = data["table"]["3-Lane|ippo"]
    for m, (mean, lo, hi) in expected.items():
        assert entry["low"][m] == pytest.approx(lo, abs=1e-12) and entry["high"][m] == pytest.approx(hi, abs=1e-12)
        assert sorted(entry["per_seed"][m]) == sorted(SEEDS[m])
    assert all(e["high"]["R_success"] <= 1.0 and e["low"]["J_acc"] >= 0.0 for e in data["table"].values())
    md = (tmp_path / "out" / "report.md").read_text()
    ippo = next(line for line in md.splitlines() if line.startswith("| IPPO |"))
    mean, lo, hi = expected["R_success"]
    assert f"{mean:.3f} [{lo:.3f}, 1.000]" in ippo
    mean, lo, hi = expected["J_acc"]
    assert f"{mean:.3f} [0.000, {hi:.3f}]" in ippo
    mean, lo, hi = expected["V_avg"]
    assert f"{mean:.3f} ± {(hi - lo) / 2:.3f}" in ippo  # an interval inside the range keeps its ± form
    # the figure: no error bar above 1 for R_success or below 0 for J_acc, and IPPO's seeds drawn as dots
    fig = next(f for f in saved if "dots: seeds" in f._suptitle.get_text())
    axes = {ax.get_title().split()[0]: ax for ax in fig.axes}
    for metric, ax in axes.items():
        ends = [y for c in ax.containers if hasattr(c, "errorbar") and c.errorbar
                for seg in c.errorbar.lines[2][0].get_segments() for y in seg[:, 1]]
        assert ends and (max(ends) <= 1.0 + 1e-12 if metric == "R_success" else min(ends) >= -1e-12)
        bar = next(c for c in ax.containers if c.get_label() == "IPPO")
        segments = bar.errorbar.lines[2][0].get_segments()
        assert sorted(segments[1][:, 1]) == pytest.approx(expected[metric][1:])  # 3-Lane, the middle bar
        dots = next(c for c in ax.collections if c.get_gid() == "seeds ippo")
        assert sorted(dots.get_offsets()[:, 1]) == pytest.approx(sorted(SEEDS[metric] * 3))


def test_figures_keep_the_legend_off_the_panels_and_tick_labels_apart(tmp_path, saved_figures):
    study, profile, store = _main_like(tmp_path)
    saved = saved_figures
    write_report(study, store, tmp_path / "out", profile=profile)
    def kind(fig) -> str:
        title = fig._suptitle.get_text()
        return "curves" if "learning curves" in title else "profiles" if "Performance profiles" in title else "bars"
    figures = {kind(f): f for f in saved}
    assert set(figures) == {"curves", "bars", "profiles"}
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    for name, fig in figures.items():
        renderer = FigureCanvasAgg(fig).get_renderer()  # pyplot let go of the figure once it was saved
        fig.draw(renderer)
        legends = fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
        assert len(legends) == 1
        box = legends[0].get_window_extent(renderer)
        labelled = {"x": 0, "y": 0}
        for ax in fig.axes:  # it covers no bar, line or point: none of the panels
            assert not box.overlaps(ax.get_window_extent(renderer)), name
            for axis, ticks in (("x", ax.get_xticklabels()), ("y", ax.get_yticklabels())):
                lo, hi = sorted(ax.get_xlim() if axis == "x" else ax.get_ylim())
                shown = [t for t in ticks if t.get_visible() and t.get_text()
                         and lo <= t.get_position()[0 if axis == "x" else 1] <= hi]
                boxes = sorted((t.get_window_extent(renderer) for t in shown),
                               key=lambda b: b.x0 if axis == "x" else b.y0)
                gaps = [b.x0 - a.x1 if axis == "x" else b.y0 - a.y1 for a, b in zip(boxes, boxes[1:])]
                assert min(gaps, default=math.inf) >= 4.0, f"{name} {axis}: {[t.get_text() for t in shown]}"
                labelled[axis] += len(shown) >= 2
        assert labelled["x"] == len(fig.axes) and labelled["y"] >= 1  # shared y axes label the first panel only


def test_the_return_is_over_the_seeds_whose_cells_record_it_which_it_names_when_not_all():
    assert figure_text("Return", 12.5, 10.0, 15.0, 3, 3) == "12.50 ± 2.50"
    assert figure_text("Return", 12.5, 12.5, 12.5, 3, 1) == "12.50 (1 of 3 seeds)"  # no interval from one seed
    assert figure_text("Return", 12.5, 10.0, 15.0, 3, 2) == "12.50 ± 2.50 (2 of 3 seeds)"
    assert figure_text("Return", math.nan, math.nan, math.nan, 3, 0) == "–"  # every cell stored before the return
    assert figure_text("J_acc", 0.5, 0.4, 0.6, 3, 0) == "0.500 ± 0.100"  # the paper's metrics: over every seed


def test_every_table_header_naming_a_metric_gives_its_unit(tmp_path):
    main, profile, store = _main_like(tmp_path)
    density = Study("dens", "Density", (("Low", "3lane", {"density_vph": 800.0}),), ("mvcm", "rmappo", "uamp"),
                    paper_table="density")
    _store(store, density, profile, lambda c: {"V_avg": 15.0, "T_travel": 30.0, "J_acc": 0.3, "R_success": 0.9})
    for study in (main, density):
        write_report(study, store, tmp_path / study.name, profile=profile)
        md = (tmp_path / study.name / "report.md").read_text()
        headers = [h for header, _ in _md_tables(md) for h in header]
        named = [(h, m) for h in headers for m in UNITS if m in h]
        assert len(named) >= 8  # ours and the paper's
        # the paper's table in its units (its T_travel counts time steps, its R_success episodes), ours in ours
        paper = [h for header, _ in _md_tables(md) if any("time steps" in h or "share of episodes" in h
                                                          for h in header) for h in header]
        assert paper and all("decision steps" not in h for h in paper)
        assert [h for h, m in named if UNITS[m] not in h and PAPER_UNITS.get(m, "?") not in h] == []
        assert any(f"T_travel {UNITS['T_travel']}" in h for h in headers)


def _latex_tables(tex: str) -> list[tuple[list[str], list[list[str]]]]:
    """The tabulars of a LaTeX file as (header, rows) of plain text: a reader of booktabs tables, written
    for this test (``group`` rows of ``\\multicolumn`` joined to the names below them as ``group: name``)."""
    def plain(cell: str) -> str:
        assert re.search(r"(?<!\\)[_%#&]", re.sub(r"\$[^$]*\$", "", cell)) is None, f"unescaped: {cell}"
        for latex, text in ((r"$\pm$", "±"), (r"$\uparrow$", "↑"), (r"$\downarrow$", "↓"), (r"$^2$", "²"),
                            (r"\_", "_"), (r"\%", "%"), ("--", "–")):
            cell = cell.replace(latex, text)
        cell = re.sub(r"\\textbf\{(.*)\}", r"\1", cell.strip())
        assert "\\" not in cell and "$" not in cell, cell
        return cell

    tables = []
    for body in re.findall(r"\\begin\{tabular\}\{(lr*)\}\n(.*?)\\end\{tabular\}", tex, flags=re.S):
        spec, inner = body
        lines = [line for line in inner.splitlines() if line.strip()]
        assert lines[0] == r"\toprule" and lines[-1] == r"\bottomrule"
        mid = lines.index(r"\midrule")
        head = [line for line in lines[1:mid] if not line.startswith(r"\cmidrule")]
        rows = [line for line in lines[mid + 1:-1]]
        assert all(line.endswith(r" \\") for line in head + rows)
        split = [[c for c in line[:-3].split(" & ")] for line in head + rows]
        assert all(len(cells) == len(spec) for cells in split[len(head) - 1:])  # one cell per column
        names = [plain(c) for c in split[len(head) - 1]]
        if len(head) == 2:  # groups over names
            groups = []
            for c in split[0][1:]:
                n, g = re.fullmatch(r"\\multicolumn\{(\d+)\}\{c\}\{(.*)\}", c).groups()
                groups += [plain(g)] * int(n)
            names = names[:1] + [f"{g}: {n}" for g, n in zip(groups, names[1:])]
        tables.append((names, [[plain(c) for c in cells] for cells in split[len(head):]]))
    return tables


def test_the_latex_tables_hold_the_same_rows_and_values_as_the_markdown(tmp_path):
    study, profile, store = _main_like(tmp_path)
    write_report(study, store, tmp_path / "out", profile=profile)
    tex = (tmp_path / "out" / "report.tex").read_text()
    assert tex.isascii()  # no package for unicode needed
    assert tex.count(r"\begin{") == tex.count(r"\end{") and tex.count("{") == tex.count("}")
    assert tex.count(r"\begin{table}") == 2 and tex.count(r"\caption{") == 2
    md_tables = _md_tables((tmp_path / "out" / "report.md").read_text())
    ours, paper = md_tables[0], md_tables[1]
    assert _latex_tables(tex) == [ours, paper]
    assert len(ours[1]) == 3 and len(ours[0]) == 16  # three methods, 3 conditions x (4 metrics + Return)


class _Text(HTMLParser):
    """The text of each block element of a page."""

    BLOCKS = {"h1", "h2", "p", "th", "td", "pre", "figcaption"}

    def __init__(self) -> None:
        super().__init__()
        self.blocks, self.open = [], 0

    def handle_starttag(self, tag, attrs):
        if tag in self.BLOCKS:
            self.blocks.append("")
            self.open += 1

    def handle_endtag(self, tag):
        if tag in self.BLOCKS:
            self.open -= 1

    def handle_data(self, data):
        if self.open:
            self.blocks[-1] += data


def test_the_html_says_what_the_markdown_says_command_method_and_cell_settings(tmp_path):
    study, profile, store = _main_like(tmp_path)
    write_report(study, store, tmp_path / "out", profile=profile, command="uamp grid run fig --profile paper")
    md = (tmp_path / "out" / "report.md").read_text()
    page = _Text()
    page.feed((tmp_path / "out" / "report.html").read_text())
    html_text = [" ".join(b.split()) for b in page.blocks]
    # every paragraph and heading of the Markdown, its inline marks removed, is a block of the page
    prose, code, in_code = [], [], False
    for line in md.splitlines():
        if line.startswith("```"):
            in_code = not in_code
        elif in_code:
            code.append(line)
        elif line and not line.startswith(("|", "![")):
            prose.append(re.sub(r"\*\*|`|^\*|\* \(PDF beside it\.\)$|^#+ ", "", line).strip())
    assert len(prose) >= 8 and [p for p in prose if p not in html_text and not p.startswith("(PDF")] == []
    regenerate = f"uamp report {study.name} --profile {profile.name} --store {store}"
    assert any("uamp grid run fig --profile paper" in b and regenerate in b for b in html_text)
    assert any(b.startswith("Each figure is the mean over training seeds") for b in html_text)
    provenance = json.loads(next(b for b in page.blocks if b.lstrip().startswith("{")))
    assert provenance == json.loads("\n".join(code))
    assert provenance["settings"]["eval_episodes"] == {str(profile.eval_episodes): provenance["cells"]}
    # and every table cell
    cells = [c for header, rows in _md_tables(md) for c in header + [x for r in rows for x in r]]
    assert [c for c in cells if c not in html_text] == []


def _entry(episodes: dict[int, dict[tuple[int, int], dict[str, float]]], learned: bool = True):
    from uamp.report import METRICS, Entry

    nan = {m: math.nan for m in METRICS}
    return Entry(nan, nan, nan, len(episodes), 1000 if learned else 0, [], [], 0, 0, learned=learned,
                 episodes=episodes)


def _ep(v_avg: float, r_success: float, t_travel: float | None = 30.0) -> dict[str, float]:
    return {"V_avg": v_avg, "T_travel": math.nan if t_travel is None else t_travel, "J_acc": 0.1,
            "R_success": r_success}


def test_paired_differences_meet_seed_with_seed_and_a_rule_based_method_with_every_seed():
    from uamp.report import _paired_text, paired_differences

    study = Study("t", "t", (("A", "3lane", {}),), ("mvcm", "rmappo", "uamp"))
    k = [(7, 0), (7, 1)]  # (eval seed, episode): the held-out episodes every cell was evaluated on
    table = {
        ("A", "uamp"): _entry({0: {k[0]: _ep(10, 1.0), k[1]: _ep(12, 0.5)}, 1: {k[0]: _ep(11, 1.0), k[1]: _ep(9, 1.0)}}),
        ("A", "rmappo"): _entry({0: {k[0]: _ep(13, 0.5), k[1]: _ep(13, 0.5, None)},
                                 1: {k[0]: _ep(12, 1.0), k[1]: _ep(12, 1.0)}}),
        ("A", "mvcm"): _entry({0: {k[0]: _ep(8, 1.0), k[1]: _ep(8, 1.0)}}, learned=False),
    }
    paired = paired_differences(study, table, resamples=2000)
    assert set(paired) == {("A", "rmappo"), ("A", "mvcm")}
    # rMAPPO - UAMP per pair: V_avg 3, 1 (seed 0) and 1, 3 (seed 1): mean 2
    v = paired[("A", "rmappo")]["V_avg"]
    assert (v["mean"], v["pairs"]) == (2.0, 4) and 1.0 <= v["low"] <= v["high"] <= 3.0
    # R_success: -0.5, 0, 0, 0: mean -0.125, an interval that holds 0
    r = paired[("A", "rmappo")]["R_success"]
    assert r["mean"] == pytest.approx(-0.125) and r["low"] <= 0.0 <= r["high"]
    # a pair without T_travel (no trip arrived) is left out: 3 pairs of 0
    assert paired[("A", "rmappo")]["T_travel"]["pairs"] == 3 and paired[("A", "rmappo")]["T_travel"]["mean"] == 0.0
    # MVCM's one cell meets both UAMP seeds: V_avg 8 - (10, 12, 11, 9) = -2, -4, -3, -1
    m = paired[("A", "mvcm")]["V_avg"]
    assert (m["mean"], m["pairs"]) == (-2.5, 4) and -4.0 <= m["low"] <= m["high"] <= -1.0
    assert _paired_text("V_avg", m).endswith(" †") and not _paired_text("R_success", r).endswith("†")
    assert _paired_text("V_avg", v).startswith("+2.000 [")
    # no UAMP row: nothing to pair with
    assert paired_differences(Study("t", "t", (("A", "3lane", {}),), ("mvcm", "rmappo")), table) == {}


def test_a_report_with_uamp_gives_each_methods_paired_difference_from_it(tmp_path):
    study = Study("pair", "Pair", (("A", "3lane", {}),), ("mvcm", "rmappo", "uamp"))
    profile = Profile("p", steps=1000, seeds=(0, 1), eval_episodes=2, episodes_per_iteration=2)
    speed = {("uamp", 0): (10.0, 12.0), ("uamp", 1): (11.0, 9.0), ("rmappo", 0): (13.0, 13.0),
             ("rmappo", 1): (12.0, 12.0), ("mvcm", 0): (8.0, 8.0)}  # V_avg on the two held-out episodes
    for c in study.cells(profile):
        v = speed[(c.method, c.seed)]
        write_json(cell_dir(tmp_path, c) / "result.json", {
            "format": "uamp-grid-cell", "key": c.key(), "cell": c.record(), "versions": {"uamp": "test"},
            "train": {"curve": []} if c.learned else {}, "train_wall_s": 0.0,
            "episodes": [{"episode": e, "eval_seed": 99, "V_avg": v[e], "T_travel": 30.0, "J_acc": 0.1,
                          "R_success": 1.0} for e in (0, 1)],
            "metrics": {"V_avg": float(np.mean(v)), "T_travel": 30.0, "J_acc": 0.1, "R_success": 1.0,
                        "collisions": 0, "teleports": 0, "timeouts": 0, "av_trips": 20}})
    data = write_report(study, tmp_path, tmp_path / "out", profile=profile)
    assert data["table"]["A|rmappo"]["paired_vs"]["V_avg"]["mean"] == 2.0  # (3 + 1 + 1 + 3) / 4
    assert data["table"]["A|mvcm"]["paired_vs"]["V_avg"]["mean"] == -2.5  # (-2 - 4 - 3 - 1) / 4
    assert data["table"]["A|uamp"]["paired_vs"] is None
    md = (tmp_path / "out" / "report.md").read_text()
    assert "## Paired differences from UAMP" in md
    header, rows = next(t for t in _md_tables(md) if t[0][1].startswith("A: ΔV_avg"))
    assert [r[0] for r in rows] == ["MVCM", "rMAPPO"]
    assert rows[1][1].startswith("+2.000 [") and rows[0][1].startswith("-2.500 [") and rows[0][1].endswith("†")
    assert rows[1][4] == "+0.000 [+0.000, +0.000]"  # equal R_success on every pair: no †
    tex = (tmp_path / "out" / "report.tex").read_text()
    assert r"$\Delta$V\_avg" in tex and r"$^\dagger$" in tex and tex.isascii()


def test_a_report_says_where_the_robustness_gap_sits_for_the_ucvl_cells(tmp_path):
    study = Study("gaps", "Gaps", (("A", "3lane", {}),), ("mvcm", "uamp", "rmappo"))
    profile = PROFILES["paper"]  # seeds 0, 1, 2
    near = {0: 0.05, 1: 0.07, 2: 0.09}  # UAMP's three seeds: mean 0.07, t-interval 0.07 ± 4.303 * 0.02 / sqrt(3)
    for c in study.cells(profile):
        train = {}
        if c.method == "uamp":
            train = {"ucvl_gaps": {"gap_rel_near": near[c.seed], "gap_rel_far": 0.01,
                                   "gap_crash_auc": float("nan") if c.seed == 2 else 0.7 + 0.1 * c.seed}}
        write_json(cell_dir(tmp_path, c) / "result.json", {
            "format": "uamp-grid-cell", "key": c.key(), "cell": c.record(), "versions": {}, "train": train,
            "train_wall_s": 0.0, "episodes": [],
            "metrics": {"V_avg": 10.0, "T_travel": 20.0, "J_acc": 0.5, "R_success": 0.5, "collisions": 10,
                        "teleports": 0, "timeouts": 0, "av_trips": 20}})
    data = write_report(study, tmp_path, tmp_path / "out", profile=profile)
    md = (tmp_path / "out" / "report.md").read_text()
    section = md.split("## Where the robustness gap sits")[1].split("## ")[0]
    (header, rows), = _md_tables(section)
    assert header[:3] == ["Condition", "Method", "seeds"] and header[3] == "relative gap, TTC < 5 s"
    assert len(rows) == 1 and rows[0][:3] == ["A", "UAMP", str(len(profile.seeds))]
    half = 4.302653 * 0.02 / 3 ** 0.5
    assert rows[0][3] == f"0.070 [{0.07 - half:.3f}, {0.07 + half:.3f}]"
    assert rows[0][4] == "0.010 [0.010, 0.010]"
    assert rows[0][5].startswith("0.750 [") and rows[0][5].endswith("] (2 seeds)")  # seed 2's NaN is left out
    assert [(g["seed"], g["gap_rel_near"]) for g in data["table"]["A|uamp"]["ucvl_gaps"]] == sorted(near.items())
    assert data["table"]["A|rmappo"]["ucvl_gaps"] is None


def test_a_report_gives_the_compute_its_cells_took(tmp_path):
    """Each cell's wall time as its result records it (the longer training record plus the final
    evaluation), summed by row: 3 rMAPPO seeds of 1790 s + 10 s is 1.50 h, the low-lr variant's 3 of
    890 s + 10 s 0.75 h (a row of its own), MVCM's 360 s 0.10 h."""
    study = Study("cmp", "Compute", (("3-Lane", "3lane", {}),), ("mvcm", "rmappo", "rmappo-lr"),
                  variants={"rmappo-lr": ("rmappo", {"lr": 1e-4}, "rMAPPO (low lr)")})
    profile = PROFILES["paper"]
    for c in study.cells(profile):
        wall = 890.0 if c.train.ppo.lr == 1e-4 else 1790.0
        write_json(cell_dir(tmp_path, c) / "result.json", {
            "format": "uamp-grid-cell", "key": c.key(), "cell": c.record(), "versions": {},
            "train": {"curve": [], "wall_s": wall, "agent_steps": c.steps} if c.learned else {},
            "train_wall_s": 500.0 if c.learned else 0.0, "eval_wall_s": 10.0 if c.learned else 360.0,
            "episodes": [], "metrics": {"V_avg": 10.0, "T_travel": 30.0, "J_acc": 0.5, "R_success": 1.0,
                                        "collisions": 0, "teleports": 0, "timeouts": 0, "av_trips": 10}})
    data = write_report(study, tmp_path, tmp_path / "out", profile=profile)
    assert data["compute_s"]["by_row"] == {"mvcm": 360.0, "rmappo": 5400.0, "rmappo-lr": 2700.0}
    assert data["compute_s"]["total"] == 8460.0
    md = " ".join((tmp_path / "out" / "report.md").read_text().split())
    assert "Compute of the 7 cells in the store: 2.35 h" in md
    assert "MVCM 0.10 h, rMAPPO 1.50 h, rMAPPO (low lr) 0.75 h" in md


def test_the_budget_table_names_each_seed_whose_curve_had_not_flattened_with_the_means_it_compares(tmp_path):
    study = Study("flat", "Flat", (("3-Lane", "3lane", {}),), ("mvcm", "ippo"))
    profile = PROFILES["paper"]
    # nine points: the thirds are three each
    rising = [0.1, 0.2, 0.3, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]  # 0.40 before, 0.70 last
    falling = [0.5, 0.6, 0.7, 0.9, 0.9, 0.9, 0.8, 0.8, 0.8]  # 0.90 before, 0.80 last
    level = [0.5, 0.6, 0.7, 0.9, 0.9, 0.91, 0.9, 0.92, 0.9]  # 0.903 before, 0.907 last

    def curve(c):
        ys = {0: falling, 2: rising}.get(c.seed, level)
        return [{"agent_steps": 1000 * (i + 1), "eval_success": y, "av_trips": 200} for i, y in enumerate(ys)]
    store = _store(tmp_path / "store", study, profile,
                   lambda c: {"V_avg": 15.0, "T_travel": 30.0, "J_acc": 0.3, "R_success": 0.9}, curve)
    write_report(study, store, tmp_path / "out", profile=profile)
    (header, rows), = [t for t in _md_tables((tmp_path / "out" / "report.md").read_text())
                       if t[0][:2] == ["Condition", "Method"] and "budget [agent steps]" in t[0]]
    by_method = {r[1]: r[header.index(next(h for h in header if h.startswith("curve flattened")))] for r in rows}
    n = len(profile.seeds)
    assert n >= 3 and by_method["IPPO"] == f"{n - 2}/{n} seeds (not: s0 0.90 → 0.80, s2 0.40 → 0.70)"  # in seed order
    assert by_method["MVCM"] == "–"


def test_the_budget_table_reads_each_curve_at_a_quarter_half_and_end_averaged_over_seeds(tmp_path):
    # seed s's curve: held-out points at 1000 ... 8000 agent steps, success 0.1 (i + 1) + 0.02 s. A quarter of
    # 8000 is 2000 (0.2 + 0.02 s), half 4000 (0.4 + 0.02 s), the end 8000 (0.8 + 0.02 s); over seeds 0 .. n-1
    # each gains 0.02 (n - 1) / 2.
    study = Study("along", "Along", (("3-Lane", "3lane", {}),), ("mvcm", "ippo"))
    profile = PROFILES["paper"]

    def curve(c):
        return [{"agent_steps": 1000 * (i + 1), "eval_success": 0.1 * (i + 1) + 0.02 * c.seed, "av_trips": 200}
                for i in range(8)]
    store = _store(tmp_path / "store", study, profile,
                   lambda c: {"V_avg": 15.0, "T_travel": 30.0, "J_acc": 0.3, "R_success": 0.9}, curve)
    data = write_report(study, store, tmp_path / "out", profile=profile)
    (header, rows), = [t for t in _md_tables((tmp_path / "out" / "report.md").read_text())
                       if t[0][:2] == ["Condition", "Method"] and "budget [agent steps]" in t[0]]
    column = header.index(next(h for h in header if h.startswith("held-out success at a quarter")))
    by_method = {r[1]: r[column] for r in rows}
    gain = 0.02 * (len(profile.seeds) - 1) / 2
    expected = [0.2 + gain, 0.4 + gain, 0.8 + gain]
    assert by_method["IPPO"] == " / ".join(f"{y:.2f}" for y in expected) and by_method["MVCM"] == "–"
    assert data["table"]["3-Lane|ippo"]["success_along"] == pytest.approx(expected)
    assert data["table"]["3-Lane|mvcm"]["success_along"] is None


def test_a_partly_run_study_names_the_training_seeds_it_misses(tmp_path):
    study = Study("part", "Part", (("3-Lane", "3lane", {}), ("2-Lane", "2lane", {})), ("mvcm", "ippo"))
    profile = PROFILES["paper"]
    store = _store(tmp_path / "store", study, profile,
                   lambda c: {"V_avg": 15.0, "T_travel": 30.0, "J_acc": 0.3, "R_success": 0.9})
    gone = [c for c in study.cells(profile) if c.method == "ippo" and c.scenario == "2lane" and c.seed == 1]
    assert len(gone) == 1 and len(profile.seeds) >= 3
    (cell_dir(store, gone[0]) / "result.json").unlink()
    data = write_report(study, store, tmp_path / "out", profile=profile)
    md = (tmp_path / "out" / "report.md").read_text()
    assert data["missing"] == [] and data["missing_seeds"] == [["2-Lane", "ippo", [1]]]
    assert "Training seeds not yet in the store (those rows are over the seeds they have): IPPO / 2-Lane: seed 1." in md
    complete = write_report(study, _store(tmp_path / "full", study, profile,
                                          lambda c: {"V_avg": 15.0, "T_travel": 30.0, "J_acc": 0.3, "R_success": 0.9}),
                            tmp_path / "out2", profile=profile)
    assert complete["missing_seeds"] == [] and "Training seeds not yet" not in (tmp_path / "out2" / "report.md").read_text()


def test_uamp_report_says_how_many_entries_and_training_seeds_a_partly_run_study_misses(tmp_path):
    from typer.testing import CliRunner

    from uamp.cli import app
    from uamp.experiments.studies import STUDIES

    study, profile = STUDIES["main"], PROFILES["paper"]
    store = _store(tmp_path / "store", study, profile,
                   lambda c: {"V_avg": 15.0, "T_travel": 30.0, "J_acc": 0.3, "R_success": 0.9})
    gone = [c for c in study.cells(profile) if (c.method, c.scenario) == ("mvcm", "2lane")
            or (c.method, c.scenario, c.seed) in {("uamp", "3lane", 0), ("ippo", "4lane", 2)}]
    assert len(gone) == 3
    for c in gone:
        (cell_dir(store, c) / "result.json").unlink()
    result = CliRunner().invoke(app, ["report", "main", "--profile", "paper", "--store", str(store),
                                      "--out", str(tmp_path / "out")], env={"COLUMNS": "400"})
    assert result.exit_code == 0, result.output
    assert "(1 entry and 2 training seeds of the others not yet in the store)" in result.output


def test_a_report_rebuilt_from_the_same_store_is_the_same_files(tmp_path):
    study, profile, store = _main_like(tmp_path)
    write_report(study, store, tmp_path / "a", profile=profile)
    time.sleep(1.1)  # a date written into a file would now differ: PDF dates have seconds
    write_report(study, store, tmp_path / "b", profile=profile)
    names = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert any(n.suffix == ".pdf" for n in names)
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_a_report_gives_run_level_statistics_over_training_runs_and_a_rule_based_methods_episodes(tmp_path):
    study = Study("runs", "Runs", (("A", "3lane", {}),), ("mvcm", "rmappo", "ippo"))
    profile = PROFILES["paper"]
    success = {"rmappo": (0.5, 0.8, 1.0), "ippo": (0.9, 0.9, 0.9)}
    mvcm_episodes = (1.0, 0.5, 0.75, 1.0)

    def metrics(c):
        r = success[c.method][c.seed] if c.learned else float(np.mean(mvcm_episodes))
        return {"V_avg": 15.0, "T_travel": 30.0, "J_acc": 0.3, "R_success": r}

    store = _store(tmp_path / "store", study, profile, metrics)
    for r in load_results(store):  # the rule-based cell's held-out episodes, each with its own success
        if r["cell"]["method"] == "mvcm":
            r["episodes"] = [{"eval_seed": 7, "episode": k, "V_avg": 15.0, "T_travel": 30.0, "J_acc": 0.3,
                              "R_success": v} for k, v in enumerate(mvcm_episodes)]
            write_json(store / "cells" / r["key"] / "result.json", r)
    data = write_report(study, store, tmp_path / "out", profile=profile)
    md = (tmp_path / "out" / "report.md").read_text()
    assert "## Run-level statistics" in md
    header, rows = next(t for t in _md_tables(md) if t[0][:3] == ["Condition", "Method", "unit (n)"])
    assert "mean R_success [share] ↑" in header and "IQM R_success [share] ↑" in header
    by_method = {row[1]: row for row in rows}
    assert by_method["rMAPPO"][2] == "training runs (3)" and by_method["MVCM"][2] == "episodes (4)"
    col = header.index("mean R_success [share] ↑")
    # three runs: the interval is their range; three equal runs: no width
    assert by_method["rMAPPO"][col] == f"{np.mean(success['rmappo']):.3f} [0.500, 1.000]"
    assert by_method["IPPO"][col] == "0.900 [0.900, 0.900]"
    assert by_method["MVCM"][col].startswith(f"{np.mean(mvcm_episodes):.3f} [")
    run_level = data["run_level"]
    assert run_level["resamples"] == 2000 and run_level["entries"]["A|mvcm"]["unit"] == "episodes"
    assert run_level["entries"]["A|rmappo"]["R_success"]["mean_low"] == pytest.approx(0.5)
    # P(rMAPPO over IPPO): of rMAPPO's 0.5, 0.8, 1.0 against IPPO's three 0.9, only 1.0 wins: 3 of 9 pairs
    pair = run_level["improvement"]["pairs"]["A|rmappo|ippo"]
    assert pair["p"] == pytest.approx(3 / 9) and pair["runs_x"] == pair["runs_y"] == 3
    header, rows = next(t for t in _md_tables(md) if t[0][:3] == ["Condition", "X", "Y"])
    assert rows == [["A", "rMAPPO", "IPPO", f"{3 / 9:.2f} [{pair['low']:.2f}, {pair['high']:.2f}]", "3 / 3"]]
    assert run_level["performance_profiles"] == "figures/performance_profiles.png"
    for ext in ("png", "pdf"):
        assert (tmp_path / "out" / "figures" / f"performance_profiles.{ext}").stat().st_size > 1000
    assert "figures/performance_profiles.png" in md and "figures/performance_profiles.png" in \
        (tmp_path / "out" / "report.html").read_text()


def test_the_run_level_statistics_give_each_learned_method_over_all_conditions_as_tasks(tmp_path):
    study, profile, store = _main_like(tmp_path)
    data = write_report(study, store, tmp_path / "out", profile=profile)
    md = (tmp_path / "out" / "report.md").read_text()
    header, rows = next(t for t in _md_tables(md) if t[0][:3] == ["Conditions", "Method", "training runs × conditions"])
    assert header[3:] == ["mean R_success [share] ↑", "IQM R_success [share] ↑"]
    by_method = {row[1]: row for row in rows}
    assert set(by_method) == {"rMAPPO", "IPPO"}  # MVCM is rule-based: no training run
    assert by_method["rMAPPO"][2:4] == ["3 × 3", "0.900 [0.900, 0.900]"]
    ippo = data["run_level"]["all_conditions"]["by_method"]["ippo"]
    # each condition's three runs resampled on their own: the lowest mean needs all of 0.8 in all three conditions
    # (chance 27^-3), so the interval is narrower than one condition's, [0.8, 1.0]
    assert ippo["mean"] == pytest.approx(np.mean(SEEDS["R_success"])) and 0.8 < ippo["mean_low"] < ippo["mean"]
    assert ippo["mean_high"] <= 1.0
    # the per-condition pairs of learned methods: rMAPPO against IPPO under each of the three
    assert sorted(data["run_level"]["improvement"]["pairs"]) == [f"{c}|rmappo|ippo" for c in ("2-Lane", "3-Lane",
                                                                                              "4-Lane")]


# -- what is bold --------------------------------------------------------------------------------------------------
BOLD_TABLE = {  # condition A: V_avg, T_travel, J_acc, R_success, Return of each row
    "mvcm": (14.0, 36.0, 1.60, 0.985, 1.0),
    "keep": (15.0, 29.0, 0.00, 0.180, 9.0),  # a reference: the best J_acc and Return, never bold
    "max-speed": (25.6, 18.3, 1.50, 0.160, 8.0),  # a reference: the best V_avg and T_travel, never bold
    "safe-follow": (14.5, 35.7, 1.58, 0.995, 2.0),  # a reference: the best R_success, never bold
    "rmappo": (16.0, 35.0, 1.55, 0.965, 3.0),  # exactly 0.02 below MVCM's success: on the bar
    "uamp": (26.0, 20.0, 1.30, 0.900, 5.0),  # fast and smooth, but 0.085 below MVCM's success: below the bar
}
"""worked by hand: the compared rows are MVCM, rMAPPO and UAMP; the best compared success is MVCM's 0.985, so
the bar is 0.965; speed and comfort go to the best of MVCM and rMAPPO (rMAPPO's 16.0, 35.0 and 1.55), success to
MVCM (0.985, not Safe-follow's 0.995), the Return, which has no bar, to UAMP (5.0, not Keep's 9.0)"""
BOLD_EXPECTED = {"V_avg": {"rmappo"}, "T_travel": {"rmappo"}, "J_acc": {"rmappo"}, "R_success": {"mvcm"},
                 "Return": {"uamp"}}


def _bold_study() -> Study:
    return Study("bold", "Bold", (("A", "3lane", {}),), tuple(BOLD_TABLE))


def _bold_metrics(c) -> dict[str, float]:
    return dict(zip(("V_avg", "T_travel", "J_acc", "R_success"), BOLD_TABLE[c.method]))


def test_bold_is_the_best_compared_method_and_a_speed_or_comfort_win_needs_the_success_bar():
    from uamp.report import TABLE_METRICS, Entry, _rows, best_rows, success_bar

    study = _bold_study()
    table = {}
    for method, values in BOLD_TABLE.items():
        mean = dict(zip(TABLE_METRICS, values))
        table[("A", method)] = Entry(mean, dict(mean), dict(mean), 1, 0, [], [], 0, 0,
                                     learned=method in ("rmappo", "uamp"), return_seeds=1)
    assert success_bar(study, table, "A") == pytest.approx(0.965)
    assert {m: best_rows(study, table, "A", m) for m in TABLE_METRICS} == BOLD_EXPECTED
    header, rows = _rows(study, table)
    bold = {(row[0], header[i].split(": ")[1].split(" ")[0]) for row in rows for i, cell in enumerate(row)
            if cell.startswith("**")}
    assert bold == {("rMAPPO", "V_avg"), ("rMAPPO", "T_travel"), ("rMAPPO", "J_acc"), ("MVCM", "R_success"),
                    ("UAMP", "Return")}


def test_a_report_never_bolds_a_reference_row_nor_a_fast_unsafe_methods_speed(tmp_path):
    study, profile = _bold_study(), Profile("one", steps=1000, seeds=(0,), eval_episodes=1, episodes_per_iteration=1)
    store = _store(tmp_path / "store", study, profile, _bold_metrics)
    data = write_report(study, store, tmp_path / "out", profile=profile)
    md = (tmp_path / "out" / "report.md").read_text()
    rows = {line.split(" | ")[0].strip("| "): line for line in md.splitlines() if line.startswith("| ")}
    for reference in ("Keep", "Max-speed", "Safe-follow"):
        assert "**" not in rows[reference]
    speed_and_comfort = rows["UAMP"].split(" | ")[1:4]  # UAMP is the fastest and smoothest compared method
    assert speed_and_comfort == ["26.000", "20.00", "1.300"]
    bold = {m: {key.split("|")[1] for key, e in data["table"].items() if m in e["bold"]} for m in BOLD_EXPECTED}
    assert bold == {**BOLD_EXPECTED, "Return": set()}  # these cells record no return
    assert data["bold"]["success_bar"]["A"] == pytest.approx(0.965)
    # the rule, in one sentence under the table
    after = md.split(rows["UAMP"])[1].strip().split("\n\n")[0]
    assert after.startswith("Bold: the best mean of each column among the methods compared") and \
        "never a reference row (Keep, Max-speed, Safe-follow)" in after and after.count(". ") == 0


def test_the_success_bar_is_the_claims_margin_of_r_success():
    from uamp.claims.file import load_claims
    from uamp.report import SUCCESS_MARGIN

    assert load_claims().margins["R_success"].of(1.0) == SUCCESS_MARGIN


# -- provenance ----------------------------------------------------------------------------------------------------
def test_the_provenance_gives_the_range_over_the_studys_cells_and_table_json_every_cells_own(tmp_path):
    study = Study("prov", "Provenance", (("A", "3lane", {}), ("B", "2lane", {})), ("mvcm", "ippo"),
                  condition_steps={"B": {"p": 600_000}})
    profile = Profile("p", steps=300_000, seeds=(0, 1), eval_episodes=2, episodes_per_iteration=4)

    def revision(c) -> str:  # A's cells at one revision, B's at two others
        return "aaa" if c.scenario == "3lane" else "ccc" if (c.method, c.seed) == ("ippo", 1) else "bbb"

    for c in study.cells(profile):
        write_json(cell_dir(tmp_path, c) / "result.json", {
            "format": "uamp-grid-cell", "key": c.key(), "cell": c.record(),
            "versions": {"python": "3.11.7", "torch": "2.4.0" if c.seed == 0 else "2.5.0", "git": revision(c)},
            "train": {"curve": [], "agent_steps": c.steps + 96} if c.learned else {}, "train_wall_s": 0.0,
            "episodes": [], "metrics": {"V_avg": 10.0, "T_travel": 30.0, "J_acc": 0.5, "R_success": 1.0,
                                        "collisions": 0, "teleports": 0, "timeouts": 0, "av_trips": 10}})
    data = write_report(study, tmp_path, tmp_path / "out", profile=profile)
    expected = {"cells": 6, "git": {"aaa": 3, "bbb": 2, "ccc": 1},
                "versions": {"python": {"3.11.7": 6}, "torch": {"2.4.0": 4, "2.5.0": 2}},
                "budget_steps": {"300000": 2, "600000": 2}, "trained_agent_steps": [300_096, 600_096],
                "rule_based_cells": 2}
    got = data["provenance"]["range"]
    assert {k: got[k] for k in expected} == expected
    assert got["settings"]["eval_episodes"] == {"2": 6} and got["settings"]["scenario"] == {"2lane": 3, "3lane": 3}
    # the report's block is that range, not one cell's
    md = (tmp_path / "out" / "report.md").read_text()
    block = md.split("## Provenance")[1].split("```json\n")[1].split("\n```")[0]
    assert json.loads(block) == {"profile": "p", **got}
    # table.json: every cell's own, in the study's order
    cells = data["provenance"]["cells"]
    assert [(p["condition"], p["row"], p["seed"], p["versions"]["git"], p["cell"]["steps"], p["agent_steps"])
            for p in cells] == [("A", "mvcm", 0, "aaa", 0, None), ("A", "ippo", 0, "aaa", 300_000, 300_096),
                                ("A", "ippo", 1, "aaa", 300_000, 300_096), ("B", "mvcm", 0, "bbb", 0, None),
                                ("B", "ippo", 0, "bbb", 600_000, 600_096), ("B", "ippo", 1, "ccc", 600_000, 600_096)]
    assert json.loads((tmp_path / "out" / "table.json").read_text())["provenance"]["cells"] == cells


# -- one look per method -------------------------------------------------------------------------------------------
def _looks(figures) -> dict[str, set[tuple]]:
    """Paper name -> the (colour, dash pattern) of every labelled line and the (colour, None) of every bar of
    ``figures`` that draws it (a rule-based level "X (rule-based)" and a profile's "X (episodes)" count as X)."""
    from matplotlib.colors import to_hex

    looks: dict[str, set[tuple]] = {}
    for fig in figures:
        for ax in fig.axes:
            for line in ax.get_lines():
                if not line.get_label().startswith("_"):  # a seed's thin line has no label
                    name = line.get_label().removesuffix(" (rule-based)").removesuffix(" (episodes)")
                    # matplotlib has no public getter of a line's dash pattern
                    looks.setdefault(name, set()).add((to_hex(line.get_color()), line._unscaled_dash_pattern))
            for bars in ax.containers:
                if hasattr(bars, "patches") and not bars.get_label().startswith("_"):
                    looks.setdefault(bars.get_label(), set()).add((to_hex(bars.patches[0].get_facecolor()), None))
    return looks


def _looks_study(tmp_path, saved, name: str, conditions, methods) -> dict[str, set[tuple]]:
    """The looks of the figures of a report of a study of ``methods`` (every row at R_success 1)."""
    study, profile = Study(name, name, conditions, methods), PROFILES["paper"]

    def curve(c):
        return [{"agent_steps": s, "eval_success": 0.5 + s / 1e6, "av_trips": 200}
                for s in range(25_000, 150_001, 25_000)]
    store = _store(tmp_path / name, study, profile, lambda c: {"V_avg": 15.0 + c.seed, "T_travel": 30.0,
                                                               "J_acc": 0.3, "R_success": 1.0 - 0.05 * c.seed}, curve)
    before = len(saved)
    write_report(study, store, tmp_path / f"{name}-out", profile=profile)
    figures = list({id(f): f for f in saved[before:]}.values())  # each saved as PNG and PDF
    kinds = [f._suptitle.get_text() for f in figures]
    assert len(kinds) == 3 and any("learning curves" in k for k in kinds) and any("Performance" in k for k in kinds)
    return _looks(figures)


def test_a_method_looks_the_same_in_every_figure_of_every_study_whatever_its_place(tmp_path, saved_figures):
    from matplotlib.colors import to_hex
    from matplotlib.lines import Line2D

    from uamp.figstyle import method_style
    from uamp.report import paper_name

    one = _looks_study(tmp_path, saved_figures, "one", (("A", "3lane", {}),),
                       ("mvcm", "keep", "safe-follow", "rmappo", "uamp"))
    two = _looks_study(tmp_path, saved_figures, "two", (("A", "3lane", {}), ("B", "2lane", {})),
                       ("uamp", "ippo", "max-speed", "mvcm", "safe-follow"))  # other places, other neighbours
    for method in ("mvcm", "keep", "safe-follow", "rmappo", "uamp", "ippo", "max-speed"):
        style = method_style(method)
        dashes = Line2D([], [], linestyle=style.linestyle)._unscaled_dash_pattern
        for looks in (one, two):
            if paper_name(method) in looks:
                assert looks[paper_name(method)] == {(to_hex(style.color), dashes), (to_hex(style.color), None)}, \
                    method
    shared = set(one) & set(two)
    assert shared == {"MVCM", "Safe-follow", "UAMP"} and all(one[n] == two[n] for n in shared)


def test_mvcm_and_safe_follow_at_one_level_both_show_in_the_learning_curves(tmp_path, saved_figures):
    study, profile = Study("lvl", "Levels", (("A", "3lane", {}),), ("mvcm", "safe-follow", "ippo")), PROFILES["demo"]
    _store(tmp_path, study, profile, lambda c: {"V_avg": 15.0, "T_travel": 30.0, "J_acc": 0.3, "R_success": 1.0},
           lambda c: [{"agent_steps": 1000, "eval_success": 0.5, "av_trips": 200},
                      {"agent_steps": 2000, "eval_success": 0.9, "av_trips": 200}])
    write_report(study, tmp_path, tmp_path / "out", profile=profile)
    fig = next(f for f in saved_figures if "learning curves" in f._suptitle.get_text())
    levels = {line.get_gid(): line for line in fig.axes[0].get_lines() if (line.get_gid() or "").startswith("level")}
    mvcm, safe = levels["level mvcm"], levels["level safe-follow"]
    assert mvcm.get_ydata()[0] == safe.get_ydata()[0] == 1.0
    assert mvcm.get_color() != safe.get_color() and mvcm._unscaled_dash_pattern != safe._unscaled_dash_pattern
    # the thinner above the wider: Safe-follow's dots run inside MVCM's dashes, not under them
    assert safe.get_linewidth() < mvcm.get_linewidth() and safe.get_zorder() > mvcm.get_zorder()


def test_the_references_styles_are_pairwise_distinct_and_every_built_in_row_has_its_own():
    from uamp.algos.registry import METHODS, RULE_BASED_METHODS
    from uamp.experiments.studies import STUDIES
    from uamp.figstyle import FALLBACK_COLORS, METHOD_STYLES, SOLID, method_style

    references = [method_style(m) for m in RULE_BASED_METHODS]  # MVCM, keep, max-speed, safe-follow and the rest
    for attribute in ("color", "linestyle", "marker", "zorder"):
        values = [getattr(s, attribute) for s in references]
        assert len(set(values)) == len(values), attribute
    assert all(s.linestyle != SOLID for s in references)
    # of any two levels the thinner is drawn above the wider
    assert sorted(references, key=lambda s: -s.linewidth) == sorted(references, key=lambda s: s.zorder)
    listed = [s.color for s in METHOD_STYLES.values()]
    assert len(set(listed)) == len(listed)
    rows = {row for st in STUDIES.values() for row in st.methods}
    assert set(METHODS) | rows <= set(METHOD_STYLES)
    # a row nobody listed: the same look every time, in a colour no listed row has
    assert method_style("my-variant") == method_style("my-variant")
    assert {method_style(f"v{i}").color for i in range(40)} <= set(FALLBACK_COLORS) and \
        not set(FALLBACK_COLORS) & set(listed)
