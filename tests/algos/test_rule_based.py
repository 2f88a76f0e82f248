"""MVCM (our reading, see uamp/algos/rule_based.py) and the SUMO-driven IDM reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

import uamp
from uamp.algos.policy import Policy
from uamp.algos.rule_based import (REFERENCES, RULE_BASED, IDMPolicy, KeepPolicy, MaxSpeedPolicy, MVCMParams,
                                   MVCMPolicy, SafeFollowPolicy, min_gap_while_braking, mvcm_acceleration,
                                   optimal_velocity, primitive_is_safe, primitive_motion, sight_distance_m)
from uamp.config import EnvConfig
from uamp.env import EXITS
from uamp.env import features as F
from uamp.primitives import Primitive

CFG = EnvConfig(lateral_obs=False)  # blocks without lateral features; 3 lanes, 20 m/s, R = 100 m, K = 8, +2 / -3 m/s^2, 1 s decisions
V_LIM = CFG.scenario.speed_limit_mps
R = CFG.perception_radius_m
T25 = math.tanh(2.5)  # tanh(s_c / w) with s_c = 25 m, w = 10 m


def make_obs(speed_mps: float, neighbors: list[tuple[float, int, float]] = (), lane: int = 1) -> np.ndarray:
    """An observation in the env's layout (HDVs, no accelerations); neighbours are
    (dx [m], lane offset, speed [m/s])."""
    k = CFG.max_neighbors
    ordered = sorted(neighbors, key=lambda n: math.hypot(n[0], n[1] * 3.2))
    slot = np.array([[0.0], [0.0], [speed_mps]]).repeat(k, axis=1)  # dx, dlane, speed per slot
    slot[:, :len(ordered)] = np.array(ordered, dtype=float).reshape(-1, 3).T
    zeros = np.zeros(k)
    return F.ObservationLayout.for_env(CFG).encode(
        ego_speed_mps=speed_mps, ego_accel_mps2=0.0, ego_lane=lane, density=0.0, present=np.arange(k) < len(ordered),
        dx_m=slot[0], dlane=slot[1], dspeed_mps=slot[2] - speed_mps, daccel_mps2=zeros, lane=lane + slot[1],
        is_av=zeros)


def test_policies_satisfy_the_protocol_and_registry() -> None:
    assert set(RULE_BASED) == {"mvcm", "idm", "random", "keep", "max-speed", "safe-follow", "primitive-ref"}
    assert REFERENCES == ("keep", "max-speed", "safe-follow")
    for name, cls in RULE_BASED.items():
        policy = cls(CFG)
        assert isinstance(policy, Policy)
        assert policy.name == name
    assert dict(MVCMPolicy.env_overrides) == {}
    assert dict(IDMPolicy.env_overrides) == {"av_control": "sumo"}
    for cls in (KeepPolicy, MaxSpeedPolicy, SafeFollowPolicy):
        assert dict(cls.env_overrides) == {}  # the agent drives: SUMO's own logic stays off


def test_keep_always_keeps() -> None:
    policy = KeepPolicy(CFG)
    obs = {"av_0": make_obs(3.0), "av_1": make_obs(20.0, [(8.0, 0, 0.0)]), "av_2": make_obs(19.0, [(30.0, 1, 25.0)])}
    assert policy.act(obs, {}) == {a: Primitive.KEEP for a in obs}


def test_max_speed_accelerates_below_the_limit_then_keeps() -> None:
    policy = MaxSpeedPolicy(CFG)
    stopped_car_ahead = [(8.0, 0, 0.0)]  # it never looks at traffic
    obs = {"av_0": make_obs(0.0, stopped_car_ahead), "av_1": make_obs(19.5), "av_2": make_obs(V_LIM),
           "av_3": make_obs(V_LIM)}
    infos = {"av_0": {}, "av_1": {}, "av_2": {}, "av_3": {"speed_mps": V_LIM - 1e-6}}
    # the env's exact speed wins over the float32 observation (the env accelerates while v < limit)
    assert policy.act(obs, infos) == {"av_0": Primitive.ACCELERATE, "av_1": Primitive.ACCELERATE,
                                      "av_2": Primitive.KEEP, "av_3": Primitive.ACCELERATE}


def test_safe_follow_accelerates_unless_the_safety_rule_objects() -> None:
    policy = SafeFollowPolicy(CFG)
    # Behind a leader at 18 m/s, the ego at 18 m/s (leader braking at 4.5, the AV stopping at 3 m/s^2):
    # accelerate: gap after 1 s = g + 15.75 - 19.1 at 20 vs 13.5 m/s, stop: + 20.25 - 66.67 >= 2 -> g >= 51.77 m
    # keep:       gap after 1 s = g + 15.75 - 18   at 18 vs 13.5 m/s, stop: + 20.25 - 54    >= 2 -> g >= 38 m
    # (net gap g = dx - 5 m)
    acc_need, keep_need = 2 - 15.75 + 19.1 - 20.25 + 400 / 6, 2 - 15.75 + 18 - 20.25 + 54
    assert (acc_need, keep_need) == pytest.approx((51.77, 38.0), abs=0.01)
    cases = {"far": 5 + acc_need + 0.05, "between": 5 + acc_need - 0.05, "keep-edge": 5 + keep_need + 0.05,
             "close": 5 + keep_need - 0.05}
    got = policy.act({k: make_obs(18.0, [(dx, 0, 18.0)]) for k, dx in cases.items()}, {})
    assert got == {"far": Primitive.ACCELERATE, "between": Primitive.KEEP, "keep-edge": Primitive.KEEP,
                   "close": Primitive.DECELERATE}
    # At the limit it keeps (as max-speed) while keeping is safe: 44.22 m net gap behind a 20 m/s leader
    need = 2 + 20 - 17.75 + 400 / 6 - 15.5**2 / 9
    at_limit = policy.act({"ok": make_obs(V_LIM, [(5 + need + 0.05, 0, V_LIM)]),
                           "short": make_obs(V_LIM, [(5 + need - 0.05, 0, V_LIM)]), "empty": make_obs(V_LIM)}, {})
    assert at_limit == {"ok": Primitive.KEEP, "short": Primitive.DECELERATE, "empty": Primitive.KEEP}
    # a slow car in the next lane is not its business; a stopped car within sight is
    assert policy.act({"a": make_obs(10.0, [(12.0, 1, 0.0)])}, {}) == {"a": Primitive.ACCELERATE}
    assert policy.act({"a": make_obs(10.0, [(12.0, 0, 0.0)])}, {}) == {"a": Primitive.DECELERATE}


def test_optimal_velocity_hand_values() -> None:
    # V(s) = 20 (tanh((s - 25) / 10) + tanh 2.5) / (1 + tanh 2.5)
    ov = lambda s: float(optimal_velocity(s, V_LIM, 25.0, 10.0))  # noqa: E731
    assert ov(0.0) == pytest.approx(0.0, abs=1e-12)
    assert ov(-3.0) == pytest.approx(0.0, abs=1e-12)  # overlap clamps to a zero gap
    assert ov(25.0) == pytest.approx(20 * T25 / (1 + T25)) == pytest.approx(9.93262, abs=1e-5)
    assert ov(30.0) == pytest.approx(14.58493, abs=1e-5)  # 20 (tanh 0.5 + tanh 2.5) / (1 + tanh 2.5)
    assert ov(40.0) == pytest.approx(19.04509, abs=1e-5)  # 20 (tanh 1.5 + tanh 2.5) / (1 + tanh 2.5)
    assert ov(1e4) == pytest.approx(20.0)


def test_mvcm_acceleration_hand_values() -> None:
    p = MVCMParams()
    # Three headways 30, 40, 20 m at 15 m/s; headway 1 was 35 m a second ago, 2 unknown, 3 unchanged.
    # U = 2/3 V(30) + 2/9 V(40) + 1/9 V(20) = 2/3 14.58493 + 2/9 19.04509 + 1/9 5.28031 = 14.54223
    # a = 0.85 (14.54223 - 15) + 0.3 * 2/3 (V(30) - V(35)) = -0.38911 + 0.2 (14.58493 - 17.59988) = -0.99210
    a = mvcm_acceleration(15.0, [30.0, 40.0, 20.0], [35.0, math.nan, 20.0], p, V_LIM)
    assert a == pytest.approx(-0.99210, abs=1e-5)
    # One headway: weights renormalise to 1 (Bando's OVM); no memory.
    assert mvcm_acceleration(0.0, [25.0], [math.nan], p, V_LIM) == pytest.approx(0.85 * 9.93262, abs=1e-5)
    # Free road: U = v_max.
    assert mvcm_acceleration(12.0, [], [], p, V_LIM) == pytest.approx(0.85 * 8.0)


def test_braking_kinematics_hand_values() -> None:
    # Both brake from 10 m/s (AV 3, leader 4.5 m/s^2): 10 + 100/9 - 100/6 = 4.444 m at the end.
    assert min_gap_while_braking(10.0, 10.0, 3.0, 10.0, 4.5) == pytest.approx(10 + 100 / 9 - 100 / 6)
    # Faster ego braking harder: the minimum is inside, dv^2 / (2 db) = 25 / 7 below the start.
    assert min_gap_while_braking(10.0, 20.0, 4.5, 15.0, 1.0) == pytest.approx(10 - 25 / 7)
    # The env's primitives (rate clipped to end in [0, limit], Euler steps of 0.1 s).
    kw = dict(interval_s=1.0, step_s=0.1, speed_limit_mps=V_LIM)
    assert primitive_motion(20.0, 2.0, **kw) == pytest.approx((20.0, 20.0))
    assert primitive_motion(19.5, 2.0, **kw) == pytest.approx((19.5 + 0.5 * 1.1 / 2, 20.0))
    assert primitive_motion(10.0, -3.0, **kw) == pytest.approx((10 - 3 * 1.1 / 2, 7.0))
    assert primitive_motion(2.0, -3.0, **kw) == pytest.approx((2 - 2 * 1.1 / 2, 0.0))


def test_safety_rule_thresholds() -> None:
    kw = dict(interval_s=1.0, step_s=0.1, speed_limit_mps=V_LIM, ego_brake_mps2=3.0, params=MVCMParams())
    # 20 m/s behind a 20 m/s leader that brakes at 4.5 m/s^2 from now: after keeping for 1 s the
    # gap is g + 17.75 - 20 at 20 vs 15.5 m/s, then 400/6 - 15.5^2/9 to stop: g >= 2 + 22.25 + 39.97.
    need = 2 + 20 - 17.75 + 400 / 6 - 15.5**2 / 9
    assert need == pytest.approx(44.22, abs=0.01)
    assert primitive_is_safe(0.0, need + 0.01, 20.0, 20.0, **kw)
    assert not primitive_is_safe(0.0, need - 0.01, 20.0, 20.0, **kw)
    # A stopped car 60 m ahead: keeping at 20 m/s leaves 40 m, less than the 66.7 m needed to stop.
    assert not primitive_is_safe(0.0, 60.0, 20.0, 0.0, **kw)


def test_decelerates_when_closing_fast_and_accelerates_on_empty_road() -> None:
    policy = MVCMPolicy(CFG)
    closing = policy.act({"av_0": make_obs(20.0, [(40.0, 0, 5.0)])}, {})
    assert closing == {"av_0": Primitive.DECELERATE}
    empty = policy.act({"av_1": make_obs(10.0)}, {})
    assert empty == {"av_1": Primitive.ACCELERATE}
    cruising = policy.act({"av_2": make_obs(20.0, [(60.0, 0, 20.0), (10.0, 1, 3.0)])}, {})
    assert cruising == {"av_2": Primitive.KEEP}  # free road ahead in its lane; a slow car in the next lane is ignored


def test_safety_rule_overrides_the_model() -> None:
    # One leader 8 m ahead at the AV's 2 m/s: OV says V(3 m) = 0.17 m/s, the model decelerates.
    policy = MVCMPolicy(CFG)
    assert policy.desired_acceleration("a", make_obs(2.0, [(8.0, 0, 2.0)]), None) < -1.0
    # A leader hidden behind a full set of K nearer neighbours in the other lanes: the AV must
    # assume a stopped car at the K-th distance, not at the radius, and brake.
    crowd = [(dx, dl, 20.0) for dx in (5.0, 12.0, 19.0, 26.0) for dl in (-1, 1)]
    obs = make_obs(20.0, crowd)
    assert sight_distance_m(obs, F.ObservationLayout.for_env(CFG)) == pytest.approx(math.hypot(26.0, 3.2), abs=1e-4)
    assert policy.desired_acceleration("a", obs, None) == pytest.approx(0.0, abs=1e-9)  # MVCM sees a free road
    assert policy.act({"a": obs}, {}) == {"a": Primitive.DECELERATE}


def test_never_changes_lane() -> None:
    rng = np.random.default_rng(0)
    policy = MVCMPolicy(CFG)
    col = F.NEIGHBOR_COLUMN
    seen = set()
    for step in range(200):
        obs = rng.uniform(-1.0, 1.0, F.obs_dim(CFG.max_neighbors)).astype(np.float32)
        obs[F.EGO_COLUMN["speed"]] = rng.uniform(0.0, 1.0)
        blocks = F.neighbor_blocks(obs)  # a view: writing it writes obs
        blocks[:, col["present"]] = rng.integers(0, 2, len(blocks))
        blocks[:, col["dlane"]] = rng.choice([-0.5, 0.0, 0.5], len(blocks))
        actions = policy.act({f"av_{step % 3}": obs}, {})
        seen.update(actions.values())
    assert seen <= {Primitive.KEEP, Primitive.ACCELERATE, Primitive.DECELERATE}
    assert len(seen) == 3


def test_memory_is_the_ov_change_of_the_same_pair_and_cleared_on_reset() -> None:
    policy = MVCMPolicy(CFG)
    ids = ("hdv_1",) + ("",) * (CFG.max_neighbors - 1)
    first, second = make_obs(15.0, [(40.0, 0, 10.0)]), make_obs(15.0, [(35.0, 0, 10.0)])
    policy.act({"av_0": first}, {"av_0": {"neighbor_ids": ids}})
    assert len(policy.history["av_0"]) == 1
    # Gap 35 -> 30 m: a = 0.85 (V(30) - 15) + 0.3 (V(30) - V(35)) = -0.35281 - 0.90449
    assert policy.desired_acceleration("av_0", second, ids) == pytest.approx(-1.25730, abs=1e-4)
    other = ("hdv_2",) + ids[1:]  # a different leader: no memory of that pair
    assert policy.desired_acceleration("av_0", second, other) == pytest.approx(-0.35281, abs=1e-4)
    policy.reset()
    assert policy.history == {}
    assert policy.desired_acceleration("av_0", second, ids) == pytest.approx(-0.35281, abs=1e-4)


def _run_episode(policy: MVCMPolicy | IDMPolicy, env) -> tuple[dict[str, str], set[int], float]:
    """One episode; returns the exits, the actions used and the largest error of the
    policy's motion model against SUMO [m] (AVs the agent drove, MVCM only)."""
    cfg = env.config
    exits: dict[str, str] = {}
    used: set[int] = set()
    motion_err = 0.0
    obs, infos = env.reset(seed=0)
    policy.reset()
    while env.agents:
        actions = policy.act({a: obs[a] for a in env.agents}, {a: infos[a] for a in env.agents})
        used.update(actions.values())
        before = {a: (infos[a]["x_m"], infos[a]["speed_mps"]) for a in env.agents}
        obs, _, _, _, infos = env.step(actions)
        for agent, info in infos.items():
            if "exit" in info:
                assert agent not in exits, f"{agent} exited twice"
                exits[agent] = info["exit"]
            elif agent in before and cfg.av_control == "agent":
                x0, v0 = before[agent]
                rate = {Primitive.KEEP: 0.0, Primitive.ACCELERATE: cfg.accel_mps2,
                        Primitive.DECELERATE: -cfg.decel_mps2}[actions[agent]]
                d, _ = primitive_motion(v0, rate, interval_s=cfg.decision_interval_s, step_s=cfg.step_length_s,
                                        speed_limit_mps=cfg.scenario.speed_limit_mps)
                motion_err = max(motion_err, abs(info["x_m"] - x0 - d))
    return exits, used, motion_err


def test_mvcm_episode_has_no_collision() -> None:
    env = uamp.make_env("3lane", seed=0)
    try:
        exits, used, motion_err = _run_episode(MVCMPolicy(env.config), env)
    finally:
        env.close()
    assert sorted(exits) == sorted(env.possible_agents)
    assert set(exits.values()) <= set(EXITS)
    assert "collided" not in exits.values()
    assert exits and sum(e == "arrived" for e in exits.values()) >= len(exits) // 2
    assert used <= {Primitive.KEEP, Primitive.ACCELERATE, Primitive.DECELERATE}
    assert motion_err < 1e-6  # the safety rule's model of the primitives is SUMO's motion


def test_safe_follow_episode_has_no_collision_and_max_speed_drives_at_the_limit() -> None:
    env = uamp.make_env("3lane", seed=0)
    try:
        exits, used, motion_err = _run_episode(SafeFollowPolicy(env.config), env)
        fast_exits, fast_used, _ = _run_episode(MaxSpeedPolicy(env.config), env)
    finally:
        env.close()
    assert sorted(exits) == sorted(env.possible_agents) and "collided" not in exits.values()
    assert used == {Primitive.KEEP, Primitive.ACCELERATE, Primitive.DECELERATE}  # never a lane change
    assert motion_err < 1e-6
    assert fast_used == {Primitive.KEEP, Primitive.ACCELERATE}
    assert sorted(fast_exits) == sorted(env.possible_agents)


def test_idm_episode_has_no_collision() -> None:
    env = uamp.make_env("3lane", seed=0, **IDMPolicy.env_overrides)
    try:
        exits, used, _ = _run_episode(IDMPolicy(env.config), env)
    finally:
        env.close()
    assert sorted(exits) == sorted(env.possible_agents)
    assert "collided" not in exits.values()
    assert sum(e == "arrived" for e in exits.values()) == len(exits)
    assert used == {Primitive.KEEP}


def test_random_policy_is_seeded_and_respects_the_mask() -> None:
    policy = RULE_BASED["random"](CFG)
    obs = {f"av_{k}": np.zeros(F.obs_dim(8), dtype=np.float32) for k in range(4)}
    infos = {a: {"action_mask": np.array([1, 1, 1, 0, 1], dtype=np.int8)} for a in obs}
    first = [policy.act(obs, infos) for _ in range(50)]
    policy.reset()
    again = [policy.act(obs, infos) for _ in range(50)]
    assert first == again
    chosen = {a for step in first for a in step.values()}
    assert chosen == {0, 1, 2, 4}  # every allowed primitive, never the masked left change
