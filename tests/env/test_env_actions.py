"""The five motion primitives (docs/design.md, 'Actions' and 'Lane indices'): 0 keep,
1 accelerate, 2 decelerate, 3 left (SUMO lane index + 1; lane 0 is the rightmost),
4 right; an impossible lane change is a reported, masked no-op."""

from __future__ import annotations

import numpy as np
import pytest

import uamp
from uamp.primitives import Primitive



@pytest.mark.parametrize("preset", ["2lane", "3lane", "4lane"])
def test_left_is_lane_plus_one_right_is_minus_one_and_edges_are_masked_noops(preset, small):
    env = uamp.make_env(preset, seed=0, **small)
    lanes = env.config.scenario.lanes
    top = lanes - 1
    try:
        obs, infos = env.reset()
        api = env._sim.api
        # SUMO lane 0 is the rightmost: driving towards +x, right is -y.
        lane_y = [api.lane.getShape(f"highway_{i}")[0][1] for i in range(lanes)]
        assert lane_y == sorted(lane_y)
        agent = env.agents[0]
        info = infos[agent]
        # Up to the top lane, one more 'left' there (no-op), down to lane 0, one more 'right' (no-op).
        start_lane = info["lane"]
        plan = [Primitive.LEFT] * (top - start_lane + 1) + [Primitive.RIGHT] * (top + 1)
        seen = {"ok_left": 0, "ok_right": 0, "noop_left": 0, "noop_right": 0}
        for action in plan:
            before = info["lane"]
            y_before = api.vehicle.getPosition(agent)[1]
            assert info["action_mask"][Primitive.LEFT] == (1 if before < top else 0)
            assert info["action_mask"][Primitive.RIGHT] == (1 if before > 0 else 0)
            obs, rewards, terms, truncs, infos = env.step({a: (action if a == agent else Primitive.KEEP)
                                                           for a in env.agents})
            info = infos[agent]
            assert "exit" not in info, f"{agent} left the road during the lane changes: {info.get('exit')}"
            after = info["lane"]
            assert after == api.vehicle.getLaneIndex(agent)  # infos report SUMO's own lane index
            assert obs[agent][2] == pytest.approx(after / top)  # the observed lane feature follows
            y_after = api.vehicle.getPosition(agent)[1]
            name = "left" if action == Primitive.LEFT else "right"
            edge = top if action == Primitive.LEFT else 0
            if before == edge:
                assert info["lane_change"] == "noop" and after == before
                assert y_after == pytest.approx(y_before)
                seen[f"noop_{name}"] += 1
            else:
                assert info["lane_change"] == "ok"
                assert after == before + (1 if action == Primitive.LEFT else -1)
                assert (y_after > y_before) == (action == Primitive.LEFT)  # physically to the left / right
                seen[f"ok_{name}"] += 1
        assert info["lane"] == 0
        assert info["action_mask"][Primitive.RIGHT] == 0 and info["action_mask"][Primitive.LEFT] == 1
        # Keep, accelerate and decelerate report no lane change.
        obs, rewards, terms, truncs, infos = env.step({a: Primitive.KEEP for a in env.agents})
        assert infos[agent]["lane_change"] is None
    finally:
        env.close()
    assert seen == {"ok_left": top - start_lane, "ok_right": top, "noop_left": 1, "noop_right": 1}


def test_longitudinal_primitives_set_the_speed_exactly(small, episode_runner):
    """With SUMO's checks off ``setSpeed`` is exact: over one 1 s decision 'keep'
    holds the speed, 'accelerate' adds 2 m/s up to the limit, 'decelerate' takes
    3 m/s down to 0; the reported acceleration is the speed change per second."""
    keep, accelerate, decelerate = Primitive.KEEP, Primitive.ACCELERATE, Primitive.DECELERATE
    cycle = [accelerate, accelerate, keep, decelerate, keep, decelerate, decelerate, accelerate]
    env = uamp.make_env("3lane", seed=4, **small)
    cfg = env.config
    v_lim = cfg.scenario.speed_limit_mps
    counted = {Primitive.KEEP: 0, Primitive.ACCELERATE: 0, Primitive.DECELERATE: 0}
    try:
        ep = episode_runner(env, lambda a, info, t: cycle[t % len(cycle)])
    finally:
        env.close()
    speed = {a: i["speed_mps"] for a, i in ep.reset_infos.items()}
    for actions, (obs, rewards, terms, truncs, infos) in zip(ep.actions, ep.steps):
        for agent, action in actions.items():
            info = infos[agent]
            if "exit" in info and info["exit"] != "timeout":
                continue  # no reading after a crash or arrival
            v0, v1 = speed[agent], info["speed_mps"]
            expected = {Primitive.KEEP: v0, Primitive.ACCELERATE: min(v0 + cfg.accel_mps2, v_lim),
                        Primitive.DECELERATE: max(v0 - cfg.decel_mps2, 0.0)}[action]
            assert v1 == pytest.approx(expected, abs=1e-6), (agent, action, v0, v1)
            assert info["accel_mps2"] == pytest.approx((v1 - v0) / cfg.decision_interval_s, abs=1e-6)
            assert obs[agent][0] == pytest.approx(v1 / v_lim, abs=1e-6)
            counted[action] += 1
        for agent, info in infos.items():
            if "speed_mps" in info:
                speed[agent] = info["speed_mps"]
    assert min(counted.values()) >= 10, counted


def test_invalid_action_is_refused_with_the_allowed_range(small):
    env = uamp.make_env("3lane", seed=0, **small)
    try:
        env.reset()
        agent = env.agents[0]
        for bad in (5, -1, 1.5, "left"):
            with pytest.raises(ValueError, match=r"an integer 0\.\.4"):
                env.step({agent: bad})
        # numpy integers, as policies return them, are accepted
        obs, *_ = env.step({agent: np.int64(Primitive.KEEP)})
        assert agent in obs
    finally:
        env.close()
