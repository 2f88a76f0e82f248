"""Measuring the paper's claims on a results store, the training run as the unit (docs/design.md, "Claims table").

A claim's statistic is computed over *units*: for a learned method, its training runs (one value per
seed: the seed's cell averaged over its held-out episodes, each episode once); for a rule-based method
alone, its held-out episodes (its seed is traffic, not training). Two methods are paired unit by unit
on the episodes both played (:func:`uamp.report.paired_runs`): a learned method's seed s against the
other's seed s, a rule-based method's one cell against every seed of a learned one, two rule-based
methods episode by episode. The interval is rliable's stratified bootstrap over those units, paired
(:func:`uamp.stats.bootstrap_distribution`); a gap change's two conditions are different traffic and are
resampled apart (its ``independent``).

Each claim is a test with one p-value (:mod:`uamp.stats`):

- *superiority*: the statistic against 0; *non-inferiority* (a tie, a "not lower"): against minus the
  metric's margin, on the worse side (one-sided at 2.5 %: our 95 % interval's worse end beyond it);
- *equivalence* (a level): our 95 % interval inside the paper's value ± the margin, or wholly outside it.

The verdicts (:data:`VERDICTS`): **reproduced** when the test holds on the paper's side and the paper's
value lies in our interval (a claim without a number: its direction is all it says); **direction
confirmed** when it holds but the paper's value lies outside; **refuted** when it fails the other way;
**inconclusive** when p >= 0.05. They are given raw and with Holm-Bonferroni's step-down over the table's
tested claims. For an inconclusive claim the row says how many runs would halve its interval and how
many would settle it at today's effect (:class:`MoreRuns`). The pooled (seed, episode) interval of the
studies' reports stays as a secondary figure (:func:`pooled`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from statistics import NormalDist
from typing import Mapping, Sequence

import numpy as np

from uamp.claims.file import Claim, Margin, check_claim, study_for
from uamp.experiments.grid import load_results
from uamp.experiments.studies import Study
from uamp.metrics import (BOOTSTRAP_RESAMPLES, bootstrap_ci95, paired_bootstrap_ci95, paired_relative_bootstrap_ci95,
                          two_sample_bootstrap_ci95)
from uamp.report import HIGHER_IS_BETTER, PAIRED_SEED, Entry, collect, paired_episodes, paired_runs, paper_name
from uamp.stats import (CONFIDENCE, EPISODE, RUN, band_test, boundary_test, bootstrap_distribution, holm,
                        percentile_interval)

REPRODUCED, DIRECTION, INCONCLUSIVE, REFUTED = "reproduced", "direction confirmed", "inconclusive", "refuted"
NOT_MEASURED, NOT_TESTED = "not measured yet", "not tested"
VERDICTS = (REPRODUCED, DIRECTION, INCONCLUSIVE, REFUTED, NOT_MEASURED, NOT_TESTED)
ALPHA = 1 - CONFIDENCE
"""the level of every test, raw or Holm-adjusted"""
Z = NormalDist().inv_cdf(1 - ALPHA / 2)


@dataclass(frozen=True)
class Pooled:
    """The studies' reports' figure: the statistic over (seed, episode) pairs, percentile 95 % interval."""

    value: float
    low: float
    high: float
    pairs: int


@dataclass(frozen=True)
class Measure:
    """Our value of a claim's statistic over its units, its 95 % interval and its test."""

    value: float
    low: float
    high: float
    unit: str
    """:data:`uamp.stats.RUN` (training runs) or :data:`uamp.stats.EPISODE` (a rule-based method's episodes)"""
    n: tuple[int, ...]
    """the units resampled (a gap change: those of each condition)"""
    p: float
    """the test's p-value (nan: fewer than 2 units, no test)"""
    outcome: str
    """the verdict when p < :data:`ALPHA`: REPRODUCED, DIRECTION or REFUTED"""
    boundary: str
    """what the statistic was tested against: ``0``, ``-0.02``, ``[0.98, 1.02]``"""
    spread: float
    """standard deviation of the statistic's per-unit value (a gap change: both conditions' in quadrature)"""
    distance: float
    """from the value to where the verdict would change (the boundary, or the band's nearer end)"""
    pooled: Pooled | None = None

    @property
    def units_text(self) -> str:
        """``3 runs``, ``20 episodes``, ``3 + 3 runs``."""
        return " + ".join(map(str, self.n)) + (" runs" if self.unit == RUN else " episodes")


@dataclass(frozen=True)
class MoreRuns:
    """What more compute would buy an inconclusive claim, from its measured spread (normal approximation: the
    interval's half-width is z x spread / sqrt(n)); counts of units (per condition for a gap change)."""

    halve: int
    """units that would halve today's interval"""
    decide: int | None
    """units whose interval would exclude the boundary at today's effect at the 5 % level (None: the effect
    sits on it)"""
    decide_family: int | None
    """the same at Bonferroni's level over the table's tested claims, a bound on Holm's"""


@dataclass(frozen=True)
class Row:
    claim: Claim
    verdict: str
    """the raw verdict (each claim's test at 5 %)"""
    measure: Measure | None = None
    paper_inside: bool | None = None
    """whether the paper's value lies in our interval (None: no value to compare)"""
    note: str = ""
    """the missing cells, partial seeds, or why the claim is not tested"""
    holm: str = ""
    """the verdict with Holm-Bonferroni's adjusted p-value (the raw one where no test ran)"""
    p_holm: float = math.nan
    more: MoreRuns | None = None


# -- units -----------------------------------------------------------------------------------------------------
def level_units(e: Entry, metric: str) -> tuple[str, np.ndarray]:
    """(unit, values): a learned method's per-seed means over its episodes, a rule-based one's episodes."""
    if e.learned:
        runs = [[ep[metric] for _, ep in sorted(e.episodes[s].items())] for s in sorted(e.episodes)]
        return RUN, np.array([np.mean([v for v in r if not math.isnan(v)]) for r in runs
                              if any(not math.isnan(v) for v in r)])
    values = [ep[metric] for s in sorted(e.episodes) for _, ep in sorted(e.episodes[s].items())]
    return EPISODE, np.array([v for v in values if not math.isnan(v)])


def paired_units(a: Entry, b: Entry, metric: str) -> tuple[str, np.ndarray, np.ndarray]:
    """(unit, a's values, b's values), unit by unit: per meeting of a learned method's runs (seed s against
    seed s, or a rule-based cell against seed s), the means over the episodes where both have a value; two
    rule-based methods, their episodes. A meeting without such an episode is left out."""
    runs = paired_runs(a, b)
    if not (a.learned or b.learned):
        runs = [[pair] for run in runs for pair in run]
    xs, ys = [], []
    for run in runs:
        ok = [(x[metric], y[metric]) for x, y in run if not (math.isnan(x[metric]) or math.isnan(y[metric]))]
        if ok:
            xs.append(np.mean([x for x, _ in ok]))
            ys.append(np.mean([y for _, y in ok]))
    return (RUN if a.learned or b.learned else EPISODE), np.array(xs), np.array(ys)


# -- the tests -------------------------------------------------------------------------------------------------
def _relative(a: np.ndarray, b: np.ndarray) -> float:
    mb = float(np.mean(b))
    return 100.0 * (float(np.mean(a)) - mb) / mb if mb != 0 else math.nan


def _difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(a) - np.mean(b))


def _sd(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1)) if len(x) > 1 else math.nan


def measure(claim: Claim, table: Mapping[tuple[str, str], Entry], margin: Margin | None = None, *,
            resamples: int = BOOTSTRAP_RESAMPLES, seed: int = PAIRED_SEED) -> Measure | None:
    """Our value of the claim's statistic over its units (the module's docstring), its interval and its test;
    None without an entry of each method or units with a value. ``margin``: the metric's, for a
    non-inferiority or equivalence test."""
    m = claim.metric
    conditions = (claim.condition, claim.to) if claim.kind == "gap_change" else (claim.condition,)
    entries = [[table.get((c, x)) for x in claim.methods] for c in conditions]
    if any(e is None for pair in entries for e in pair):
        return None
    if margin is None and claim.test in ("non_inferiority", "equivalence"):
        raise ValueError(f"claim {claim.id}: its {claim.test} test needs the margin of {m}")
    pooled_ = pooled(claim, table, resamples=resamples, seed=seed)
    if claim.kind == "level":
        unit, a = level_units(entries[0][0], m)
        units, stat, per_unit = (a,), (lambda x: float(np.mean(x))), a
    elif claim.kind == "gap_change":  # A's advantage, A - B on the metric's better side, per unit, per condition
        better = 1.0 if HIGHER_IS_BETTER[m] else -1.0
        got = [paired_units(x, y, m) for x, y in entries]
        unit, advantages = got[0][0], [better * (a - b) for _, a, b in got]
        units, stat = tuple(advantages[::-1]), _difference  # at `to` minus at `condition`
        per_unit = np.array([math.sqrt(sum(_sd(x) ** 2 for x in advantages))])
    else:
        unit, a, b = paired_units(entries[0][0], entries[0][1], m)
        units = (a, b)
        stat = _relative if claim.kind == "relative_change" else _difference
        per_unit = (100.0 * (a - b) / abs(float(np.mean(b))) if claim.kind == "relative_change" and len(b)
                    and np.mean(b) != 0 else a - b)
    if any(len(u) == 0 for u in units):
        return None
    value = stat(*units)
    if math.isnan(value):
        return None
    n = tuple(len(u) for u in units) if claim.kind == "gap_change" else (len(units[0]),)
    spread = float(per_unit[0]) if claim.kind == "gap_change" else _sd(per_unit)
    if min(n) < 2:
        return Measure(value, math.nan, math.nan, unit, n, math.nan, INCONCLUSIVE, "–", spread, math.nan, pooled_)
    dist = bootstrap_distribution(stat, *units, independent=claim.kind == "gap_change", resamples=resamples,
                                  seed=seed)
    dist = dist[np.isfinite(dist)]
    low, high = percentile_interval(dist)
    return _tested(claim, margin, value, low, high, dist, unit, n, spread, pooled_, units)


def _tested(claim: Claim, margin: Margin | None, value: float, low: float, high: float, dist: np.ndarray, unit: str,
            n: tuple[int, ...], spread: float, pooled_: Pooled | None, units: tuple[np.ndarray, ...]) -> Measure:
    """The claim's test on the bootstrap distribution ``dist`` of its statistic."""
    paper = claim.paper_value
    inside = paper is not None and low <= paper <= high
    if claim.test == "equivalence":
        delta = margin.of(float(paper))  # type: ignore[arg-type, union-attr]
        p, holds = band_test(dist, float(paper) - delta, float(paper) + delta)  # type: ignore[arg-type]
        fmt = "{:.3g}"
        return Measure(value, low, high, unit, n, p, REPRODUCED if holds else REFUTED,
                       f"[{fmt.format(paper - delta)}, {fmt.format(paper + delta)}]",  # type: ignore[operator]
                       spread, abs(delta - abs(value - float(paper))), pooled_)  # type: ignore[arg-type]
    boundary = 0.0
    if claim.test == "non_inferiority":
        boundary = -claim.side * margin.of(float(np.mean(units[1])))  # type: ignore[union-attr]
    p, side = boundary_test(dist, boundary)
    outcome = (REPRODUCED if paper is None or inside else DIRECTION) if side == claim.side else REFUTED
    return Measure(value, low, high, unit, n, p, outcome, f"{boundary:+.3g}" if boundary else "0", spread,
                   abs(value - boundary), pooled_)


def pooled(claim: Claim, table: Mapping[tuple[str, str], Entry], *, resamples: int = BOOTSTRAP_RESAMPLES,
           seed: int = PAIRED_SEED) -> Pooled | None:
    """The statistic over (seed, episode) pairs as the studies' reports give it, percentile-bootstrap 95 %
    interval over the pairs; None without pairs."""
    m = claim.metric
    if claim.kind == "gap_change":
        better = 1.0 if HIGHER_IS_BETTER[m] else -1.0
        adv = [better * np.array([x[m] - y[m] for x, y in paired_episodes(table[(c, claim.methods[0])],
                                                                       table[(c, claim.methods[1])])], dtype=float)
               for c in (claim.condition, claim.to)]
        value, low, high = two_sample_bootstrap_ci95(adv[1], adv[0], resamples=resamples, seed=seed)
        n = int(sum(np.sum(~np.isnan(g)) for g in adv))
    elif claim.kind == "level":
        e = table[(claim.condition, claim.methods[0])]
        a = np.array([ep[m] for s in sorted(e.episodes) for _, ep in sorted(e.episodes[s].items())])
        value, low, high = bootstrap_ci95(a, resamples=resamples, seed=seed)
        n = int(np.sum(~np.isnan(a)))
    else:
        pairs = paired_episodes(table[(claim.condition, claim.methods[0])], table[(claim.condition, claim.methods[1])])
        a, b = np.array([x[m] for x, _ in pairs]), np.array([y[m] for _, y in pairs])
        if claim.kind == "relative_change":
            value, low, high = (100.0 * v for v in paired_relative_bootstrap_ci95(a, b, resamples=resamples, seed=seed))
        else:
            value, low, high = paired_bootstrap_ci95(a, b, resamples=resamples, seed=seed)
        n = int(np.sum(~np.isnan(a - b)))
    return Pooled(value, low, high, n) if n and not math.isnan(value) else None


def more_runs(got: Measure, family: int) -> MoreRuns | None:
    """:class:`MoreRuns` of a measure with a spread and an interval; ``family``: the tested claims of the table."""
    width = got.high - got.low
    if not (math.isfinite(got.spread) and got.spread > 0 and math.isfinite(width) and width > 0):
        return None
    now = min(got.n)

    def needed(z: float) -> int | None:
        if not (math.isfinite(got.distance) and got.distance > 0):
            return None
        return max(now + 1, math.ceil((z * got.spread / got.distance) ** 2))

    z_family = NormalDist().inv_cdf(1 - ALPHA / (2 * max(family, 1)))
    return MoreRuns(max(now + 1, math.ceil((4 * Z * got.spread / width) ** 2)), needed(Z), needed(z_family))


def decided(outcome: str, p: float) -> str:
    """The verdict of a test with p-value ``p``: its outcome when p < :data:`ALPHA`, else inconclusive."""
    return outcome if math.isfinite(p) and p < ALPHA else INCONCLUSIVE


# -- the table ---------------------------------------------------------------------------------------------------
def judge(claims: Sequence[Claim], store: Path, *, traffic: str = "calibrated", profile: str = "",
          margins: Mapping[str, Margin] | None = None, resamples: int = BOOTSTRAP_RESAMPLES) -> list[Row]:
    """Every claim's row, measured on ``store``: the studies of ``traffic``, at each claim's profile or
    ``profile`` for all; raw verdicts, then Holm's over the claims with a test."""
    margins = margins or {}
    done = {r["key"] for r in load_results(store)}
    tables: dict[tuple[str, str], dict[tuple[str, str], Entry]] = {}
    cells: dict[tuple[str, str], list[tuple[str, str, bool]]] = {}
    rows = []
    for claim in claims:
        if claim.kind == "untested":
            rows.append(Row(claim, NOT_TESTED, note=claim.reason, holm=NOT_TESTED))
            continue
        st = study_for(claim, traffic)
        check_claim(claim, st, claim.id, f"study {st.name}")
        prof = st.profile(profile or claim.profile)
        at = (st.name, prof.name)
        if at not in tables:
            tables[at] = collect(st, store, prof)
            cells[at] = [(st.condition_of(c), st.row_of(c, prof), c.key() in done) for c in st.cells(prof)]
        note = _missing_text(st, claim, cells[at])
        got = measure(claim, tables[at], margins.get(claim.metric), resamples=resamples)
        if got is None:
            rows.append(Row(claim, NOT_MEASURED, note=note or "no pair of episodes with a value (or B's mean is 0)",
                            holm=NOT_MEASURED))
            continue
        if math.isnan(got.p):
            note = "; ".join(x for x in (note, f"{got.units_text}: no interval") if x)
        paper = claim.paper_value
        inside = None if paper is None or math.isnan(got.low) else bool(got.low <= paper <= got.high)
        rows.append(Row(claim, decided(got.outcome, got.p), got, inside, note))
    return adjusted(rows)


def adjusted(rows: Sequence[Row]) -> list[Row]:
    """``rows`` with Holm's verdicts over those with a test, and what more runs would buy the inconclusive."""
    tested = [i for i, r in enumerate(rows) if r.measure is not None and math.isfinite(r.measure.p)]
    p_holm = dict(zip(tested, holm([rows[i].measure.p for i in tested])))  # type: ignore[union-attr]
    out = []
    for i, r in enumerate(rows):
        if r.measure is None:
            out.append(r if r.holm else replace(r, holm=r.verdict))
            continue
        p = float(p_holm.get(i, math.nan))
        verdict = decided(r.measure.outcome, p)
        more = more_runs(r.measure, len(tested)) if INCONCLUSIVE in (r.verdict, verdict) else None
        out.append(Row(r.claim, r.verdict, r.measure, r.paper_inside, r.note, verdict, p, more))
    return out


def _missing_text(st: Study, claim: Claim, cells: Sequence[tuple[str, str, bool]]) -> str:
    """``missing in main / 2-Lane: rMAPPO (3 of 3 cells), UAMP (1 of 3 cells)``, or '' when the
    store holds every cell of the claim; ``cells`` are the study's (condition, row, done)."""
    texts = []
    for condition in (claim.condition, claim.to) if claim.to else (claim.condition,):
        parts = []
        for m in claim.methods:
            mine = [done for label, row, done in cells if label == condition and row == m]
            if not all(mine):
                parts.append(f"{paper_name(m, st)} ({mine.count(False)} of {len(mine)} cells)")
        if parts:
            texts.append(f"missing in {st.name} / {condition}: {', '.join(parts)}")
    return "; ".join(texts)

