"""Run-level statistics of a study with rliable: the training run, not the (seed, episode) pair, as the unit.

The pooled intervals of the reports (:func:`uamp.metrics.paired_bootstrap_ci95`) resample (training seed,
held-out episode) pairs as if they were independent, which understates the spread between training runs.
Here, for a learned method, each training run (seed) gives one score per metric, its cell's value pooled
over its held-out episodes, and the intervals come from rliable's stratified bootstrap over runs
(``rliable.library.get_interval_estimates``, percentile, :data:`RUN_RESAMPLES` resamples, 95%), one study
condition at a time (tasks = 1; the metrics are the columns of one score matrix, each column resampled
over the runs on its own, which is what rliable's stratified bootstrap does per task, so each metric's
interval is the one a call of its own would give):

* the mean and the interquartile mean (IQM, rliable's 25 % trimmed mean) with their 95 % intervals;
* the probability of improvement P(X > Y) + ½ P(X = Y) of a run of X over a run of Y
  (``rliable.metrics.probability_of_improvement``), with its interval from rliable's independent
  stratified bootstrap of the two sets of runs, for every pair of learned methods of a condition;
* performance profiles (``rliable.library.create_performance_profile``, drawn with
  ``rliable.plot_utils.plot_performance_profiles``): the share of runs whose R_success exceeds τ.

A rule-based method has no training run: its one cell per condition has no spread but the traffic's. Its
"runs" here are its held-out episodes (each episode's metrics), so its intervals resample episodes only
and every table and figure labels it ``episodes``. An episode's R_success is the share of that episode's
trips, so its mean over episodes weights episodes, not trips, and need not equal the pooled figure.

Deterministic: rliable and arch draw from numpy's global generator, so each bootstrap seeds it with
:data:`RUN_SEED` and puts the caller's state back afterwards.

A pure helper (layer 0 of docs/design.md, "Package layout"): it reads table entries by their attributes
``learned``, ``values`` and ``episodes`` (those of :class:`uamp.report.Entry`) and imports nothing of the
rest of uamp but :mod:`uamp.atomic` and :mod:`uamp.figstyle` (a method's colour and line style). rliable
(with arch, statsmodels, seaborn and pandas) takes seconds to import, and matplotlib is heavy: both are
imported inside the functions that use them.
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from uamp.atomic import write_atomic
from uamp.figstyle import MethodStyle, method_style

RUN_RESAMPLES = 2000
"""bootstrap resamples of every run-level interval (and of the performance profiles' bands)"""
RUN_SEED = 0
"""the seed of numpy's global generator for each run-level bootstrap"""
CONFIDENCE = 0.95
PROFILE_METRIC = "R_success"
PROFILE_TAUS = np.linspace(0.0, 1.0, 21)
"""the thresholds τ of the performance profiles, on R_success (a share)"""
IMPROVEMENT_METRIC = "R_success"
"""the metric of the probability-of-improvement table"""

RUN = "runs"
EPISODE = "episodes"
"""the unit of a method's scores: training runs (learned) or held-out episodes (rule-based)"""


@contextlib.contextmanager
def seeded(seed: int = RUN_SEED) -> Iterator[None]:
    """numpy's global generator seeded with ``seed`` inside, as it was outside."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def interval_estimates(scores: np.ndarray, *, resamples: int = RUN_RESAMPLES, seed: int = RUN_SEED
                       ) -> dict[str, np.ndarray]:
    """Mean and IQM of each column of ``scores`` (runs × columns, no nan) over its runs, with rliable's
    stratified-bootstrap percentile 95 % intervals: ``mean``, ``mean_low``, ``mean_high``, ``iqm``,
    ``iqm_low``, ``iqm_high``, one value per column. One run gives its value and no interval (nan)."""
    from rliable import library, metrics  # seconds to import (arch, statsmodels, pandas): only when used

    scores = np.asarray(scores, dtype=float)
    if scores.ndim != 2 or scores.shape[0] == 0:
        raise ValueError(f"scores must be runs x columns with at least one run, got shape {scores.shape}")
    cols = scores.shape[1]

    def aggregate(s: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_mean(s[:, [j]]) for j in range(cols)]
                        + [metrics.aggregate_iqm(s[:, [j]]) for j in range(cols)])

    point = aggregate(scores)
    if scores.shape[0] < 2:
        low = high = np.full(2 * cols, math.nan)
    else:
        with seeded(seed):
            _, ci = library.get_interval_estimates({"s": scores}, aggregate, reps=resamples,
                                                   confidence_interval_size=CONFIDENCE)
        low, high = ci["s"][0], ci["s"][1]
    return {"mean": point[:cols], "mean_low": low[:cols], "mean_high": high[:cols],
            "iqm": point[cols:], "iqm_low": low[cols:], "iqm_high": high[cols:]}


def probability_of_improvement(x: np.ndarray, y: np.ndarray, *, resamples: int = RUN_RESAMPLES,
                               seed: int = RUN_SEED) -> tuple[float, float, float]:
    """P(X > Y) + ½ P(X = Y) of a run of X over a run of Y (each runs × tasks, the mean over tasks), with
    the 95 % interval of rliable's independent stratified bootstrap of the two sets of runs; (p, low,
    high), no interval (nan) when either has one run."""
    from rliable import library, metrics  # seconds to import: only when used

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    p = float(metrics.probability_of_improvement(x, y))
    if x.shape[0] < 2 or y.shape[0] < 2:
        return p, math.nan, math.nan
    with seeded(seed):
        _, ci = library.get_interval_estimates(
            {"xy": [x, y]}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
            reps=resamples, confidence_interval_size=CONFIDENCE)
    return p, float(ci["xy"][0][0]), float(ci["xy"][1][0])


def unit_scores(entry: Any, metrics: Sequence[str]) -> tuple[str, np.ndarray]:
    """(unit, scores units × metrics) of a table entry: a learned method's training runs (each seed's
    cell value, ``entry.values``) or a rule-based method's held-out episodes (``entry.episodes``, a metric
    the episodes do not record is nan)."""
    if entry.learned:
        runs = len(next(iter(entry.values.values()), []))
        return RUN, np.array([[entry.values.get(m, [math.nan] * runs)[i] for m in metrics]
                              for i in range(runs)], dtype=float).reshape(runs, len(metrics))
    episodes = [ep for seed in sorted(entry.episodes) for _, ep in sorted(entry.episodes[seed].items())]
    return EPISODE, np.array([[ep.get(m, math.nan) for m in metrics] for ep in episodes],
                             dtype=float).reshape(len(episodes), len(metrics))


def entry_stats(entry: Any, metrics: Sequence[str], *, resamples: int = RUN_RESAMPLES, seed: int = RUN_SEED
                ) -> dict[str, Any]:
    """``{"unit": ..., metric: {"n", "mean", "mean_low", "mean_high", "iqm", "iqm_low", "iqm_high"}}`` of
    one entry over its units; a unit without a value of a metric (T_travel with no trip arrived) is left
    out of that metric, and a metric without any value is nan with n = 0. Metrics with the same units
    share one bootstrap."""
    unit, scores = unit_scores(entry, metrics)
    out: dict[str, Any] = {"unit": unit}
    groups: dict[bytes, list[int]] = {}
    for j in range(len(metrics)):
        groups.setdefault((~np.isnan(scores[:, j])).tobytes(), []).append(j)
    for mask_bytes, cols in groups.items():
        mask = np.frombuffer(mask_bytes, dtype=bool)
        n = int(mask.sum())
        if n == 0:
            est = {k: np.full(len(cols), math.nan) for k in ("mean", "mean_low", "mean_high", "iqm", "iqm_low",
                                                               "iqm_high")}
        else:
            est = interval_estimates(scores[mask][:, cols], resamples=resamples, seed=seed)
        for i, j in enumerate(cols):
            out[metrics[j]] = {"n": n, **{k: float(v[i]) for k, v in est.items()}}
    return out


def study_stats(conditions: Sequence[str], methods: Sequence[str], table: Mapping[tuple[str, str], Any],
                metrics: Sequence[str], *, resamples: int = RUN_RESAMPLES, seed: int = RUN_SEED
                ) -> dict[tuple[str, str], dict[str, Any]]:
    """(condition, method) -> :func:`entry_stats`, for the entries of ``table`` that have units."""
    out = {}
    for label in conditions:
        for method in methods:
            e = table.get((label, method))
            if e is not None and unit_scores(e, metrics)[1].shape[0]:
                out[(label, method)] = entry_stats(e, metrics, resamples=resamples, seed=seed)
    return out


def study_aggregate(conditions: Sequence[str], methods: Sequence[str], table: Mapping[tuple[str, str], Any],
                    metric: str = PROFILE_METRIC, *, resamples: int = RUN_RESAMPLES, seed: int = RUN_SEED
                    ) -> dict[str, dict[str, Any]]:
    """method -> ``{"runs", "tasks", "mean", "mean_low", "mean_high", "iqm", "iqm_low", "iqm_high"}`` of
    ``metric`` over the study's conditions as rliable's tasks: the score matrix is runs × conditions, the
    mean is the mean of the conditions' means and the IQM is over all its runs, and the stratified
    bootstrap resamples each condition's runs on its own. For each learned method with a value in every
    run of every condition and as many runs in each (rliable's matrix is rectangular); only with two or
    more conditions."""
    from rliable import library, metrics  # seconds to import: only when used

    out: dict[str, dict[str, Any]] = {}
    if len(conditions) < 2:
        return out
    for method in methods:
        entries = [table.get((label, method)) for label in conditions]
        if any(e is None or not e.learned for e in entries):
            continue
        columns = [unit_scores(e, [metric])[1][:, 0] for e in entries]
        if len({len(c) for c in columns}) != 1 or not len(columns[0]) or any(np.isnan(c).any() for c in columns):
            continue
        scores = np.stack(columns, axis=1)
        point = [metrics.aggregate_mean(scores), metrics.aggregate_iqm(scores)]
        if scores.shape[0] < 2:
            low = high = [math.nan, math.nan]
        else:
            with seeded(seed):
                _, ci = library.get_interval_estimates(
                    {"s": scores}, lambda x: np.array([metrics.aggregate_mean(x), metrics.aggregate_iqm(x)]),
                    reps=resamples, confidence_interval_size=CONFIDENCE)
            low, high = ci["s"][0], ci["s"][1]
        out[method] = {"runs": int(scores.shape[0]), "tasks": int(scores.shape[1]),
                       "mean": float(point[0]), "mean_low": float(low[0]), "mean_high": float(high[0]),
                       "iqm": float(point[1]), "iqm_low": float(low[1]), "iqm_high": float(high[1])}
    return out


def study_improvements(conditions: Sequence[str], methods: Sequence[str], table: Mapping[tuple[str, str], Any],
                       metric: str = IMPROVEMENT_METRIC, higher_is_better: bool = True, *,
                       resamples: int = RUN_RESAMPLES, seed: int = RUN_SEED
                       ) -> dict[tuple[str, str, str], dict[str, float]]:
    """(condition, X, Y) -> ``{"p", "low", "high", "runs_x", "runs_y"}``: the probability that a training
    run of X does better than one of Y on ``metric``, for every pair of learned methods of a condition (X
    before Y in ``methods``' order; P(Y over X) is 1 − P(X over Y)). Runs without a value are left out."""
    sign = 1.0 if higher_is_better else -1.0
    out = {}
    for label in conditions:
        runs = {}
        for method in methods:
            e = table.get((label, method))
            if e is not None and e.learned:
                _, s = unit_scores(e, [metric])
                s = s[~np.isnan(s[:, 0])]
                if s.shape[0]:
                    runs[method] = sign * s
        names = [m for m in methods if m in runs]
        for i, x in enumerate(names):
            for y in names[i + 1:]:
                p, low, high = probability_of_improvement(runs[x], runs[y], resamples=resamples, seed=seed)
                out[(label, x, y)] = {"p": p, "low": low, "high": high, "runs_x": int(runs[x].shape[0]),
                                      "runs_y": int(runs[y].shape[0])}
    return out


# -- tests of claims: bootstrap distributions over runs, p-values, Holm's step-down -------------------------------
def bootstrap_distribution(statistic: Any, *units: np.ndarray, independent: bool = False,
                           resamples: int = RUN_RESAMPLES, seed: int = RUN_SEED) -> np.ndarray:
    """``statistic(*units)`` over ``resamples`` of rliable's stratified bootstrap of the units (one task).
    Paired (the default): every resample draws one set of unit indices for all of ``units`` (equal lengths),
    so unit i of each stays together, as a training run's seed pairs A's run with B's. ``independent``: each
    of ``units`` (of any lengths) is resampled apart (rliable's independent bootstrap), as two conditions'
    runs are different traffic."""
    from rliable import library  # seconds to import: only when used

    cols = [np.asarray(u, dtype=float).reshape(-1, 1) for u in units]
    kind = library.StratifiedIndependentBootstrap if independent else library.StratifiedBootstrap
    with seeded(seed):
        dist = kind(*cols).apply(lambda *xs: np.array([statistic(*(x[:, 0] for x in xs))]), reps=resamples)
    return np.asarray(dist, dtype=float).ravel()


def percentile_interval(dist: np.ndarray) -> tuple[float, float]:
    """The percentile 95 % interval of a bootstrap distribution."""
    low, high = np.percentile(dist, [100 * (1 - CONFIDENCE) / 2, 100 * (1 + CONFIDENCE) / 2])
    return float(low), float(high)


def tail(dist: np.ndarray, below: float | None = None, above: float | None = None) -> float:
    """The bootstrap's one-sided p-value (count + 1) / (resamples + 1) of the resamples at or below ``below``
    (or at or above ``above``): never 0, as a finite bootstrap cannot rule a tail out."""
    hits = np.sum(dist <= below) if below is not None else np.sum(dist >= above)
    return float((hits + 1) / (len(dist) + 1))


def boundary_test(dist: np.ndarray, boundary: float) -> tuple[float, int]:
    """(p, side) of the two-sided test of the statistic against ``boundary``: p = 2 x the smaller tail (at most
    1), side +1 when the distribution lies above the boundary (its lower tail is the smaller), -1 below."""
    low, high = tail(dist, below=boundary), tail(dist, above=boundary)
    return min(1.0, 2 * min(low, high)), (1 if low < high else -1)


def band_test(dist: np.ndarray, low: float, high: float) -> tuple[float, bool]:
    """(p, inside) of the equivalence test of the statistic against the band [low, high]: inside, p = 2 x the
    larger of the tails outside the band (both one-sided tests of TOST at 2.5 %); outside, p = 2 x the smaller of
    the tails towards the band (the statistic clearly above ``high`` or below ``low``); the smaller p of the two."""
    p_in = min(1.0, 2 * max(tail(dist, below=low), tail(dist, above=high)))
    p_out = min(1.0, 2 * min(tail(dist, below=high), tail(dist, above=low)))
    return (p_in, True) if p_in <= p_out else (p_out, False)


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm–Bonferroni's step-down adjusted p-values of a family (statsmodels' ``multipletests``), in its order."""
    from statsmodels.stats.multitest import multipletests  # a second to import: only when used

    p = np.asarray(pvalues, dtype=float)
    return multipletests(p, alpha=1 - CONFIDENCE, method="holm")[1] if len(p) else p


# -- the report's tables and figure ------------------------------------------------------------------------------
def _interval(fmt: str, value: float, low: float, high: float) -> str:
    if math.isnan(value):
        return "–"
    text = fmt.format(value)
    return text + f" [{fmt.format(low)}, {fmt.format(high)}]" if not (math.isnan(low) or math.isnan(high)) else text


def stats_rows(conditions: Sequence[str], methods: Sequence[str], stats: Mapping[tuple[str, str], Mapping[str, Any]],
               metrics: Sequence[str], names: Mapping[str, str], headers: Mapping[str, str],
               formats: Mapping[str, str]) -> tuple[list[str], list[list[str]]]:
    """The report's run-level table: per condition and method, the unit and its count, then per metric
    the mean [95 % CI] and the IQM [95 % CI]."""
    header = ["Condition", "Method", "unit (n)"] + [f"{kind} {headers[m]}" for m in metrics for kind in ("mean", "IQM")]
    rows = []
    for label in conditions:
        for method in methods:
            s = stats.get((label, method))
            if s is None:
                continue
            n = max(s[m]["n"] for m in metrics)
            row = [label, names.get(method, method), f"{'training runs' if s['unit'] == RUN else 'episodes'} ({n})"]
            for m in metrics:
                d = s[m]
                row += [_interval(formats[m], d["mean"], d["mean_low"], d["mean_high"]),
                        _interval(formats[m], d["iqm"], d["iqm_low"], d["iqm_high"])]
            rows.append(row)
    return header, rows


def aggregate_rows(aggregate: Mapping[str, Mapping[str, Any]], names: Mapping[str, str], header_metric: str,
                   fmt: str) -> tuple[list[str], list[list[str]]]:
    """The report's table over all conditions: per learned method, runs × conditions, mean and IQM [CI]."""
    header = ["Conditions", "Method", "training runs × conditions", f"mean {header_metric}", f"IQM {header_metric}"]
    rows = [["all", names.get(m, m), f"{d['runs']} × {d['tasks']}", _interval(fmt, d["mean"], d["mean_low"], d["mean_high"]),
             _interval(fmt, d["iqm"], d["iqm_low"], d["iqm_high"])] for m, d in aggregate.items()]
    return header, rows


def improvement_rows(improvements: Mapping[tuple[str, str, str], Mapping[str, float]], names: Mapping[str, str],
                     header_metric: str) -> tuple[list[str], list[list[str]]]:
    """The report's probability-of-improvement table: per condition and pair, P [95 % CI] and the runs."""
    header = ["Condition", "X", "Y", f"P(X better than Y) on {header_metric}", "runs of X / Y"]
    rows = [[label, names.get(x, x), names.get(y, y), _interval("{:.2f}", d["p"], d["low"], d["high"]),
             f"{d['runs_x']} / {d['runs_y']}"] for (label, x, y), d in improvements.items()]
    return header, rows


def profile_figure(conditions: Sequence[str], methods: Sequence[str], table: Mapping[tuple[str, str], Any],
                   fig_dir: Path, names: Mapping[str, str], *, name: str = "performance_profiles",
                   metric: str = PROFILE_METRIC, taus: np.ndarray = PROFILE_TAUS, resamples: int = RUN_RESAMPLES,
                   seed: int = RUN_SEED) -> str | None:
    """Performance profiles of ``metric``, one panel per condition: the share of a method's runs (a
    rule-based method's episodes, labelled so) whose value exceeds τ, with rliable's stratified-bootstrap
    95 % band. Written as ``fig_dir/NAME.png`` and ``.pdf`` (no date in the PDF); returns the PNG's name,
    or None when no entry has a unit."""
    scores: dict[str, dict[str, np.ndarray]] = {}
    styles: dict[str, MethodStyle] = {}  # by the method's name, as the report's other figures draw it
    for label in conditions:
        for method in methods:
            e = table.get((label, method))
            if e is None:
                continue
            unit, s = unit_scores(e, [metric])
            s = s[~np.isnan(s[:, 0])]
            if s.shape[0]:
                tag = names.get(method, method) + ("" if unit == RUN else " (episodes)")
                scores.setdefault(label, {})[tag] = s
                styles[tag] = method_style(method)
    if not scores:
        return None
    import matplotlib  # heavy: only when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import library, plot_utils  # seconds to import: only when used

    panels = [c for c in conditions if c in scores]
    fig, axes = plt.subplots(1, len(panels), figsize=(max(4.2 * len(panels), 7.0), 3.4), squeeze=False, sharey=True)
    for ax, label in zip(axes[0], panels):
        with seeded(seed):
            profiles, cis = library.create_performance_profile(scores[label], taus, reps=resamples,
                                                               confidence_interval_size=CONFIDENCE)
        plot_utils.plot_performance_profiles(profiles, taus, performance_profile_cis=cis, ax=ax,
                                             colors={t: st.color for t, st in styles.items()},
                                             linestyles={t: st.linestyle for t, st in styles.items()},
                                             xticks=[0.0, 0.25, 0.5, 0.75, 1.0], xlabel=f"{metric} threshold τ",
                                             ylabel="share of runs > τ" if ax is axes[0][0] else "",
                                             labelsize="small", ticklabelsize="small")
        for line in ax.get_lines():  # rliable draws every line 2 points wide, unmarked, in its order
            st = styles[line.get_label()]
            line.set(linewidth=st.linewidth, zorder=st.zorder, marker=st.marker, markevery=4, markersize=4)
        ax.set_xticks([0.0, 0.25, 0.5, 0.75, 1.0], labels=["0", "0.25", "0.5", "0.75", "1"])
        ax.set_title(label, fontsize=9)
    handles, labels = {}, []
    for ax in axes[0]:
        for h, text in zip(*ax.get_legend_handles_labels()):
            if text not in handles:
                handles[text] = h
                labels.append(text)
    fig.legend([handles[t] for t in labels], labels, loc="upper center", bbox_to_anchor=(0.5, -0.06),
               ncol=min(len(labels), 6), fontsize=8, frameon=False, handlelength=3.5)  # room for dashes
    fig.suptitle(f"Performance profiles of {metric} over training runs (rule-based: episodes), "
                 f"95% stratified-bootstrap bands", fontsize=9)
    fig_dir.mkdir(parents=True, exist_ok=True)
    for ext in ("png", "pdf"):
        write_atomic(fig_dir / f"{name}.{ext}", lambda tmp, ext=ext: fig.savefig(
            tmp, format=ext, dpi=130, bbox_inches="tight", metadata={"CreationDate": None} if ext == "pdf" else None))
    plt.close(fig)
    return f"{name}.png"
