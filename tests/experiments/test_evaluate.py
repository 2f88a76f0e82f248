"""The evaluation harness: same seed, same metrics; different seeds differ; every AV counted."""

from __future__ import annotations

import math

import pytest

from uamp.algos.checkpoint import CheckpointError

from uamp.algos.registry import MethodError, env_overrides_for, make_policy
from uamp.config import build_env_config
from uamp.experiments.evaluate import run_episodes, summarize_runs
from uamp.scenarios import load_preset


def _config(small, **extra):
    return build_env_config(None, {**load_preset("3lane"), **small, **extra})


@pytest.mark.parametrize("method", ["mvcm", "idm"])
def test_same_seed_gives_the_same_metrics_and_different_seeds_differ(small, method):
    cfg = _config(small)
    policy = make_policy(method, cfg)
    first = run_episodes(policy, cfg, episodes=2, seed=5)
    again = run_episodes(policy, cfg, episodes=2, seed=5)
    other = run_episodes(policy, cfg, episodes=2, seed=6)
    assert [r.summary for r in first] == [r.summary for r in again]
    assert [r.trips for r in first] == [r.trips for r in again]
    assert [r.summary["V_avg"] for r in first] != [r.summary["V_avg"] for r in other]
    # The two episodes of one seed are different traffic too.
    assert first[0].summary["V_avg"] != first[1].summary["V_avg"]


def test_every_av_trip_is_counted_once_with_its_exit(small):
    cfg = _config(small)
    results = run_episodes(make_policy("mvcm", cfg), cfg, episodes=2, seed=0)
    for r in results:
        agents = [t.agent for t in r.trips]
        assert len(agents) == len(set(agents))
        assert r.summary["av_trips"] + r.summary["not_departed"] == cfg.scenario.num_avs
        assert sum(r.summary[k] for k in ("arrived", "collisions", "teleports", "timeouts")) == len(r.trips)
        for t in r.trips:
            assert t.decisions == len(t.speeds_mps) == len(t.accels_mps2)
            assert all(0.0 <= v <= cfg.scenario.speed_limit_mps + 1e-9 for v in t.speeds_mps)


def test_idm_reference_hands_the_avs_to_sumo_and_mvcm_does_not(small):
    assert env_overrides_for("idm") == {"av_control": "sumo"}
    assert env_overrides_for("mvcm") == {}
    with pytest.raises(MethodError, match="unknown method 'nope'"):
        env_overrides_for("nope")


def test_learning_methods_are_refused_until_trained(small):
    cfg = _config(small)
    with pytest.raises(MethodError, match="learning method: give a trained --checkpoint"):
        make_policy("rmappo", cfg)
    with pytest.raises(MethodError, match="learning method: give a trained --checkpoint"):
        make_policy("uamp", cfg)
    with pytest.raises(CheckpointError, match="checkpoint x.pt does not exist"):
        make_policy("uamp", cfg, checkpoint="x.pt")
    with pytest.raises(MethodError, match="takes no checkpoint"):
        make_policy("mvcm", cfg, checkpoint="x.pt")


def test_every_learning_method_is_a_variant_of_the_one_loop():
    from uamp.algos.registry import LEARNED_METHODS
    from uamp.algos.variants import VARIANTS

    assert set(LEARNED_METHODS) == set(VARIANTS)


def test_summary_over_seeds_has_a_95_interval(small):
    cfg = _config(small)
    policy = make_policy("idm", cfg)
    by_seed = {s: run_episodes(policy, cfg, episodes=1, seed=s) for s in (0, 1, 2)}
    summary = summarize_runs(by_seed)
    ci = summary["ci95_over_seeds"]["V_avg"]
    per_seed = [summary["per_seed"][str(s)]["V_avg"] for s in (0, 1, 2)]
    assert math.isclose(ci["mean"], sum(per_seed) / 3)
    assert ci["low"] < ci["mean"] < ci["high"]
    assert summary["episodes"] == 3 and summary["seeds"] == [0, 1, 2]


def test_episodes_must_be_positive(small):
    cfg = _config(small)
    with pytest.raises(ValueError, match="episodes=0"):
        run_episodes(make_policy("idm", cfg), cfg, episodes=0, seed=0)
