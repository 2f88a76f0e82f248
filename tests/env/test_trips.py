"""The trip recorder (uamp/env/trips.py) against a real episode: each trip's speeds,
accelerations, exit and minimum TTC are the ones the per-step infos reported, and those
speeds are the ones SUMO reports (road_view) -- not whatever the recorder computes."""

from __future__ import annotations

import math

import pytest

import uamp
from uamp.env.trips import TripRecorder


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
