"""The reward (uamp/env/rewards.py; docs/design.md, "Reward"): every term against numbers
worked out by hand from its formula, the env's terms against the formula applied to the
speeds SUMO reports, and the property the reward exists for: a faster safe trip earns
more undiscounted return than a slower one."""

from __future__ import annotations

import math

import numpy as np
import pytest

import uamp
from uamp.config import ConfigError, RewardConfig
from uamp.env.rewards import REWARD_TERMS, reward_terms
from uamp.primitives import Primitive

V_LIM = 20.0


def test_default_terms_hand_values() -> None:
    # Defaults: w_e = 1, p = 2, collision 20, arrival 0, accel 0.1, jerk 0.05.
    terms = reward_terms(RewardConfig(), speed_mps=15.0, speed_limit_mps=V_LIM, accel_mps2=1.5, jerk_mps3=-2.0,
                         collided=False, arrived=False)
    assert set(terms) == set(REWARD_TERMS)
    assert terms["efficiency"] == pytest.approx(0.5625, abs=1e-12)  # 1.0 * (15 / 20)^2
    assert terms["accel"] == pytest.approx(-0.025, abs=1e-12)  # -0.1 * (1.5 / 3)^2
    assert terms["jerk"] == pytest.approx(-0.05 * 4.0 / 9.0, abs=1e-12)  # -0.05 * (2 / 3)^2
    assert terms["collision"] == 0.0 and terms["arrival"] == 0.0
    arrived = reward_terms(RewardConfig(), speed_mps=20.0, speed_limit_mps=V_LIM, accel_mps2=0.0, jerk_mps3=0.0,
                           collided=False, arrived=True)
    assert arrived == {"efficiency": 1.0, "collision": 0.0, "arrival": 0.0, "accel": 0.0, "jerk": 0.0}


def test_weighted_terms_hand_values() -> None:
    cfg = RewardConfig(efficiency=2.0, efficiency_exponent=3.0, collision=25.0, arrival=5.0, accel=0.4, jerk=0.3)
    terms = reward_terms(cfg, speed_mps=10.0, speed_limit_mps=V_LIM, accel_mps2=-3.0, jerk_mps3=6.0,
                         collided=False, arrived=True)
    assert terms["efficiency"] == pytest.approx(0.25, abs=1e-12)  # 2 * (10 / 20)^3
    assert terms["arrival"] == pytest.approx(5.0, abs=1e-12)
    assert terms["accel"] == pytest.approx(-0.4, abs=1e-12)  # -0.4 * (-3 / 3)^2
    assert terms["jerk"] == pytest.approx(-1.2, abs=1e-12)  # -0.3 * (6 / 3)^2
    assert terms["collision"] == 0.0
    # A crash is paid once, and a crashed AV that SUMO also lists as arrived gets no bonus.
    crash = reward_terms(cfg, speed_mps=10.0, speed_limit_mps=V_LIM, accel_mps2=0.0, jerk_mps3=0.0,
                         collided=True, arrived=True)
    assert crash["collision"] == pytest.approx(-25.0) and crash["arrival"] == 0.0
    # The speed share is clipped to [0, 1]: above the limit pays like the limit, reversing pays nothing.
    for speed, share in ((26.0, 1.0), (20.0, 1.0), (-0.5, 0.0), (0.0, 0.0)):
        got = reward_terms(cfg, speed_mps=speed, speed_limit_mps=V_LIM, accel_mps2=0.0, jerk_mps3=0.0,
                           collided=False, arrived=False)["efficiency"]
        assert got == pytest.approx(2.0 * share, abs=1e-12)


def test_wave_one_values_give_wave_ones_reward() -> None:
    """efficiency_exponent = 1 and arrival = 5 are the reward before issue 10: v / v_lim per decision, +5 on arrival."""
    old = RewardConfig(efficiency_exponent=1.0, arrival=5.0)
    for speed in (0.0, 3.3, 11.0, 17.123456789, 19.99, 20.0):
        terms = reward_terms(old, speed_mps=speed, speed_limit_mps=V_LIM, accel_mps2=0.7, jerk_mps3=-0.3,
                             collided=False, arrived=True)
        assert terms["efficiency"] == speed / V_LIM  # exactly: x ** 1.0 is x
        assert terms["arrival"] == 5.0
        assert terms["accel"] == -0.1 * (0.7 / 3.0) ** 2 and terms["jerk"] == -0.05 * (0.3 / 3.0) ** 2


@pytest.mark.parametrize(("field", "value", "allowed"), [
    ("efficiency_exponent", 0.5, "a number >= 1"),
    ("efficiency_exponent", -1.0, "a non-negative number"),
    ("arrival", -5.0, "a non-negative number"),
])
def test_bad_reward_weights_are_refused(field: str, value: float, allowed: str) -> None:
    with pytest.raises(ConfigError) as caught:
        uamp.make_env("3lane", **{f"reward.{field}": value})
    assert caught.value.field_name == f"reward.{field}" and allowed in str(caught.value)


W = {"efficiency": 1.5, "efficiency_exponent": 2.0, "collision": 30.0, "arrival": 4.0, "accel": 0.2, "jerk": 0.1}
"""weights of the episode test, chosen so that every term is non-zero and distinct from the defaults"""


def test_env_terms_are_the_formula_on_sumos_speeds(small, episode_runner, random_policy):
    """Each AV's terms of each step, recomputed here from the formula with the weights W and
    the speeds of the decision snapshots before and after the step (road_view): v after the
    interval (before it on the exit step), a = dv / 1 s (0 on the exit step), j = da / 1 s."""
    env = uamp.make_env("3lane", seed=5, **{**small, "num_avs": 5, "length_m": 500.0},
                        **{f"reward.{k}": v for k, v in W.items()})
    dt = env.config.decision_interval_s
    before: dict[str, float] = {}
    prev_accel: dict[str, float] = {}
    seen = {"steps": 0, "arrived": 0, "collided": 0, "accel": 0}

    def speeds(env) -> dict[str, float]:
        view = env.road_view()
        return dict(zip(view["ids"], view["speed_mps"].tolist()))

    def on_before(env, t) -> None:
        before.clear()
        before.update(speeds(env))

    def on_after(env, t, out) -> None:
        _, rewards, _, _, infos = out
        now = speeds(env)
        for agent, info in infos.items():
            if "rewards" not in info:  # joined this step, has not acted
                continue
            exit_ = info.get("exit")
            v0 = before[agent]
            if exit_ in ("arrived", "collided", "teleported"):
                v, a = v0, 0.0
            else:
                v = now[agent]
                a = (v - v0) / dt
            j = (a - prev_accel.get(agent, 0.0)) / dt
            prev_accel[agent] = a
            want = {"efficiency": W["efficiency"] * min(max(v / V_LIM, 0.0), 1.0) ** 2,
                    "collision": -W["collision"] if exit_ == "collided" else 0.0,
                    "arrival": W["arrival"] if exit_ == "arrived" else 0.0,
                    "accel": -W["accel"] * (a / 3.0) ** 2,
                    "jerk": -W["jerk"] * (j / 3.0) ** 2}
            got = info["rewards"]
            assert set(got) == set(want)
            for name, value in want.items():
                assert got[name] == pytest.approx(value, abs=1e-9), (agent, t, name, got, want)
            assert rewards[agent] == pytest.approx(sum(want.values()), abs=1e-9)
            seen["steps"] += 1
            seen["arrived"] += exit_ == "arrived"
            seen["collided"] += exit_ == "collided"
            seen["accel"] += abs(a) > 0.5

    try:  # random allowed primitives: accelerations, braking, lane changes and crashes
        episode_runner(env, random_policy(9), before_step=on_before, after_step=on_after)
    finally:
        env.close()
    # Measured: 121 AV-steps, 3 arrivals, 2 collisions, 36 steps with |a| > 0.5 m/s^2.
    assert seen["steps"] > 80 and seen["arrived"] >= 2 and seen["collided"] >= 1 and seen["accel"] > 20, seen


EMPTY_ROAD = dict(lanes=1, length_m=500.0, speed_limit_mps=V_LIM, density_vph=40.0, num_avs=1, warmup_s=0.0,
                  av_window_s=90.0, max_episode_s=120.0)
"""one AV on one 500 m lane; at seed 0 the only other vehicle enters 65 s after it, behind it"""


def _constant_speed_trip(target_mps: float, **reward: float) -> tuple[list[float], list[float], str]:
    """av_0 brakes to ``target_mps`` (or accelerates to it), then keeps it up to the goal:
    (its speed after each decision, its reward of each decision, its exit)."""
    env = uamp.make_env("3lane", seed=0, **EMPTY_ROAD, **{f"reward.{k}": v for k, v in reward.items()})
    speeds: list[float] = []
    rewards: list[float] = []
    exit_ = ""
    try:
        env.reset(seed=0)
        while env.agents:
            view = env.road_view()
            me = view["ids"].index("av_0")
            x, v = view["x_m"][me], view["speed_mps"][me]
            assert not (view["x_m"] > x).any(), "the road ahead of av_0 must be empty"
            action = (Primitive.DECELERATE if v > target_mps + 1e-6 else
                      Primitive.ACCELERATE if v < target_mps - 1e-6 else Primitive.KEEP)
            _, r, _, _, infos = env.step({"av_0": int(action)})
            speeds.append(infos["av_0"]["speed_mps"])
            rewards.append(r["av_0"])
            exit_ = infos["av_0"].get("exit", exit_)
    finally:
        env.close()
    return speeds, rewards, exit_


def test_a_faster_safe_trip_earns_more_undiscounted_return():
    """Two scripted trips on an empty road, at 20 m/s and (after braking 20 -> 17 -> 14) at 11 m/s.

    With the default reward the fast one earns about w_e D (v2 - v1) / (Δt v_lim^2) =
    500 * 9 / 400 = 11 more (module docstring of uamp.env.rewards); measured 25.0 against 13.5.
    With wave 1's reward (p = 1, arrival +5) the efficiency sums differ by less than one
    decision's term (25.0 against 24.65): only the rounding to whole decisions separates them.
    """
    fast_v, fast_r, fast_exit = _constant_speed_trip(V_LIM)
    slow_v, slow_r, slow_exit = _constant_speed_trip(11.0)
    assert fast_exit == slow_exit == "arrived"
    assert fast_v == [V_LIM] * len(fast_v)  # constant from the first decision (it enters at the limit)
    assert slow_v[:3] == pytest.approx([17.0, 14.0, 11.0]) and slow_v[3:] == pytest.approx([11.0] * (len(slow_v) - 3))
    assert len(fast_v) < len(slow_v)  # 25 against 44 decisions
    assert sum(fast_r) > sum(slow_r) + 8.0
    # The efficiency terms alone account for it, close to the formula's 11.25.
    eff = [sum(min(v / V_LIM, 1.0) ** 2 for v in trip) for trip in (fast_v, slow_v)]
    assert sum(fast_r) == pytest.approx(eff[0], abs=1e-9)  # constant speed: no comfort cost, no bonus
    assert eff[0] - eff[1] == pytest.approx(500.0 * (V_LIM - 11.0) / V_LIM ** 2, rel=0.1)
    # Wave 1: v / v_lim summed over a trip is about D / (v_lim Δt) whatever the speed.
    _, old_fast, _ = _constant_speed_trip(V_LIM, efficiency_exponent=1.0, arrival=5.0)
    _, old_slow, _ = _constant_speed_trip(11.0, efficiency_exponent=1.0, arrival=5.0)
    old_eff = [sum(v / V_LIM for v in trip) for trip in (fast_v, slow_v)]
    assert abs(old_eff[0] - old_eff[1]) < 1.0
    assert sum(old_fast) == pytest.approx(old_eff[0] + 5.0, abs=1e-9)
    assert sum(old_fast) - sum(old_slow) < 1.0  # the comfort cost of braking is all that separates them
    # And the discounted return (gamma = 0.99) prefers the fast trip under both rewards.
    disc = [float(np.sum(np.asarray(r) * 0.99 ** np.arange(len(r)))) for r in (fast_r, slow_r, old_fast, old_slow)]
    assert disc[0] > disc[1] and disc[2] > disc[3] and not math.isnan(sum(disc))
