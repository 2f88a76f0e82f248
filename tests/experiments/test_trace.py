"""`uamp eval --trace`: one row per decision and AV, with intents, ε, nominal and robust values."""

from __future__ import annotations

import json

import numpy as np
import torch
from typer.testing import CliRunner

from uamp.algos.checkpoint import save_checkpoint
from uamp.algos.ppo import PPOConfig, PPOLearner
from uamp.algos.variants import VARIANTS
from uamp.cli import app
from uamp.config import build_env_config, to_dict
from uamp.scenarios import load_preset

ARGS = ["--episodes", "2", "--length-m", "300", "--num-avs", "3"]


def _checkpoint(small, tmp_path, method):
    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    torch.manual_seed(0)
    learner = PPOLearner.for_env(VARIANTS[method], cfg, PPOConfig(hidden=(32, 32)))
    return save_checkpoint(tmp_path / f"{method}.pt", learner, method=method, env_config=to_dict(cfg), iteration=0,
                           agent_steps=0)


def test_a_uamp_trace_has_every_decision_with_its_intents_radius_and_values(small, tmp_path):
    ckpt = _checkpoint(small, tmp_path, "uamp")
    trace, out = tmp_path / "trace.jsonl", tmp_path / "e.json"
    result = CliRunner().invoke(app, ["eval", "-m", "uamp", "--checkpoint", str(ckpt), *ARGS, "--trace", str(trace),
                                      "--json", str(out)])
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in trace.read_text().splitlines()]
    summary = json.loads(out.read_text())
    assert summary["trace"]["decisions"] == len(rows) > 20
    assert {r["episode"] for r in rows} == {0, 1} and {r["seed"] for r in rows} == {0}
    # one row per AV and decision, each AV's steps consecutive from 0
    for ep in (0, 1):
        for agent in {r["agent"] for r in rows if r["episode"] == ep}:
            steps = [r["step"] for r in rows if r["episode"] == ep and r["agent"] == agent]
            assert steps == list(range(steps[0], steps[0] + len(steps)))
    with_hdvs = [r for r in rows if r["hdv_intents"]]
    assert len(with_hdvs) > 10
    for r in with_hdvs:
        assert 0.0 < r["eps"] <= 1.0
        assert r["robust_value"] <= r["nominal_value"] + 1e-9
        for nb in r["hdv_intents"]:
            assert nb["id"].startswith("hdv_") and abs(sum(nb["probs"]) - 1.0) < 1e-3 and nb["dist_m"] <= 100.0
    for r in rows:
        if not r["hdv_intents"]:
            assert r["eps"] == 0.0 and r["nominal_value"] is None and r["robust_value"] is None
    assert "robust value below nominal in" in " ".join(result.output.split())
    # each AV's last decision carries its trip's exit, as the evaluation counted them
    exits = [r["exit"] for r in rows if "exit" in r]
    assert len(exits) == summary["av_trips"] and exits.count("collided") == summary["collisions"]
    for ep in (0, 1):
        for agent in {r["agent"] for r in rows if r["episode"] == ep}:
            mine = [r for r in rows if r["episode"] == ep and r["agent"] == agent]
            assert "exit" in mine[-1] and not any("exit" in r for r in mine[:-1])
    # the gap relative to the value, split at a time-to-collision of 5 s, from the rows themselves
    for name, near in (("near", True), ("far", False)):
        part = [r for r in with_hdvs if ((r["ttc_s"] if r["ttc_s"] is not None else np.inf) < 5.0) == near]
        scale = sum(abs(r["nominal_value"]) for r in part)
        expected = sum(r["nominal_value"] - r["robust_value"] for r in part) / scale if scale > 0 else None
        got = summary["trace"][f"gap_rel_{name}"]
        assert (got is None and expected is None) or abs(got - expected) <= 1e-4 * max(1.0, abs(expected)), name
    # the gap and ε by the ego's speed, in bands of 0.5, 0.75 and 0.9 of the limit, from the rows themselves
    limit = summary["config"]["scenario"]["speed_limit_mps"]
    bands = summary["trace"]["gap_by_speed"]
    expected = []
    for lo, hi in ((0.0, 0.5), (0.5, 0.75), (0.75, 0.9), (0.9, None)):
        part = [r for r in with_hdvs if lo * limit <= r["speed_mps"] < (hi or float("inf")) * limit]
        if part:
            expected.append((lo, hi, len(part), sum(r["nominal_value"] - r["robust_value"] for r in part) / len(part),
                             sum(r["eps"] for r in part) / len(part)))
    assert [(b["from"], b["to"], b["decisions"]) for b in bands] == [e[:3] for e in expected]
    assert sum(b["decisions"] for b in bands) == len(with_hdvs)
    for b, e in zip(bands, expected):
        assert abs(b["gap_mean"] - e[3]) <= 1e-5 and abs(b["eps_mean"] - e[4]) <= 1e-5
    assert "mean gap by the ego's speed (share of the limit): " in " ".join(result.output.split())


def test_a_trace_of_a_method_without_predictor_has_values_but_no_intents(small, tmp_path):
    ckpt = _checkpoint(small, tmp_path, "ippo")
    trace = tmp_path / "t.jsonl"
    result = CliRunner().invoke(app, ["eval", "-m", "ippo", "--checkpoint", str(ckpt), *ARGS, "--trace", str(trace)])
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in trace.read_text().splitlines()]
    assert rows and all("eps" not in r and np.isfinite(r["value"]) for r in rows)


def test_trace_needs_exactly_one_learned_method(small, tmp_path):
    result = CliRunner().invoke(app, ["eval", "-m", "mvcm", *ARGS, "--trace", str(tmp_path / "t.jsonl")])
    assert result.exit_code == 2 and "--trace records one learned method's decisions; got 0" in result.output
    assert not (tmp_path / "t.jsonl").exists()


def test_uamp_train_ends_with_the_gap_summary_of_its_last_half(tmp_path):
    from uamp.algos.ucvl import training_gap_summary
    from uamp.experiments.train import read_metrics

    run = tmp_path / "run"
    args = ["--steps", "150", "--workers", "1", "--episodes-per-iteration", "1", "--eval-every", "0",
            "--eval-episodes", "1", "--length-m", "300", "--num-avs", "3", "--hidden", "16", "--hidden", "16", "--epochs", "1",
            "--minibatches", "1", "--seed", "4"]
    result = CliRunner().invoke(app, ["train", "-m", "uamp", *args, "--run-dir", str(run)],
                                env={"COLUMNS": "400"})
    assert result.exit_code == 0, result.output
    rows = read_metrics(run)
    assert len(rows) >= 2 and all("ucvl/gap_sum_near" in r for r in rows)
    gaps = training_gap_summary(rows)
    out = " ".join(result.output.split())
    near = "–" if gaps["gap_rel_near"] is None else f"{gaps['gap_rel_near']:.4f}"
    assert (f"UCVL over the last half of training (iterations {gaps['first_iteration']:.0f}-"
            f"{gaps['last_iteration']:.0f}): gap / |V| {near} at TTC < 5 s") in out
    assert gaps["last_iteration"] == rows[-1]["iteration"] and gaps["iterations"] == len(rows) - len(rows) // 2
    # a method without UCVL has no such line
    plain = CliRunner().invoke(app, ["train", "-m", "ippo", *args, "--run-dir", str(tmp_path / "ippo")])
    assert plain.exit_code == 0, plain.output
    assert "UCVL over" not in plain.output
