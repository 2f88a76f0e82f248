"""Run-level statistics (uamp/stats.py): the training run as the unit, rliable's bootstrap, IQM, P(improvement)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from uamp import stats
from uamp.metrics import bootstrap_ci95


def _learned(runs: dict[int, list[float]], metric: str = "R_success") -> SimpleNamespace:
    """A learned entry: per training seed, its held-out episodes' values; the seed's value their mean."""
    return SimpleNamespace(learned=True, values={metric: [float(np.mean(eps)) for _, eps in sorted(runs.items())]},
                           episodes={s: {(0, k): {metric: v} for k, v in enumerate(eps)} for s, eps in runs.items()})


def _rule_based(episodes: list[float], metric: str = "R_success") -> SimpleNamespace:
    return SimpleNamespace(learned=False, values={metric: [float(np.mean(episodes))]},
                           episodes={0: {(0, k): {metric: v} for k, v in enumerate(episodes)}})


def _numpy_bootstrap(values: np.ndarray, resamples: int = 4000, seed: int = 1) -> tuple[float, float]:
    """The percentile 95% interval of the mean over ``values`` resampled with replacement (one stratum)."""
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), size=(resamples, len(values)))].mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def test_a_learned_methods_interval_is_over_its_runs_and_widens_with_the_spread_between_them():
    episodes = 20
    alike = _learned({s: [0.8] * episodes for s in range(3)})
    apart = _learned({0: [0.5] * episodes, 1: [0.8] * episodes, 2: [1.0] * episodes})
    same = stats.entry_stats(alike, ["R_success"])["R_success"]
    spread = stats.entry_stats(apart, ["R_success"])["R_success"]
    assert stats.entry_stats(apart, ["R_success"])["unit"] == stats.RUN and spread["n"] == 3
    assert (same["mean_low"], same["mean_high"]) == pytest.approx((0.8, 0.8))
    # three runs: all three alike in a resample has chance 1/27 > 2.5 %, so the interval is [min, max]
    assert spread["mean"] == pytest.approx(2.3 / 3)
    assert (spread["mean_low"], spread["mean_high"]) == pytest.approx((0.5, 1.0))
    # the pooled (seed, episode) bootstrap of the same values sees 60 "independent" draws: far narrower
    pooled = np.array([v for eps in apart.episodes.values() for ep in eps.values() for v in ep.values()])
    _, p_low, p_high = bootstrap_ci95(pooled)
    assert spread["mean_high"] - spread["mean_low"] > 3 * (p_high - p_low)


def test_the_run_level_interval_is_a_stratified_bootstrap_over_runs():
    runs = np.array([0.42, 0.55, 0.61, 0.7, 0.74, 0.8, 0.83, 0.9, 0.97, 1.0])
    entry = SimpleNamespace(learned=True, values={"R_success": list(runs)}, episodes={})
    s = stats.entry_stats(entry, ["R_success"])["R_success"]
    low, high = _numpy_bootstrap(runs)
    assert s["n"] == 10 and s["mean"] == pytest.approx(runs.mean())
    assert (s["mean_low"], s["mean_high"]) == pytest.approx((low, high), abs=0.02)


def test_the_iqm_is_the_mean_of_the_middle_half_of_the_runs():
    runs = [5.0, 0.0, 100.0, 3.0, 1.0, 6.0, 2.0, 4.0]  # sorted 0..6, 100: the middle half is 2, 3, 4, 5
    entry = SimpleNamespace(learned=True, values={"V_avg": runs}, episodes={})
    s = stats.entry_stats(entry, ["V_avg"])["V_avg"]
    assert s["iqm"] == pytest.approx(3.5) and s["mean"] == pytest.approx(np.mean(runs))
    assert s["iqm_low"] <= 3.5 <= s["iqm_high"] and s["iqm_high"] < 100.0
    est = stats.interval_estimates(np.array(runs)[:, None])
    assert est["iqm"][0] == pytest.approx(3.5)


def test_the_probability_of_improvement_is_p_greater_plus_half_p_equal():
    x, y = [1.0, 2.0, 3.0], [2.0, 2.0, 0.0]
    by_hand = np.mean([(a > b) + 0.5 * (a == b) for a in x for b in y])
    assert by_hand == pytest.approx(6 / 9)
    p, low, high = stats.probability_of_improvement(np.array(x)[:, None], np.array(y)[:, None])
    assert p == pytest.approx(by_hand) and 0.0 <= low <= p <= high <= 1.0
    table = {("A", "x"): SimpleNamespace(learned=True, values={"J_acc": x}, episodes={}),
             ("A", "y"): SimpleNamespace(learned=True, values={"J_acc": y}, episodes={}),
             ("A", "rule"): _rule_based([0.0, 9.0], "J_acc")}
    up = stats.study_improvements(["A"], ["x", "rule", "y"], table, "J_acc", higher_is_better=True)
    assert list(up) == [("A", "x", "y")]  # learned pairs only
    assert up[("A", "x", "y")]["p"] == pytest.approx(6 / 9) and up[("A", "x", "y")]["runs_x"] == 3
    # lower is better: the chance that a run of x is lower
    down = stats.study_improvements(["A"], ["x", "y"], table, "J_acc", higher_is_better=False)
    assert down[("A", "x", "y")]["p"] == pytest.approx(np.mean([(a < b) + 0.5 * (a == b) for a in x for b in y]))


def test_a_rule_based_method_resamples_its_episodes():
    episodes = [1.0, 0.5, 0.75, 1.0, 0.25, 1.0, 0.9, 0.6, 0.8, 1.0, 0.7, 0.95]
    s = stats.entry_stats(_rule_based(episodes), ["R_success"])
    assert s["unit"] == stats.EPISODE and s["R_success"]["n"] == len(episodes)
    assert s["R_success"]["mean"] == pytest.approx(np.mean(episodes))
    low, high = _numpy_bootstrap(np.array(episodes))
    assert (s["R_success"]["mean_low"], s["R_success"]["mean_high"]) == pytest.approx((low, high), abs=0.03)
    # the same episodes as one training run of a learned method: one unit, no interval
    one_run = stats.entry_stats(_learned({0: episodes}), ["R_success"])["R_success"]
    assert one_run["n"] == 1 and math.isnan(one_run["mean_low"]) and math.isnan(one_run["mean_high"])


def test_a_unit_without_a_value_is_left_out_of_that_metric_only():
    entry = SimpleNamespace(learned=True, values={"R_success": [0.9, 0.0, 0.8], "T_travel": [30.0, math.nan, 32.0]},
                            episodes={})
    s = stats.entry_stats(entry, ["R_success", "T_travel", "Return"])
    assert s["R_success"]["n"] == 3 and s["T_travel"]["n"] == 2 and s["Return"]["n"] == 0
    assert s["T_travel"]["mean"] == pytest.approx(31.0) and math.isnan(s["Return"]["mean"])


def test_the_bootstrap_is_seeded_and_leaves_numpys_generator_as_it_was():
    entry = SimpleNamespace(learned=True, values={"R_success": [0.3, 0.9, 0.5, 0.7, 0.65]}, episodes={})
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a = stats.entry_stats(entry, ["R_success"])
    assert (np.random.get_state()[1] == before).all()
    np.random.seed(7)  # another global state: the same intervals
    assert stats.entry_stats(entry, ["R_success"]) == a
    assert stats.entry_stats(entry, ["R_success"], seed=stats.RUN_SEED + 1) != a


def test_the_performance_profiles_are_one_figure_of_the_study(tmp_path):
    table = {("A", "x"): _learned({0: [1.0], 1: [0.5], 2: [0.9]}), ("A", "r"): _rule_based([1.0, 0.0, 0.5]),
             ("B", "x"): _learned({0: [0.7], 1: [0.6]})}
    name = stats.profile_figure(["A", "B"], ["x", "r"], table, tmp_path, {"x": "X", "r": "R"})
    assert name == "performance_profiles.png"
    for ext in ("png", "pdf"):
        assert (tmp_path / f"performance_profiles.{ext}").stat().st_size > 1000
    assert stats.profile_figure(["A"], ["x"], {}, tmp_path / "none", {}) is None


def test_over_all_conditions_each_condition_is_a_task_whose_runs_are_resampled_on_their_own():
    a = np.array([0.2, 0.4, 0.5, 0.9, 0.95])
    b = np.array([0.6, 0.7, 0.75, 0.8, 1.0])
    table = {("A", "x"): SimpleNamespace(learned=True, values={"R_success": list(a)}, episodes={}),
             ("B", "x"): SimpleNamespace(learned=True, values={"R_success": list(b)}, episodes={}),
             ("A", "y"): SimpleNamespace(learned=True, values={"R_success": [0.5, 0.6]}, episodes={}),
             ("B", "y"): SimpleNamespace(learned=True, values={"R_success": [0.5]}, episodes={}),  # not rectangular
             ("A", "r"): _rule_based([1.0, 0.0]), ("B", "r"): _rule_based([1.0, 1.0])}
    agg = stats.study_aggregate(["A", "B"], ["x", "y", "r"], table)
    assert list(agg) == ["x"] and agg["x"]["runs"] == 5 and agg["x"]["tasks"] == 2
    assert agg["x"]["mean"] == pytest.approx((a.mean() + b.mean()) / 2)
    both = np.sort(np.concatenate([a, b]))  # 10 scores: the IQM drops the 2 lowest and the 2 highest
    assert agg["x"]["iqm"] == pytest.approx(both[2:8].mean())
    # a numpy stratified bootstrap: each condition's runs resampled on their own
    rng = np.random.default_rng(3)
    means = np.array([a[rng.integers(0, 5, 5)].mean() / 2 + b[rng.integers(0, 5, 5)].mean() / 2
                      for _ in range(4000)])
    assert (agg["x"]["mean_low"], agg["x"]["mean_high"]) == pytest.approx(
        (np.percentile(means, 2.5), np.percentile(means, 97.5)), abs=0.02)
    assert stats.study_aggregate(["A"], ["x"], table) == {}
