"""The paper's claims against a results store: one row per quantitative claim of its results section.

The claims are data (``uamp/experiments/claims.yaml``): each names the study, condition,
metric and methods it is about and what the paper says (a percentage, an ordering, a
level). Each is measured on the store as the study reports measure paired differences
(:func:`uamp.report.paired_episodes`): on the held-out episodes both methods played, a learned
method's seed s against the other's seed s, a rule-based method against every seed, with a
percentile-bootstrap 95% interval over the (seed, episode) pairs. The verdicts (:func:`verdict`):

- a percentage or an ordering is *confirmed* when our interval excludes 0 on the paper's side,
  *refuted* when it excludes 0 on the other side, and *inconclusive* (at this power) when it
  holds 0; for a percentage, and an ordering with the table's numbers, the row also says whether
  the paper's value lies in our interval;
- a level is confirmed when the paper's value lies in our interval, refuted when not;
- a gap change (the paper's "A's advantage over B becomes smaller from condition C to D") is A's
  advantage at D minus at C, an advantage the mean paired A - B of its condition turned to the
  metric's better side (B - A where lower is better); the two conditions are different traffic,
  so their advantages are resampled independently (:func:`uamp.metrics.two_sample_bootstrap_ci95`),
  and the verdict is the percentage's;
- *not measured* when the store lacks the cells (named), *not tested* for a claim no paired
  interval can settle (the file says why).

The file's second part, the paper's inconsistencies, is hand arithmetic on its tables, printed
as it is. Output: ``claims.md`` and ``claims.json`` beside it, both complete or neither.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from uamp.atomic import atomic_path, jsonable
from uamp.config import ConfigError
from uamp.experiments.grid import METRICS, load_results
from uamp.experiments.studies import CALIBRATED_STUDIES, STUDIES, Study, StudyError, read_yaml
from uamp.metrics import (BOOTSTRAP_RESAMPLES, bootstrap_ci95, paired_bootstrap_ci95, paired_relative_bootstrap_ci95,
                          two_sample_bootstrap_ci95)
from uamp.report import (FORMATS, HIGHER_IS_BETTER, PAIRED_SEED, Block, Entry, Heading, Para, Table, collect,
                         paired_episodes, paper_name, to_markdown)

KINDS = ("relative_change", "ordering", "level", "gap_change", "untested")
"""what a claim says: (A - B) / B in %, A better than B, A's value, A's advantage over B smaller (or
larger) in another condition, or nothing an interval settles"""
METHODS_OF_KIND = {"relative_change": 2, "ordering": 2, "level": 1, "gap_change": 2}
GAP_CHANGES = {"smaller": -1, "larger": 1}
"""a gap change's paper value -> the sign it gives A's advantage at `to` minus at `condition`"""
INCONSISTENCY_VERDICTS = ("consistent", "rounding", "inconsistent", "unsupported", "doubtful")
TRAFFIC: dict[str, str] = {"calibrated": "", "freeflow": "-freeflow"}
"""traffic -> suffix of the studies measured: the paper's operating point, or wave 1's free-flow twins"""
TRAFFIC_NOTES: dict[str, str] = {
    "calibrated": "The studies at the paper's operating point (the presets `2lane`, `3lane`, `4lane`, docs/design.md, "
                  "\"Operating point\").",
    "freeflow": "The studies on wave 1's free-flow traffic (the `*-freeflow` presets: 1000 m, 20 m/s, HDVs near the "
                "limit), where every method drives near 19.5 m/s and efficiency hardly separates them; their P-DRL "
                "and MAPPO-PIS cells ran wave 1's models of those methods (docs/results/README.md). A verdict here is "
                "about that traffic, not the paper's.",
}
"""what the header of a claims table says about its traffic"""
CONFIRMED, REFUTED, INCONCLUSIVE = "confirmed", "refuted", "inconclusive at this power"
NOT_MEASURED, NOT_TESTED = "not measured yet", "not tested"
VERDICTS = (CONFIRMED, REFUTED, INCONCLUSIVE, NOT_MEASURED, NOT_TESTED)
CLAIM_FIELDS = ("id", "text", "where", "kind", "paper", "study", "condition", "to", "metric", "methods", "profile",
                "reason")
INCONSISTENCY_FIELDS = ("id", "what", "where", "arithmetic", "finding", "verdict", "claim")


@dataclass(frozen=True)
class ClaimsSettings:
    """Which store the paper's claims are measured in, at which profile, on which traffic."""

    store: Path = Path("results")
    """results store (cells/, cells.csv, episodes.csv)"""
    profile: str = ""
    """budget profile of the cells measured (default: the claims file's, paper)"""
    traffic: str = "calibrated"
    """calibrated: the studies the claims name (the paper's operating point); freeflow: their -freeflow twins
    (wave 1's traffic, the cells of the committed store)"""

    def __post_init__(self) -> None:
        if self.traffic not in TRAFFIC:
            raise ConfigError("traffic", self.traffic, " or ".join(TRAFFIC))


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and how to measure it."""

    id: str
    text: str
    where: str
    kind: str
    paper: float | str | tuple[float, float]
    """relative_change: the text's signed percentage; ordering: the table's (A, B) or 'qualitative';
    level: the table's value; gap_change: smaller or larger"""
    study: str = ""
    condition: str = ""
    to: str = ""
    """a gap change's second condition (A's advantage at ``condition`` against its advantage here)"""
    metric: str = ""
    methods: tuple[str, ...] = ()
    """(A, B); a level's (A,)"""
    profile: str = ""
    reason: str = ""
    """why an untested claim is not measured"""

    @property
    def side(self) -> int:
        """The sign the paper gives our statistic: of (A - B) / B for a percentage, of A - B for an
        ordering (+1 where higher is better), of A's advantage at to minus at condition for a gap
        change (-1: it shrinks); 0 for a level."""
        if self.kind == "gap_change":
            return GAP_CHANGES[str(self.paper)]
        if self.kind == "relative_change":
            return 1 if float(self.paper) > 0 else -1  # type: ignore[arg-type]
        if self.kind == "ordering":
            return 1 if HIGHER_IS_BETTER[self.metric] else -1
        return 0

    @property
    def paper_value(self) -> float | None:
        """The paper's value of our statistic: the percentage, the table's A - B, the level; None
        for a qualitative claim."""
        if isinstance(self.paper, tuple):
            return self.paper[0] - self.paper[1]
        return None if isinstance(self.paper, str) else float(self.paper)


@dataclass(frozen=True)
class Inconsistency:
    """A statement of the paper checked by hand against its own tables."""

    id: str
    what: str
    where: str
    arithmetic: str
    finding: str
    verdict: str
    claim: str = ""
    """the claim whose printed number this checks, if any"""


@dataclass(frozen=True)
class ClaimsFile:
    """A claims file as read: its default profile, its claims and the paper's inconsistencies."""

    profile: str
    claims: tuple[Claim, ...]
    inconsistencies: tuple[Inconsistency, ...]
    source: str


@dataclass(frozen=True)
class Measure:
    """Our value of a claim's statistic and its 95% interval (percent for a relative change)."""

    value: float
    low: float
    high: float
    pairs: int
    """(seed, episode) pairs, or a level's (seed, episode) values"""


@dataclass(frozen=True)
class Row:
    claim: Claim
    verdict: str
    measure: Measure | None = None
    paper_inside: bool | None = None
    """whether the paper's value lies in our interval (None: no value to compare)"""
    note: str = ""
    """the missing cells, partial seeds, or why the claim is not tested"""


# -- reading and checking the claims file --------------------------------------------------------
def load_claims(path: Path | None = None) -> ClaimsFile:
    """The claims file at ``path`` (default the package's ``claims.yaml``), every claim checked
    against the studies it names (:class:`StudyError` naming the file and the field)."""
    if path is None:
        source = "claims.yaml"
        text = resources.files("uamp.experiments").joinpath("claims.yaml").read_text()
    else:
        source = str(path)
        if not Path(path).is_file():
            raise StudyError(source, "", "not a file (a claims file is YAML)" if Path(path).exists() else "no such file")
        try:
            text = Path(path).read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise StudyError(source, "", f"cannot be read: {exc}") from None
    return parse_claims(read_yaml(text, source), source)


def parse_claims(data: Any, source: str) -> ClaimsFile:
    if not isinstance(data, Mapping) or set(data) - {"profile", "claims", "inconsistencies"} or "claims" not in data:
        raise StudyError(source, "", "a claims file is a mapping of profile, claims and inconsistencies")
    profile = data.get("profile", "paper")
    claims = tuple(_claim(c, f"claims[{i}]", profile, source) for i, c in enumerate(_list(data["claims"], "claims",
                                                                                            source)))
    ids = [c.id for c in claims]
    for i, c in enumerate(claims):
        if c.id in ids[:i]:
            raise StudyError(source, f"claims[{i}].id", f"{c.id!r} is the id of an earlier claim")
    found = tuple(_inconsistency(x, f"inconsistencies[{i}]", set(ids), source)
                  for i, x in enumerate(_list(data.get("inconsistencies", []), "inconsistencies", source)))
    return ClaimsFile(profile, claims, found, source)


def _list(value: Any, where: str, source: str) -> list[Any]:
    if not isinstance(value, list):
        raise StudyError.invalid(source, where, value, "a list")
    return value


def _fields(value: Any, where: str, allowed: Sequence[str], required: Sequence[str], source: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise StudyError.invalid(source, where, value, f"a mapping of {', '.join(allowed)}")
    for key in value:
        if key not in allowed:
            raise StudyError(source, where, f"unknown key {key!r} (allowed: {', '.join(allowed)})")
    for key in required:
        if not isinstance(value.get(key), str) or not value[key].strip():
            raise StudyError(source, f"{where}.{key}", "missing: a non-empty string")
    return value


def _claim(value: Any, where: str, profile: str, source: str) -> Claim:
    c = _fields(value, where, CLAIM_FIELDS, ("id", "text", "where", "kind"), source)
    kind = c["kind"]
    if kind not in KINDS:
        raise StudyError.invalid(source, f"{where}.kind", kind, f"one of {', '.join(KINDS)}")
    if kind != "gap_change" and "to" in c:
        raise StudyError(source, f"{where}.to", "only a gap_change compares two conditions")
    if kind == "untested":
        _fields(c, where, CLAIM_FIELDS, ("reason",), source)
        return Claim(c["id"], c["text"], c["where"], kind, str(c.get("paper", "qualitative")), reason=c["reason"])
    _fields(c, where, CLAIM_FIELDS, ("study", "condition", "metric") + (("to",) if kind == "gap_change" else ()),
            source)
    claim = Claim(c["id"], c["text"], c["where"], kind, _paper(c.get("paper"), kind, f"{where}.paper", source),
                  study=c["study"], condition=c["condition"], to=c.get("to", ""), metric=c["metric"],
                  methods=tuple(c.get("methods") or ()), profile=c.get("profile", profile))
    check_claim(claim, STUDIES[claim.study] if claim.study in CALIBRATED_STUDIES else None, where, source)
    return claim


def _paper(value: Any, kind: str, where: str, source: str) -> float | str | tuple[float, float]:
    def number(x: Any) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

    if kind == "gap_change":
        if isinstance(value, str) and value in GAP_CHANGES:
            return value
        raise StudyError.invalid(source, where, value, " or ".join(GAP_CHANGES))
    if kind == "ordering":
        if value == "qualitative":
            return value
        if isinstance(value, list) and len(value) == 2 and all(number(x) for x in value):
            return float(value[0]), float(value[1])
        raise StudyError.invalid(source, where, value, "the table's [A, B], or qualitative")
    if not number(value) or (kind == "relative_change" and value == 0):
        raise StudyError.invalid(source, where, value, "a number (a percentage: signed and not 0)"
                                 if kind == "relative_change" else "a number")
    return float(value)


def check_claim(claim: Claim, st: Study | None, where: str, source: str) -> None:
    """Refuse a claim whose study, condition, methods or metric the study does not have."""
    if st is None:
        raise StudyError.invalid(source, f"{where}.study", claim.study, f"one of {', '.join(CALIBRATED_STUDIES)}")
    labels = [label for label, _, _ in st.conditions]
    if claim.condition not in labels:
        raise StudyError.invalid(source, f"{where}.condition", claim.condition,
                                 f"a condition of study {st.name}: {', '.join(labels)}")
    if claim.kind == "gap_change" and (claim.to not in labels or claim.to == claim.condition):
        raise StudyError.invalid(source, f"{where}.to", claim.to, f"another condition of study {st.name}: "
                                 f"{', '.join(x for x in labels if x != claim.condition)}")
    if claim.metric not in METRICS:
        raise StudyError.invalid(source, f"{where}.metric", claim.metric, f"one of {', '.join(METRICS)}")
    n = METHODS_OF_KIND[claim.kind]
    if len(claim.methods) != n or len(set(claim.methods)) != n:
        raise StudyError.invalid(source, f"{where}.methods", list(claim.methods),
                                 f"{n} distinct rows of study {st.name}" + (" ([A, B])" if n == 2 else " ([A])"))
    for m in claim.methods:
        if m not in st.methods:
            raise StudyError.invalid(source, f"{where}.methods", m,
                                     f"a row of study {st.name}: {', '.join(st.methods)}")
    try:
        st.profile(claim.profile)
    except ConfigError as exc:
        raise StudyError(source, f"{where}.profile", str(exc)) from None


def _inconsistency(value: Any, where: str, ids: set[str], source: str) -> Inconsistency:
    x = _fields(value, where, INCONSISTENCY_FIELDS, ("id", "what", "where", "arithmetic", "finding", "verdict"), source)
    if x["verdict"] not in INCONSISTENCY_VERDICTS:
        raise StudyError.invalid(source, f"{where}.verdict", x["verdict"],
                                 f"one of {', '.join(INCONSISTENCY_VERDICTS)}")
    if x.get("claim", "") and x["claim"] not in ids:
        raise StudyError.invalid(source, f"{where}.claim", x["claim"], "the id of a claim above")
    return Inconsistency(x["id"], x["what"], x["where"], x["arithmetic"], x["finding"], x["verdict"],
                         x.get("claim", ""))


# -- measuring ------------------------------------------------------------------------------------
def verdict(side: int, low: float, high: float) -> str:
    """Confirmed when [low, high] excludes 0 on ``side`` (+1: above, -1: below), refuted when it
    excludes 0 on the other, inconclusive when it holds 0 (or is nan)."""
    if low > 0 or high < 0:
        return CONFIRMED if (low > 0) == (side > 0) else REFUTED
    return INCONCLUSIVE


def measure(claim: Claim, table: Mapping[tuple[str, str], Entry], *, resamples: int = BOOTSTRAP_RESAMPLES,
            seed: int = PAIRED_SEED) -> Measure | None:
    """Our value of the claim's statistic on the entries of ``table`` (the study's
    :func:`uamp.report.collect`): None without an entry of each method or a pair with a value."""
    m = claim.metric
    if claim.kind == "gap_change":  # A's advantage: A - B on the metric's better side, per pair
        better = 1.0 if HIGHER_IS_BETTER[m] else -1.0
        advantages = []
        for condition in (claim.condition, claim.to):
            a_b = [table.get((condition, x)) for x in claim.methods]
            if any(e is None for e in a_b):
                return None
            advantages.append(better * np.array([x[m] - y[m] for x, y in paired_episodes(a_b[0], a_b[1])],
                                                dtype=np.float64))
        value, low, high = two_sample_bootstrap_ci95(advantages[1], advantages[0], resamples=resamples, seed=seed)
        n = int(sum(np.sum(~np.isnan(g)) for g in advantages))  # the pairs of both conditions
        return Measure(value, low, high, n) if not math.isnan(value) else None
    entries = [table.get((claim.condition, m)) for m in claim.methods]
    if any(e is None for e in entries):
        return None
    if claim.kind == "level":
        (e,) = entries
        a = np.array([ep[m] for s in sorted(e.episodes) for _, ep in sorted(e.episodes[s].items())])
        value, low, high = bootstrap_ci95(a, resamples=resamples, seed=seed)
        n = int(np.sum(~np.isnan(a)))
    else:
        pairs = paired_episodes(entries[0], entries[1])
        a, b = np.array([x[m] for x, _ in pairs]), np.array([y[m] for _, y in pairs])
        if claim.kind == "relative_change":
            value, low, high = (100.0 * v for v in paired_relative_bootstrap_ci95(a, b, resamples=resamples, seed=seed))
        else:
            value, low, high = paired_bootstrap_ci95(a, b, resamples=resamples, seed=seed)
        n = int(np.sum(~np.isnan(a - b)))
    return Measure(value, low, high, n) if n and not math.isnan(value) else None


def study_for(claim: Claim, traffic: str) -> Study:
    """The study a claim is measured on: the one it names, or its twin on the other traffic."""
    name = claim.study + TRAFFIC[traffic]
    if name not in STUDIES:
        raise ConfigError("traffic", traffic, f"a traffic with study {name} (claim {claim.id})")
    return STUDIES[name]


def judge(claims: Sequence[Claim], store: Path, *, traffic: str = "calibrated", profile: str = "",
          resamples: int = BOOTSTRAP_RESAMPLES) -> list[Row]:
    """Every claim's row, measured on ``store``: the studies of ``traffic``, at each claim's
    profile or ``profile`` for all."""
    done = {r["key"] for r in load_results(store)}
    tables: dict[tuple[str, str], dict[tuple[str, str], Entry]] = {}
    cells: dict[tuple[str, str], list[tuple[str, str, bool]]] = {}
    rows = []
    for claim in claims:
        if claim.kind == "untested":
            rows.append(Row(claim, NOT_TESTED, note=claim.reason))
            continue
        st = study_for(claim, traffic)
        check_claim(claim, st, claim.id, f"study {st.name}")
        prof = st.profile(profile or claim.profile)
        at = (st.name, prof.name)
        if at not in tables:
            tables[at] = collect(st, store, prof)
            cells[at] = [(st.condition_of(c), st.row_of(c, prof), c.key() in done) for c in st.cells(prof)]
        note = _missing_text(st, claim, cells[at])
        got = measure(claim, tables[at], resamples=resamples)
        if got is None:
            rows.append(Row(claim, NOT_MEASURED, note=note or "no pair of episodes with a value (or B's mean is 0)"))
            continue
        paper = claim.paper_value
        inside = None if paper is None else bool(got.low <= paper <= got.high)
        if claim.kind == "level":
            decided = CONFIRMED if inside else REFUTED
        else:
            decided = verdict(claim.side, got.low, got.high)
        rows.append(Row(claim, decided, got, inside, note))
    return rows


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


# -- writing --------------------------------------------------------------------------------------
def _paper_text(claim: Claim) -> str:
    if claim.kind == "relative_change":
        return f"{float(claim.paper):+.1f}%"  # type: ignore[arg-type]
    if isinstance(claim.paper, tuple):
        fmt = FORMATS[claim.metric]
        a, b = claim.paper
        return f"{fmt.format(a)} vs {fmt.format(b)} (Δ {fmt.replace('{:', '{:+').format(a - b)})"
    return claim.paper if isinstance(claim.paper, str) else FORMATS[claim.metric].format(claim.paper)


def _ours_text(row: Row) -> str:
    got = row.measure
    if got is None:
        return "–"
    if row.claim.kind == "relative_change":
        return f"{got.value:+.1f}% [{got.low:+.1f}, {got.high:+.1f}]"
    fmt = FORMATS[row.claim.metric]
    if row.claim.kind in ("ordering", "gap_change"):
        fmt = fmt.replace("{:", "{:+")
    return f"{fmt.format(got.value)} [{fmt.format(got.low)}, {fmt.format(got.high)}]"


def _statistic(claim: Claim) -> str:
    """What our figure is, e.g. ``(UAMP − rMAPPO) / rMAPPO, T_travel``."""
    st = STUDIES.get(claim.study)
    names = [paper_name(m, st) for m in claim.methods]
    if claim.kind == "relative_change":
        return f"({names[0]} − {names[1]}) / {names[1]}, {claim.metric}"
    if claim.kind == "ordering":
        return f"{names[0]} − {names[1]}, {claim.metric} ({'↑' if HIGHER_IS_BETTER[claim.metric] else '↓'})"
    if claim.kind == "level":
        return f"{names[0]}, {claim.metric}"
    if claim.kind == "gap_change":
        return f"{names[0]}'s advantage over {names[1]} at {claim.to} − at {claim.condition}, {claim.metric}"
    return "–"


def _inside_text(row: Row) -> str:
    return "–" if row.paper_inside is None or row.claim.kind == "level" else ("yes" if row.paper_inside else "no")


SECTIONS = (("§4.2", "Main results (§4.2, Table 1)"), ("§4.3", "Ablation (§4.3)"),
            ("§4.4 density", "Traffic density (§4.4, Table 2)"), ("§4.4 penetration", "AV penetration (§4.4)"),
            ("§4.4 styles", "Human driving styles (§4.4, Table 3)"), ("§4.4 overall", "Overall (§4.4)"))
"""(prefix of a claim's ``where``, heading): the sections of the claims table, in the paper's order"""


def _counts_text(rows: Sequence[Row]) -> str:
    """``2 confirmed, 1 refuted (3 claims)``: the verdicts the rows have, in :data:`VERDICTS` order."""
    counts = {v: sum(r.verdict == v for r in rows) for v in VERDICTS}
    return ", ".join(f"{n} {v}" for v, n in counts.items() if n) + f" ({len(rows)} claim{'s' * (len(rows) != 1)})"


def claims_document(rows: Sequence[Row], found: Sequence[Inconsistency], *, store: Path, traffic: str, profile: str,
                    cells: tuple[int, int], command: str) -> list[Block]:
    """The claims table as report blocks (:func:`uamp.report.to_markdown`)."""
    studies = sorted({r.claim.study + TRAFFIC[traffic] for r in rows if r.claim.study})
    counts = {v: sum(r.verdict == v for r in rows) for v in VERDICTS}
    doc: list[Block] = [
        Heading("The paper's claims against our measurements", 1),
        Para(f"Built from the store `{store}`, traffic `{traffic}` (studies {', '.join(f'`{s}`' for s in studies)}), "
             f"profile `{profile}`: the store holds {cells[0]} of these studies' {cells[1]} cells. "
             f"Regenerate: `{command}`. {TRAFFIC_NOTES[traffic]}"),
        Para("Each row is one claim of the paper's results section (`uamp/experiments/claims.yaml`). *Ours* is the "
             "same quantity on the store: on the held-out episodes both methods played (the same traffic), a "
             "learned method's seed s against the other's seed s and a rule-based method against every seed, "
             "with a percentile-bootstrap 95% interval over the (seed, episode) pairs "
             f"({BOOTSTRAP_RESAMPLES:,} resamples). A relative change is (A − B) / B of the pairs' means, its "
             "interval the ratio of the means of each resample; an ordering is the mean paired difference A − B; "
             "a level is A's mean over its (seed, episode) values. A gap change is A's advantage over B (the mean "
             "paired A − B, turned to the metric's better side) in one condition minus in another: the conditions "
             "are different traffic, so each advantage is resampled over its own (seed, episode) pairs, "
             "independently of the other, and its pairs are those of both. Each episode counts once, whatever "
             "its trips."),
        Para("Verdicts. **confirmed**: our interval excludes 0 on the paper's side (a claimed reduction lies "
             "wholly below 0, a claimed gain or a better ordering wholly on the better side, a claimed smaller "
             "advantage below 0 and a larger one above); **refuted**: it "
             "excludes 0 on the other side; **inconclusive at this power**: it holds 0. A level is confirmed when "
             "the paper's value lies in our interval and refuted when not. *Paper's value in ours* says, "
             "separately, whether the paper's percentage (or, for an ordering, the table's difference) lies in "
             "our interval. **not measured yet**: the store lacks the cells (named); **not tested**: a claim no "
             "interval can settle (the reason given). The bootstrap treats the seeds' episodes as "
             "exchangeable, so with few seeds it understates the spread between training runs; our absolute "
             "values are not the paper's (its road and traffic are not given, docs/design.md, \"Operating "
             "point\"), so percentages are compared as directions first."),
        Para("Summary: " + ", ".join(f"{counts[v]} {v}" for v in VERDICTS) + f" ({len(rows)} claims). By metric: "
             + "; ".join(f"{m} {_counts_text([r for r in rows if r.claim.metric == m])}"
                         for m in METRICS if any(r.claim.metric == m for r in rows)) + "."),
    ]
    header = ["id", "claim", "where", "ours is", "paper", "ours [95%]", "verdict", "paper's value in ours", "pairs",
              "note"]
    for prefix, title in SECTIONS:
        mine = [r for r in rows if r.claim.where.startswith(prefix)]
        if not mine:
            continue
        doc += [Heading(title), Para(f"{_counts_text(mine)}."), Table(header, [
            [f"`{r.claim.id}`", r.claim.text, r.claim.where, _statistic(r.claim), _paper_text(r.claim), _ours_text(r),
             f"**{r.verdict}**", _inside_text(r), str(r.measure.pairs) if r.measure else "–", r.note or "–"]
            for r in mine])]
    doc += [Heading("What the paper itself gets inconsistent"),
            Para("Worked out by hand from the paper's Tables 1-3 (T1, T2, T3) and text; the arithmetic is shown. "
                 "consistent: the printed statement follows from the table; rounding: within one unit of its last "
                 "digit; inconsistent: the table (or the text elsewhere) says otherwise; unsupported: nothing in "
                 "the paper to check it against; doubtful: true as printed, but odd."),
            Table(["id", "statement", "where", "arithmetic", "finding", "verdict", "claim"],
                  [[f"`{x.id}`", x.what, x.where, x.arithmetic, x.finding, f"**{x.verdict}**",
                    f"`{x.claim}`" if x.claim else "–"] for x in found])]
    return doc


def claims_data(rows: Sequence[Row], found: Sequence[Inconsistency], **header: Any) -> dict[str, Any]:
    """The claims table as plain data (claims.json)."""
    return {**header, "claims": [
        {"id": r.claim.id, "text": r.claim.text, "where": r.claim.where, "kind": r.claim.kind, "study": r.claim.study,
         "condition": r.claim.condition, "to": r.claim.to or None, "metric": r.claim.metric,
         "methods": list(r.claim.methods),
         "paper": list(r.claim.paper) if isinstance(r.claim.paper, tuple) else r.claim.paper,
         "ours": None if r.measure is None else {"value": r.measure.value, "low": r.measure.low,
                                                 "high": r.measure.high, "pairs": r.measure.pairs},
         "verdict": r.verdict, "paper_inside": r.paper_inside, "note": r.note} for r in rows],
        "inconsistencies": [{"id": x.id, "what": x.what, "where": x.where, "arithmetic": x.arithmetic,
                             "finding": x.finding, "verdict": x.verdict, "claim": x.claim or None} for x in found]}


def _cells_in_store(claims: Sequence[Claim], store: Path, *, traffic: str, profile: str) -> tuple[int, int]:
    """(cells of the claims' studies at their profiles that the store holds, cells of those studies)."""
    keys: set[str] = set()
    for at in {(c.study, profile or c.profile) for c in claims if c.kind != "untested"}:
        st = STUDIES[at[0] + TRAFFIC[traffic]]
        keys |= {c.key() for c in st.cells(st.profile(at[1]))}
    return len(keys & {r["key"] for r in load_results(store)}), len(keys)


def write_claims(store: Path, out: Path, *, claims_path: Path | None = None, traffic: str = "calibrated",
                 profile: str = "", command: str = "", resamples: int = BOOTSTRAP_RESAMPLES) -> dict[str, Any]:
    """Measure the claims on ``store`` and write ``out`` (Markdown) and the same as JSON beside it
    (``out`` with suffix .json); every input is checked before either is written, and the two
    appear together. Returns the data of claims.json."""
    ClaimsSettings(store=store, profile=profile, traffic=traffic)
    if not (Path(store) / "cells").is_dir():
        raise ConfigError("store", str(store), "a results store (a folder with cells/)")
    parsed = load_claims(claims_path)
    rows = judge(parsed.claims, store, traffic=traffic, profile=profile, resamples=resamples)
    used = profile or parsed.profile
    command = command or (f"uamp claims --store {store} --traffic {traffic}" + (f" --profile {profile}" if profile
                                                                                  else "") + f" --out {out}")
    cells = _cells_in_store(parsed.claims, store, traffic=traffic, profile=profile)
    md = to_markdown(claims_document(rows, parsed.inconsistencies, store=store, traffic=traffic, profile=used,
                                     cells=cells, command=command))
    data = claims_data(rows, parsed.inconsistencies, store=str(store), traffic=traffic, profile=used,
                       cells={"in_store": cells[0], "of_studies": cells[1]}, claims_file=parsed.source, command=command)
    out = Path(out)
    with atomic_path(out) as md_tmp, atomic_path(out.with_suffix(".json")) as json_tmp:
        md_tmp.write_text(md)
        json_tmp.write_text(json.dumps(jsonable(data), indent=2) + "\n")
    return data
