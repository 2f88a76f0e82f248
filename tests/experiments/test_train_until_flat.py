"""uamp train --until-flat: a run stops once its held-out curve has flattened, its steps a cap
(uamp/experiments/convergence.py, docs/design.md "Budgets that converge")."""

from __future__ import annotations

import pytest

import uamp.experiments.train as train_module
from uamp.algos.ppo import PPOConfig
from uamp.config import ConfigError
from uamp.experiments.convergence import flattened
from uamp.experiments.train import TrainConfig, Trainer, read_metrics

SMALL_PPO = PPOConfig(hidden=(32, 32), epochs=2, minibatches=2, chunk_len=5)


def _config(small, **kw) -> TrainConfig:
    base = dict(method="rmappo", overrides=dict(small), total_steps=100_000, workers=1, episodes_per_iteration=2,
                eval_every=1, eval_episodes=1, ppo=SMALL_PPO, seed=3)
    return TrainConfig(**{**base, **kw})


def test_the_rule_compares_the_last_third_with_the_third_before() -> None:
    assert flattened([0.5, 0.6, 0.7, 0.9, 0.91, 0.92, 0.92, 0.91, 0.93]) is True  # 0.91 -> 0.92
    assert flattened([0.5, 0.6, 0.7, 0.86, 0.87, 0.88, 0.9, 0.9, 0.9]) is False  # 0.87 -> 0.90
    assert flattened([0.9] * 8) is None  # fewer than nine points cannot tell


def test_a_run_until_flat_stops_after_the_iteration_its_curve_flattened_in(small, tmp_path, monkeypatch):
    asked = []

    def flat_from_the_third_point(values):
        asked.append(len(values))
        return True if len(values) >= 3 else None
    monkeypatch.setattr(train_module, "flattened", flat_from_the_third_point)
    cfg = _config(small, until_flat=True, eval_every=2)
    trainer = Trainer(cfg, tmp_path / "run")
    last = trainer.run()
    rows = read_metrics(tmp_path / "run")
    # Checks after iterations 2, 4 and 6; the third completes beside iteration 7's collection and
    # finds the curve flat: iteration 7 ends the run, and gets a check of its own, the final evaluation.
    assert trainer.stopped_flat and [r["iteration"] for r in rows] == [1, 2, 3, 4, 5, 6, 7]
    assert [r["iteration"] for r in rows if "eval/R_success" in r] == [2, 4, 6, 7] and last["iteration"] == 7
    assert trainer.agent_steps < cfg.total_steps
    assert (tmp_path / "run" / "checkpoints" / "final.pt").is_file()
    # resumed, a run that stopped flat stays stopped: nothing more is trained or logged
    again = Trainer.resume_run(tmp_path / "run")
    again.run()
    assert again.stopped_flat and read_metrics(tmp_path / "run") == rows


def test_without_until_flat_the_curve_does_not_stop_the_run(small, tmp_path, monkeypatch):
    monkeypatch.setattr(train_module, "flattened", lambda values: True)
    trainer = Trainer(_config(small, total_steps=1), tmp_path / "run")
    trainer.run(stop_after_iterations=3)
    assert not trainer.stopped_flat


def test_until_flat_needs_checks_during_training() -> None:
    with pytest.raises(ConfigError, match="eval_every >= 1"):
        TrainConfig(until_flat=True, eval_every=0)
