"""bench env reports the documented figures (speed targets live in the command, not in tests)."""

from __future__ import annotations

import pytest

from uamp.config import build_env_config
from uamp.experiments.bench import bench_env
from uamp.scenarios import load_preset


def test_bench_env_reports_rates_and_their_ratio(small):
    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    result = bench_env(cfg, episodes=1, repeats=1)
    for key in ("decisions_per_s", "bare_decisions_per_s", "ratio", "num_avs", "scenario"):
        assert key in result
    assert result["num_avs"] == 3 and result["decisions"] > 10
    assert result["decisions_per_s"] > 0 and result["bare_decisions_per_s"] > 0
    assert result["ratio"] == pytest.approx(result["decisions_per_s"] / result["bare_decisions_per_s"])
    assert 0.0 < result["mean_active_avs"] <= 3.0


def test_bench_env_refuses_traci(small):
    cfg = build_env_config(None, {**load_preset("3lane"), **small, "backend": "traci"})
    with pytest.raises(ValueError, match="libsumo"):
        bench_env(cfg, episodes=1, repeats=1)


def test_bench_inference_times_predictor_and_policy_beside_the_simulation(small):
    from uamp.experiments.bench import bench_inference

    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    result = bench_inference(cfg, episodes=1, repeats=2)
    assert result["num_avs"] == 3 and result["decisions_timed"] >= 1
    assert 0 < result["live_avs_per_decision"] <= 3
    for key in ("predictor_ms", "policy_ms", "simulation_ms"):
        assert result[key] > 0, key
    assert result["inference_ms"] == pytest.approx(result["predictor_ms"] + result["policy_ms"])
    assert result["inference_over_simulation"] == pytest.approx(result["inference_ms"] / result["simulation_ms"])
