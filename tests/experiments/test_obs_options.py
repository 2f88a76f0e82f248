"""The observation options in training runs (PPOConfig.obs_norm, EnvConfig.role_gap_features):
the input statistics of a run are those of every batch it learned from, are saved in its
checkpoints and restored on resume (same statistics, same greedy actions), and evaluation of a
checkpoint applies them; ``uamp train`` takes both options and records them; cells at the
defaults keep their keys."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch
from typer.testing import CliRunner

from uamp.algos.checkpoint import learner_from_checkpoint, load_checkpoint
from uamp.algos.ppo import InputNorm, PPOConfig
from uamp.algos.registry import make_policy
from uamp.cli import app
from uamp.env import features as F
from uamp.experiments.grid import Cell
from uamp.experiments.train import TrainConfig, Trainer
from uamp.scenarios import env_config_for

PPO = PPOConfig(hidden=(32, 32), epochs=2, minibatches=2, chunk_len=5, obs_norm=True)


def _config(small, **kw) -> TrainConfig:
    base = dict(method="ippo", overrides={**small, "role_gap_features": True}, total_steps=100_000, workers=1,
                episodes_per_iteration=2, eval_every=0, eval_episodes=1, ppo=PPO, seed=5)
    return TrainConfig(**{**base, **kw})


def _state(learner) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in learner.obs_norm.state_dict().items()}


def _equal(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_run_normalises_by_the_batches_it_saw_and_resumes_with_the_same_statistics_and_actions(small, tmp_path):
    straight = Trainer(_config(small), tmp_path / "straight")
    episodes = []
    straight.on_episode = lambda _pool, episode: episodes.append(episode)
    straight.run(stop_after_iterations=2)
    # the statistics are numpy's over every step of both iterations' batches (the actor's input: the
    # observation with its role gap features; the critic's: that and the progress)
    steps = [tr for ep in episodes for tr in ep.trajectories]
    obs = np.concatenate([tr.obs for tr in steps]).astype(np.float64)
    critic_in = np.concatenate([tr.critic_in for tr in steps]).astype(np.float64)
    norm = straight.learner.obs_norm
    layout = F.ObservationLayout.for_env(straight.env_config)
    assert layout.role_gaps and obs.shape[1] == layout.dim and critic_in.shape[1] == layout.dim + 1
    assert float(norm.actor.count) == len(obs) == float(norm.critic.count) > 40
    np.testing.assert_allclose(norm.actor.mean.numpy(), obs.mean(axis=0), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(norm.actor.var.numpy(), obs.var(axis=0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(norm.critic.mean.numpy(), critic_in.mean(axis=0), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(norm.critic.var.numpy(), critic_in.var(axis=0), rtol=1e-9, atol=1e-12)

    # Stopped after one iteration and resumed: the statistics come back as they were saved ...
    first = Trainer(_config(small), tmp_path / "resumed")
    first.run(stop_after_iterations=1)
    saved = _state(first.learner)
    again = Trainer(_config(small), tmp_path / "resumed", resume=True)
    assert again.iteration == 1 and _equal(_state(again.learner), saved) and float(saved["actor.count"]) > 0
    # ... and the resumed run ends where the straight one did, statistics and weights alike
    again.run(stop_after_iterations=1)
    assert _equal(_state(again.learner), _state(straight.learner))
    for key, value in straight.learner.actor.state_dict().items():
        assert torch.equal(value, again.learner.actor.state_dict()[key]), key

    # The checkpoint records both options and holds the statistics.
    path = tmp_path / "resumed" / "checkpoints" / "latest.pt"
    payload = load_checkpoint(path)
    assert payload["ppo"]["obs_norm"] is True and payload["env_config"]["role_gap_features"] is True
    loaded = learner_from_checkpoint(payload)
    assert _equal(_state(loaded), _state(straight.learner))
    # Greedy actions of the checkpoint's policy, built for evaluation on a scenario that does not set
    # role_gap_features (it takes the checkpoint's), equal the trained learner's on the same observations.
    policy = make_policy("ippo", env_config_for("3lane", small), path)
    assert dict(policy.env_overrides) == {"role_gap_features": True}
    mask = np.ones((len(obs), 5), dtype=np.int8)
    h = np.zeros((len(obs), 0), dtype=np.float32)
    x = obs.astype(np.float32)
    want = straight.learner.acting().act(x, mask, h, None, deterministic=True)
    got = policy.learner.acting().act(x, mask, h, None, deterministic=True)
    assert np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1])
    # which needs the statistics: the same weights with fresh ones (inputs as they come) act otherwise
    loaded.obs_norm = InputNorm(loaded.obs_dim, loaded.critic_dim)
    fresh = loaded.acting()
    assert not np.allclose(fresh.actor.step(x, h)[0], policy.learner.acting().actor.step(
        policy.learner.obs_norm.actor.normalize_numpy(x), h)[0], atol=1e-4)

    # uamp eval --checkpoint on the plain scenario: the run's observation options and statistics
    out = tmp_path / "e.json"
    result = CliRunner().invoke(app, ["eval", "-m", "ippo", "--checkpoint", str(path), "--episodes", "1",
                                      "--length-m=300", "--num-avs=3", "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert json.loads(out.read_text())["av_trips"] == 3


def test_uamp_train_takes_both_options_and_records_them(small, tmp_path):
    help_text = CliRunner().invoke(app, ["train", "--help"], env={"COLUMNS": "200"}).output
    assert "--obs-norm" in help_text and "--role-gap-features" in help_text
    run = tmp_path / "run"
    scenario = [f"--{k.replace('_', '-')}={v}" for k, v in small.items() if k in ("length_m", "num_avs", "warmup_s",
                                                                                   "max_episode_s", "av_window_s")]
    result = CliRunner().invoke(app, ["train", "-m", "ippo", "--steps", "1", "--episodes-per-iteration", "1",
                                      "--eval-episodes", "1", "--hidden", "16", "--obs-norm", "--role-gap-features",
                                      *scenario, "--run-dir", str(run)])
    assert result.exit_code == 0, result.output
    config = json.loads((run / "config.json").read_text())
    assert config["train"]["ppo"]["obs_norm"] is True and config["env"]["role_gap_features"] is True
    assert config["train"]["overrides"]["role_gap_features"] is True
    payload = load_checkpoint(run / "checkpoints" / "final.pt")
    assert payload["ppo"]["obs_norm"] and payload["env_config"]["role_gap_features"]
    assert float(payload["learner"]["obs_norm"]["actor.count"]) > 0
    assert payload["obs_dim"] == 4 + 8 * 10 + 12
    # Options off by default: a run without them has neither, and no statistics in its checkpoint.
    plain = CliRunner().invoke(app, ["train", "-m", "ippo", "--steps", "1", "--episodes-per-iteration", "1",
                                     "--eval-episodes", "1", "--hidden", "16", *scenario, "--run-dir",
                                     str(tmp_path / "plain")])
    assert plain.exit_code == 0, plain.output
    payload = load_checkpoint(tmp_path / "plain" / "checkpoints" / "final.pt")
    assert payload["ppo"]["obs_norm"] is False and payload["env_config"]["role_gap_features"] is False
    assert "obs_norm" not in payload["learner"] and payload["obs_dim"] == 4 + 8 * 10
    # --resume keeps the run's own options
    refused = CliRunner().invoke(app, ["train", "--resume", str(run), "--no-role-gap-features"])
    assert refused.exit_code != 0 and "--role-gap-features" in refused.output


def test_cells_at_the_defaults_keep_their_keys_and_the_options_make_other_cells():
    # keys computed before either option existed (git 4d67c7c)
    assert Cell.of("3lane", "uamp", 0).key() == "8a8e11e8aae4b7bb"
    assert Cell.of("3lane", "rmappo", 0).key() == "b075232bea75c220"
    assert Cell.of("3lane-freeflow", "ippo", 0, {"density_vph": 1600}).key() == "982f85ecaf66b891"
    assert Cell.of("3lane", "mvcm", 0).key() == "f0efd735cde95799"
    for method in ("ippo", "rmappo", "pdrl", "mappo-pis", "uamp", "uamp-no-intent", "uamp-no-ucvl"):
        base = Cell.of("3lane", method, 0)
        assert Cell.of("3lane", method, 0, {"role_gap_features": False}, ppo={"obs_norm": False}).key() == base.key()
        keys = {base.key(), Cell.of("3lane", method, 0, ppo={"obs_norm": True}).key(),
                Cell.of("3lane", method, 0, {"role_gap_features": True}).key(),
                Cell.of("3lane", method, 0, {"role_gap_features": True}, ppo={"obs_norm": True}).key()}
        assert len(keys) == 4, method
    cell = Cell.of("3lane", "ippo", 0, {"role_gap_features": True}, ppo={"obs_norm": True})
    assert cell.record()["ppo"] == {"obs_norm": True} and cell.record()["overrides"] == {"role_gap_features": True}
    assert dataclasses.asdict(cell.train.ppo)["obs_norm"] is True and cell.env_config().role_gap_features


def test_a_rollout_worker_normalises_with_the_statistics_of_the_weights_it_was_sent(small, monkeypatch):
    """Workers never update the statistics: they take them with each iteration's weights."""
    from uamp.config import build_env_config, to_dict
    from uamp.experiments import train as train_mod
    from uamp.algos.ppo import PPOLearner
    from uamp.algos.variants import VARIANTS
    from uamp.scenarios import load_preset

    cfg = build_env_config(None, {**load_preset("3lane"), **small, "role_gap_features": True})
    source = PPOLearner.for_env(VARIANTS["ippo"], cfg, PPO)
    rng = np.random.default_rng(0)
    source.obs_norm.actor.update(rng.normal(1.0, 2.0, (30, source.obs_dim)))
    source.obs_norm.critic.update(rng.normal(1.0, 2.0, (30, source.critic_dim)))
    args = {"env": to_dict(cfg), "variant": "ippo", "ppo": to_dict(PPO),
            "dims": [source.obs_dim, source.state_dim, source.n_actions, source.predictor_features],
            "weights": train_mod._weights_blob(source)}
    monkeypatch.setattr(train_mod, "_CACHE", {})
    try:
        _, worker = train_mod._worker_env_and_learner(args)
        assert _equal(_state(worker), _state(source))
        x = rng.normal(1.0, 2.0, (5, source.obs_dim)).astype(np.float32)
        h = np.zeros((5, 0), dtype=np.float32)
        mask = np.ones((5, 5), dtype=np.int8)
        assert np.array_equal(worker.acting().act(x, mask, h, None, True)[1], source.acting().act(x, mask, h, None, True)[1])
    finally:
        train_mod._CACHE.get("env") and train_mod._CACHE["env"].close()


def test_a_study_searches_both_options_as_a_condition_and_a_variant(tmp_path):
    from uamp.experiments.studies import check_study, load_study

    path = tmp_path / "obs-options.yaml"
    path.write_text("""name: obs-options
title: observation options
conditions:
  - {label: Plain, preset: 3lane, overrides: {role_gap_features: false}}
  - {label: Gaps, preset: 3lane, overrides: {role_gap_features: true}}
methods: [ippo, ippo-norm]
variants:
  ippo-norm: {method: ippo, ppo: {obs_norm: true}, name: "IPPO, input normalisation"}
profiles:
  tiny: {steps: 1000, seeds: [0], eval_episodes: 1, episodes_per_iteration: 2}
""")
    st = load_study(path)
    profile = st.profile("tiny")
    check_study(st, profile)
    cells = st.cells(profile)
    assert len({c.key() for c in cells}) == len({c.label() for c in cells}) == 4
    assert {(c.env_config().role_gap_features, c.train.ppo.obs_norm) for c in cells} == \
        {(False, False), (False, True), (True, False), (True, True)}
    plain = next(c for c in cells if st.condition_of(c) == "Plain" and st.row_of(c, profile) == "ippo")
    assert plain.key() == Cell.of("3lane", "ippo", 0, steps=1000, episodes_per_iteration=2, eval_episodes=1).key()
    assert "3lane[role_gap_features=True]/ippo[obs_norm=True]/s0" in {c.label() for c in cells}
