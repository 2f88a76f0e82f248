"""The fixed-agent view (docs/design.md, "Gymnasium and SB3"): every AV an agent in every step.

PettingZoo's ``parallel_api_test`` is the peer's contract; SuperSuit's vectoriser, which
refuses an env whose agents come and go, and SB3's PPO on it are the learners it is for.
"""

from __future__ import annotations

import warnings

from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import parallel_api_test

import uamp
from uamp.env import FixedAgentsEnv

KEEP_ONLY = [1, 0, 0, 0, 0]


def test_parallel_api_test_passes_on_the_fixed_agent_view(small):
    env = FixedAgentsEnv(uamp.make_env("3lane", **small))
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            parallel_api_test(env, num_cycles=200)
        assert env.agents == []  # the episode ran to its end
    finally:
        env.close()
    assert [str(w.message) for w in caught if "pettingzoo" in w.filename] == []


def test_every_av_is_an_agent_in_every_step_and_absent_ones_are_padded(small, random_policy):
    env = FixedAgentsEnv(uamp.make_env("3lane", **small))
    base = env.unwrapped
    policy = random_policy(5)
    seen_absent = {"not entered": 0, "gone": 0}
    entered: set[str] = set()
    try:
        obs, infos = env.reset(seed=2)
        assert env.agents == env.possible_agents == ["av_0", "av_1", "av_2"]
        assert base.agents == ["av_0"]
        steps = 0
        while env.agents:
            assert env.agents == env.possible_agents
            for agent in env.possible_agents:
                assert obs[agent].shape == env.observation_space(agent).shape
                assert infos[agent]["active"] == (agent in base.agents)
                if agent in base.agents:
                    entered.add(agent)
                elif "exit" not in infos[agent]:  # absent: padded (the exit step still shows the AV)
                    assert not obs[agent].any() and list(infos[agent]["action_mask"]) == KEEP_ONLY
                    seen_absent["gone" if agent in entered else "not entered"] += 1
            before = list(base.agents)
            obs, rewards, terms, truncs, infos = env.step({a: policy(a, infos[a], steps) for a in env.agents})
            steps += 1
            for name, d in (("obs", obs), ("rewards", rewards), ("terms", terms), ("truncs", truncs),
                            ("infos", infos)):
                assert set(d) == set(env.possible_agents), name
            for agent in env.possible_agents:
                if agent not in before and agent not in base.agents:
                    assert rewards[agent] == 0.0
            if env.agents:  # the flags stay down until the episode ends
                assert not any(terms.values()) and not any(truncs.values())
    finally:
        env.close()
    assert seen_absent["not entered"] > 0 and seen_absent["gone"] > 0
    # At the end every AV has exactly one flag: terminated if its trip ended by arrival,
    # collision or teleport, truncated if it timed out or never entered.
    assert all(terms[a] != truncs[a] for a in env.possible_agents)
    assert all(terms[a] for a in entered) and not base.not_departed
    assert steps > 10


def test_the_actions_of_inactive_avs_are_ignored(small, random_policy):
    """Two runs of one seed, one giving actions to the active AVs only, the other to every AV,
    the inactive ones' being nonsense (which the multi-agent env would refuse): same episode."""
    runs = []
    for garbage in (False, True):
        env = FixedAgentsEnv(uamp.make_env("3lane", **small))
        policy = random_policy(11)
        try:
            out = env.reset(seed=4)
            outputs, infos = [out], out[1]
            t = 0
            while env.agents:
                actions = {a: policy(a, infos[a], t) for a in env.agents if infos[a]["active"]}
                if garbage:
                    actions |= {a: 99 for a in env.agents if not infos[a]["active"]}
                out = env.step(actions)
                outputs.append(out)
                infos, t = out[4], t + 1
        finally:
            env.close()
        runs.append(outputs)
    assert len(runs[0]) == len(runs[1]) > 10
    for t, (a, b) in enumerate(zip(*runs)):
        assert data_equivalence(a, b), f"step {t} differs"


def test_supersuit_vectorises_it_and_sb3_ppo_trains_on_it(small, sb3_sandbox):
    """The README's example on the short road: SuperSuit makes one row per AV (it refuses an
    env whose agents change), SB3's PPO trains a shared policy on the rows."""
    import supersuit as ss
    import torch
    from stable_baselines3 import PPO

    torch.manual_seed(0)  # SuperSuit's vector env has no seed() for PPO's seed=
    env = FixedAgentsEnv(uamp.make_env("3lane", **small))
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, 1, num_cpus=0, base_class="stable_baselines3")
    try:
        model = PPO("MlpPolicy", vec, n_steps=128, batch_size=64, device="cpu")
        model.learn(total_timesteps=1024)  # several episodes: the vectoriser resets at each end
        assert model.num_timesteps >= 1024 and vec.num_envs == 3
        obs = vec.reset()
        assert obs.shape == (3, env.observation_space("av_0").shape[0])
        actions, _ = model.predict(obs, deterministic=True)
        assert actions.shape == (3,) and all(0 <= a < 5 for a in actions)
    finally:
        vec.close()
