"""Evaluation metrics: pure functions from per-AV trip records to the paper's figures.

This module owns the definitions of the four metrics of the paper's section 5
("Evaluation Metrics") and docs/design.md, "Metrics" -- ``V_avg``, ``T_travel``,
``J_acc``, ``R_success`` -- plus the extras the report shows beside them (exit
counts, hard brakes, minimum time-to-collision, and ``Return``, the objective
the methods optimise: the undiscounted return per AV trip under the env's own
reward, term by term), the Student-t 95%
confidence interval used to report every figure over training seeds, and the
percentile-bootstrap intervals over evaluated episodes (one run's figure, and
paired differences between methods on the same episodes).

Everything here is a pure function of :class:`Trip` records (numpy and scipy, no
SUMO): the env and the evaluation loop fill the records, the report formats the
numbers. A trip is one AV in one episode; episode-level metrics average over
AV trips, as docs/design.md, "Definitions", fixes ("share of AV trips that arrive without
collision").
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

EXITS: tuple[str, ...] = ("arrived", "collided", "teleported", "timeout")
"""How an AV's trip can end (docs/design.md, "Exits"; ``infos[agent]["exit"]``)."""

COLLISION_CAUSES: tuple[str, ...] = ("rear-end", "struck-from-behind", "own-lane-change", "cut-in")
"""Why a collided trip collided, one cause each (docs/design.md, "Exits";
``infos[agent]["collision_cause"]``, classified in :mod:`uamp.env.collisions`)."""

REWARD_TERMS: tuple[str, ...] = ("efficiency", "collision", "arrival", "accel", "jerk")
"""The named terms of the env's reward, whose sum is an AV's reward of a decision (docs/design.md,
"Reward"; ``infos[agent]["rewards"]``). Computed in :mod:`uamp.env.rewards`, which takes the names
from here, as :mod:`uamp.env.collisions` does the causes: a :class:`Trip` carries its return term by
term and checks the names."""

RETURN_KEYS: tuple[str, ...] = ("Return", *(f"Return_{term}" for term in REWARD_TERMS))
"""The summary names of the return (:func:`summarize`): ``Return``, the mean undiscounted return per
AV trip, then ``Return_<term>``, each term's mean sum per AV trip (they add up to ``Return``)."""

HARD_BRAKE_MPS2: float = -4.0
"""Default hard-braking threshold [m/s^2]: SUMO's default passenger-car ``decel``
is 4.5 m/s^2, so an interval at -4 or below is close to a full service brake."""


@dataclass(frozen=True)
class Trip:
    """One AV's trip in one episode."""

    agent: str
    """the AV's agent id, e.g. ``"av_0"``"""
    exit: str
    """how the trip ended: one of :data:`EXITS`"""
    speeds_mps: tuple[float, ...]
    """speed after each decision step the AV took [m/s] (length = decisions)"""
    accels_mps2: tuple[float, ...]
    """realised mean longitudinal acceleration of each decision interval [m/s^2]"""
    min_ttc_s: float = math.inf
    """smallest time-to-collision observed on the trip [s]; inf if never closing in"""
    collision_cause: str | None = None
    """why a collided trip collided, one of :data:`COLLISION_CAUSES` (the env gives every
    collision one); None for every other exit"""
    return_terms: tuple[float, ...] = (0.0,) * len(REWARD_TERMS)
    """each reward term summed over the trip's decisions, in :data:`REWARD_TERMS` order (the weighted
    values of ``infos[agent]["rewards"]``); a mapping term -> sum may be given, a term it leaves out
    summing 0. All 0 for a trip without a decision, which earned no reward"""

    def __post_init__(self) -> None:
        if not isinstance(self.agent, str):
            raise ValueError(f"invalid agent={self.agent!r}: agent ids are strings")
        if self.exit not in EXITS:
            raise ValueError(f"invalid exit={self.exit!r}: one of {list(EXITS)}")
        if self.collision_cause is not None and (self.exit != "collided"
                                                 or self.collision_cause not in COLLISION_CAUSES):
            raise ValueError(f"invalid collision_cause={self.collision_cause!r} of a {self.exit!r} trip: "
                             f"one of {list(COLLISION_CAUSES)} for a collided trip, else None")
        # Stored as tuples of floats whatever sequence was passed, so a Trip
        # stays hashable and immutable (a list or a numpy array would not).
        speeds = tuple(float(v) for v in self.speeds_mps)
        accels = tuple(float(a) for a in self.accels_mps2)
        object.__setattr__(self, "speeds_mps", speeds)
        object.__setattr__(self, "accels_mps2", accels)
        if len(speeds) != len(accels):
            raise ValueError(
                f"invalid speeds_mps/accels_mps2 lengths {len(speeds)}/{len(accels)}: "
                "one speed and one acceleration per decision step, equal lengths"
            )
        # TraCI reports INVALID_DOUBLE_VALUE (-2**30) for a vehicle that has
        # left the network; a negative or non-finite speed is such a reading
        # leaking into the record, and would silently wreck V_avg.
        bad_speeds = [v for v in speeds if not (math.isfinite(v) and v >= 0.0)]
        if bad_speeds:
            raise ValueError(f"invalid speeds_mps value {bad_speeds[0]!r}: finite and >= 0 [m/s]")
        bad_accels = [a for a in accels if not math.isfinite(a)]
        if bad_accels:
            raise ValueError(f"invalid accels_mps2 value {bad_accels[0]!r}: finite [m/s^2]")
        min_ttc = float(self.min_ttc_s)
        if math.isnan(min_ttc) or min_ttc < 0.0:
            raise ValueError(f"invalid min_ttc_s={self.min_ttc_s!r}: >= 0 [s], inf if never closing in")
        object.__setattr__(self, "min_ttc_s", min_ttc)
        terms = _checked_return_terms(self.return_terms)
        if not speeds and any(terms):
            raise ValueError(f"invalid return_terms={terms!r} of a trip without a decision: all 0 (no reward)")
        object.__setattr__(self, "return_terms", terms)

    @property
    def decisions(self) -> int:
        """Number of decision steps the AV took (the paper's active duration T_i)."""
        return len(self.speeds_mps)

    @property
    def return_(self) -> float:
        """The trip's undiscounted return under the env's reward: its rewards summed over its
        decisions, which is its terms' sums summed (0 for a trip without a decision)."""
        return float(sum(self.return_terms))

    @property
    def returns_by_term(self) -> dict[str, float]:
        """Each reward term's sum over the trip, by name (:data:`REWARD_TERMS` order)."""
        return dict(zip(REWARD_TERMS, self.return_terms))

    @property
    def success(self) -> bool:
        """Arrived at the goal without collision.

        The env classifies a crashed AV as ``"collided"`` even though SUMO also
        lists it as arrived, so ``exit == "arrived"`` already excludes collisions.
        """
        return self.exit == "arrived"


def _checked_return_terms(value: Any) -> tuple[float, ...]:
    """A trip's ``return_terms`` as a tuple of finite floats in :data:`REWARD_TERMS` order, from that
    tuple or from a mapping term -> sum (a term left out sums 0); a ValueError names what is wrong.
    A tuple, not a dict, so that a Trip stays hashable and immutable."""
    if isinstance(value, Mapping):
        unknown = [name for name in value if name not in REWARD_TERMS]
        if unknown:
            raise ValueError(f"invalid return_terms term {unknown[0]!r}: one of {list(REWARD_TERMS)}")
        value = [value.get(name, 0.0) for name in REWARD_TERMS]
    terms = tuple(float(v) for v in value)
    if len(terms) != len(REWARD_TERMS):
        raise ValueError(f"invalid return_terms of {len(terms)} values: one per term of {list(REWARD_TERMS)}")
    bad = [v for v in terms if not math.isfinite(v)]
    if bad:
        raise ValueError(f"invalid return_terms value {bad[0]!r}: finite")
    return terms


def v_avg(trips: Iterable[Trip]) -> float:
    """Episodic average speed V_avg [m/s]: mean over AVs of each AV's mean speed.

    Paper section 5, "Episodic Average Speed". Each AV weighs the same whatever
    its trip length. AVs with no decision step have no speed sample and are
    skipped; nan if no AV has one.
    """
    per_av = [float(np.mean(t.speeds_mps)) for t in trips if t.decisions > 0]
    return float(np.mean(per_av)) if per_av else math.nan


def t_travel(trips: Iterable[Trip]) -> float:
    """Average travel time T_travel [decision steps]: mean decisions to reach the goal.

    Paper section 5, "Average Travel Time": only trips that reach the goal
    (successes) have a travel time; nan if there are none.
    """
    steps = [t.decisions for t in trips if t.success]
    return float(np.mean(steps)) if steps else math.nan


def j_acc(trips: Iterable[Trip]) -> float:
    """Acceleration cost J_acc [m/s^2]: mean over AVs of the RMS longitudinal acceleration.

    Paper section 5, equation of J_acc:
    ``J_acc = 1/|I| * sum_{i in I} sqrt(1/T_i * sum_{t=1}^{T_i} (alpha_t^i)^2)``.
    I is taken as the AVs with T_i > 0 (the term is undefined for T_i = 0);
    nan if there are none.
    """
    rms_per_av = [math.sqrt(float(np.mean(np.square(t.accels_mps2)))) for t in trips if t.decisions > 0]
    return float(np.mean(rms_per_av)) if rms_per_av else math.nan


def r_success(trips: Iterable[Trip]) -> float:
    """Success rate R_success in [0, 1]: share of AV trips that arrive without collision.

    Paper section 5, "Success Rate", counted per AV trip (docs/design.md, "Definitions");
    nan if there are no trips.
    """
    outcomes = [t.success for t in trips]
    return float(np.mean(outcomes)) if outcomes else math.nan


def mean_return(trips: Iterable[Trip]) -> float:
    """Return: mean over AV trips of each trip's undiscounted return under the env's own reward
    (:attr:`Trip.return_`), the objective the methods optimise, in reward units per trip.

    Every trip counts, as for R_success: an AV that entered and left without a decision earned
    nothing and counts with 0. nan if there are no trips.
    """
    returns = [t.return_ for t in trips]
    return float(np.mean(returns)) if returns else math.nan


def mean_return_terms(trips: Iterable[Trip]) -> dict[str, float]:
    """Each reward term's mean sum per AV trip, under its summary name ``Return_<term>``
    (:data:`RETURN_KEYS`, in :data:`REWARD_TERMS` order): where :func:`mean_return` comes from
    (efficiency earned, collision penalties paid, comfort costs). They add up to it; over the same
    trips, so an AV without a decision counts with 0 in each. nan for each if there are no trips."""
    terms = [t.return_terms for t in trips]
    if not terms:
        return dict.fromkeys(RETURN_KEYS[1:], math.nan)
    return {key: float(mean) for key, mean in zip(RETURN_KEYS[1:], np.mean(terms, axis=0))}


def exit_counts(trips: Iterable[Trip]) -> dict[str, int]:
    """Number of trips ending in each exit; all of :data:`EXITS` are keys, in that order."""
    counts = dict.fromkeys(EXITS, 0)
    for t in trips:
        counts[t.exit] += 1
    return counts


def collision_causes(trips: Iterable[Trip]) -> dict[str, int]:
    """Number of collided trips per cause; all of :data:`COLLISION_CAUSES` are keys, in that
    order. A collided trip recorded without a cause (never by the env) counts in none."""
    counts = dict.fromkeys(COLLISION_CAUSES, 0)
    for t in trips:
        if t.collision_cause is not None:
            counts[t.collision_cause] += 1
    return counts


def hard_brakes(trips: Iterable[Trip], threshold_mps2: float = HARD_BRAKE_MPS2) -> int:
    """Number of decision intervals with acceleration <= ``threshold_mps2``, over all trips."""
    if not (math.isfinite(threshold_mps2) and threshold_mps2 < 0.0):
        raise ValueError(f"invalid threshold_mps2={threshold_mps2!r}: a finite deceleration < 0 [m/s^2]")
    return sum(sum(1 for a in t.accels_mps2 if a <= threshold_mps2) for t in trips)


def min_ttc(trips: Iterable[Trip]) -> float:
    """Smallest time-to-collision over all trips [s]; inf if there are none."""
    return min((t.min_ttc_s for t in trips), default=math.inf)


def summarize(trips: Iterable[Trip]) -> dict[str, Any]:
    """Every metric of a set of trips, under the names the report and ``metrics.jsonl`` use."""
    trips = list(trips)  # read more than once below
    counts = exit_counts(trips)
    return {
        "V_avg": v_avg(trips),
        "T_travel": t_travel(trips),
        "J_acc": j_acc(trips),
        "R_success": r_success(trips),
        "Return": mean_return(trips),
        **mean_return_terms(trips),
        "collisions": counts["collided"],
        "teleports": counts["teleported"],
        "timeouts": counts["timeout"],
        "arrived": counts["arrived"],
        "av_trips": len(trips),
        "hard_brakes": hard_brakes(trips),
        "min_ttc_s": min_ttc(trips),
        "collision_causes": collision_causes(trips),
    }


def student_t_critical(df: int, confidence: float = 0.95) -> float:
    """The two-sided Student-t critical value: t with P(|T| <= t) = ``confidence``, i.e.
    scipy's quantile at (1 + confidence) / 2. E.g. df=1: 12.706, df=2: 4.303, df=9: 2.262,
    df=30: 2.042, df -> inf: 1.960."""
    if isinstance(df, bool) or not isinstance(df, (int, np.integer)) or df < 1:
        raise ValueError(f"invalid df={df!r}: an integer >= 1")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"invalid confidence={confidence!r}: strictly between 0 and 1")
    return float(stats.t.ppf(0.5 + confidence / 2.0, int(df)))


def mean_ci95(values: Iterable[float]) -> tuple[float, float, float]:
    """Mean and Student-t 95% confidence interval of the mean: ``(mean, low, high)``.

    docs/design.md ("Confidence intervals and seeds") reports every figure as mean and 95% CI over training
    seeds: half-width = t_{0.975, n-1} * s / sqrt(n) with s the sample standard
    deviation (ddof=1). nan values (e.g. a seed with no successful trip, whose
    T_travel is nan) are ignored; with one value low = high = mean; with none,
    all three are nan. An infinite value makes the mean infinite (or nan) and
    the bounds nan.
    """
    x = np.asarray(list(values), dtype=np.float64)
    x = x[~np.isnan(x)]
    n = x.size
    if n == 0:
        return math.nan, math.nan, math.nan
    if not np.all(np.isfinite(x)):
        with np.errstate(invalid="ignore"):  # inf + -inf: the mean is nan, by design
            return float(np.mean(x)), math.nan, math.nan
    mean = float(np.mean(x))
    if n == 1:
        return mean, mean, mean
    half_width = student_t_critical(n - 1) * float(np.std(x, ddof=1)) / math.sqrt(n)
    return mean, mean - half_width, mean + half_width


BOOTSTRAP_RESAMPLES = 10_000
"""resamples of a bootstrap interval, unless asked otherwise"""


def bootstrap_ci95(values: Iterable[float], weights: Iterable[float] | None = None, *,
                   resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> tuple[float, float, float]:
    """Mean and percentile-bootstrap 95% interval of the mean: ``(mean, low, high)``.

    The values (e.g. one per evaluated episode) are resampled with replacement, ``resamples``
    times, by ``numpy.random.default_rng(seed)``, so the interval is reproducible; low and high
    are the 2.5% and 97.5% quantiles of the resampled means. With ``weights`` (one per value,
    >= 0) the mean is ``sum(w x) / sum(w)`` in the sample and in every resample (an episode's
    success share weighted by its trips gives the share over all trips). nan values are dropped
    with their weights; with one value low = high = mean; with none, all three are nan.
    """
    x = np.asarray(list(values), dtype=np.float64)
    w = np.ones_like(x) if weights is None else np.asarray(list(weights), dtype=np.float64)
    if w.shape != x.shape:
        raise ValueError(f"{x.size} values but {w.size} weights")
    if np.any(w < 0) or not np.all(np.isfinite(w)):
        raise ValueError("weights must be finite and >= 0")
    if not (isinstance(resamples, int) and resamples >= 1):
        raise ValueError(f"invalid resamples={resamples!r}: an integer >= 1")
    keep = ~np.isnan(x)
    x, w = x[keep], w[keep]
    if x.size == 0 or w.sum() == 0:
        return math.nan, math.nan, math.nan
    mean = float(np.sum(w * x) / np.sum(w))
    if x.size == 1:
        return mean, mean, mean
    idx = _resample_indices(x.size, resamples, seed)
    wi = w[idx]
    with np.errstate(invalid="ignore", divide="ignore"):  # a resample of zero weights has no mean
        means = np.sum(wi * x[idx], axis=1) / np.sum(wi, axis=1)
    low, high = np.nanquantile(means, [0.025, 0.975])
    return mean, float(low), float(high)


def _resample_indices(n: int, resamples: int, seed: int) -> np.ndarray:
    """``resamples`` rows of ``n`` indices drawn with replacement from ``range(n)`` by
    ``numpy.random.default_rng(seed)``: the resamples of every bootstrap here."""
    return np.random.default_rng(seed).integers(0, n, size=(resamples, n))


def paired_bootstrap_ci95(a: Iterable[float], b: Iterable[float], *, resamples: int = BOOTSTRAP_RESAMPLES,
                          seed: int = 0) -> tuple[float, float, float]:
    """Mean difference ``a - b`` of paired values (``a[i]`` and ``b[i]`` measured on the same unit,
    e.g. two methods on the same episode) and its percentile-bootstrap 95% interval: the units
    are resampled, each with both of its values (:func:`bootstrap_ci95` of the differences). A
    pair with a nan is dropped."""
    x, y = np.asarray(list(a), dtype=np.float64), np.asarray(list(b), dtype=np.float64)
    if x.shape != y.shape:
        raise ValueError(f"paired values need equal lengths, not {x.size} and {y.size}")
    return bootstrap_ci95(x - y, resamples=resamples, seed=seed)


def two_sample_bootstrap_ci95(a: Iterable[float], b: Iterable[float], *, resamples: int = BOOTSTRAP_RESAMPLES,
                              seed: int = 0) -> tuple[float, float, float]:
    """Difference of the means of two independent samples, ``mean(a) - mean(b)``, and its
    percentile-bootstrap 95% interval: each sample is resampled on its own (no unit of one has a
    partner in the other, e.g. two conditions evaluated on different traffic), ``a`` by
    ``numpy.random.default_rng(seed)`` and ``b`` by ``seed + 1``. nan values are dropped; with one
    value on each side low = high = the difference, with an empty side all three are nan."""
    x, y = np.asarray(list(a), dtype=np.float64), np.asarray(list(b), dtype=np.float64)
    if not (isinstance(resamples, int) and resamples >= 1):
        raise ValueError(f"invalid resamples={resamples!r}: an integer >= 1")
    x, y = x[~np.isnan(x)], y[~np.isnan(y)]
    if x.size == 0 or y.size == 0:
        return math.nan, math.nan, math.nan
    difference = float(np.mean(x) - np.mean(y))
    if x.size == 1 and y.size == 1:
        return difference, difference, difference
    differences = (np.mean(x[_resample_indices(x.size, resamples, seed)], axis=1)
                   - np.mean(y[_resample_indices(y.size, resamples, seed + 1)], axis=1))
    low, high = np.quantile(differences, [0.025, 0.975])
    return difference, float(low), float(high)


def paired_relative_bootstrap_ci95(a: Iterable[float], b: Iterable[float], *, resamples: int = BOOTSTRAP_RESAMPLES,
                                   seed: int = 0) -> tuple[float, float, float]:
    """Relative change ``(mean(a) - mean(b)) / mean(b)`` of paired values (a fraction: -0.2 is "a is
    20% below b") and its percentile-bootstrap 95% interval: the pairs are resampled as by
    :func:`paired_bootstrap_ci95` (the same draws for the same seed), each resample giving the
    ratio of its two means. A pair with a nan is dropped; with one pair low = high = the change,
    with none (or mean(b) = 0) all three are nan."""
    x, y = np.asarray(list(a), dtype=np.float64), np.asarray(list(b), dtype=np.float64)
    if x.shape != y.shape:
        raise ValueError(f"paired values need equal lengths, not {x.size} and {y.size}")
    if not (isinstance(resamples, int) and resamples >= 1):
        raise ValueError(f"invalid resamples={resamples!r}: an integer >= 1")
    keep = ~(np.isnan(x) | np.isnan(y))
    x, y = x[keep], y[keep]
    if x.size == 0 or np.mean(y) == 0:
        return math.nan, math.nan, math.nan
    change = float((np.mean(x) - np.mean(y)) / np.mean(y))
    if x.size == 1:
        return change, change, change
    idx = _resample_indices(x.size, resamples, seed)
    with np.errstate(invalid="ignore", divide="ignore"):  # a resample whose b's mean is 0 has no ratio
        mean_y = np.mean(y[idx], axis=1)
        changes = (np.mean(x[idx], axis=1) - mean_y) / mean_y
    changes[~np.isfinite(changes)] = np.nan
    low, high = np.nanquantile(changes, [0.025, 0.975])
    return change, float(low), float(high)


__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "COLLISION_CAUSES",
    "EXITS",
    "HARD_BRAKE_MPS2",
    "RETURN_KEYS",
    "REWARD_TERMS",
    "Trip",
    "bootstrap_ci95",
    "collision_causes",
    "exit_counts",
    "hard_brakes",
    "j_acc",
    "mean_ci95",
    "mean_return",
    "mean_return_terms",
    "min_ttc",
    "paired_bootstrap_ci95",
    "paired_relative_bootstrap_ci95",
    "r_success",
    "roc_auc",
    "student_t_critical",
    "summarize",
    "t_travel",
    "two_sample_bootstrap_ci95",
    "v_avg",
]


def roc_auc(scores: Iterable[float], labels: Iterable[bool]) -> float:
    """Area under the ROC curve of ``scores`` separating the True ``labels`` from the False ones:
    the probability that a random positive scores above a random negative, ties counting one half
    (the Mann-Whitney U statistic over n_pos n_neg). NaN without both classes."""
    s = np.asarray(list(scores), dtype=np.float64)
    y = np.asarray(list(labels), dtype=bool)
    if s.shape != y.shape or s.ndim != 1:
        raise ValueError(f"scores and labels must be 1-D of one length, got {s.shape} and {y.shape}")
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return math.nan
    order = np.argsort(s, kind="stable")
    ranks = np.empty(len(s))
    ranks[order] = np.arange(1, len(s) + 1)
    _, inverse, counts = np.unique(s, return_inverse=True, return_counts=True)
    # ties share the mean of their ranks
    sums = np.bincount(inverse, weights=ranks)
    ranks = (sums / counts)[inverse]
    return float((ranks[y].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))
