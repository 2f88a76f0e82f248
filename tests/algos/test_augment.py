"""Observation augmentations reach the actor, the critic, checkpoints and evaluation alike."""

from __future__ import annotations

import numpy as np
import torch
from typer.testing import CliRunner

from uamp.algos.augment import augmented_obs_dim, make_augmenter
from uamp.algos.checkpoint import save_checkpoint
from uamp.algos.physics_prediction import predicted_intents
from uamp.algos.ppo import PPOConfig, PPOLearner
from uamp.algos.rollout import run_episode
from uamp.algos.variants import VARIANTS
from uamp.cli import app
from uamp.config import build_env_config, to_dict
from uamp.env import HighwayEnv
from uamp.env import features as F
from uamp.scenarios import load_preset

PPO = PPOConfig(hidden=(32, 32))


def _cfg(small):
    return build_env_config(None, {**load_preset("3lane"), **small})


def test_pdrl_observation_carries_the_physics_intents_of_its_neighbours(small):
    cfg = _cfg(small)
    k = cfg.max_neighbors
    base = F.obs_dim(k)
    assert augmented_obs_dim("none", cfg) == base and augmented_obs_dim("physics", cfg) == base + 5 * k
    sc = cfg.scenario
    learner = PPOLearner(VARIANTS["pdrl"], base + 5 * k, F.state_dim(sc.num_avs, sc.lanes, sc.length_m), 5, PPO)
    env = HighwayEnv(cfg)
    try:
        rollout = run_episode(env, learner, seed=2, generator=torch.Generator().manual_seed(0))
    finally:
        env.close()
    hdv_slots = 0
    for tr in rollout.trajectories:
        assert tr.obs.shape == (tr.length, base + 5 * k)
        raw = tr.obs[:, :base]
        expected = predicted_intents(raw, lanes=sc.lanes, speed_limit_mps=sc.speed_limit_mps,
                                     radius_m=cfg.perception_radius_m, intent_threshold_mps2=cfg.intent_threshold_mps2)
        np.testing.assert_array_equal(tr.obs[:, base:].reshape(tr.length, k, 5), expected)
        np.testing.assert_array_equal(tr.critic_in, tr.obs)  # decentralised critic sees the same
        hdv_slots += int(expected.sum())
    assert hdv_slots > 20  # one-hot rows for the HDV neighbours that were there


def test_unknown_augmentation_is_refused(small):
    import pytest

    with pytest.raises(ValueError, match="unknown augmentation 'psychic'"):
        make_augmenter("psychic", _cfg(small))


def test_a_pdrl_checkpoint_evaluates_through_the_cli(small, tmp_path):
    cfg = _cfg(small)
    sc = cfg.scenario
    learner = PPOLearner(VARIANTS["pdrl"], augmented_obs_dim("physics", cfg),
                         F.state_dim(sc.num_avs, sc.lanes, sc.length_m), 5, PPO)
    path = save_checkpoint(tmp_path / "pdrl.pt", learner, method="pdrl", env_config=to_dict(cfg), iteration=0,
                           agent_steps=0)
    result = CliRunner().invoke(app, ["eval", "-m", "pdrl", "--checkpoint", str(path), "--episodes", "1",
                                      "--length-m", "300", "--num-avs", "3"])
    assert result.exit_code == 0, result.output
    assert "P-DRL" in result.output
