"""Reports of a study from the results store: tables in the paper's layout, figures, provenance.

Reads only the store (the cells' ``result.json``, from which ``cells.csv`` and
``episodes.csv`` are made), never the trainer. For each condition
of the study and each method, every metric is the mean over training seeds of
the per-seed value (itself pooled over the held-out episodes), with a Student-t
95% interval over seeds, clipped to the metric's range (``METRIC_RANGE``: a share
of trips is never above 1, a speed or an acceleration never below 0); a
rule-based method has one cell per condition and no interval. Beside the paper's
four metrics the tables give ``Return``, the mean undiscounted return per AV
trip under the env's reward (the objective the methods optimise; not in the
paper), a dash for cells stored before it was recorded
(:mod:`uamp.experiments.returns`). The best mean of each column among the methods
compared (:func:`compared`: the learned methods and MVCM, never a reference row) is
marked (bold), higher is better for V_avg, R_success and Return, lower for T_travel
and J_acc; a speed or comfort figure only of a method that clears the success bar
(:data:`SUCCESS_MARGIN`). Every header names its unit.

Where the paper prints numbers (main table, density and style tables) they
are shown beside ours. Our absolute values are not the paper's: the road,
the demand and the HDV models are the ones described in docs/design.md, and the
paper does not give its own; compare orderings, not values.

The report is built once as a list of blocks (headings, paragraphs, tables,
figures, code) and written from it as ``report.md`` and ``report.html``, so the
two say the same; its tables of results also go to ``report.tex`` (booktabs).

A section "Run-level statistics" takes the training run as the unit instead (:mod:`uamp.stats`, with
rliable): mean and IQM with stratified-bootstrap intervals over runs, the probability of improvement
between learned methods and performance profiles; a rule-based method is resampled over its episodes.

Output (``--out``, default ``docs/results/STUDY-PROFILE``): ``report.md``,
``report.html``, ``report.tex``, ``figures/*.png`` and ``*.pdf``, ``table.json``.
"""

from __future__ import annotations

import html
import json
import math
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence, Union

import numpy as np

from uamp.atomic import write_atomic, write_json
from uamp.experiments.compute import cell_compute_s
from uamp.experiments.convergence import FLAT_MIN_POINTS, FLAT_TOLERANCE
from uamp.experiments.grid import (Cell, METRICS, flattened, flattening_means,
                                   load_results)
from uamp.algos.registry import PAPER_NAMES, RULE_BASED_METHODS
from uamp.algos.rule_based import REFERENCES
from uamp.experiments.evaluate import DEGENERATE_SHARE
from uamp.experiments.returns import cell_return
from uamp.experiments.studies import Profile, Study
from uamp.figstyle import method_style
from uamp import stats
from uamp.metrics import BOOTSTRAP_RESAMPLES, COLLISION_CAUSES, mean_ci95, paired_bootstrap_ci95
from uamp.primitives import ACTIONS

TABLE_METRICS = (*METRICS, "Return")
"""the columns of the tables of results: the paper's four metrics, then the return per AV trip"""
HIGHER_IS_BETTER = {"V_avg": True, "T_travel": False, "J_acc": False, "R_success": True, "Return": True}
UNITS = {"V_avg": "m/s", "T_travel": "decision steps", "J_acc": "m/s²", "R_success": "share",
         "Return": "reward per trip"}
"""docs/design.md, "Definitions": T_travel counts decisions of 1 s, R_success is a share of AV trips,
Return sums the env's rewards (dimensionless) over a trip"""
HEADERS = {m: f"{m} [{UNITS[m]}] {'↑' if up else '↓'}" for m, up in HIGHER_IS_BETTER.items()}
PAPER_UNITS = {"V_avg": "m/s", "T_travel": "time steps", "J_acc": "m/s²", "R_success": "share of episodes"}
"""the paper's units of its tables' columns (its §4.1, "Evaluation Metrics"): its T_travel counts time steps of a
length it never states, and its R_success is the share of episodes, not of trips, without a collision"""
PAPER_HEADERS = {m: f"{m} [{unit}] {'↑' if HIGHER_IS_BETTER[m] else '↓'}" for m, unit in PAPER_UNITS.items()}
FORMATS = {"V_avg": "{:.3f}", "T_travel": "{:.2f}", "J_acc": "{:.3f}", "R_success": "{:.3f}", "Return": "{:.2f}"}
METRIC_RANGE = {"V_avg": (0.0, math.inf), "T_travel": (0.0, math.inf), "J_acc": (0.0, math.inf),
                "R_success": (0.0, 1.0), "Return": (-math.inf, math.inf)}
"""the values a metric can take: a t-interval over a few seeds reaches past them (R_success 0.95 ± 0.08)
and is clipped to them"""

# The paper's printed numbers (uamp-paper.tex): method -> condition -> metric.
PAPER_MAIN = {
    "mvcm": {"2-Lane": (13.236, 38.400, 0.551, 1.000), "3-Lane": (14.739, 34.700, 0.368, 1.000),
             "4-Lane": (20.529, 25.500, 0.617, 1.000)},
    "rmappo": {"2-Lane": (7.993, 58.900, 0.299, 0.850), "3-Lane": (15.135, 49.400, 0.658, 0.910),
               "4-Lane": (21.443, 24.400, 0.855, 1.000)},
    "ippo": {"2-Lane": (14.514, 41.200, 0.243, 1.000), "3-Lane": (13.373, 45.400, 0.306, 0.960),
             "4-Lane": (22.579, 23.500, 0.869, 1.000)},
    "pdrl": {"2-Lane": (11.894, 53.333, 0.516, 0.940), "3-Lane": (14.505, 38.200, 0.273, 0.980),
             "4-Lane": (18.955, 24.200, 0.832, 0.980)},
    "mappo-pis": {"2-Lane": (11.840, 62.500, 0.422, 0.910), "3-Lane": (12.301, 55.200, 0.209, 0.960),
                  "4-Lane": (20.623, 27.800, 0.632, 1.000)},
    "uamp": {"2-Lane": (15.242, 38.400, 0.143, 1.000), "3-Lane": (17.472, 31.600, 0.203, 1.000),
             "4-Lane": (20.286, 21.300, 0.567, 1.000)},
}
PAPER_TRAVEL_JACC = {  # T_travel and J_acc of MVCM, rMAPPO, UAMP
    "density": {"Low": {"mvcm": (18.220, 0.668), "rmappo": (15.80, 0.982), "uamp": (15.500, 0.099)},
                "Medium": {"mvcm": (14.827, 0.885), "rmappo": (14.70, 0.787), "uamp": (14.000, 0.454)},
                "High": {"mvcm": (22.300, 0.897), "rmappo": (21.88, 0.522), "uamp": (19.500, 0.399)}},
    "styles": {"Cautious": {"mvcm": (14.611, 0.901), "rmappo": (12.90, 0.819), "uamp": (11.400, 0.164)},
               "Medium": {"mvcm": (14.827, 0.885), "rmappo": (14.70, 0.787), "uamp": (14.000, 0.454)},
               "Aggressive": {"mvcm": (19.500, 1.042), "rmappo": (18.200, 0.762), "uamp": (20.900, 0.174)}},
}


@dataclass
class Entry:
    """One (condition, method) of the table."""

    mean: dict[str, float]
    low: dict[str, float]
    high: dict[str, float]
    seeds: int
    budget: int
    flattened: list[bool | None]
    curves: list[list[dict[str, Any]]]
    """per seed (in ``seed_ids``' order), its held-out success curve during training"""
    collisions: int
    av_trips: int
    collision_causes: dict[str, int] | None = None
    """collided trips per cause over the seeds; None if a cell predates the causes"""
    degenerate: list[str | None] | None = None
    """per seed, the reference policy the cell's actions match (None: not degenerate); None if
    a cell predates the flag"""
    reference_match: dict[str, float] | None = None
    """per reference policy, the mean over seeds of the share of matching decisions"""
    action_histogram: dict[str, int] | None = None
    """decisions per primitive over the seeds"""
    learned: bool = True
    values: dict[str, list[float]] = field(default_factory=dict)
    """per metric, the value of each seed's cell (nan where it has none)"""
    episodes: dict[int, dict[tuple[int, int], dict[str, float]]] = field(default_factory=dict)
    """training seed -> (eval seed, episode) -> that held-out episode's metrics (nan where none)"""
    seed_ids: list[int] = field(default_factory=list)
    """the training seed of each entry of ``flattened`` and ``curves``"""
    ucvl_gaps: list[dict[str, float]] = field(default_factory=list)
    """per seed whose cell has them, in seed order, where its robustness gap sat over the last half
    of training (:func:`uamp.algos.ucvl.training_gap_summary`, with the cell's ``seed``)"""
    return_seeds: int = 0
    """the seeds whose cell records the return (the cells stored before it was recorded do not): its
    mean and interval are over these"""


def paper_name(method: str, study: Study | None = None) -> str:
    return study.display_name(method) if study is not None else PAPER_NAMES.get(method, method)


def collect(study: Study, store: Path, profile: Profile | str) -> dict[tuple[str, str], Entry]:
    """The study's table from the store: (condition label, method) -> Entry, for the cells
    of ``profile`` that are done."""
    prof = _profile(study, profile)
    wanted = {c.key(): c for c in study.cells(prof)}
    by_group: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in load_results(store):
        cell = wanted.get(r["key"])
        if cell is None:
            continue
        by_group.setdefault((study.condition_of(cell), study.row_of(cell, prof)), []).append(r)
    table: dict[tuple[str, str], Entry] = {}
    for group, results in by_group.items():
        mean, low, high = {}, {}, {}
        # a metric without data (T_travel when no trip arrived) is stored as null
        values = {m: [math.nan if r["metrics"][m] is None else float(r["metrics"][m]) for r in results]
                  for m in METRICS}
        values["Return"] = [cell_return(r) for r in results]  # nan for a cell stored before the return
        for m in TABLE_METRICS:
            mu, lo, hi = mean_ci95(values[m])
            mean[m], (low[m], high[m]) = mu, clip_interval(m, lo, hi)
        table[group] = Entry(mean, low, high, len(results), int(results[0]["cell"]["steps"]),
                             [flattened(r["train"]["curve"]) if r["train"].get("curve") else None
                              for r in results],
                             [r["train"].get("curve", []) for r in results],
                             sum(int(r["metrics"]["collisions"]) for r in results),
                             sum(int(r["metrics"]["av_trips"]) for r in results),
                             **_behaviour(results), learned=results[0]["cell"]["method"] not in RULE_BASED_METHODS,
                             values=values, episodes={int(r["cell"]["seed"]): _episodes(r) for r in results},
                             seed_ids=[int(r["cell"]["seed"]) for r in results],
                             ucvl_gaps=sorted(({"seed": int(r["cell"]["seed"]), **g} for r in results
                                               if (g := (r.get("train") or {}).get("ucvl_gaps"))),
                                              key=lambda g: g["seed"]),
                             return_seeds=sum(not math.isnan(v) for v in values["Return"]))
    return table


GAP_COLUMNS: tuple[tuple[str, str], ...] = (
    ("gap_rel_near", "relative gap, TTC < 5 s"), ("gap_rel_far", "relative gap, otherwise"),
    ("gap_crash_auc", "crash-within-3-decisions AUC of the gap"))
"""the columns of the report's UCVL section: keys of training_gap_summary and their headers"""


def _gap_rows(study: Study, table: Mapping[tuple[str, str], Entry]) -> tuple[list[str], list[list[str]]] | None:
    """Where the robustness gap sat, per (condition, method) with UCVL: mean over seeds and t-interval."""
    rows = []
    for (label, method), e in sorted(table.items()):
        if not e.ucvl_gaps:
            continue
        cells = []
        for key, _ in GAP_COLUMNS:
            values = [g[key] for g in e.ucvl_gaps if g.get(key) is not None and math.isfinite(g[key])]
            if not values:
                cells.append("–")
                continue
            mu, lo, hi = mean_ci95(values)
            cells.append(f"{mu:.3f}" + (f" [{lo:.3f}, {hi:.3f}]" if len(values) > 1 else "")
                         + (f" ({len(values)} seeds)" if len(values) < len(e.ucvl_gaps) else ""))
        rows.append([label, paper_name(method, study), str(len(e.ucvl_gaps)), *cells])
    if not rows:
        return None
    return ["Condition", "Method", "seeds", *(header for _, header in GAP_COLUMNS)], rows


def _episodes(result: Mapping[str, Any]) -> dict[tuple[int, int], dict[str, float]]:
    return {(int(e["eval_seed"]), int(e["episode"])): {m: math.nan if e.get(m) is None else float(e[m])
                                                       for m in METRICS}
            for e in result["episodes"]}


PAIRED_BASE = "uamp"
"""the row every other method of a report is paired with (the paper's method)"""
PAIRED_SEED = 0
"""seed of the numpy Generator that resamples the (seed, episode) pairs"""


Pair = tuple[dict[str, float], dict[str, float]]
"""one held-out episode's metrics under two methods (the same traffic)"""


def paired_runs(a: Entry, b: Entry) -> list[list[Pair]]:
    """The held-out episodes ``a`` and ``b`` both played, as (a's metrics, b's metrics), one list per
    meeting of their cells, ordered by training seed, then (eval seed, episode) within each.

    Two learned methods meet seed by seed (a's seed s against b's seed s, the seeds both have); a
    rule-based method has one cell, which meets every seed of the other (two rule-based methods:
    their one cell each, one meeting)."""
    if a.learned and b.learned:
        cells = [(a.episodes[s], b.episodes[s]) for s in sorted(a.episodes.keys() & b.episodes.keys())]
    elif b.learned:
        cells = [(a_eps, b.episodes[s]) for a_eps in list(a.episodes.values())[:1] for s in sorted(b.episodes)]
    else:
        cells = [(a.episodes[s], b_eps) for b_eps in list(b.episodes.values())[:1] for s in sorted(a.episodes)]
    return [[(mine[k], theirs[k]) for k in sorted(mine.keys() & theirs.keys())] for mine, theirs in cells]


def paired_episodes(a: Entry, b: Entry) -> list[Pair]:
    """:func:`paired_runs`' pairs in one list: every held-out episode both played, seed by seed."""
    return [pair for run in paired_runs(a, b) for pair in run]


def paired_differences(study: Study, table: Mapping[tuple[str, str], Entry], base: str = PAIRED_BASE, *,
                       resamples: int = BOOTSTRAP_RESAMPLES, seed: int = PAIRED_SEED
                       ) -> dict[tuple[str, str], dict[str, dict[str, float]]]:
    """(condition, method) -> metric -> the paired difference ``method - base``: mean and
    percentile-bootstrap 95% interval over (training seed, held-out episode) pairs, and how many.

    Every cell of a study is evaluated on the same held-out episodes, so a learned method's seed
    s meets ``base``'s seed s on each episode, and a rule-based method (one cell) meets every
    seed of ``base`` on that episode. A pair where either has no value (T_travel with no trip
    arrived) is left out. Each episode counts once, whatever its number of trips."""
    out: dict[tuple[str, str], dict[str, dict[str, float]]] = {}
    if base not in study.methods:
        return out
    for label, _, _ in study.conditions:
        ref = table.get((label, base))
        if ref is None:
            continue
        for method in study.methods:
            e = table.get((label, method))
            if method == base or e is None:
                continue
            pairs = paired_episodes(e, ref)
            if not pairs:
                continue
            diffs = {}
            for m in METRICS:
                a, b = np.array([x[m] for x, _ in pairs]), np.array([y[m] for _, y in pairs])
                mean, low, high = paired_bootstrap_ci95(a, b, resamples=resamples, seed=seed)
                diffs[m] = {"mean": mean, "low": low, "high": high, "pairs": int(np.sum(~np.isnan(a - b)))}
            out[(label, method)] = diffs
    return out


def _paired_text(metric: str, d: Mapping[str, float] | None) -> str:
    """``+0.012 [-0.004, +0.031]``, with ``†`` where the interval excludes 0."""
    if d is None or math.isnan(d["mean"]):
        return "–"
    fmt = FORMATS[metric].replace("{:", "{:+")
    text = f"{fmt.format(d['mean'])} [{fmt.format(d['low'])}, {fmt.format(d['high'])}]"
    return text + " †" if d["low"] > 0 or d["high"] < 0 else text


def _paired_rows(study: Study, paired: Mapping[tuple[str, str], Mapping[str, Mapping[str, float]]]
                 ) -> tuple[list[str], list[list[str]]]:
    header = ["Method"] + [f"{label}: Δ{HEADERS[m]}" for label, _, _ in study.conditions for m in METRICS]
    rows = [[paper_name(method, study)] + [_paired_text(m, paired.get((label, method), {}).get(m))
                                           for label, _, _ in study.conditions for m in METRICS]
            for method in study.methods if method != PAIRED_BASE
            and any((label, method) in paired for label, _, _ in study.conditions)]
    return header, rows


def clip_interval(metric: str, low: float, high: float) -> tuple[float, float]:
    """``(low, high)`` within ``METRIC_RANGE[metric]``; nan stays nan (no interval)."""
    lo_bound, hi_bound = METRIC_RANGE[metric]
    return (low if math.isnan(low) else max(low, lo_bound)), (high if math.isnan(high) else min(high, hi_bound))


def interval_text(metric: str, mean: float, low: float, high: float, seeds: int) -> str:
    """``mean ± half-width``, or ``mean [low, high]`` where clipping made the interval lopsided; the
    mean alone for one seed, a dash without data."""
    if math.isnan(mean):
        return "–"
    fmt = FORMATS[metric]
    text = fmt.format(mean)
    if seeds > 1 and not math.isnan(low) and not math.isnan(high):
        if math.isclose(mean - low, high - mean, rel_tol=1e-9, abs_tol=1e-12):
            text += " ± " + fmt.format((high - low) / 2)
        else:
            text += f" [{fmt.format(low)}, {fmt.format(high)}]"
    return text


def _behaviour(results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Collision causes, degenerate flags, reference matches and actions of a group of cells
    (their ``collision_causes`` and ``behaviour``; all None if one cell was stored without them)."""
    if not all("collision_causes" in r and "behaviour" in r for r in results):
        return {}
    causes = {c: sum(int(r["collision_causes"][c]) for r in results) for c in COLLISION_CAUSES}
    behaviour = [r["behaviour"] for r in results]
    match = {ref: float(np.mean([math.nan if b["reference_match"][ref] is None else b["reference_match"][ref]
                                 for b in behaviour])) for ref in REFERENCES}
    histogram = {a: sum(int(b["action_histogram"][a]) for b in behaviour) for a in ACTIONS}
    return {"collision_causes": causes, "degenerate": [b["degenerate"] for b in behaviour],
            "reference_match": match, "action_histogram": histogram}


def _behaviour_rows(study: Study, table: Mapping[tuple[str, str], Entry]) -> tuple[list[str], list[list[str]]]:
    """Per condition and method: collisions by cause, the degenerate flag, the closest
    reference and the actions taken."""
    header = ["Condition", "Method", "collisions / AV trips", *(f"{c} [trips]" for c in COLLISION_CAUSES),
              f"degenerate (matches a reference in ≥ {DEGENERATE_SHARE:.0%} of decisions)",
              "closest reference (mean share)", "actions: " + " / ".join(ACTIONS) + " [%]"]
    rows = []
    for label, _, _ in study.conditions:
        for method in study.methods:
            e = table.get((label, method))
            if e is None:
                continue
            row = [label, paper_name(method, study), f"{e.collisions}/{e.av_trips}"]
            if e.collision_causes is None or e.degenerate is None:
                rows.append(row + ["not recorded"] * (len(header) - len(row)))
                continue
            row += [str(e.collision_causes[c]) for c in COLLISION_CAUSES]
            if not e.learned:
                row.append("– (rule-based)")
            else:
                flags = [f for f in e.degenerate if f]
                if not flags:
                    row.append(f"no (0/{len(e.degenerate)} seeds)")
                else:
                    names = sorted(set(flags), key=REFERENCES.index)
                    row.append(f"**{', '.join(names)}** ({len(flags)}/{len(e.degenerate)} seeds)")
            match = e.reference_match or {}
            known = {r: v for r, v in match.items() if not math.isnan(v)}
            closest = max(known, key=lambda r: known[r], default=None)
            row.append(f"{closest} {known[closest]:.2f}" if closest else "–")
            total = sum((e.action_histogram or {}).values())
            row.append(" / ".join(f"{100 * n / total:.0f}" for n in e.action_histogram.values()) if total else "–")
            rows.append(row)
    return header, rows


def _cell_text(e: Entry | None, metric: str) -> str:
    if e is None:
        return "–"
    return figure_text(metric, e.mean[metric], e.low[metric], e.high[metric], e.seeds, e.return_seeds)


def figure_text(metric: str, mean: float, low: float, high: float, seeds: int, return_seeds: int) -> str:
    """An entry's figure as the tables print it (:func:`interval_text`). The Return is over the
    ``return_seeds`` whose cells record it, which it names when they are not all ``seeds``."""
    if metric != "Return":
        return interval_text(metric, mean, low, high, seeds)
    text = interval_text(metric, mean, low, high, return_seeds)
    return text + f" ({return_seeds} of {seeds} seeds)" if 0 < return_seeds < seeds else text


COMPARED_RULE_BASED: tuple[str, ...] = ("mvcm",)
"""the rule-based method the paper compares (its baseline in Tables 1-3); every other rule-based row (the
references keep, max-speed and safe-follow, IDM, random, the primitive reference) shows what a fixed
behaviour scores on the same traffic and wins no column"""
SUCCESS_MARGIN = 0.02
"""the success bar of a speed or comfort win: a compared method whose R_success is more than this below the
best compared R_success of its condition is bold for no V_avg, T_travel or J_acc, since driving fast or
smoothly by crashing is no win. It is the claims' margin of R_success (``uamp/experiments/claims.yaml``,
``margins``): a method that much worse on success is inferior by the claims' standard"""
SUCCESS_BARRED = ("V_avg", "T_travel", "J_acc")
"""the columns the success bar applies to: speed and comfort"""


def compared(study: Study, row: str) -> bool:
    """Whether a row of ``study`` is a method compared (a learned method, a variant of one, or MVCM), not a
    reference whose figures only say what a fixed behaviour scores."""
    method, _ = study.spec(row)
    return method not in RULE_BASED_METHODS or method in COMPARED_RULE_BASED


def success_bar(study: Study, table: Mapping[tuple[str, str], Entry], condition: str) -> float:
    """The least R_success of a speed or comfort win under ``condition``: the best compared method's mean
    minus :data:`SUCCESS_MARGIN` (nan when no compared method has one)."""
    values = [table[(condition, m)].mean["R_success"] for m in study.methods
              if compared(study, m) and (condition, m) in table]
    values = [v for v in values if not math.isnan(v)]
    return max(values) - SUCCESS_MARGIN if values else math.nan


def best_rows(study: Study, table: Mapping[tuple[str, str], Entry], condition: str, metric: str) -> set[str]:
    """The rows bold in ``metric`` under ``condition``: of the compared rows with a value (and for speed and
    comfort, with an R_success at or above :func:`success_bar`), those with the best mean (all on a tie)."""
    bar = success_bar(study, table, condition)
    vals = {m: table[(condition, m)].mean[metric] for m in study.methods
            if compared(study, m) and (condition, m) in table}
    if metric in SUCCESS_BARRED:
        vals = {m: v for m, v in vals.items() if table[(condition, m)].mean["R_success"] >= bar - 1e-12}
    vals = {m: v for m, v in vals.items() if not math.isnan(v)}
    if not vals:
        return set()
    best = max(vals.values()) if HIGHER_IS_BETTER[metric] else min(vals.values())
    return {m for m, v in vals.items() if v == best}


def bold_rule(study: Study) -> str:
    """The sentence under the main table that says which figures are bold."""
    references = [paper_name(m, study) for m in study.methods if not compared(study, m)]
    never = f", never a reference row ({', '.join(references)})" if references else ""
    return (f"Bold: the best mean of each column among the methods compared (the learned methods and MVCM){never}; "
            f"a V_avg, T_travel or J_acc only of a method whose R_success is at most {SUCCESS_MARGIN:g} below the "
            "best compared R_success of its condition (the claims' margin of R_success), as speed or comfort won "
            "by crashing is no win.")


def _rows(study: Study, table: Mapping[tuple[str, str], Entry]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the main table, the best of each column in bold (``**``, :func:`best_rows`)."""
    header = ["Method"] + [f"{label}: {HEADERS[m]}" for label, _, _ in study.conditions for m in TABLE_METRICS]
    best = {(label, m): best_rows(study, table, label, m) for label, _, _ in study.conditions for m in TABLE_METRICS}
    rows = []
    for method in study.methods:
        row = [paper_name(method, study)]
        for label, _, _ in study.conditions:
            for m in TABLE_METRICS:
                text = _cell_text(table.get((label, method)), m)
                row.append(f"**{text}**" if text != "–" and method in best[(label, m)] else text)
        rows.append(row)
    return header, rows


def _paper_rows(study: Study) -> tuple[list[str], list[list[str]]] | None:
    labels = [label for label, _, _ in study.conditions]
    if study.paper_table == "main":
        header = ["Method"] + [f"{label}: {PAPER_HEADERS[m]}" for label in labels for m in METRICS]
        rows = [[paper_name(method, study)] + [FORMATS[m].format(PAPER_MAIN[method][label][i])
                                               if label in PAPER_MAIN[method] else "–"
                                               for label in labels for i, m in enumerate(METRICS)]
                for method in study.methods if method in PAPER_MAIN]
        return header, rows
    if study.paper_table in PAPER_TRAVEL_JACC:
        data = PAPER_TRAVEL_JACC[study.paper_table]
        methods = ("mvcm", "rmappo", "uamp")
        header = ["Condition"] + [f"{PAPER_HEADERS[metric]}: {paper_name(m, study)}" for metric in ("T_travel", "J_acc")
                                  for m in methods]
        rows = [[label] + [f"{data[label][m][0]:.3f}" for m in methods] + [f"{data[label][m][1]:.3f}" for m in methods]
                for label in data]
        return header, rows
    return None


# -- figures ---------------------------------------------------------------------------------
def _steps_label(x: float, _pos: int) -> str:
    """Agent steps in thousands: six-digit tick labels run into each other on a panel 4 inches wide."""
    return f"{x / 1000:g}k"


def _legend_below(fig, axes) -> None:
    """One legend for the figure, below its panels, where it covers no line, bar or point."""
    handles, labels = {}, []
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels()):
            if label not in handles:
                handles[label] = h
                labels.append(label)
    if labels:
        fig.legend([handles[label] for label in labels], labels, loc="upper center", bbox_to_anchor=(0.5, -0.02),
                   ncol=min(len(labels), 6), fontsize=8, frameon=False, handlelength=3.5)  # room for dashes


def _figures(study: Study, table: Mapping[tuple[str, str], Entry], out: Path) -> list[tuple[str, str]]:
    """Learning curves and per-condition bars; returns (caption, png name)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: list[tuple[str, str]] = []
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    styles = {m: method_style(m) for m in study.methods}  # by name: the same in every study

    def save(fig, name: str, caption: str) -> None:
        for ext in ("png", "pdf"):
            # no creation date in the PDF: a report rebuilt from the same store is the same file
            write_atomic(fig_dir / f"{name}.{ext}", lambda tmp, ext=ext: fig.savefig(
                tmp, format=ext, dpi=130, bbox_inches="tight", metadata={"CreationDate": None} if ext == "pdf" else None))
        plt.close(fig)
        figs.append((caption, f"figures/{name}.png"))

    # Learning curves: held-out success during training, mean over seeds, per condition.
    learned = [m for m in study.methods if any(table.get((c, m)) and table[(c, m)].curves and
                                               table[(c, m)].curves[0] for c, _, _ in study.conditions)]
    if learned:
        n = len(study.conditions)
        fig, axes = plt.subplots(1, n, figsize=(max(4.2 * n, 7.0), 3.4), squeeze=False, sharey=True)
        for ax, (label, _, _) in zip(axes[0], study.conditions):
            for m in learned:
                e = table.get((label, m))
                if e is None or not e.curves or not e.curves[0]:
                    continue
                steps = sorted({p["agent_steps"] for curve in e.curves for p in curve})
                curves = [[p for p in curve if p.get("eval_success") is not None] for curve in e.curves]
                curves = [c for c in curves if c]
                if not curves:
                    continue
                for curve in curves:
                    xs = [p["agent_steps"] for p in curve]
                    ax.plot(xs, [p["eval_success"] for p in curve], color=styles[m].color, alpha=0.25, lw=0.8)
                grid_x = np.linspace(min(steps), max(steps), 30)
                ys = np.mean([np.interp(grid_x, [p["agent_steps"] for p in c], [p["eval_success"] for p in c])
                              for c in curves], axis=0)
                ax.plot(grid_x, ys, **styles[m].line(), marker=styles[m].marker, markevery=6, markersize=4,
                        label=paper_name(m, study))
            for m in study.methods:  # the rule-based rows of the same condition, as levels to beat
                e = table.get((label, m))
                if e is not None and not e.learned and not math.isnan(e.mean["R_success"]):
                    level = ax.axhline(e.mean["R_success"], **styles[m].line(),
                                       label=f"{paper_name(m, study)} (rule-based)")
                    level.set_gid(f"level {m}")
            ax.set_title(label)
            ax.set_xlabel("agent steps")
            ax.xaxis.set_major_formatter(_steps_label)
            ax.locator_params(axis="x", nbins=6)
            ax.grid(alpha=0.3)
        trips = sorted({p["av_trips"] for e in table.values() for curve in e.curves for p in curve
                        if p.get("av_trips") is not None})
        axes[0][0].set_ylabel(f"held-out R_success [{UNITS['R_success']}]" + (
            f"\n({trips[0]}-{trips[-1]} AV trips per point)" if len(trips) > 1 else
            f"\n({trips[0]} AV trips per point)" if trips else ""))
        _legend_below(fig, axes[0])
        fig.suptitle(f"{study.title}: learning curves (thin: one seed, thick: mean, dashed or dotted: rule-based)",
                     fontsize=10, y=1.04)
        save(fig, "learning_curves", "Learning curves: held-out success during training (thin lines: seeds; "
                                     "dashed or dotted: the rule-based rows' R_success in the table, whose held-out "
                                     "episodes differ from the curve points').")

    # Bars: mean, the 95% interval clipped to the metric's range, and each seed's value as a dot.
    fig, axes = plt.subplots(1, len(METRICS), figsize=(4.0 * len(METRICS), 3.2), squeeze=False)
    width = 0.8 / max(len(study.methods), 1)
    xs = np.arange(len(study.conditions))
    for ax, metric in zip(axes[0], METRICS):
        for i, m in enumerate(study.methods):
            x_bar = xs + (i - (len(study.methods) - 1) / 2) * width
            means, below, above, dots = [], [], [], []
            for x, (label, _, _) in zip(x_bar, study.conditions):
                e = table.get((label, m))
                mu = e.mean[metric] if e else math.nan
                has_ci = e is not None and e.seeds > 1 and not math.isnan(e.low[metric]) and not math.isnan(mu)
                means.append(mu)
                below.append(mu - e.low[metric] if has_ci else 0.0)
                above.append(e.high[metric] - mu if has_ci else 0.0)
                dots += [(x, v) for v in (e.values.get(metric, []) if e else []) if not math.isnan(v)]
            ax.bar(x_bar, means, width, yerr=[below, above], capsize=2, color=styles[m].color,
                   label=paper_name(m, study))
            if dots:
                seeds = ax.scatter([d[0] for d in dots], [d[1] for d in dots], s=12, facecolors="white",
                                   edgecolors="k", linewidths=0.7, zorder=4)
                seeds.set_gid(f"seeds {m}")
        lo_bound, hi_bound = METRIC_RANGE[metric]
        ax.set_ylim(bottom=lo_bound)
        if math.isfinite(hi_bound):
            ax.set_ylim(top=hi_bound * 1.05)
        ax.set_xticks(xs, [label for label, _, _ in study.conditions])
        ax.set_title(HEADERS[metric])
        ax.grid(axis="y", alpha=0.3)
    _legend_below(fig, axes[0])
    fig.suptitle(f"{study.title} (mean, 95% interval over training seeds, dots: seeds)", fontsize=10, y=1.04)
    save(fig, "metrics", "The four metrics per condition: mean, 95% interval over training seeds (clipped to the "
                         "metric's range) and each seed's value (dots).")
    return figs


# -- the document ----------------------------------------------------------------------------
# Text is Markdown inline: `code`, **bold**, *italic*; each writer below turns it into its own markup.
@dataclass(frozen=True)
class Heading:
    text: str
    level: int = 2


@dataclass(frozen=True)
class Para:
    text: str


@dataclass(frozen=True)
class Table:
    header: Sequence[str]
    rows: Sequence[Sequence[str]]
    caption: str = ""
    """set for the tables of results, which also go to the LaTeX file"""


@dataclass(frozen=True)
class Figure:
    caption: str
    path: str


@dataclass(frozen=True)
class Code:
    text: str
    lang: str = ""


Block = Union[Heading, Para, Table, Figure, Code]
_INLINE = re.compile(r"`([^`]+)`|\*\*(.+?)\*\*|\*(.+?)\*")


def _inline(text: str, code, bold, italic, plain) -> str:
    """``text`` with its inline Markdown replaced by ``code(s)``, ``bold(s)``, ``italic(s)``; the rest
    through ``plain``."""
    out, at = [], 0
    for m in _INLINE.finditer(text):
        out.append(plain(text[at:m.start()]))
        c, b, i = m.groups()
        out.append(code(c) if c is not None else bold(_inline(b, code, bold, italic, plain)) if b is not None
                   else italic(_inline(i, code, bold, italic, plain)))
        at = m.end()
    out.append(plain(text[at:]))
    return "".join(out)


def to_markdown(blocks: Sequence[Block]) -> str:
    lines: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            lines += ["#" * b.level + " " + b.text]
        elif isinstance(b, Para):
            lines += [b.text]
        elif isinstance(b, Table):
            lines += ["| " + " | ".join(b.header) + " |", "|" + "---|" * len(b.header)]
            lines += ["| " + " | ".join(row) + " |" for row in b.rows]
        elif isinstance(b, Figure):
            lines += [f"![{b.caption}]({b.path})", "", f"*{b.caption}* (PDF beside it.)"]
        else:
            lines += [f"```{b.lang}", b.text, "```"]
        lines.append("")
    return "\n".join(lines)


def _html_inline(text: str) -> str:
    return _inline(text, lambda c: f"<code>{html.escape(c)}</code>", lambda t: f"<b>{t}</b>",
                   lambda t: f"<i>{t}</i>", html.escape)


HTML_STYLE = ("body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
              "table{border-collapse:collapse;margin:1em 0;font-size:0.9em}"
              "th,td{border:1px solid #ccc;padding:4px 8px;text-align:right}th{background:#f3f3f3}"
              "td:first-child,th:first-child{text-align:left}img{max-width:100%}pre{background:#f7f7f7;padding:1em}")


def to_html(blocks: Sequence[Block], title: str) -> str:
    body = []
    for b in blocks:
        if isinstance(b, Heading):
            body.append(f"<h{b.level}>{_html_inline(b.text)}</h{b.level}>")
        elif isinstance(b, Para):
            body.append(f"<p>{_html_inline(b.text)}</p>")
        elif isinstance(b, Table):
            head = "".join(f"<th>{_html_inline(h)}</th>" for h in b.header)
            rows = "".join("<tr>" + "".join(f"<td>{_html_inline(c)}</td>" for c in row) + "</tr>" for row in b.rows)
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif isinstance(b, Figure):
            body.append(f"<figure><img src='{html.escape(b.path)}' alt='{html.escape(b.caption)}'>"
                        f"<figcaption>{html.escape(b.caption)}</figcaption></figure>")
        else:
            body.append(f"<pre>{html.escape(b.text)}</pre>")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{HTML_STYLE}</style></head><body>{''.join(body)}</body></html>")


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
                  "±": r"$\pm$", "↑": r"$\uparrow$", "↓": r"$\downarrow$", "²": r"$^2$", "–": "--", "≥": r"$\geq$",
                  "ε": r"$\varepsilon$", "×": r"$\times$", "†": r"$^\dagger$", "Δ": r"$\Delta$"}


def _latex_inline(text: str) -> str:
    def plain(t: str) -> str:
        return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in t)
    return _inline(text, lambda c: r"\texttt{" + plain(c) + "}", lambda t: r"\textbf{" + t + "}",
                   lambda t: r"\emph{" + t + "}", plain)


def to_latex(tables: Sequence[Table]) -> str:
    """The tables as LaTeX (booktabs): headers ``group: name`` (``2-Lane: V_avg``) become a row of
    groups over a row of names."""
    parts = ["% uamp report: \\usepackage{booktabs}; one table environment per table", ""]
    for t in tables:
        split = [h.split(": ", 1) for h in t.header[1:]]
        grouped = all(len(p) == 2 for p in split)
        lines = [r"\begin{table}[ht]", r"\centering", r"\small", r"\begin{tabular}{l" + "r" * (len(t.header) - 1) + "}",
                 r"\toprule"]
        if grouped:
            groups: list[tuple[str, int]] = []
            for g, _ in split:
                if groups and groups[-1][0] == g:
                    groups[-1] = (g, groups[-1][1] + 1)
                else:
                    groups.append((g, 1))
            lines.append(" & ".join([""] + [rf"\multicolumn{{{n}}}{{c}}{{{_latex_inline(g)}}}" for g, n in groups])
                         + r" \\")
            col, rules = 2, []
            for _, n in groups:
                rules.append(rf"\cmidrule(lr){{{col}-{col + n - 1}}}")
                col += n
            lines.append(" ".join(rules))
            names = [t.header[0]] + [name for _, name in split]
        else:
            names = list(t.header)
        lines.append(" & ".join(_latex_inline(h) for h in names) + r" \\")
        lines.append(r"\midrule")
        lines += [" & ".join(_latex_inline(c) for c in row) + r" \\" for row in t.rows]
        lines += [r"\bottomrule", r"\end{tabular}", rf"\caption{{{_latex_inline(t.caption)}}}", r"\end{table}", ""]
        parts += lines
    return "\n".join(parts)


CURVE_FRACTIONS = (0.25, 0.5, 1.0)
"""where along its curve the budget table reads a seed's held-out success: a quarter, half, the end"""


def success_along(e: Entry) -> list[float] | None:
    """Mean over seeds of the held-out success at each of :data:`CURVE_FRACTIONS` of a seed's
    curve (the point nearest that share of its last point's agent steps, the earlier on a tie):
    how fast a row learned, beside where it ended. None without a curve point."""
    means = []
    for fraction in CURVE_FRACTIONS:
        ys = []
        for curve in e.curves:
            points = [p for p in curve if p.get("eval_success") is not None]
            if points:
                target = fraction * points[-1]["agent_steps"]
                ys.append(min(points, key=lambda p: abs(p["agent_steps"] - target))["eval_success"])
        if not ys:
            return None
        means.append(float(np.mean(ys)))
    return means


def _flattened_verdict(e: Entry) -> str:
    """The budget table's curve column: yes, no or k/n seeds, naming each seed whose curve had
    not flattened with the two means compared (before → last)."""
    flat = [f for f in e.flattened if f is not None]
    if not flat:
        return "too few points"
    if all(flat):
        return "yes"
    not_flat = []
    for seed, f, curve in sorted(zip(e.seed_ids, e.flattened, e.curves), key=lambda t: t[0]):
        if f is False and (means := flattening_means(curve)) is not None:
            not_flat.append(f"s{seed} {means[0]:.2f} → {means[1]:.2f}")
    head = "no" if not any(flat) else f"{sum(flat)}/{len(flat)} seeds"
    return f"{head} (not: {', '.join(not_flat)})" if not_flat else head


NOT_RECORDED = "not recorded"
"""a version a cell's result does not hold (a test store's, or one written before it was recorded)"""


def cell_provenance(study: Study, profile: Profile, results: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Every finished cell of ``study`` (``results``, its cells' ``result.json``), in the order of the study's
    conditions, rows and seeds: its condition, row, training seed and key, the settings it ran with
    (:meth:`Cell.record`), whether it learned, the agent steps it trained (None for a rule-based cell) and the
    versions and git revision it recorded."""
    cells = {c.key(): c for c in study.cells(profile)}
    order = {(label, row): i for i, (label, row) in enumerate(
        (label, row) for label, _, _ in study.conditions for row in study.methods)}
    out = []
    for r in results:
        c = cells[r["key"]]
        out.append({"condition": study.condition_of(c), "row": study.row_of(c, profile), "seed": c.seed,
                    "key": r["key"], "cell": r["cell"], "learned": c.learned,
                    "agent_steps": (r.get("train") or {}).get("agent_steps") if c.learned else None,
                    "versions": dict(r.get("versions") or {})})
    return sorted(out, key=lambda p: (order[(p["condition"], p["row"])], p["seed"]))


def _either(values: Iterable[Any]) -> str:
    """The distinct ``values`` in order, joined by "or": one value, or each of the cells' values."""
    return " or ".join(str(v) for v in sorted(set(values)))


def _counts(values: Sequence[Any]) -> dict[str, int]:
    """How many of ``values`` are each value (as JSON text, a string as itself), the most frequent first."""
    counts = Counter(v if isinstance(v, str) else json.dumps(v, sort_keys=True) for v in values)
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def provenance_range(cells: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The range of :func:`cell_provenance` over a study's cells, each value with the number of cells that
    have it: git revisions, package versions, the learned cells' budgets and trained agent steps, and the
    settings the cells recorded (a rule-based cell records no training: steps, episodes per iteration 0)."""
    learned = [p for p in cells if p["learned"]]
    packages = dict.fromkeys(k for p in cells for k in p["versions"] if k != "git")  # in the order recorded
    trained = [int(p["agent_steps"]) for p in learned if p["agent_steps"] is not None]
    fields = [k for k in (cells[0]["cell"] if cells else {}) if k not in ("method", "seed", "steps")]
    return {"cells": len(cells),
            "git": _counts([p["versions"].get("git", NOT_RECORDED) for p in cells]),
            "versions": {k: _counts([p["versions"].get(k, NOT_RECORDED) for p in cells]) for k in packages},
            "budget_steps": _counts([p["cell"]["steps"] for p in learned]),
            "trained_agent_steps": [min(trained), max(trained)] if trained else None,
            "rule_based_cells": len(cells) - len(learned),
            "settings": {k: _counts([p["cell"].get(k) for p in cells]) for k in fields}}


def write_report(study: Study, store: Path, out: Path, *, profile: Profile | str, command: str = "",
                 report_command: str = "") -> dict[str, Any]:
    """Write report.md, report.html, report.tex, figures and table.json; returns the table as data."""
    profile_name = _profile(study, profile).name
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = collect(study, store, profile)
    expected = {(label, m) for label, _, _ in study.conditions for m in study.methods}
    missing = sorted(expected - set(table))
    seeds_wanted: dict[tuple[str, str], set[int]] = {}
    for c in study.cells(_profile(study, profile)):
        seeds_wanted.setdefault((study.condition_of(c), study.row_of(c, _profile(study, profile))), set()).add(c.seed)
    missing_seeds = sorted((group, sorted(wanted - set(table[group].seed_ids)))
                           for group, wanted in seeds_wanted.items()
                           if group in table and wanted - set(table[group].seed_ids))
    header, rows = _rows(study, table)
    figures = _figures(study, table, out) if table else []
    results = [r for r in load_results(store) if r["key"] in {c.key() for c in study.cells(_profile(study, profile))}]
    budget_rows = []
    for (label, method), e in sorted(table.items()):
        if e.budget:
            verdict = _flattened_verdict(e)
            along = success_along(e)
            budget_rows.append([label, paper_name(method, study), f"{e.budget:,}", str(e.seeds),
                                " / ".join(f"{y:.2f}" for y in along) if along else "–", verdict,
                                f"{e.collisions}/{e.av_trips}"])
        else:
            budget_rows.append([label, paper_name(method, study), "rule-based", "–", "–", "–",
                                f"{e.collisions}/{e.av_trips}"])
    budget_header = ["Condition", "Method", "budget [agent steps]", "training seeds",
                     "held-out success at a quarter / half / the end of training (mean over seeds)",
                     f"curve flattened (mean of the last third of the held-out points within {FLAT_TOLERANCE:g} "
                     f"of the third before; at least {FLAT_MIN_POINTS} points)",
                     "collisions / AV trips"]
    paper = _paper_rows(study)
    all_cells = study.cells(_profile(study, profile))
    ranges = ", ".join(f"{m} in [{lo:g}, {hi:g}]" if math.isfinite(hi) else f"{m} ≥ {lo:g}"
                       for m, (lo, hi) in METRIC_RANGE.items() if math.isfinite(lo))
    doc: list[Block] = [
        Heading(study.title, 1),
        Para(f"Study `{study.name}`, profile `{profile_name}`: {len(results)} cells from the store `{store}`."),
        Para(f"Regenerate: `{command or f'uamp grid run {study.name} --profile {profile_name} --store {store}'}` "
             f"then `{report_command or f'uamp report {study.name} --profile {profile_name} --store {store}'}` "
             "(finished cells are "
             "reused, so with this store the report is rebuilt without training)."),
        Para("Each figure is the mean over training seeds of the per-seed value (pooled over "
             f"{_either(c.eval_episodes for c in all_cells)} held-out episodes of traffic seed "
             f"{_either(c.eval_seed for c in all_cells)}, the same "
             "traffic for every method), ± the half-width of the Student-t 95% interval over seeds; where that "
             f"interval reaches past the metric's range ({ranges}) it is clipped and shown as [low, high]. "
             "Rule-based methods have one cell per condition. T_travel counts "
             "decisions of 1 s. Return, not in the paper, is the objective the methods optimise: the mean "
             "undiscounted return per AV trip under the env's own reward (docs/design.md, 'Reward'), an AV "
             "without a decision counting 0; a dash where the cells were stored before the return was "
             "recorded."),
        Table(header, rows, caption=f"{study.title}: mean and 95% interval over training seeds"),
        Para(bold_rule(study)),
    ]
    if missing:
        doc.append(Para(f"Not yet in the store: {', '.join(f'{paper_name(m, study)} / {c}' for c, m in missing)}."))
    if missing_seeds:
        doc.append(Para("Training seeds not yet in the store (those rows are over the seeds they have): "
                        + "; ".join(f"{paper_name(m, study)} / {c}: seed{'s' if len(seeds) > 1 else ''} "
                                    f"{', '.join(map(str, seeds))}" for (c, m), seeds in missing_seeds) + "."))
    if paper is not None:
        doc += [Heading("The paper's numbers"),
                Para("As printed in the paper. Our road, demand and human models are those of docs/design.md "
                     "('Scenario'); the paper does not give its own, so compare orderings, not values."),
                Table(*paper, caption=f"{study.title}: the paper's printed numbers")]
    paired = paired_differences(study, table)
    if paired:
        doc += [Heading(f"Paired differences from {paper_name(PAIRED_BASE, study)}"),
                Para(f"Each method minus {paper_name(PAIRED_BASE, study)} on the same held-out episodes: the mean "
                     "over (training seed, episode) pairs, a learned method's seed s against its seed s and a "
                     "rule-based method against every seed, with a percentile-bootstrap 95% interval over the "
                     f"pairs ({BOOTSTRAP_RESAMPLES:,} resamples). Each episode counts once, whatever its trips, so "
                     "a difference need not equal the difference of the pooled figures above. † marks an interval "
                     "that excludes 0. The bootstrap treats the seeds' episodes as exchangeable: with few seeds it "
                     "understates the spread between training runs, which the seed intervals above show. These "
                     "pooled (seed, episode) intervals are secondary: the run-level statistics below take the "
                     "training run as the unit."),
                Table(*_paired_rows(study, paired),
                      caption=f"{study.title}: paired differences from {paper_name(PAIRED_BASE, study)}")]
    run_level, run_data = _run_level(study, table, out)
    doc += run_level
    behaviour_header, behaviour_rows = _behaviour_rows(study, table)
    doc += [Heading("Collision causes and degenerate policies"),
            Para("Every collided trip has one cause (docs/design.md, \"Exits\"): `own-lane-change` (the AV changed "
                 "into the collision lane in the collision interval or the one before), else `cut-in` (the other "
                 "vehicle did), else `rear-end` (the AV ran into the vehicle ahead), else `struck-from-behind`. "
                 f"A learned cell is degenerate when its greedy actions match those of a reference policy (keep, "
                 f"max-speed, safe-follow) in {DEGENERATE_SHARE:.0%} or more of its decisions on the same traffic; "
                 "rule-based methods are never flagged. Counts are summed over seeds; \"not recorded\": the cell was "
                 "stored before causes and flags were."),
            Table(behaviour_header, behaviour_rows)]
    gap_rows = _gap_rows(study, table)
    if gap_rows is not None:
        doc += [Heading("Where the robustness gap sits"),
                Para("For every cell that trains with UCVL, over the last half of its training iterations "
                     "(docs/design.md, 'Calibrated targets'): the robustness gap (nominal minus robust expected "
                     "value of the counterfactual successors) relative to the value, the sum of the gaps over the sum "
                     "of |V|, on the steps whose time-to-collision with the leader is under 5 s and on the others, "
                     "pooled over the iterations; and the ROC AUC "
                     "of the gap as a score for a collision of the AV within its next 3 decisions, each iteration's "
                     "weighted by its steps before a crash. Mean over seeds [95% t-interval]."),
                Table(*gap_rows)]
    compute = _compute_by_row(study, _profile(study, profile), all_cells, results)
    doc += [Heading("Budgets and learning curves"), Table(budget_header, budget_rows),
            Para(f"Compute of the {len(results)} cells in the store: {sum(compute.values()) / 3600:.2f} h "
                 "(training and final evaluation, as each cell's result records its wall time; by method: "
                 + ", ".join(f"{paper_name(m, study)} {s / 3600:.2f} h" for m, s in compute.items())
                 + "). `uamp grid plan` adds the cells not yet run.")]
    doc += [Figure(caption, path) for caption, path in figures]
    provenance = cell_provenance(study, _profile(study, profile), results)
    doc += [Heading("Provenance"),
            Para(f"Over the {len(results)} cells of the study in the store, each value with the number of cells "
                 "that have it: the git revisions and package versions they ran with, the learned cells' budgets "
                 "[agent steps] and the agent steps they trained, and the settings the cells recorded (a "
                 "rule-based cell records no training: 0 episodes per iteration, no PPO settings). Every cell's "
                 "own is in `table.json` under `provenance.cells`."),
            Code(json.dumps({"profile": profile_name, **provenance_range(provenance)}, indent=2, default=str),
                 "json")]
    write_atomic(out / "report.md", lambda tmp: tmp.write_text(to_markdown(doc)))
    write_atomic(out / "report.html", lambda tmp: tmp.write_text(to_html(doc, study.title)))
    tex = to_latex([b for b in doc if isinstance(b, Table) and b.caption])
    write_atomic(out / "report.tex", lambda tmp: tmp.write_text(tex))
    data = {"study": study.name, "profile": profile_name, "missing": [list(x) for x in missing],
            "missing_seeds": [[c, m, seeds] for (c, m), seeds in missing_seeds],
            "table": {f"{c}|{m}": {"mean": e.mean, "low": e.low, "high": e.high, "seeds": e.seeds,
                                   "per_seed": e.values, "budget": e.budget, "flattened": e.flattened,
                                   "success_along": success_along(e) if e.budget else None,
                                   "collision_causes": e.collision_causes, "degenerate": e.degenerate,
                                   "reference_match": e.reference_match, "action_histogram": e.action_histogram,
                                   "ucvl_gaps": e.ucvl_gaps or None, "return_seeds": e.return_seeds,
                                   "paired_vs": {"base": PAIRED_BASE, **paired[(c, m)]} if (c, m) in paired else None,
                                   "bold": [x for x in TABLE_METRICS if m in best_rows(study, table, c, x)]}
                      for (c, m), e in table.items()},
            "bold": {"compared": [m for m in study.methods if compared(study, m)], "success_margin": SUCCESS_MARGIN,
                     "success_bar": {label: success_bar(study, table, label) for label, _, _ in study.conditions},
                     "success_barred": list(SUCCESS_BARRED)},
            "compute_s": {"total": sum(compute.values()), "by_row": compute}, "run_level": run_data,
            "provenance": {"profile": profile_name, "range": provenance_range(provenance), "cells": provenance}}
    write_json(out / "table.json", data)
    return data


def _run_level(study: Study, table: Mapping[tuple[str, str], Entry], out: Path) -> tuple[list[Block], dict[str, Any]]:
    """The report's run-level statistics (:mod:`uamp.stats`): its blocks and its part of table.json."""
    labels, names = [label for label, _, _ in study.conditions], {m: paper_name(m, study) for m in study.methods}
    by_entry = stats.study_stats(labels, study.methods, table, TABLE_METRICS)
    improvements = stats.study_improvements(labels, study.methods, table, stats.IMPROVEMENT_METRIC,
                                            HIGHER_IS_BETTER[stats.IMPROVEMENT_METRIC])
    aggregate = stats.study_aggregate(labels, study.methods, table, stats.PROFILE_METRIC)
    figure = stats.profile_figure(labels, study.methods, table, out / "figures", names) if by_entry else None
    data = {"resamples": stats.RUN_RESAMPLES, "seed": stats.RUN_SEED, "confidence": stats.CONFIDENCE,
            "entries": {f"{c}|{m}": s for (c, m), s in by_entry.items()},
            "improvement": {"metric": stats.IMPROVEMENT_METRIC,
                            "pairs": {f"{c}|{x}|{y}": d for (c, x, y), d in improvements.items()}},
            "all_conditions": {"metric": stats.PROFILE_METRIC, "by_method": aggregate},
            "performance_profiles": f"figures/{figure}" if figure else None}
    if not by_entry:
        return [], data
    blocks: list[Block] = [
        Heading("Run-level statistics"),
        Para("The training run as the unit (docs/design.md, 'Confidence intervals and seeds'): each seed's cell "
             "value is one score, and the 95% intervals come from rliable's stratified bootstrap over the runs "
             f"of each condition (percentile, {stats.RUN_RESAMPLES:,} resamples, seed {stats.RUN_SEED}). IQM is the "
             "interquartile mean, the mean of the middle half of the runs (with fewer than 4 runs it is the "
             "mean). A rule-based method has no training run: its units are its held-out episodes (each "
             "episode's value, an episode's R_success the share of its trips), so its intervals resample "
             "episodes only and it is labelled `episodes`. With 3 runs an interval spans at most the runs' "
             "range."),
        Table(*stats.stats_rows(labels, study.methods, by_entry, TABLE_METRICS, names, HEADERS, FORMATS))]
    if aggregate:
        blocks += [Para(f"{stats.PROFILE_METRIC} over all conditions, each condition one of rliable's tasks: the "
                        "score matrix is training runs × conditions, the mean is the mean of the conditions' means, "
                        "the IQM is over all its runs, and the stratified bootstrap resamples each condition's runs "
                        "on its own. Learned methods with as many runs in every condition."),
                   Table(*stats.aggregate_rows(aggregate, names, HEADERS[stats.PROFILE_METRIC],
                                               FORMATS[stats.PROFILE_METRIC]))]
    if improvements:
        blocks += [Para(f"Probability of improvement on {stats.IMPROVEMENT_METRIC}: the chance that a training run "
                        "of X has a higher value than one of Y, ties counting half (rliable's "
                        "`probability_of_improvement`, the Mann-Whitney U over the runs' pairs), with the 95% "
                        "interval of rliable's independent stratified bootstrap of the two sets of runs; every "
                        "pair of learned methods per condition (P of Y over X is 1 − P). 0.5 is no difference."),
                   Table(*stats.improvement_rows(improvements, names, HEADERS[stats.IMPROVEMENT_METRIC]))]
    if figure:
        blocks.append(Figure(f"Performance profiles: the share of runs (a rule-based method: of episodes) whose "
                             f"{stats.PROFILE_METRIC} exceeds τ, with 95% stratified-bootstrap bands",
                             f"figures/{figure}"))
    return blocks, data


def _compute_by_row(study: Study, profile: Profile, cells: Sequence[Cell],
                    results: list[dict[str, Any]]) -> dict[str, float]:
    """Wall time [s] of the finished ones of the study's ``cells`` by row, in the study's row order
    (:func:`uamp.experiments.compute.cell_compute_s`); a variant is a row of its own."""
    row_of = {c.key(): study.row_of(c, profile) for c in cells}
    spent: dict[str, float] = {}
    for r in results:
        row = row_of[r["key"]]
        spent[row] = spent.get(row, 0.0) + cell_compute_s(r)
    return {row: spent[row] for row in study.methods if row in spent}


def _profile(study: Study, p: Profile | str) -> Profile:
    return p if isinstance(p, Profile) else study.profile(p)
