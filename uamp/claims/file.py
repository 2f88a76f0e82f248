"""The paper's claims as data: reading and checking a claims file (``uamp/experiments/claims.yaml``).

Each claim names the study, condition, metric and methods it is about, what the paper says (a
percentage, an ordering, a level, a gap that shrinks or grows) and the test that settles it
(:data:`TESTS`): superiority for a claimed effect, non-inferiority for a tie or a "not lower", and
equivalence for a level, the last two within the file's margin of the metric (:class:`Margin`).
The file's second part, the paper's inconsistencies, is hand arithmetic on its tables. How a claim
is measured is :mod:`uamp.claims.measure`; how the table is written, :mod:`uamp.claims.document`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

from uamp.claims.settings import TRAFFIC, ClaimsSettings  # noqa: F401  (re-exported)
from uamp.config import ConfigError
from uamp.experiments.grid import METRICS
from uamp.experiments.studies import CALIBRATED_STUDIES, STUDIES, Study, StudyError, read_yaml
from uamp.report import HIGHER_IS_BETTER

KINDS = ("relative_change", "ordering", "level", "gap_change", "untested")
"""what a claim says: (A - B) / B in %, A better than B, A's value, A's advantage over B smaller (or
larger) in another condition, or nothing an interval settles"""
METHODS_OF_KIND = {"relative_change": 2, "ordering": 2, "level": 1, "gap_change": 2}
GAP_CHANGES = {"smaller": -1, "larger": 1}
"""a gap change's paper value -> the sign it gives A's advantage at `to` minus at `condition`"""
INCONSISTENCY_VERDICTS = ("consistent", "rounding", "inconsistent", "unsupported", "doubtful")
TRAFFIC_NOTES: dict[str, str] = {
    "calibrated": "The studies at the paper's operating point (the presets `2lane`, `3lane`, `4lane`, docs/design.md, "
                  "\"Operating point\").",
    "freeflow": "The studies on wave 1's free-flow traffic (the `*-freeflow` presets: 1000 m, 20 m/s, HDVs near the "
                "limit), where every method drives near 19.5 m/s and efficiency hardly separates them; their P-DRL "
                "and MAPPO-PIS cells ran wave 1's models of those methods (docs/results/README.md). A verdict here is "
                "about that traffic, not the paper's.",
}
"""what the header of a claims table says about its traffic"""
CLAIM_FIELDS = ("id", "text", "where", "kind", "paper", "study", "condition", "to", "metric", "methods", "profile",
                "reason", "test")
TESTS = ("superiority", "non_inferiority", "equivalence")
"""how a claim is settled: its effect on the paper's side of 0; not worse than B by more than the metric's
margin (a tie, a "not lower"); within the margin of the paper's level"""
TESTS_OF_KIND = {"relative_change": ("superiority",), "ordering": ("superiority", "non_inferiority"),
                 "gap_change": ("superiority",), "level": ("equivalence",)}
"""the tests each kind of claim may ask for, its default first"""
INCONSISTENCY_FIELDS = ("id", "what", "where", "arithmetic", "finding", "verdict", "claim")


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
    test: str = ""
    """one of :data:`TESTS` (default: the kind's first, :data:`TESTS_OF_KIND`); '' for an untested claim"""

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
class Margin:
    """The largest difference of a metric a tie, a "not lower" or a level claim allows: an absolute one
    (in the metric's units) or a share of the reference (B's mean, or the paper's level)."""

    absolute: float = 0.0
    relative: float = 0.0

    def of(self, reference: float) -> float:
        """The margin in the metric's units beside ``reference``."""
        return self.absolute if self.relative == 0.0 else self.relative * abs(reference)

    def text(self) -> str:
        return f"{self.absolute:g}" if self.relative == 0.0 else f"{100 * self.relative:g}%"


@dataclass(frozen=True)
class ClaimsFile:
    """A claims file as read: its default profile, its margins, its claims and the paper's inconsistencies."""

    profile: str
    claims: tuple[Claim, ...]
    inconsistencies: tuple[Inconsistency, ...]
    source: str
    margins: Mapping[str, Margin] = field(default_factory=dict)
    """metric -> the margin of its non-inferiority and equivalence tests"""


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
    if (not isinstance(data, Mapping) or set(data) - {"profile", "margins", "claims", "inconsistencies"}
            or "claims" not in data):
        raise StudyError(source, "", "a claims file is a mapping of profile, margins, claims and inconsistencies")
    profile = data.get("profile", "paper")
    margins = _margins(data.get("margins", {}), source)
    claims = tuple(_claim(c, f"claims[{i}]", profile, source) for i, c in enumerate(_list(data["claims"], "claims",
                                                                                            source)))
    ids = [c.id for c in claims]
    for i, c in enumerate(claims):
        if c.id in ids[:i]:
            raise StudyError(source, f"claims[{i}].id", f"{c.id!r} is the id of an earlier claim")
        if c.test in ("non_inferiority", "equivalence") and c.metric not in margins:
            raise StudyError(source, f"claims[{i}].test", f"{c.test} needs a margin of {c.metric} in margins")
    found = tuple(_inconsistency(x, f"inconsistencies[{i}]", set(ids), source)
                  for i, x in enumerate(_list(data.get("inconsistencies", []), "inconsistencies", source)))
    return ClaimsFile(profile, claims, found, source, margins)


def _margins(value: Any, source: str) -> dict[str, Margin]:
    """``{metric: {abs: x} or {rel: x}}`` as margins (x a number >= 0; rel a share, 0.05 for 5%)."""
    if not isinstance(value, Mapping):
        raise StudyError.invalid(source, "margins", value, "a mapping of metric to {abs: x} or {rel: x}")
    out = {}
    for metric, m in value.items():
        where = f"margins.{metric}"
        if metric not in METRICS:
            raise StudyError.invalid(source, "margins", metric, f"one of {', '.join(METRICS)}")
        if (not isinstance(m, Mapping) or len(m) != 1 or next(iter(m)) not in ("abs", "rel")
                or not isinstance(next(iter(m.values())), (int, float)) or isinstance(next(iter(m.values())), bool)
                or not math.isfinite(next(iter(m.values()))) or next(iter(m.values())) < 0):
            raise StudyError.invalid(source, where, m, "{abs: x} or {rel: x}, a number x >= 0")
        out[metric] = Margin(absolute=float(m["abs"])) if "abs" in m else Margin(relative=float(m["rel"]))
    return out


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
        if "test" in c:
            raise StudyError(source, f"{where}.test", "an untested claim has no test")
        return Claim(c["id"], c["text"], c["where"], kind, str(c.get("paper", "qualitative")), reason=c["reason"])
    _fields(c, where, CLAIM_FIELDS, ("study", "condition", "metric") + (("to",) if kind == "gap_change" else ()),
            source)
    test = c.get("test", TESTS_OF_KIND[kind][0])
    if test not in TESTS_OF_KIND[kind]:
        raise StudyError.invalid(source, f"{where}.test", test, f"for a {kind}: {' or '.join(TESTS_OF_KIND[kind])}")
    claim = Claim(c["id"], c["text"], c["where"], kind, _paper(c.get("paper"), kind, f"{where}.paper", source),
                  study=c["study"], condition=c["condition"], to=c.get("to", ""), metric=c["metric"],
                  methods=tuple(c.get("methods") or ()), profile=c.get("profile", profile), test=test)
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


def study_for(claim: Claim, traffic: str) -> Study:
    """The study a claim is measured on: the one it names, or its twin on the other traffic."""
    name = claim.study + TRAFFIC[traffic]
    if name not in STUDIES:
        raise ConfigError("traffic", traffic, f"a traffic with study {name} (claim {claim.id})")
    return STUDIES[name]
