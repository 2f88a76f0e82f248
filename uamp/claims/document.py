"""The claims table as Markdown and JSON (``claims.md`` and ``claims.json`` beside it, both complete or neither),
and what changed against an earlier claims.json."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from uamp.atomic import atomic_path, jsonable
from uamp.claims.file import TRAFFIC, TRAFFIC_NOTES, Claim, ClaimsSettings, Inconsistency, Margin, load_claims
from uamp.claims.measure import ALPHA, VERDICTS, Row, judge
from uamp.config import ConfigError
from uamp.experiments.grid import METRICS, load_results
from uamp.experiments.studies import STUDIES
from uamp.metrics import BOOTSTRAP_RESAMPLES
from uamp.report import FORMATS, HIGHER_IS_BETTER, PAPER_UNITS, UNITS, Block, Heading, Para, Table, paper_name, to_markdown
from uamp.stats import RUN

SECTIONS = (("§4.2", "Main results (§4.2, Table 1)"), ("§4.3", "Ablation (§4.3)"),
            ("§4.4 density", "Traffic density (§4.4, Table 2)"), ("§4.4 penetration", "AV penetration (§4.4)"),
            ("§4.4 styles", "Human driving styles (§4.4, Table 3)"), ("§4.4 overall", "Overall (§4.4)"))
"""(prefix of a claim's ``where``, heading): the sections of the claims table, in the paper's order"""
TEST_NAMES = {"superiority": "superiority", "non_inferiority": "non-inferiority", "equivalence": "equivalence"}


def _paper_text(claim: Claim) -> str:
    if claim.kind == "relative_change":
        return f"{float(claim.paper):+.1f}%"  # type: ignore[arg-type]
    if isinstance(claim.paper, tuple):
        fmt = FORMATS[claim.metric]
        a, b = claim.paper
        return f"{fmt.format(a)} vs {fmt.format(b)} (Δ {fmt.replace('{:', '{:+').format(a - b)})"
    return claim.paper if isinstance(claim.paper, str) else FORMATS[claim.metric].format(claim.paper)


def _interval_text(claim: Claim, value: float, low: float, high: float) -> str:
    if claim.kind == "relative_change":
        body = f"{value:+.1f}%"
        return body if math.isnan(low) else f"{body} [{low:+.1f}, {high:+.1f}]"
    fmt = FORMATS[claim.metric]
    if claim.kind in ("ordering", "gap_change"):
        fmt = fmt.replace("{:", "{:+")
    return fmt.format(value) if math.isnan(low) else f"{fmt.format(value)} [{fmt.format(low)}, {fmt.format(high)}]"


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


def _test_text(row: Row) -> str:
    if row.measure is None:
        return TEST_NAMES.get(row.claim.test, "–")
    return f"{TEST_NAMES[row.claim.test]} vs {row.measure.boundary}"


def _more_text(row: Row) -> str:
    more = row.more
    if more is None:
        return "–"
    unit = "runs" if row.measure and row.measure.unit == RUN else "episodes"
    per = " per condition" if row.claim.kind == "gap_change" else ""

    def n(x: int | None) -> str:
        return "never at this effect" if x is None else str(x)

    return f"halve: {more.halve}; decide: {n(more.decide)} (family-wise {n(more.decide_family)}) {unit}{per}"


def _counts_text(rows: Sequence[Row], holm: bool = False) -> str:
    """``2 reproduced, 1 refuted (3 claims)``: the verdicts the rows have, in :data:`VERDICTS` order."""
    counts = {v: sum((r.holm if holm else r.verdict) == v for r in rows) for v in VERDICTS}
    return ", ".join(f"{n} {v}" for v, n in counts.items() if n) + f" ({len(rows)} claim{'s' * (len(rows) != 1)})"


def _units_text(rows: Sequence[Row]) -> str:
    """``83 claims on 3 runs, 3 on 20 episodes``: how many measured claims rest on each count of units."""
    counts: dict[str, int] = {}
    for r in rows:
        if r.measure is not None:
            counts[r.measure.units_text] = counts.get(r.measure.units_text, 0) + 1
    texts = [f"{n} claim{'s' * (n != 1)} on {units}" for units, n in sorted(counts.items(), key=lambda x: -x[1])]
    return ", ".join(texts) or "no measured claim"


def _method_paragraphs(margins: Mapping[str, Margin], resamples: int) -> list[Block]:
    margin_text = ", ".join(f"{m} {margins[m].text()}" for m in METRICS if m in margins) or "none"
    return [
        Para("Each row is one claim of the paper's results section (`uamp/experiments/claims.yaml`). *Ours* is the "
             "same quantity on the store, with the **training run as the unit**: a learned method's seed gives one "
             "value, its cell's mean over the held-out episodes (each episode once); two methods meet seed by seed "
             "on the episodes both played (a rule-based method's one cell meets every seed); a rule-based method "
             "alone, or two rule-based methods, are measured over the held-out episodes, since their seed is "
             "traffic, not training. The 95% interval is rliable's stratified bootstrap over those units, paired "
             f"({resamples:,} resamples); a gap change's two conditions are different traffic and are resampled "
             "apart. A relative change is (A − B) / B of the units' means; an ordering the mean A − B; a level A's "
             "mean; a gap change A's advantage over B (A − B turned to the metric's better side) in one condition "
             "minus in the other. *Pooled* is the studies' reports' figure over (seed, episode) pairs, which "
             "ignores the spread between training runs; it is secondary."),
        Para("Tests. **superiority**: the statistic against 0; **non-inferiority** (the paper's ties and its \"not "
             "lower\", \"without sacrificing\", \"comparable\"): against the metric's margin on the worse side, "
             "one-sided at 2.5% (our interval's worse end beyond the margin); **equivalence** (a level): our "
             "interval inside the paper's value ± the margin, or wholly outside it. Margins, from the claims file: "
             f"{margin_text} (a percentage of B's mean, or of the paper's level). Each test has one bootstrap p-value "
             "((resamples beyond the boundary + 1) / (resamples + 1), doubled)."),
        Para("Verdicts. **reproduced**: the test holds on the paper's side and the paper's value lies in our "
             "interval (a claim without a number: its direction is all it says); **direction confirmed**: it holds "
             "but the paper's value lies outside our interval; **refuted**: it fails the other way (the effect on "
             "the other side, inferior beyond the margin, or the level outside the band); **inconclusive**: "
             f"p ≥ {ALPHA:g}. *Holm* is the verdict with Holm–Bonferroni's step-down adjusted p-value over every "
             "tested claim of the table. *More runs* (inconclusive claims): the runs that would halve our interval, "
             "and the runs whose interval would settle the test at today's effect and spread (normal "
             "approximation), raw and at Bonferroni's family-wise level, a bound on Holm's. **not measured yet**: "
             "the store lacks the cells (named); **not tested**: a claim no interval can settle (the reason "
             "given). With 3 training runs the bootstrap knows 10 resamples of them: it can say little more than "
             "whether every run agrees."),
        Para("Units. The paper's numbers are in its units: its T_travel counts " + PAPER_UNITS["T_travel"] + " of a "
             "length it never states, and its R_success is a " + PAPER_UNITS["R_success"] + " without a collision. "
             f"Ours: T_travel in {UNITS['T_travel']} of 1 s, R_success a share of AV trips (docs/design.md, "
             "\"Definitions\"). So *paper's value in ours* compares its T_travel difference as if its step were ours, "
             "and our absolute values are not the paper's (its road and traffic are not given, docs/design.md, "
             "\"Operating point\")."),
    ]


def claims_document(rows: Sequence[Row], found: Sequence[Inconsistency], *, store: Path, traffic: str, profile: str,
                    cells: tuple[int, int], command: str, margins: Mapping[str, Margin] | None = None,
                    resamples: int = BOOTSTRAP_RESAMPLES, previous: Mapping[str, Any] | None = None) -> list[Block]:
    """The claims table as report blocks (:func:`uamp.report.to_markdown`); ``previous``: an earlier
    claims.json, whose verdicts the table's last section compares."""
    studies = sorted({r.claim.study + TRAFFIC[traffic] for r in rows if r.claim.study})
    doc: list[Block] = [
        Heading("The paper's claims against our measurements", 1),
        Para(f"Built from the store `{store}`, traffic `{traffic}` (studies {', '.join(f'`{s}`' for s in studies)}), "
             f"profile `{profile}`: the store holds {cells[0]} of these studies' {cells[1]} cells. "
             f"Regenerate: `{command}`. {TRAFFIC_NOTES[traffic]}"),
        *_method_paragraphs(margins or {}, resamples),
        Para(f"Summary, raw: {_counts_text(rows)}. With Holm: {_counts_text(rows, holm=True)}. By metric (raw; "
             "Holm): " + "; ".join(f"{m} {_counts_text(mine)}; {_counts_text(mine, holm=True)}" for m in METRICS
                                   if (mine := [r for r in rows if r.claim.metric == m])) + "."),
        Para("What the verdicts rest on: " + _units_text(rows) + "."),
    ]
    header = ["id", "claim", "where", "ours is", "test", "paper", "ours [95%] over runs", "units", "verdict", "Holm",
              "paper's value in ours", "pooled [95%] (seed, episode)", "more runs", "note"]
    for prefix, title in SECTIONS:
        mine = [r for r in rows if r.claim.where.startswith(prefix)]
        if not mine:
            continue
        doc += [Heading(title), Para(f"Raw: {_counts_text(mine)}. Holm: {_counts_text(mine, holm=True)}."),
                Table(header, [_row_cells(r) for r in mine])]
    if previous is not None:
        doc += changes_document(rows, previous)
    doc += [Heading("What the paper itself gets inconsistent"),
            Para("Worked out by hand from the paper's Tables 1-3 (T1, T2, T3) and text; the arithmetic is shown. "
                 "consistent: the printed statement follows from the table; rounding: within one unit of its last "
                 "digit; inconsistent: the table (or the text elsewhere) says otherwise; unsupported: nothing in "
                 "the paper to check it against; doubtful: true as printed, but odd."),
            Table(["id", "statement", "where", "arithmetic", "finding", "verdict", "claim"],
                  [[f"`{x.id}`", x.what, x.where, x.arithmetic, x.finding, f"**{x.verdict}**",
                    f"`{x.claim}`" if x.claim else "–"] for x in found])]
    return doc


def _row_cells(r: Row) -> list[str]:
    got = r.measure
    pooled = got.pooled if got else None
    inside = "–" if r.paper_inside is None or r.claim.kind == "level" else ("yes" if r.paper_inside else "no")
    return [f"`{r.claim.id}`", r.claim.text, r.claim.where, _statistic(r.claim), _test_text(r), _paper_text(r.claim),
            _interval_text(r.claim, got.value, got.low, got.high) if got else "–", got.units_text if got else "–",
            f"**{r.verdict}**", f"**{r.holm}**", inside,
            f"{_interval_text(r.claim, pooled.value, pooled.low, pooled.high)} ({pooled.pairs} pairs)" if pooled else "–",
            _more_text(r), r.note or "–"]


def changes_document(rows: Sequence[Row], previous: Mapping[str, Any]) -> list[Block]:
    """How the verdicts moved from an earlier claims.json (its ``verdict`` per claim id): a count per (earlier,
    now raw, now Holm) and the claims that moved."""
    before = {c["id"]: c["verdict"] for c in previous.get("claims", [])}
    moves: dict[tuple[str, str, str], list[str]] = {}
    for r in rows:
        if r.claim.id in before:
            moves.setdefault((before[r.claim.id], r.verdict, r.holm), []).append(r.claim.id)
    new = [r.claim.id for r in rows if r.claim.id not in before]
    table = Table(["earlier verdict", "now (raw)", "now (Holm)", "claims", "which"],
                  [[a, b, c, str(len(ids)), ", ".join(f"`{i}`" for i in ids) if (a, b, c) != (a, a, a) else "–"]
                   for (a, b, c), ids in sorted(moves.items())])
    text = (f"The verdicts of `{previous.get('command', 'an earlier claims.json')}` (its statistics: "
            f"{previous.get('statistics', 'pooled (seed, episode) pairs, direction only')}) against these.")
    return [Heading("What changed since the earlier table"), Para(text + (f" New claims: {', '.join(new)}." if new
                                                                         else "")), table]


def claims_data(rows: Sequence[Row], found: Sequence[Inconsistency], **header: Any) -> dict[str, Any]:
    """The claims table as plain data (claims.json)."""
    def measure(r: Row) -> dict[str, Any] | None:
        got = r.measure
        if got is None:
            return None
        return {"value": got.value, "low": got.low, "high": got.high, "unit": got.unit, "n": list(got.n), "p": got.p,
                "p_holm": r.p_holm, "test_boundary": got.boundary, "spread": got.spread,
                "pooled": None if got.pooled is None else vars(got.pooled),
                "more_runs": None if r.more is None else vars(r.more)}

    return {**header, "claims": [
        {"id": r.claim.id, "text": r.claim.text, "where": r.claim.where, "kind": r.claim.kind, "test": r.claim.test,
         "study": r.claim.study, "condition": r.claim.condition, "to": r.claim.to or None, "metric": r.claim.metric,
         "methods": list(r.claim.methods),
         "paper": list(r.claim.paper) if isinstance(r.claim.paper, tuple) else r.claim.paper,
         "ours": measure(r), "verdict": r.verdict, "verdict_holm": r.holm, "paper_inside": r.paper_inside,
         "note": r.note} for r in rows],
        "counts": {"raw": {v: sum(r.verdict == v for r in rows) for v in VERDICTS},
                   "holm": {v: sum(r.holm == v for r in rows) for v in VERDICTS}},
        "inconsistencies": [{"id": x.id, "what": x.what, "where": x.where, "arithmetic": x.arithmetic,
                             "finding": x.finding, "verdict": x.verdict, "claim": x.claim or None} for x in found]}


def _cells_in_store(claims: Sequence[Claim], store: Path, *, traffic: str, profile: str) -> tuple[int, int]:
    """(cells of the claims' studies at their profiles that the store holds, cells of those studies)."""
    keys: set[str] = set()
    for at in {(c.study, profile or c.profile) for c in claims if c.kind != "untested"}:
        st = STUDIES[at[0] + TRAFFIC[traffic]]
        keys |= {c.key() for c in st.cells(st.profile(at[1]))}
    return len(keys & {r["key"] for r in load_results(store)}), len(keys)


def _read_previous(path: Path | None) -> dict[str, Any] | None:
    if path is None:
        return None
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError("--previous", str(path), f"an earlier claims.json ({exc.__class__.__name__})") from None
    if not isinstance(data, dict) or not isinstance(data.get("claims"), list):
        raise ConfigError("--previous", str(path), "an earlier claims.json (a mapping with a list of claims)")
    return data


STATISTICS = ("training runs as the unit (rliable's stratified bootstrap), tests of superiority, non-inferiority and "
              "equivalence, Holm-Bonferroni")
"""what claims.json says its verdicts rest on (read back by a later table's comparison)"""


def write_claims(store: Path, out: Path, *, claims_path: Path | None = None, traffic: str = "calibrated",
                 profile: str = "", command: str = "", resamples: int = BOOTSTRAP_RESAMPLES,
                 previous: Path | None = None) -> dict[str, Any]:
    """Measure the claims on ``store`` and write ``out`` (Markdown) and the same as JSON beside it
    (``out`` with suffix .json); every input is checked before either is written, and the two
    appear together. ``previous``: an earlier claims.json to compare the verdicts with. Returns the
    data of claims.json."""
    ClaimsSettings(store=store, profile=profile, traffic=traffic)
    if not (Path(store) / "cells").is_dir():
        raise ConfigError("store", str(store), "a results store (a folder with cells/)")
    earlier = _read_previous(previous)
    parsed = load_claims(claims_path)
    rows = judge(parsed.claims, store, traffic=traffic, profile=profile, margins=parsed.margins, resamples=resamples)
    used = profile or parsed.profile
    command = command or (f"uamp claims --store {store} --traffic {traffic}" + (f" --profile {profile}" if profile
                                                                                  else "") + f" --out {out}"
                          + (f" --previous {previous}" if previous else ""))
    cells = _cells_in_store(parsed.claims, store, traffic=traffic, profile=profile)
    md = to_markdown(claims_document(rows, parsed.inconsistencies, store=store, traffic=traffic, profile=used,
                                     cells=cells, command=command, margins=parsed.margins, resamples=resamples,
                                     previous=earlier))
    data = claims_data(rows, parsed.inconsistencies, store=str(store), traffic=traffic, profile=used,
                       cells={"in_store": cells[0], "of_studies": cells[1]}, claims_file=parsed.source, command=command,
                       statistics=STATISTICS, margins={m: vars(x) for m, x in parsed.margins.items()})
    out = Path(out)
    with atomic_path(out) as md_tmp, atomic_path(out.with_suffix(".json")) as json_tmp:
        md_tmp.write_text(md)
        json_tmp.write_text(json.dumps(jsonable(data), indent=2) + "\n")
    return data

