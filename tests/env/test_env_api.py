"""PettingZoo conformance and seeding of the highway env (docs/design.md, "Contract").

PettingZoo's own ``parallel_api_test`` and ``parallel_seed_test`` are the peer's
test suite; the seed test needs two envs alive at once, which libsumo cannot
do (one simulation per process), so it runs over TraCI. Our own libsumo seed
tests run the envs one after the other.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import parallel_api_test, parallel_seed_test

import uamp
from uamp.scenarios import PRESETS


def _same_episode(a, b) -> None:
    """Two Episodes are identical: reset outputs, every step's five dicts, actions and exits."""
    assert data_equivalence(a.reset_obs, b.reset_obs), "reset observations differ"
    assert data_equivalence(a.reset_infos, b.reset_infos), "reset infos differ"
    assert len(a.steps) == len(b.steps)
    for t, (sa, sb) in enumerate(zip(a.steps, b.steps)):
        for name, da, db in zip(("obs", "rewards", "terminations", "truncations", "infos"), sa, sb):
            assert data_equivalence(da, db), f"step {t}: {name} differ"
    assert a.actions == b.actions
    assert a.exits == b.exits


@pytest.mark.parametrize("preset", PRESETS)
def test_parallel_api_test_passes_on_every_preset(preset, small):
    env = uamp.make_env(preset, **small)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            parallel_api_test(env, num_cycles=200)
        # The API test ran its episodes to the end (200 cycles > ~40 decisions).
        assert env.agents == []
    finally:
        env.close()
    assert env.config.scenario.lanes == int(preset[0])
    # PettingZoo reports contract slips (an agent without an observation, a
    # dead agent given a reward, AVs neither terminated nor truncated) as warnings.
    api_warnings = [str(w.message) for w in caught if "pettingzoo" in w.filename]
    assert api_warnings == []


@pytest.mark.parametrize("preset", PRESETS)
def test_parallel_seed_test_passes_over_traci_on_every_preset(preset, small):
    made = []

    def make_env():
        env = uamp.make_env(preset, backend="traci", **small)
        made.append(env)
        return env

    try:
        parallel_seed_test(make_env, num_cycles=50)
    finally:
        for env in made:
            env.close()
    assert len(made) == 2
    assert all(env.config.backend == "traci" for env in made)


def test_two_traci_envs_and_libsumo_run_the_same_episode_in_lockstep(small, random_policy):
    """PettingZoo's parallel_seed_test stops after one step (its ``any(terminations)``
    is true for any non-empty dict); this runs whole episodes. Two TraCI
    simulations live at once, and libsumo beside them, all with seed 42 and the
    same actions, must agree on every output of every step."""
    envs = [uamp.make_env("3lane", backend=b, **small) for b in ("traci", "traci", "libsumo")]
    try:
        first = [env.reset(seed=42) for env in envs]
        for other in first[1:]:
            assert data_equivalence(first[0], other)
        policy = random_policy(7)
        latest = dict(first[0][1])
        steps = 0
        while envs[0].agents:
            assert all(env.agents == envs[0].agents for env in envs)
            actions = {a: policy(a, latest.get(a, {}), steps) for a in envs[0].agents}
            outs = [env.step(dict(actions)) for env in envs]
            for other in outs[1:]:
                assert data_equivalence(outs[0], other), f"step {steps} differs"
            latest.update(outs[0][4])
            steps += 1
        assert all(env.agents == [] for env in envs)
        assert steps > 20  # a whole short episode, not a single step
    finally:
        for env in envs:
            env.close()


@pytest.mark.parametrize("preset", PRESETS)
def test_same_seed_in_sequence_gives_identical_episodes(preset, small, episode_runner, random_policy):
    episodes, demands = [], []
    for _ in range(2):
        env = uamp.make_env(preset, seed=11, **small)
        try:
            episodes.append(episode_runner(env, random_policy(3)))
            demands.append(list(env.demand))
        finally:
            env.close()
    assert demands[0] == demands[1]
    _same_episode(*episodes)
    assert len(episodes[0].steps) > 20
    # Every AV of this short scenario enters and leaves, so the comparison covers exits too.
    assert set(episodes[0].exits) == set(env.possible_agents)


def test_different_seeds_give_different_traffic_and_observations(small):
    demands, first_obs = [], []
    for seed in (1, 2):
        env = uamp.make_env("3lane", seed=seed, **small)
        try:
            obs, _ = env.reset()
            demands.append([(d.veh_id, d.depart_s, d.lane, d.style) for d in env.demand])
            first_obs.append(np.concatenate([obs[a] for a in sorted(obs)]))
        finally:
            env.close()
    assert demands[0] != demands[1]
    assert not (first_obs[0].shape == first_obs[1].shape and np.array_equal(*first_obs))


def test_reset_seed_restarts_the_sequence_and_plain_reset_moves_on(small):
    env = uamp.make_env("3lane", **small)  # no seed: a fixed default, never a random one
    try:
        obs_a, infos_a = env.reset(seed=5)
        demand_a = list(env.demand)
        env.reset()  # the next episode of seed 5's sequence: new traffic
        demand_next = list(env.demand)
        obs_b, infos_b = env.reset(seed=5)
        demand_b = list(env.demand)
        env.reset(seed=None)
        demand_default_next = list(env.demand)
    finally:
        env.close()
    assert demand_a == demand_b
    assert data_equivalence(obs_a, obs_b) and data_equivalence(infos_a, infos_b)
    assert demand_next != demand_a
    assert demand_default_next == demand_next

    demands = []
    for seed in (None, 0):
        env = uamp.make_env("3lane", seed=seed, **small)
        try:
            env.reset()
            demands.append(list(env.demand))
        finally:
            env.close()
    assert demands[0] == demands[1]  # the default seed is 0
