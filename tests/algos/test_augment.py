"""Observation augmentations reach the actor, the critic, checkpoints and evaluation alike."""

from __future__ import annotations

import numpy as np
import torch
from typer.testing import CliRunner

from uamp.algos.augment import PIS_MAX_ROUNDS, augmented_obs_dim, make_augmenter
from uamp.algos.checkpoint import LearnedPolicy, save_checkpoint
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
    base = F.obs_dim(k, lateral=True)
    assert base == 4 + 10 * k
    assert augmented_obs_dim("none", cfg) == base and augmented_obs_dim("physics", cfg) == base + 5 * k
    learner = PPOLearner.for_env(VARIANTS["pdrl"], cfg, PPO)
    assert learner.obs_dim == base + 5 * k
    env = HighwayEnv(cfg)
    try:
        rollout = run_episode(env, learner, seed=2, rng=np.random.default_rng(0))
    finally:
        env.close()
    hdv_slots = 0
    for tr in rollout.trajectories:
        assert tr.obs.shape == (tr.length, base + 5 * k)
        raw = tr.obs[:, :base]
        expected = predicted_intents(raw, cfg)
        np.testing.assert_array_equal(tr.obs[:, base:].reshape(tr.length, k, 5), expected)
        # the decentralised critic sees the same, and the progress along the road
        np.testing.assert_array_equal(tr.critic_in[:, :-1], tr.obs)
        progress = tr.critic_in[:, -1]
        assert (np.diff(progress) >= 0).all() and 0.0 <= progress[0] < progress[-1] <= 1.0
        hdv_slots += int(expected.sum())
    assert hdv_slots > 20  # one-hot rows for the HDV neighbours that were there


def test_unknown_augmentation_is_refused(small):
    import pytest

    with pytest.raises(ValueError, match="unknown augmentation 'psychic'"):
        make_augmenter("psychic", _cfg(small))


def test_a_pdrl_checkpoint_evaluates_through_the_cli(small, tmp_path):
    cfg = _cfg(small)
    learner = PPOLearner.for_env(VARIANTS["pdrl"], cfg, PPO)
    path = save_checkpoint(tmp_path / "pdrl.pt", learner, method="pdrl", env_config=to_dict(cfg), iteration=0,
                           agent_steps=0)
    result = CliRunner().invoke(app, ["eval", "-m", "pdrl", "--checkpoint", str(path), "--episodes", "1",
                                      "--length-m", "300", "--num-avs", "3"])
    assert result.exit_code == 0, result.output
    assert "P-DRL" in result.output


def _predictor_learner(method, cfg):
    torch.manual_seed(0)
    return PPOLearner.for_env(VARIANTS[method], cfg, PPO)


def test_uamp_observation_carries_the_predictors_distributions_and_records_its_training_rows(small):
    cfg = _cfg(small)
    k, base = cfg.max_neighbors, F.obs_dim(cfg.max_neighbors, cfg.lateral_obs)
    learner = _predictor_learner("uamp", cfg)
    env = HighwayEnv(cfg)
    try:
        rollout = run_episode(env, learner, seed=2, rng=np.random.default_rng(0))
    finally:
        env.close()
    from uamp.models.intent import hdv_mask

    hdv_rows = 0
    for tr in rollout.trajectories:
        assert tr.obs.shape == (tr.length, base + 5 * k) and tr.intents.shape == (tr.length, k, 5)
        np.testing.assert_array_equal(tr.obs[:, base:].reshape(tr.length, k, 5), tr.intents)
        mask = hdv_mask(tr.obs[:, :base], cfg.lateral_obs)
        np.testing.assert_allclose(tr.intents.sum(-1)[mask], 1.0, atol=1e-5)
        assert (tr.intents[~mask] == 0).all()
        hdv_rows += int(mask.sum())
    assert hdv_rows > 20
    rows = rollout.intent_rows
    assert rows["features"].shape[0] == rollout.agent_steps == sum(tr.length for tr in rollout.trajectories)
    assert int(rows["hdv_mask"].sum()) == hdv_rows
    labelled = (rows["labels"] >= 0)
    assert labelled.sum() > 0 and not (labelled & ~rows["hdv_mask"]).any()
    probs, labels = rollout.predicted
    assert len(labels) == labelled.sum() and probs.shape == (len(labels), 5)
    assert set(np.unique(labels)) <= set(range(5))


def test_hidden_intents_stay_out_of_the_observation_but_reach_the_trajectory(small):
    cfg = _cfg(small)
    learner = _predictor_learner("uamp-no-intent", cfg)
    env = HighwayEnv(cfg)
    try:
        rollout = run_episode(env, learner, seed=2, rng=np.random.default_rng(0))
    finally:
        env.close()
    tr = rollout.trajectories[0]
    assert tr.obs.shape[1] == F.obs_dim(cfg.max_neighbors, cfg.lateral_obs) and tr.intents.shape[1:] == (cfg.max_neighbors, 5)
    assert tr.intents.sum() > 0


def _pis_config(small):
    """Six AVs in dense traffic on the short road: AVs meet each other in their slots."""
    return build_env_config(None, {**load_preset("3lane"), **small, "num_avs": 6, "density_vph": 1800})


class _Seen:
    """A tracer that keeps the observations a LearnedPolicy acted on."""

    def __init__(self) -> None:
        self.obs: list[tuple[list[str], np.ndarray]] = []

    def begin_episode(self) -> None:
        self.obs = []

    def record(self, policy, agents, obs, infos, chosen) -> None:
        self.obs.append((list(agents), obs.copy()))


def test_pis_shows_each_av_neighbour_the_primitive_it_then_takes(small):
    """Greedy acting: the slot of AV neighbour j holds the one-hot of the primitive that the env then
    applies to j at that same decision; HDV slots the predictor's most probable intent."""
    cfg = _pis_config(small)
    learner = _predictor_learner("mappo-pis", cfg)
    policy = LearnedPolicy(learner, "mappo-pis", cfg)
    policy.tracer = seen = _Seen()
    probe = make_augmenter("intent", cfg, learner.predictor)
    base = F.obs_dim(cfg.max_neighbors, cfg.lateral_obs)
    env = HighwayEnv(cfg)
    shared_slots = changed = unsettled = 0
    previous: dict[str, int] = {}
    try:
        obs, infos = env.reset(seed=4)
        policy.reset()
        probe.reset()
        while env.agents:
            agents = list(env.agents)
            settled_before = policy.augmenter.unsettled
            chosen = policy.act({a: obs[a] for a in agents}, {a: infos[a] for a in agents})
            applied = {a: int(chosen[a]) for a in agents}  # what env.step applies
            acted_agents, acted = seen.obs[-1]
            assert acted_agents == agents
            block = acted[:, base:].reshape(len(agents), -1, 5)
            p = probe(agents, np.stack([obs[a] for a in agents]), infos)[:, base:].reshape(len(agents), -1, 5)
            settled = policy.augmenter.unsettled == settled_before
            unsettled += not settled
            for i, a in enumerate(agents):
                for slot, vid in enumerate(infos[a]["neighbor_ids"]):
                    if vid in applied:
                        if settled:
                            assert block[i, slot].tolist() == np.eye(5)[applied[vid]].tolist(), (a, vid)
                            shared_slots += 1
                            changed += vid in previous and previous[vid] != applied[vid]
                    elif p[i, slot].sum() > 0.5:
                        assert block[i, slot].tolist() == np.eye(5)[p[i, slot].argmax()].tolist()
                    else:
                        assert (block[i, slot] == 0).all()
            previous = applied
            obs, _, _, _, infos = env.step(applied)
    finally:
        env.close()
    # measured: 58 shared slots, 13 of them where the AV's primitive differs from its previous one
    # (where sharing the previous primitive shows the wrong one), no unsettled decision
    assert shared_slots >= 40 and changed >= 8 and unsettled == 0, (shared_slots, changed, unsettled)


def test_pis_rollouts_and_evaluation_share_the_same_intentions(small):
    """A greedy rollout (training's path) and a greedy LearnedPolicy (evaluation's) see identical
    observations, intentions included."""
    cfg = _pis_config(small)
    learner = _predictor_learner("mappo-pis", cfg)
    env = HighwayEnv(cfg)
    try:
        rollout = run_episode(env, learner, seed=4, rng=None, deterministic=True)
    finally:
        env.close()
    policy = LearnedPolicy(learner, "mappo-pis", cfg)
    policy.tracer = seen = _Seen()
    env = HighwayEnv(cfg)
    try:
        obs, infos = env.reset(seed=4)
        policy.reset()
        while env.agents:
            obs, _, _, _, infos = env.step(policy.act({a: obs[a] for a in env.agents}, infos))
    finally:
        env.close()
    per_agent: dict[str, list[np.ndarray]] = {}
    for agents, o in seen.obs:
        for a, row in zip(agents, o):
            per_agent.setdefault(a, []).append(row)
    assert {tr.agent for tr in rollout.trajectories} == set(per_agent)
    for tr in rollout.trajectories:
        np.testing.assert_array_equal(tr.obs, np.stack(per_agent[tr.agent]))


def test_pis_intentions_settle_on_a_fixed_point_or_stop_after_the_last_round(small):
    """With a hand-made actor: intentions are formed again until no AV changes its own, and a
    cycle stops after PIS_MAX_ROUNDS with the last round shown."""
    cfg = _pis_config(small)
    learner = _predictor_learner("mappo-pis", cfg)
    aug = make_augmenter("pis", cfg, learner.predictor)
    base = F.obs_dim(cfg.max_neighbors, cfg.lateral_obs)
    env = HighwayEnv(cfg)
    try:
        obs, infos = env.reset(seed=4)
        for _ in range(60):  # to a decision with an AV in an AV's slots
            agents = list(env.agents)
            if any(v in agents for a in agents for v in infos[a]["neighbor_ids"]):
                break
            obs, _, _, _, infos = env.step({a: 0 for a in agents})
        agents = list(env.agents)
        o = np.stack([obs[a] for a in agents])
        pairs = [(i, slot, vid) for i, a in enumerate(agents) for slot, vid in enumerate(infos[a]["neighbor_ids"])
                 if vid in agents]
        assert pairs
        aug.reset()
        aug.observe_actions({a: 0 for a in agents})  # everyone kept at the previous decision
        calls = []

        def copy_the_neighbour(x: np.ndarray) -> np.ndarray:
            # intend the primitive the first AV neighbour is shown with, plus one (keep -> accelerate)
            calls.append(x)
            block = x[:, base:].reshape(len(agents), -1, 5)
            out = np.zeros(len(agents), dtype=np.int64)
            for i, slot, _ in pairs:
                out[i] = min(int(block[i, slot].argmax()) + 1, 1)
            return out

        out = aug(agents, o, infos, intend=copy_the_neighbour)
        block = out[:, base:].reshape(len(agents), -1, 5)
        # round 1 shows keep, everyone with an AV neighbour intends accelerate, the rest keep; round 2
        # shows that and nobody changes: a fixed point, two rounds
        expected = {a: (1 if any(i == j for j, _, _ in pairs) else 0) for i, a in enumerate(agents)}
        assert len(calls) == 2 and aug.unsettled == 0 and aug.last_intentions == expected
        for i, slot, vid in pairs:
            assert block[i, slot].tolist() == np.eye(5)[expected[vid]].tolist()

        flips = []

        def contrary(x: np.ndarray) -> np.ndarray:
            # intend the opposite of what one is shown to intend: never settles
            flips.append(x)
            shown = {vid: int(x[i, base:].reshape(-1, 5)[slot].argmax()) for i, slot, vid in pairs}
            return np.array([1 - shown.get(a, 0) if a in shown else 0 for a in agents], dtype=np.int64)

        aug.observe_actions({a: 0 for a in agents})
        out = aug(agents, o, infos, intend=contrary)
        assert len(flips) == PIS_MAX_ROUNDS and aug.unsettled == 1
        block = out[:, base:].reshape(len(agents), -1, 5)
        for i, slot, vid in pairs:  # the last round's intentions are the ones shown
            assert block[i, slot].tolist() == np.eye(5)[aug.last_intentions[vid]].tolist()
        # a final observation (no decision follows) shows the previous primitives, without the actor
        final = aug(agents, o, infos, final=True, intend=contrary)
        assert len(flips) == PIS_MAX_ROUNDS
        for i, slot, vid in pairs:
            assert final[i, base:].reshape(-1, 5)[slot].tolist() == np.eye(5)[0].tolist()
    finally:
        env.close()


def test_a_final_observation_does_not_advance_the_trackers_state(small):
    cfg = _cfg(small)
    learner = _predictor_learner("uamp", cfg)
    aug = make_augmenter("intent", cfg, learner.predictor)
    env = HighwayEnv(cfg)
    try:
        obs, infos = env.reset(seed=1)
        aug.reset()
        for _ in range(5):
            agents = list(env.agents)
            aug(agents, np.stack([obs[a] for a in agents]), infos)
            obs, _, _, _, infos = env.step({a: 0 for a in agents})
        agents = list(env.agents)
        before = {key: v.copy() for key, v in aug.tracker.states.items()}
        aug(agents[:1], np.stack([obs[agents[0]]]), infos, final=True)
        assert before.keys() == aug.tracker.states.keys() and len(before) > 0
        assert all(np.array_equal(before[key], aug.tracker.states[key]) for key in before)
    finally:
        env.close()


def test_predictor_augmentations_need_the_predictor(small):
    import pytest

    with pytest.raises(ValueError, match="augmentation 'intent' needs the intent predictor"):
        make_augmenter("intent", _cfg(small))
