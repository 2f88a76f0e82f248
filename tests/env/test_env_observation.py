"""Observations, global state, infos and reward terms (docs/design.md, 'Environment';
paper section 2)."""

from __future__ import annotations

import numpy as np
import pytest

import uamp
from uamp.env.features import EGO_COLUMN, EGO_FEATURES, NEIGHBOR_FEATURES
from uamp.env.rewards import REWARD_TERMS
from uamp.primitives import Primitive

N_EGO, N_NBR = len(EGO_FEATURES), len(NEIGHBOR_FEATURES)


def _check_obs_and_infos(env, obs: dict, infos: dict) -> None:
    cfg = env.config
    k = cfg.max_neighbors
    lanes = cfg.scenario.lanes
    for agent, o in obs.items():
        space = env.observation_space(agent)
        assert space is env.observation_space(agent)
        assert space is env.observation_space(env.possible_agents[0])  # one cached space for all
        assert env.action_space(agent) is env.action_space(agent)
        assert o.shape == space.shape == (N_EGO + k * N_NBR,)
        assert o.dtype == np.float32 and space.contains(o)
        info = infos[agent]
        if "action_mask" not in info:
            # Only an AV that left the road this step (its obs is the last one it had)
            # comes without the per-observation infos; a timed-out AV is still on it.
            assert info["exit"] in ("arrived", "collided", "teleported")
            assert set(info) >= {"exit", "trip", "rewards", "speed_mps", "accel_mps2", "lane_change"}
            continue
        mask = np.asarray(info["action_mask"])
        assert mask.shape == (5,) and set(mask.tolist()) <= {0, 1}
        assert mask[:3].tolist() == [1, 1, 1]
        assert mask[3] == (info["lane"] < lanes - 1) and mask[4] == (info["lane"] > 0)
        ids = info["neighbor_ids"]
        assert len(ids) == k and len(info["neighbor_styles"]) == k
        assert len(set(i for i in ids if i)) == sum(1 for i in ids if i)  # no vehicle twice
        assert agent not in ids
        labels = info["intent_labels"]
        assert all(isinstance(v, int) and -1 <= v <= 4 for v in labels)
        assert len(labels) == k  # all -1 on the agent's first observation
        # Ego block: speed / v_lim and lane / (lanes - 1).
        assert o[EGO_COLUMN["speed"]] == pytest.approx(info["speed_mps"] / cfg.scenario.speed_limit_mps, abs=1e-6)
        assert o[EGO_COLUMN["lane"]] == pytest.approx(info["lane"] / max(lanes - 1, 1), abs=1e-6)
        assert 0.0 <= o[EGO_COLUMN["density"]] <= 1.0
        # Neighbour blocks: 'present' and 'is_av' agree with the ids; padding is all zeros.
        block = o[N_EGO:].reshape(k, N_NBR)
        present = np.array([bool(i) for i in ids])
        assert np.array_equal(block[:, NEIGHBOR_FEATURES.index("present")] == 1.0, present)
        assert not block[~present].any()
        is_av = np.array([i.startswith("av_") for i in ids])
        assert np.array_equal(block[:, NEIGHBOR_FEATURES.index("is_av")] == 1.0, is_av & present)
        radius_in_dx = np.abs(block[present, NEIGHBOR_FEATURES.index("dx")])
        assert np.all(radius_in_dx <= 1.0 + 1e-6)  # within the perception radius
        for vid, style in zip(ids, info["neighbor_styles"]):
            if not vid or vid.startswith("av_"):
                assert style == ("av" if vid else "")
            else:
                assert style in ("aggressive", "normal", "cautious")


def test_observation_state_infos_and_reward_terms_over_an_episode(small, episode_runner, random_policy):
    env = uamp.make_env("3lane", seed=21, **{**small, "num_avs": 5})
    state_shapes = []
    checked = {"steps": 0, "rewards": 0}

    def after(env, t, out) -> None:
        obs, rewards, terms, truncs, infos = out
        _check_obs_and_infos(env, obs, infos)
        s = env.state()
        state_shapes.append(s.shape)
        assert s.dtype == np.float32 and env.state_space.contains(s)
        # Per-AV block of the state: 'active' exactly for the AVs still on the road.
        active = s[: 5 * len(env.possible_agents)].reshape(-1, 5)[:, 0]
        on_road = {a for a in env.possible_agents if a in env.agents}
        if env.agents:
            assert {a for a, flag in zip(env.possible_agents, active) if flag == 1.0} >= on_road
        assert set(obs) == set(rewards) == set(terms) == set(truncs) == set(infos)
        for agent, r in rewards.items():
            terms_ = infos[agent].get("rewards")
            if terms_ is None:  # an agent that joined this step has not acted yet
                assert r == 0.0
                continue
            assert set(terms_) == set(REWARD_TERMS)
            assert r == pytest.approx(sum(terms_.values()), abs=1e-9)
            checked["rewards"] += 1
        checked["steps"] += 1

    assert env.state().shape == env.state_space.shape  # before reset too (zeros)
    try:
        explore = random_policy(5)  # every third decision random (lane changes included), else keep
        ep = episode_runner(env, lambda a, info, t: explore(a, info, t) if t % 3 == 0 else 0, after_step=after)
    finally:
        env.close()
    _check_obs_and_infos(env, ep.reset_obs, ep.reset_infos)
    for info in ep.reset_infos.values():  # nothing observed before: no labels yet
        assert info["intent_labels"] == (-1,) * env.config.max_neighbors
    assert set(state_shapes) == {env.state_space.shape}
    assert checked["steps"] == len(ep.steps) > 20 and checked["rewards"] > 50


def test_intent_labels_are_the_manoeuvre_each_hdv_neighbour_performed(small, episode_runner):
    """intent_labels[j] at step t describes neighbor_ids[j] of step t-1: -1 for padding,
    AVs and vehicles that left, else what SUMO shows the HDV did over the interval.

    The expected label is worked out here from SUMO's readings before and after the step,
    not by the package's ``intent_labels``: SUMO lane 0 is the rightmost, so a lane index
    that rose is a change to the *left* (3), one that fell to the right (4) -- and the
    vehicle's lateral position confirms it: the road runs along +x, so its left is +y.
    Otherwise the mean acceleration over the interval against +-0.5 m/s^2."""
    env = uamp.make_env("3lane", seed=3, density_vph=3600, style_mix="aggressive",
                        **{**small, "length_m": 600.0, "max_episode_s": 150.0})
    cfg = env.config
    before: dict[str, tuple[int, float, float]] = {}
    clock = {"before": 0.0}
    prev_ids: dict[str, tuple[str, ...]] = {}
    tally = {"hdv": 0, "minus_one": 0, "left": 0, "right": 0, "speed_change": 0}

    def read(api) -> dict[str, tuple[int, float, float]]:
        """vehicle -> (SUMO lane index, speed [m/s], lateral position y [m])"""
        return {v: (api.vehicle.getLaneIndex(v), api.vehicle.getSpeed(v), api.vehicle.getPosition(v)[1])
                for v in api.vehicle.getIDList()}

    def on_before(env, t) -> None:
        before.clear()
        before.update(read(env._sim.api))
        clock["before"] = env.sim_time_s

    def on_after(env, t, out) -> None:
        infos = out[4]
        if env._sim is None:  # the episode is over: SUMO is closed, nothing to compare against
            return
        now = read(env._sim.api)
        interval_s = env.sim_time_s - clock["before"]
        for agent, info in infos.items():
            if agent in prev_ids and "intent_labels" in info:
                labels = info["intent_labels"]
                assert len(labels) == len(prev_ids[agent]) == cfg.max_neighbors
                for vid, label in zip(prev_ids[agent], labels):
                    if not vid or vid.startswith("av_") or vid not in now or vid not in before:
                        assert label == -1
                        tally["minus_one"] += 1
                        continue
                    (lane0, v0, y0), (lane1, v1, y1) = before[vid], now[vid]
                    if lane1 > lane0:
                        # moved towards +y, its left: 0.8 m in the interval of a 4 s lane change
                        # (3.2 m / 4 s), a whole 3.2 m lane when lane changes are instantaneous
                        assert y1 > y0 + 0.5
                        expected = Primitive.LEFT
                        tally["left"] += 1
                    elif lane1 < lane0:
                        assert y1 < y0 - 0.5
                        expected = Primitive.RIGHT
                        tally["right"] += 1
                    elif (v1 - v0) / interval_s > 0.5:
                        expected = Primitive.ACCELERATE
                    elif (v1 - v0) / interval_s < -0.5:
                        expected = Primitive.DECELERATE
                    else:
                        expected = Primitive.KEEP
                    assert label == int(expected), (agent, vid, before[vid], now[vid], label)
                    tally["hdv"] += 1
                    tally["speed_change"] += label in (Primitive.ACCELERATE, Primitive.DECELERATE)
            if "neighbor_ids" in info:
                prev_ids[agent] = info["neighbor_ids"]

    def on_reset(env, obs, infos) -> None:
        for agent, info in infos.items():
            prev_ids[agent] = info["neighbor_ids"]

    try:
        ep = episode_runner(env, lambda a, info, t: 0, before_step=on_before, after_step=on_after,
                            after_reset=on_reset)
    finally:
        env.close()
    assert ep.steps
    # Enough real labels, of every kind, for the check to mean something
    # (measured: 572 HDV labels, 17 left, 5 right, 298 accelerate/decelerate, 316 -1).
    assert tally["hdv"] > 300 and tally["speed_change"] > 50, tally
    assert tally["left"] >= 5 and tally["right"] >= 2 and tally["minus_one"] > 0, tally
