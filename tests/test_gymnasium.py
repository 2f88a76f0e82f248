"""The single-agent view for Gymnasium and SB3 users (docs/design.md, "Gymnasium and SB3").

``gymnasium.make("uamp/3lane-v0")`` after ``import uamp``; Gymnasium's own ``check_env``
is the peer's test suite, and SB3's PPO runs the README's example on it.
"""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uamp
from uamp.algos.rule_based import KeepPolicy
from uamp.config import ConfigError
from uamp.env import EXITS
from uamp.single_agent import SingleAgentEnv


def _gym_warnings(caught) -> list[str]:
    """Gymnasium's complaints among caught warnings, less the note that check_env was handed
    gymnasium.make's wrappers (which is what the test means to check)."""
    return [str(w.message) for w in caught if "gymnasium" in w.filename
            and "is different from the unwrapped version" not in str(w.message)]


def _episode(env, policy, seed: int = 1000) -> tuple[float, bool, bool, dict, int]:
    """Run one episode of the single-agent view, ``policy(obs, info)`` choosing the actions: its
    return, terminated, truncated, the last info and the number of steps."""
    obs, info = env.reset(seed=seed)
    ret, steps, done = 0.0, 0, False
    while not done:
        action = policy(obs, info)
        obs, reward, terminated, truncated, info = env.step(action)
        assert env.observation_space.contains(obs)
        ret, steps, done = ret + reward, steps + 1, terminated or truncated
    return ret, terminated, truncated, info, steps


def test_import_uamp_registers_the_ids_and_stays_light():
    for env_id, preset in uamp.GYMNASIUM_IDS.items():
        spec = gymnasium.spec(env_id)
        assert spec.entry_point == "uamp.single_agent:SingleAgentEnv" and spec.kwargs == {"scenario": preset}
    assert sorted(uamp.GYMNASIUM_IDS) == ["uamp/2lane-v0", "uamp/3lane-v0", "uamp/4lane-v0"]
    # The entry point is a string: importing uamp loads neither the env, SUMO, the policies nor torch.
    code = ("import sys, uamp, gymnasium; assert 'uamp/3lane-v0' in gymnasium.registry; "
            "print(sorted(m for m in ('uamp.single_agent', 'uamp.env', 'uamp.algos', 'libsumo', 'torch') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    # A process that never imported uamp (a vectoriser's worker) names the module in the id.
    code = "import gymnasium; env = gymnasium.make('uamp:uamp/2lane-v0'); print(env.spec.id); env.close()"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "uamp/2lane-v0"


def test_check_env_passes_on_gymnasium_make(small):
    # TraCI: check_env builds a second env while the first one's episode is open, which libsumo's
    # one simulation per process refuses (the libsumo default passes with skip_render_check=True).
    env = gymnasium.make("uamp/3lane-v0", backend="traci", **small)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env)
    finally:
        env.close()
    assert _gym_warnings(caught) == []
    assert isinstance(env.unwrapped, SingleAgentEnv)
    assert env.observation_space.shape == (84,) and env.action_space == gymnasium.spaces.Discrete(5)


def test_check_env_passes_on_libsumo_without_the_second_env(small):
    env = gymnasium.make("uamp/2lane-v0", **small)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env, skip_render_check=True)
    finally:
        env.close()
    assert _gym_warnings(caught) == []
    assert env.unwrapped.config.scenario.lanes == 2


@pytest.mark.parametrize("ego", ["av_0", "av_2"])
def test_reset_waits_for_the_ego_and_the_episode_ends_with_its_exit(small, ego):
    env = gymnasium.make("uamp/3lane-v0", others="keep", **({} if ego == "av_0" else {"ego": ego}), **small)
    inner = env.unwrapped
    try:
        obs, info = env.reset(seed=3)
        ego_depart = next(d.depart_s for d in inner.parallel_env.demand if d.veh_id == ego)
        assert inner.ego == ego and ego in inner.parallel_env.agents
        assert inner.parallel_env.sim_time_s >= ego_depart
        assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
        assert set(info) >= {"action_mask", "neighbor_ids", "speed_mps"}
        assert np.array_equal(inner.action_masks(), np.asarray(info["action_mask"], dtype=bool))
        ret, terminated, truncated, info, steps = _episode(env, lambda o, i: 0)
        assert np.isfinite(ret) and steps > 0
        assert info["exit"] in EXITS and info["trip"]["exit"] == info["exit"]
        assert terminated == (info["exit"] != "timeout") and truncated == (info["exit"] == "timeout")
        assert inner.parallel_env._sim is None  # SUMO is closed as soon as the ego has left
        with pytest.raises(RuntimeError, match="call reset"):
            inner.step(0)
    finally:
        env.close()


def test_the_horizon_truncates_the_egos_episode(small):
    """An ego that brakes to a standstill and stays there is still on the road at the horizon:
    its episode is truncated, not terminated, and says timeout."""
    env = gymnasium.make("uamp/3lane-v0", others="keep", **small)
    try:
        ret, terminated, truncated, info, steps = _episode(env, lambda o, i: 2, seed=0)
        config, ended_s = env.unwrapped.config, env.unwrapped.parallel_env.sim_time_s
    finally:
        env.close()
    assert (terminated, truncated, info["exit"]) == (False, True, "timeout")
    horizon_s = config.scenario.horizon_s  # the first decision point at or past it ends the episode
    assert horizon_s <= ended_s < horizon_s + config.decision_interval_s
    assert np.isfinite(ret) and steps > 0


def test_the_ego_alone_follows_the_actions_the_others_follow_their_policy(small):
    class Recording(KeepPolicy):
        """keep, recording which AVs it was asked for"""

        def __init__(self) -> None:
            super().__init__()
            self.asked: set[str] = set()

        def act(self, observations, infos):
            self.asked |= set(observations)
            return super().act(observations, infos)

    others = Recording()
    env = SingleAgentEnv("3lane", ego="av_1", others=others, **small)
    try:
        _, terminated, truncated, info, _ = _episode(env, lambda o, i: 2 if i["speed_mps"] > 5.0 else 0)
        assert "av_0" in others.asked and "av_1" not in others.asked  # av_0 enters first, driven by the policy
        assert terminated or truncated
        env.reset(seed=0)
        with pytest.raises(ValueError, match="an integer 0..4"):
            env.step(7)
    finally:
        env.close()


@pytest.mark.parametrize("kwargs, field", [({"others": "idm"}, "others"), ({"others": "nobody"}, "others"),
                                           ({"ego": "av_9"}, "ego"), ({"density_vph": -1}, "density_vph")])
def test_bad_settings_are_refused_before_sumo_starts(small, kwargs, field):
    with pytest.raises(ConfigError) as err:
        gymnasium.make("uamp/3lane-v0", **{**small, **kwargs})
    assert err.value.field_name == field


def test_close_leaves_no_sumo_process(small, sumo_children):
    env = gymnasium.make("uamp/3lane-v0", backend="traci", **small)
    env.reset(seed=0)
    env.step(0)
    assert sumo_children() != []
    env.close()
    env.close()
    assert sumo_children() == []


def test_sb3_ppo_learns_and_evaluates_on_the_single_agent_view(small, sb3_sandbox):
    """The README's example on the short road: PPO trains a few thousand steps, then drives
    av_0 to a classified exit with actions of the action space and a finite return."""
    from stable_baselines3 import PPO

    env = gymnasium.make("uamp/3lane-v0", **small)
    try:
        model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, seed=0, device="cpu")
        model.learn(total_timesteps=2048)
        assert model.num_timesteps >= 2048
        actions: list[int] = []

        def act(obs, info):
            action, _ = model.predict(obs, deterministic=True)
            actions.append(int(action))
            return action

        for seed in (1000, 1001):
            ret, terminated, truncated, info, steps = _episode(env, act, seed)
            assert np.isfinite(ret) and terminated != truncated
            assert info["exit"] in EXITS and steps == info["trip"]["decisions"]
        assert actions and all(env.action_space.contains(a) for a in actions)
    finally:
        env.close()
