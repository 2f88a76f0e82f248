"""PPO learns to drive: on a short calibrated road it beats the random and the fixed policies.

Slow (a few minutes on 2 cores), so out of the default run: ``./run test -m slow``.
"""

from __future__ import annotations

import numpy as np
import pytest

from uamp.algos.checkpoint import LearnedPolicy
from uamp.algos.registry import make_policy
from uamp.experiments.evaluate import run_episodes
from uamp.experiments.train import TrainConfig, Trainer

SHORT = {"length_m": 300.0, "num_avs": 3, "warmup_s": 20.0, "max_episode_s": 100.0, "av_window_s": 60.0}
"""the calibrated 3-lane traffic (slow HDVs under a 35 m/s limit) on a 300 m road with 3 AVs"""

HELD_OUT = 2**31 + 7_000_000
EPISODES = 30  # 90 AV trips per policy, the same traffic for each


def _success_per_episode(policy, env_config) -> np.ndarray:
    results = run_episodes(policy, env_config, episodes=EPISODES, seed=HELD_OUT)
    return np.array([np.mean([t.exit == "arrived" for t in r.trips]) for r in results])


@pytest.mark.slow
@pytest.mark.timeout(1200)  # about a minute on a quiet machine; the default 300 s is for fast tests
def test_ppo_beats_random_keep_and_max_speed_on_held_out_traffic(tmp_path):
    cfg = TrainConfig(method="ippo", scenario="3lane", overrides=SHORT, total_steps=60_000, workers=2, seed=0,
                      eval_every=0)
    trainer = Trainer(cfg, tmp_path / "run")
    trainer.run()
    env_config = cfg.env_config()
    learned = _success_per_episode(LearnedPolicy(trainer.learner, "ippo", env_config), env_config)
    for name in ("random", "keep", "max-speed"):
        other = _success_per_episode(make_policy(name, env_config), env_config)
        diff = learned - other  # paired: the same held-out episodes
        half = 1.96 * diff.std(ddof=1) / np.sqrt(len(diff))
        assert diff.mean() - half > 0.0, (name, learned.mean(), other.mean())
    assert learned.mean() >= 0.9
