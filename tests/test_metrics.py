"""Tests of uamp.metrics against hand-computed trajectories (docs/design.md, "Metrics")."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from uamp.metrics import (
    COLLISION_CAUSES,
    EXITS,
    RETURN_KEYS,
    REWARD_TERMS,
    Trip,
    bootstrap_ci95,
    collision_causes,
    exit_counts,
    hard_brakes,
    j_acc,
    mean_ci95,
    mean_return,
    mean_return_terms,
    min_ttc,
    paired_bootstrap_ci95,
    r_success,
    student_t_critical,
    summarize,
    t_travel,
    v_avg,
)


def two_avs() -> list[Trip]:
    """av_0 arrives after 2 decisions, av_1 collides after 1."""
    return [
        Trip("av_0", "arrived", speeds_mps=(10.0, 20.0), accels_mps2=(1.0, -1.0), min_ttc_s=3.5,
             return_terms={"efficiency": 1.25, "accel": -0.2, "jerk": -0.05}),
        Trip("av_1", "collided", speeds_mps=(30.0,), accels_mps2=(2.0,), min_ttc_s=0.4, collision_cause="cut-in",
             return_terms={"efficiency": 1.0, "collision": -20.0, "accel": -0.04}),
    ]


# --- Trip -------------------------------------------------------------------


def test_trip_properties() -> None:
    arrived, collided = two_avs()
    assert arrived.decisions == 2
    assert collided.decisions == 1
    assert arrived.success is True
    assert collided.success is False


@pytest.mark.parametrize("exit_", ["collided", "teleported", "timeout"])
def test_only_arrival_is_a_success(exit_: str) -> None:
    assert Trip("av_0", exit_, (10.0,), (0.0,)).success is False


def test_trip_stores_sequences_as_float_tuples_and_is_hashable() -> None:
    trip = Trip("av_0", "arrived", [10, 20], [1, -1])  # type: ignore[arg-type]
    assert trip.speeds_mps == (10.0, 20.0)
    assert trip.accels_mps2 == (1.0, -1.0)
    assert isinstance(trip.speeds_mps, tuple) and all(isinstance(v, float) for v in trip.speeds_mps)
    assert hash(trip) == hash(Trip("av_0", "arrived", (10.0, 20.0), (1.0, -1.0)))
    assert trip.min_ttc_s == math.inf


def test_a_trips_return_is_the_sum_of_its_terms_kept_in_the_terms_order() -> None:
    arrived, collided = two_avs()
    assert arrived.return_terms == (1.25, 0.0, 0.0, -0.2, -0.05)  # REWARD_TERMS order, a term left out is 0
    assert arrived.return_ == pytest.approx(1.0) and collided.return_ == pytest.approx(-19.04)
    assert list(collided.returns_by_term) == list(REWARD_TERMS) and collided.returns_by_term["collision"] == -20.0
    assert Trip("av_0", "arrived", (10.0,), (0.0,)).return_ == 0.0  # none given: every term 0
    same = Trip("av_0", "arrived", (10.0, 20.0), (1.0, -1.0), min_ttc_s=3.5, return_terms=[1.25, 0, 0, -0.2, -0.05])
    assert same == arrived and hash(same) == hash(arrived)


@pytest.mark.parametrize(("terms", "message"), [
    ({"speed": 1.0}, "term 'speed'"), ((1.0, 2.0), "of 2 values"), ((math.nan, 0.0, 0.0, 0.0, 0.0), "finite"),
    ({"collision": -math.inf}, "finite")])
def test_trip_rejects_unknown_missing_or_non_finite_return_terms(terms, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Trip("av_0", "collided", (10.0,), (0.0,), return_terms=terms)


def test_a_trip_without_a_decision_has_return_0_in_every_term() -> None:
    assert Trip("av_0", "collided", (), ()).return_terms == (0.0,) * len(REWARD_TERMS)
    with pytest.raises(ValueError, match="without a decision"):
        Trip("av_0", "collided", (), (), return_terms={"collision": -20.0})


def test_return_is_the_mean_per_trip_an_early_exit_counting_0() -> None:
    trips = [*two_avs(), Trip("av_2", "collided", (), ())]
    assert mean_return(trips) == pytest.approx((1.0 - 19.04) / 3)
    terms = mean_return_terms(trips)
    assert list(terms) == list(RETURN_KEYS[1:]) and terms["Return_collision"] == pytest.approx(-20.0 / 3)
    assert sum(terms.values()) == pytest.approx(mean_return(trips))
    assert math.isnan(mean_return([])) and all(math.isnan(v) for v in mean_return_terms([]).values())


def test_trip_rejects_unknown_exit_naming_allowed_values() -> None:
    with pytest.raises(ValueError, match=r"exit='crashed'.*'arrived', 'collided', 'teleported', 'timeout'"):
        Trip("av_0", "crashed", (10.0,), (0.0,))


def test_trip_rejects_unequal_lengths() -> None:
    with pytest.raises(ValueError, match=r"lengths 2/1.*equal lengths"):
        Trip("av_0", "arrived", (10.0, 20.0), (1.0,))


@pytest.mark.parametrize("speed", [-(2.0**30), -0.1, math.nan, math.inf])
def test_trip_rejects_invalid_speed(speed: float) -> None:
    # -2**30 is TraCI's INVALID_DOUBLE_VALUE for a vehicle that has left.
    with pytest.raises(ValueError, match=r"invalid speeds_mps value .*finite and >= 0"):
        Trip("av_0", "arrived", (10.0, speed), (0.0, 0.0))


@pytest.mark.parametrize("accel", [math.nan, -math.inf])
def test_trip_rejects_non_finite_accel(accel: float) -> None:
    with pytest.raises(ValueError, match=r"invalid accels_mps2 value"):
        Trip("av_0", "arrived", (10.0,), (accel,))


@pytest.mark.parametrize("ttc", [-1.0, math.nan])
def test_trip_rejects_invalid_min_ttc(ttc: float) -> None:
    with pytest.raises(ValueError, match=r"invalid min_ttc_s=.*>= 0"):
        Trip("av_0", "arrived", (10.0,), (0.0,), min_ttc_s=ttc)


def test_trip_rejects_non_string_agent() -> None:
    with pytest.raises(ValueError, match=r"invalid agent=0: agent ids are strings"):
        Trip(0, "arrived", (10.0,), (0.0,))  # type: ignore[arg-type]


# --- the paper's four metrics -----------------------------------------------


def test_v_avg_two_avs() -> None:
    # av_0 mean (10 + 20)/2 = 15, av_1 mean 30 -> (15 + 30)/2 = 22.5
    assert v_avg(two_avs()) == pytest.approx(22.5)


def test_v_avg_weighs_each_av_equally_not_each_step() -> None:
    trips = [Trip("av_0", "arrived", (10.0,), (0.0,)), Trip("av_1", "arrived", (20.0, 20.0, 20.0), (0.0, 0.0, 0.0))]
    # per AV: (10 + 20)/2 = 15; pooling the four steps would give 70/4 = 17.5
    assert v_avg(trips) == pytest.approx(15.0)


def test_t_travel_counts_successes_only() -> None:
    # av_0 arrived after 2 decisions; the collided av_1 has no travel time
    assert t_travel(two_avs()) == pytest.approx(2.0)


def test_collided_trip_never_enters_t_travel_or_success() -> None:
    trips = [
        Trip("av_0", "arrived", (10.0,) * 4, (0.0,) * 4),
        Trip("av_1", "arrived", (10.0,) * 6, (0.0,) * 6),
        Trip("av_2", "collided", (10.0,) * 100, (0.0,) * 100),
    ]
    assert t_travel(trips) == pytest.approx((4 + 6) / 2)
    assert r_success(trips) == pytest.approx(2 / 3)


def test_j_acc_two_avs() -> None:
    # av_0 sqrt((1^2 + (-1)^2)/2) = 1, av_1 sqrt(2^2/1) = 2 -> (1 + 2)/2 = 1.5
    assert j_acc(two_avs()) == pytest.approx(1.5)


def test_j_acc_is_mean_of_per_av_rms() -> None:
    trips = [Trip("av_0", "arrived", (10.0, 10.0), (3.0, 4.0)), Trip("av_1", "arrived", (10.0,) * 4, (0.0,) * 4)]
    # av_0 sqrt((9 + 16)/2) = sqrt(12.5) = 3.5355339, av_1 0 -> 1.7677670
    # (pooled RMS would be sqrt(25/6) = 2.04; mean |a| would be 0.875 per step)
    assert j_acc(trips) == pytest.approx(math.sqrt(12.5) / 2)
    assert j_acc(trips) == pytest.approx(1.7677670, abs=1e-7)


def test_r_success_two_avs() -> None:
    assert r_success(two_avs()) == pytest.approx(0.5)


def test_zero_decision_trip_is_skipped_by_speed_and_comfort_but_counted_as_trip() -> None:
    trips = [*two_avs(), Trip("av_2", "teleported", (), ())]
    assert trips[2].decisions == 0
    assert v_avg(trips) == pytest.approx(22.5)
    assert j_acc(trips) == pytest.approx(1.5)
    assert r_success(trips) == pytest.approx(1 / 3)
    assert exit_counts(trips)["teleported"] == 1


def test_metrics_of_no_trips_are_nan() -> None:
    assert math.isnan(v_avg([]))
    assert math.isnan(t_travel([]))
    assert math.isnan(j_acc([]))
    assert math.isnan(r_success([]))


def test_speed_and_comfort_nan_when_no_av_took_a_decision() -> None:
    trips = [Trip("av_0", "timeout", (), ())]
    assert math.isnan(v_avg(trips))
    assert math.isnan(j_acc(trips))
    assert math.isnan(t_travel(trips))
    assert r_success(trips) == 0.0


# --- extras -----------------------------------------------------------------


def test_exit_counts_has_all_four_keys_in_order() -> None:
    assert exit_counts([]) == {"arrived": 0, "collided": 0, "teleported": 0, "timeout": 0}
    assert list(exit_counts([])) == list(EXITS)
    trips = [*two_avs(), Trip("av_2", "timeout", (5.0,), (0.0,)), Trip("av_3", "collided", (5.0,), (0.0,))]
    assert exit_counts(trips) == {"arrived": 1, "collided": 2, "teleported": 0, "timeout": 1}


def test_collision_causes_count_every_cause_and_have_all_four_keys_in_order() -> None:
    assert COLLISION_CAUSES == ("rear-end", "struck-from-behind", "own-lane-change", "cut-in")
    assert collision_causes([]) == {"rear-end": 0, "struck-from-behind": 0, "own-lane-change": 0, "cut-in": 0}
    assert list(collision_causes([])) == list(COLLISION_CAUSES)
    trips = [*two_avs(), Trip("av_2", "collided", (5.0,), (0.0,), collision_cause="rear-end"),
             Trip("av_3", "collided", (5.0,), (0.0,), collision_cause="rear-end"),
             Trip("av_4", "collided", (5.0,), (0.0,))]  # no cause recorded: counted in no cause
    assert collision_causes(trips) == {"rear-end": 2, "struck-from-behind": 0, "own-lane-change": 0, "cut-in": 1}


@pytest.mark.parametrize("exit_, cause", [("arrived", "rear-end"), ("timeout", "cut-in"), ("collided", "crash"),
                                          ("collided", "rear_end")])
def test_a_cause_belongs_to_a_collided_trip_and_is_one_of_the_four(exit_: str, cause: str) -> None:
    with pytest.raises(ValueError, match=f"invalid collision_cause='{cause}' of a '{exit_}' trip"):
        Trip("av_0", exit_, (10.0,), (0.0,), collision_cause=cause)


def test_hard_brakes_counts_intervals_at_or_below_threshold() -> None:
    trips = [
        Trip("av_0", "arrived", (20.0, 16.0, 12.0), (-4.0, -3.99, -5.0)),
        Trip("av_1", "collided", (10.0, 2.0), (-8.0, 0.0)),
    ]
    assert hard_brakes(trips) == 3  # -4.0 (inclusive), -5.0, -8.0
    assert hard_brakes(trips, threshold_mps2=-5.0) == 2  # -5.0, -8.0
    assert hard_brakes(trips, threshold_mps2=-9.0) == 0
    assert hard_brakes([]) == 0


@pytest.mark.parametrize("threshold", [0.0, 1.0, math.nan, -math.inf])
def test_hard_brakes_rejects_non_deceleration_threshold(threshold: float) -> None:
    with pytest.raises(ValueError, match=r"invalid threshold_mps2=.*deceleration < 0"):
        hard_brakes(two_avs(), threshold_mps2=threshold)


def test_min_ttc() -> None:
    assert min_ttc(two_avs()) == pytest.approx(0.4)
    assert min_ttc([Trip("av_0", "arrived", (10.0,), (0.0,))]) == math.inf
    assert min_ttc([]) == math.inf


def test_summarize_two_avs() -> None:
    summary = summarize(two_avs())
    assert summary == {
        "V_avg": pytest.approx(22.5),
        "T_travel": pytest.approx(2.0),
        "J_acc": pytest.approx(1.5),
        "R_success": pytest.approx(0.5),
        "Return": pytest.approx((1.0 - 19.04) / 2),
        "Return_efficiency": pytest.approx(1.125),
        "Return_collision": pytest.approx(-10.0),
        "Return_arrival": 0.0,
        "Return_accel": pytest.approx(-0.12),
        "Return_jerk": pytest.approx(-0.025),
        "collisions": 1,
        "teleports": 0,
        "timeouts": 0,
        "arrived": 1,
        "av_trips": 2,
        "hard_brakes": 0,
        "min_ttc_s": pytest.approx(0.4),
        "collision_causes": {"rear-end": 0, "struck-from-behind": 0, "own-lane-change": 0, "cut-in": 1},
    }


def test_summarize_reads_a_generator_once_only() -> None:
    summary = summarize(trip for trip in two_avs())
    assert summary["V_avg"] == pytest.approx(22.5)
    assert summary["av_trips"] == 2


def test_summarize_of_no_trips() -> None:
    summary = summarize([])
    assert all(math.isnan(summary[k]) for k in ("V_avg", "T_travel", "J_acc", "R_success", *RETURN_KEYS))
    assert summary["av_trips"] == 0
    assert summary["collisions"] == summary["arrived"] == summary["hard_brakes"] == 0
    assert summary["min_ttc_s"] == math.inf


# --- Student-t confidence interval ------------------------------------------


@pytest.mark.parametrize(
    ("df", "expected"),
    # two-sided 95% critical values from the standard t table
    [(1, 12.706), (2, 4.303), (3, 3.182), (5, 2.571), (7, 2.365), (10, 2.228), (30, 2.042), (60, 2.000),
     (120, 1.980), (1000, 1.962)],
)
def test_student_t_critical_matches_table(df: int, expected: float) -> None:
    assert student_t_critical(df) == pytest.approx(expected, abs=5e-4)


def test_student_t_critical_closed_forms_and_limit() -> None:
    # df=1 is Cauchy: t = tan(pi/2 * 0.95); df=2: t = sqrt(2 c^2 / (1 - c^2)) for coverage c
    assert student_t_critical(1) == pytest.approx(math.tan(math.pi / 2 * 0.95), rel=1e-12)
    assert student_t_critical(2) == pytest.approx(math.sqrt(2 * 0.95**2 / (1 - 0.95**2)), rel=1e-12)
    # large df: the normal 97.5% quantile z plus the first Cornish-Fisher term (z^3 + z) / (4 df)
    z = 1.959963985
    assert student_t_critical(100_000) == pytest.approx(z + (z**3 + z) / (4 * 100_000), abs=1e-7)
    assert student_t_critical(4, confidence=0.99) == pytest.approx(4.604, abs=5e-4)


@pytest.mark.parametrize(("df", "confidence"), [(0, 0.95), (1.5, 0.95), (True, 0.95), (3, 1.0), (3, 0.0)])
def test_student_t_critical_rejects_bad_input(df: int, confidence: float) -> None:
    with pytest.raises(ValueError, match=r"invalid (df|confidence)="):
        student_t_critical(df, confidence)


def test_mean_ci95_three_values() -> None:
    mean, low, high = mean_ci95([1.0, 2.0, 3.0])
    half_width = 4.303 * 1.0 / math.sqrt(3)  # s = 1, t_{0.975, 2} = 4.303
    assert mean == pytest.approx(2.0)
    assert low == pytest.approx(2.0 - half_width, abs=1e-3)
    assert high == pytest.approx(2.0 + half_width, abs=1e-3)


def test_mean_ci95_eight_values() -> None:
    # mean 5, s = sqrt(32/7) = 2.13809, t_{0.975, 7} = 2.365 -> half-width 1.7877
    mean, low, high = mean_ci95([2, 4, 4, 4, 5, 5, 7, 9])
    assert mean == pytest.approx(5.0)
    assert high - mean == pytest.approx(2.365 * math.sqrt(32 / 7) / math.sqrt(8), abs=1e-3)
    assert mean - low == pytest.approx(high - mean)


def test_mean_ci95_single_value_has_zero_width() -> None:
    assert mean_ci95([5.0]) == (5.0, 5.0, 5.0)


def test_mean_ci95_ignores_nan() -> None:
    # [1, 3]: mean 2, s = sqrt(2), half-width 12.706 * sqrt(2)/sqrt(2) = 12.706
    mean, low, high = mean_ci95([1.0, math.nan, 3.0])
    assert mean == pytest.approx(2.0)
    assert low == pytest.approx(2.0 - 12.706, abs=1e-3)
    assert high == pytest.approx(2.0 + 12.706, abs=1e-3)
    assert mean_ci95([math.nan, 4.0]) == (4.0, 4.0, 4.0)


def test_mean_ci95_of_nothing_is_nan() -> None:
    assert all(math.isnan(x) for x in mean_ci95([]))
    assert all(math.isnan(x) for x in mean_ci95([math.nan, math.nan]))


def test_mean_ci95_with_infinity_has_nan_bounds() -> None:
    mean, low, high = mean_ci95([1.0, math.inf])
    assert mean == math.inf
    assert math.isnan(low) and math.isnan(high)


def test_mean_ci95_identical_values_have_zero_width() -> None:
    assert mean_ci95([0.75, 0.75, 0.75, 0.75]) == pytest.approx((0.75, 0.75, 0.75))


# --- bootstrap intervals over episodes ----------------------------------------

def test_bootstrap_ci95_matches_the_exact_bootstrap_distribution_of_a_small_sample() -> None:
    # n = 4: the bootstrap distribution of the mean is that of the 4**4 equally likely ordered
    # resamples, enumerated here; the Monte Carlo bounds must sit at its 2.5% and 97.5% points
    values = [0.0, 1.0, 2.0, 10.0]
    exact = np.sort([sum(c) / 4 for c in itertools.product(values, repeat=4)])
    mean, low, high = bootstrap_ci95(values, resamples=20_000, seed=3)
    assert mean == pytest.approx(13 / 4)
    below_low, upto_low = np.mean(exact < low - 1e-12), np.mean(exact <= low + 1e-12)
    assert below_low <= 0.025 + 0.005 and upto_low >= 0.025 - 0.005
    below_high, upto_high = np.mean(exact < high - 1e-12), np.mean(exact <= high + 1e-12)
    assert below_high <= 0.975 + 0.005 and upto_high >= 0.975 - 0.005


def test_bootstrap_ci95_of_a_large_sample_is_the_normal_interval() -> None:
    # n = 400 from a skew-free distribution: the percentile interval is mean +- 1.96 sigma / sqrt(n),
    # sigma the sample's standard deviation (ddof 0: the bootstrap's own)
    x = np.random.default_rng(12345).normal(5.0, 2.0, size=400)
    half = 1.959964 * np.std(x) / math.sqrt(400)
    mean, low, high = bootstrap_ci95(x, seed=0)
    assert mean == pytest.approx(float(np.mean(x)))
    assert low == pytest.approx(mean - half, abs=0.05 * half)
    assert high == pytest.approx(mean + half, abs=0.05 * half)
    assert low < mean < high


def test_bootstrap_ci95_weights_give_the_pooled_share_and_a_reproducible_interval() -> None:
    # three episodes: 1 of 2, 2 of 2 and 0 of 1 trips arrived -> 3 of 5 over all trips
    shares, trips = [0.5, 1.0, 0.0], [2, 2, 1]
    mean, low, high = bootstrap_ci95(shares, trips, seed=7)
    assert mean == pytest.approx(3 / 5)
    assert 0.0 <= low <= mean <= high <= 1.0
    assert bootstrap_ci95(shares, trips, seed=7) == (mean, low, high)  # a fixed-seed Generator
    assert bootstrap_ci95(shares, seed=7)[0] == pytest.approx(0.5)  # unweighted: the mean of the shares


def test_bootstrap_ci95_edge_cases() -> None:
    assert bootstrap_ci95([0.4]) == (0.4, 0.4, 0.4)
    assert bootstrap_ci95([0.4, math.nan]) == (0.4, 0.4, 0.4)  # nan dropped with its weight
    assert all(math.isnan(v) for v in bootstrap_ci95([]))
    assert bootstrap_ci95([0.3, 0.3, 0.3]) == pytest.approx((0.3, 0.3, 0.3))
    with pytest.raises(ValueError, match="weights"):
        bootstrap_ci95([0.1, 0.2], [1.0])
    with pytest.raises(ValueError, match="weights"):
        bootstrap_ci95([0.1, 0.2], [1.0, -1.0])


def test_paired_bootstrap_is_the_bootstrap_of_the_differences_and_narrower_than_unpaired() -> None:
    rng = np.random.default_rng(0)
    common = rng.uniform(0.0, 1.0, size=40)  # episodes differ a lot; the methods by a little
    b = common
    a = common + 0.05 + rng.normal(0.0, 0.01, size=40)
    mean, low, high = paired_bootstrap_ci95(a, b, seed=1)
    assert mean == pytest.approx(float(np.mean(a - b)))
    assert (mean, low, high) == bootstrap_ci95(a - b, seed=1)
    assert low < mean < high and low > 0.0
    _, ua_low, ua_high = bootstrap_ci95(a, seed=1)
    _, ub_low, ub_high = bootstrap_ci95(b, seed=1)
    assert high - low < 0.2 * ((ua_high - ua_low) + (ub_high - ub_low)) / 2  # pairing removes the episodes' spread
    assert paired_bootstrap_ci95(b + 0.25, b) == pytest.approx((0.25, 0.25, 0.25))  # a constant shift: no width
    assert paired_bootstrap_ci95([1.0, math.nan, 0.0], [0.0, 0.0, math.nan]) == (1.0, 1.0, 1.0)  # only pair 0
    with pytest.raises(ValueError, match="equal lengths"):
        paired_bootstrap_ci95([1.0], [1.0, 2.0])


def test_more_episodes_of_the_same_spread_narrow_the_interval() -> None:
    d = [0.1, -0.1, 0.3, 0.0, 0.2]
    _, low_5, high_5 = bootstrap_ci95(d, seed=0)
    _, low_20, high_20 = bootstrap_ci95(d * 4, seed=0)
    assert high_20 - low_20 == pytest.approx((high_5 - low_5) / 2, rel=0.15)  # width ~ 1 / sqrt(n)


def test_roc_auc_counts_the_pairs_a_score_orders_right():
    from scipy.stats import mannwhitneyu

    from uamp.metrics import roc_auc

    # positives 0.35 and 0.8 against negatives 0.1 and 0.4: 3 of the 4 pairs in order
    assert roc_auc([0.1, 0.4, 0.35, 0.8], [False, False, True, True]) == pytest.approx(0.75)
    # a tie counts one half: (0.5 + 1) / 2
    assert roc_auc([1.0, 1.0, 2.0], [True, False, True]) == pytest.approx(0.75)
    rng = np.random.default_rng(0)
    s = np.round(rng.normal(size=200), 1)  # many ties
    y = rng.random(200) < 0.3 + 0.2 * (s > 0)
    u = mannwhitneyu(s[y], s[~y]).statistic
    assert roc_auc(s, y) == pytest.approx(u / (y.sum() * (~y).sum()), rel=1e-12)
    assert math.isnan(roc_auc([1.0, 2.0], [True, True]))
    with pytest.raises(ValueError, match="scores and labels must be 1-D of one length"):
        roc_auc([1.0, 2.0], [True])
