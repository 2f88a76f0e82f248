"""The trip recorder (uamp/env/trips.py) against a real episode: each trip's speeds,
accelerations, exit and minimum TTC are the ones the per-step infos reported, and those
speeds are the ones SUMO reports (road_view) -- not whatever the recorder computes; its
return is the sum of the rewards the env paid, term by term, and an early exit's is 0."""

from __future__ import annotations

import math

import pytest

import uamp
from uamp import metrics
from uamp.env.trips import TripRecorder
from uamp.metrics import REWARD_TERMS, Trip
from uamp.primitives import Primitive


def test_trips_are_the_per_step_infos_of_a_real_episode(small, episode_runner, random_policy):
    env = uamp.make_env("3lane", seed=5, **{**small, "num_avs": 5, "length_m": 500.0})
    dt = env.config.decision_interval_s
    recorder = TripRecorder()
    speeds: dict[str, list[float]] = {}
    accels: dict[str, list[float]] = {}
    sumo_speeds: dict[str, list[float]] = {}
    sumo_accels: dict[str, list[float]] = {}
    exits: dict[str, str] = {}
    decisions: dict[str, int] = {}
    min_ttc: dict[str, float] = {}
    before: dict[str, float] = {}

    def see_ttc(infos: dict) -> None:
        for agent, info in infos.items():
            if "ttc_s" in info:
                min_ttc[agent] = min(min_ttc.get(agent, math.inf), info["ttc_s"])

    def on_reset(env, obs, infos) -> None:
        recorder.reset(infos)
        see_ttc(infos)

    def on_before(env, t) -> None:
        view = env.road_view()
        before.clear()
        before.update(zip(view["ids"], view["speed_mps"].tolist()))

    def on_after(env, t, out) -> None:
        infos = out[4]
        acting = [a for a in infos if "rewards" in infos[a]]  # given an action this step
        recorder.step(acting, infos)
        view = env.road_view()
        now = dict(zip(view["ids"], view["speed_mps"].tolist()))
        for agent in acting:
            info = infos[agent]
            speeds.setdefault(agent, []).append(info["speed_mps"])
            accels.setdefault(agent, []).append(info["accel_mps2"])
            # SUMO's own reading: after the interval, or before it on the step the AV left the road.
            gone = info.get("exit") in ("arrived", "collided", "teleported")
            sumo_speeds.setdefault(agent, []).append(before[agent] if gone else now[agent])
            sumo_accels.setdefault(agent, []).append(0.0 if gone else (now[agent] - before[agent]) / dt)
            if "exit" in info:
                exits[agent] = info["exit"]
                decisions[agent] = info["trip"]["decisions"]
        see_ttc(infos)

    try:
        episode_runner(env, random_policy(9), before_step=on_before, after_step=on_after, after_reset=on_reset)
    finally:
        env.close()
    trips = recorder.trips(env.early_exits)
    assert [t.agent for t in trips] == sorted(exits, key=lambda a: int(a.split("_")[1]))
    assert {t.agent: t.exit for t in trips} == exits
    for trip in trips:
        a = trip.agent
        assert list(trip.speeds_mps) == speeds[a] == pytest.approx(sumo_speeds[a], abs=1e-9)
        assert len(trip.speeds_mps) == decisions[a]
        # The interval-mean acceleration: SUMO's speed change over the decision, 0 on the step it left the road.
        assert list(trip.accels_mps2) == accels[a] == pytest.approx(sumo_accels[a], abs=1e-9)
        assert trip.min_ttc_s == min_ttc[a]
    # Measured: 5 trips of 11-37 decisions, 3 arrived, 2 collided.
    assert len(trips) == 5 and {"arrived", "collided"} <= set(exits.values()), exits


SCRIPT = (Primitive.ACCELERATE, Primitive.ACCELERATE, Primitive.LEFT, Primitive.KEEP, Primitive.DECELERATE,
          Primitive.RIGHT, Primitive.ACCELERATE, Primitive.KEEP)
"""a fixed action script: av_k plays SCRIPT[(t + k) % 8] at decision t of the episode"""


def test_a_trips_return_is_the_hand_sum_of_the_rewards_the_env_paid(small, episode_runner):
    env = uamp.make_env("3lane", seed=5, **{**small, "num_avs": 5, "length_m": 500.0})
    recorder = TripRecorder()
    paid: dict[str, float] = {}  # the step rewards env.step returned
    terms: dict[str, dict[str, float]] = {}  # infos[agent]["rewards"], summed here term by term
    exits: dict[str, str] = {}

    def on_after(env, t, out) -> None:
        _, rewards, _, _, infos = out
        acting = [a for a in infos if "rewards" in infos[a]]  # given an action this step
        recorder.step(acting, infos)
        for agent in acting:
            paid[agent] = paid.get(agent, 0.0) + rewards[agent]
            for term, value in infos[agent]["rewards"].items():
                terms.setdefault(agent, dict.fromkeys(REWARD_TERMS, 0.0))[term] += value
            if "exit" in infos[agent]:
                exits[agent] = infos[agent]["exit"]

    try:
        episode_runner(env, lambda agent, info, t: SCRIPT[(t + int(agent.split("_")[1])) % len(SCRIPT)], seed=5,
                       after_step=on_after, after_reset=lambda env, obs, infos: recorder.reset(infos))
    finally:
        env.close()
    trips = recorder.trips(env.early_exits, env.early_exit_causes)
    by_agent = {t.agent: t for t in trips}
    for agent, trip in by_agent.items():
        assert trip.return_ == pytest.approx(paid[agent], abs=1e-9)
        assert trip.returns_by_term == pytest.approx(terms[agent], abs=1e-12)
    summary = metrics.summarize(trips)
    assert summary["Return"] == pytest.approx(sum(paid.values()) / len(trips), abs=1e-9)
    for term in REWARD_TERMS:
        assert summary[f"Return_{term}"] == pytest.approx(sum(t[term] for t in terms.values()) / len(trips), abs=1e-9)
    # Measured: av_0 collides at decision 22 (-20 there, a return of -0.16), the other four arrive with 22.7-22.8.
    assert exits == {"av_0": "collided", "av_1": "arrived", "av_2": "arrived", "av_3": "arrived", "av_4": "arrived"}
    assert by_agent["av_0"].returns_by_term["collision"] == -env.config.reward.collision
    assert all(by_agent[a].return_ > 20.0 for a in ("av_1", "av_2", "av_3", "av_4"))


def test_early_exits_are_trips_with_a_return_of_0_in_every_term():
    rec = TripRecorder()
    rec.reset({})
    rec.step(["av_0"], {"av_0": {"speed_mps": 10.0, "accel_mps2": 0.0,
                                 "rewards": {"efficiency": 0.25, "collision": 0.0, "arrival": 0.0, "accel": 0.0,
                                             "jerk": 0.0}}})
    rec.step(["av_0"], {"av_0": {"speed_mps": 12.0, "accel_mps2": 2.0, "exit": "arrived",
                                 "rewards": {"efficiency": 0.36, "collision": 0.0, "arrival": 0.0, "accel": -0.04,
                                             "jerk": -0.02}}})
    trips = rec.trips(early_exits={"av_1": "collided", "av_2": "arrived"}, early_exit_causes={"av_1": "rear-end"})
    assert [t.agent for t in trips] == ["av_0", "av_1", "av_2"]
    assert trips[0].returns_by_term == pytest.approx({"efficiency": 0.61, "collision": 0.0, "arrival": 0.0,
                                                      "accel": -0.04, "jerk": -0.02})
    for early in trips[1:]:
        assert early.decisions == 0 and early.return_ == 0.0 and early.return_terms == (0.0,) * len(REWARD_TERMS)
    summary = metrics.summarize(trips)
    assert summary["av_trips"] == 3 and summary["Return"] == pytest.approx(0.55 / 3)
    assert summary["Return_efficiency"] == pytest.approx(0.61 / 3) and summary["Return_collision"] == 0.0
    # a trip without a decision earned nothing: a return given to it is refused
    with pytest.raises(ValueError, match="without a decision"):
        Trip("av_1", "collided", (), (), collision_cause="rear-end", return_terms={"collision": -20.0})
