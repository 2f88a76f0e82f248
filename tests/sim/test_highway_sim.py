"""The SUMO side: options that keep crashes visible, one libsumo simulation per process,
every step watched for events, and exact AV speed control (docs/design.md, "Controlling an AV")."""

from __future__ import annotations

import numpy as np
import pytest

from uamp.config import EnvConfig, ScenarioConfig
from uamp.scenarios.build import build_scenario, generate_demand
from uamp.sim.highway import HighwaySim, sumo_args
from uamp.sim.session import SumoSession, SumoSessionError

SHORT = ScenarioConfig(lanes=3, length_m=300.0, num_avs=1, warmup_s=10.0, av_window_s=30.0, max_episode_s=60.0)


def _option(args: list[str], name: str) -> str:
    return args[args.index(name) + 1]


def test_sumo_options_keep_crashes_and_jams_visible():
    cfg = EnvConfig(scenario=SHORT)
    args = sumo_args(cfg, build_scenario(SHORT), sumo_seed=2**40 + 3)
    assert _option(args, "--collision.action") == "remove"  # SUMO's default 'teleport' hides crashes
    assert _option(args, "--collision.mingap-factor") == "0"  # only true overlaps are collisions
    assert _option(args, "--collision.check-junctions") == "true"
    assert _option(args, "--time-to-teleport") == "-1"  # no jam teleports by default
    assert _option(args, "--step-length") == "0.1"
    assert 0 <= int(_option(args, "--seed")) < 2**31 - 1  # a large seed is folded into SUMO's range
    warn = sumo_args(EnvConfig(scenario=SHORT, collision_action="warn", time_to_teleport_s=3.0),
                     build_scenario(SHORT), sumo_seed=1)
    assert _option(warn, "--collision.action") == "warn" and _option(warn, "--time-to-teleport") == "3"


def test_a_second_libsumo_simulation_is_refused_while_one_is_open():
    cfg = EnvConfig(scenario=SHORT)
    built = build_scenario(SHORT)
    demand = generate_demand(SHORT, 0)
    first = HighwaySim(cfg, built, demand, sumo_seed=0)
    try:
        first.advance(10)
        with pytest.raises(SumoSessionError, match="libsumo runs one simulation per process"):
            SumoSession("libsumo", sumo_args(cfg, built, 1))
        first.advance(10)  # the open one is untouched
        assert first.time_s == pytest.approx(2.0)
    finally:
        first.close()
    first.close()  # twice is fine
    second = HighwaySim(cfg, built, demand, sumo_seed=0)
    try:
        assert second.time_s == 0.0
    finally:
        second.close()
    with pytest.raises(SumoSessionError, match="unknown backend"):
        SumoSession("sumo-web", [])


def test_advance_reports_every_departure_and_arrival_and_snapshot_is_consistent():
    cfg = EnvConfig(scenario=SHORT)
    demand = generate_demand(SHORT, 1)
    scheduled = {d.veh_id for d in demand if d.depart_s < 40.0}
    sim = HighwaySim(cfg, build_scenario(SHORT), demand, sumo_seed=1)
    try:
        events = sim.advance(400)  # 40 s, checked at every one of the 400 steps
        snap = sim.snapshot()
    finally:
        sim.close()
    departed = set(events.departed)
    assert len(events.departed) == len(departed)  # each departure once
    assert departed <= {d.veh_id for d in demand}
    assert len(departed) >= 0.9 * len(scheduled)  # at most a short insertion backlog
    assert events.arrived and events.arrived <= departed  # 300 m take ~15 s: early vehicles arrived
    assert snap.time_s == pytest.approx(40.0)
    n = len(snap.ids)
    assert n > 0 and all(a.shape == (n,) for a in (snap.x_m, snap.lane, snap.speed_mps, snap.accel_mps2, snap.is_av))
    assert set(snap.ids) == (departed - events.arrived - events.collided)
    assert np.all((snap.x_m >= 0) & (snap.x_m <= SHORT.length_m)) and np.all((snap.lane >= 0) & (snap.lane < 3))
    assert np.all(snap.speed_mps >= 0) and np.all(snap.speed_mps <= SHORT.speed_limit_mps * 1.5)
    assert snap.is_av.tolist() == [v.startswith("av_") for v in snap.ids]
    assert all(snap.row_of[v] == i for i, v in enumerate(snap.ids))


def test_controlled_av_speed_changes_exactly_as_commanded():
    """Speed mode 32: ``setAcceleration`` changes the speed by accel x 0.1 s per step and
    ``setSpeed`` holds it, whatever SUMO's car-following model would do."""
    cfg = EnvConfig(scenario=SHORT)
    demand = generate_demand(SHORT, 2)
    sim = HighwaySim(cfg, build_scenario(SHORT), demand, sumo_seed=2)
    try:
        for _ in range(int(SHORT.horizon_s * 10)):
            if "av_0" in sim.advance(1).departed:
                break
        else:
            pytest.fail("av_0 never departed")
        sim.take_control("av_0")
        v = sim.api.vehicle
        sim.hold_speed("av_0", 12.0)
        sim.advance(1)
        speeds = []
        sim.accelerate("av_0", -2.0, 1.0)
        for _ in range(10):
            sim.advance(1)
            speeds.append(v.getSpeed("av_0"))
        np.testing.assert_allclose(speeds, 12.0 - 0.2 * np.arange(1, 11), atol=1e-6)
        sim.hold_speed("av_0", 10.0)
        held = [v.getSpeed("av_0") for _ in range(5) if not sim.advance(1).collided]
        np.testing.assert_allclose(held, 10.0, atol=1e-9)
        assert v.getSpeedMode("av_0") == 32 and v.getLaneChangeMode("av_0") == 0
    finally:
        sim.close()


@pytest.mark.parametrize("mix", ["balanced", (1.0, 0.0, 0.0)], ids=["balanced", "aggressive-only"])
def test_hdv_only_traffic_does_not_crash(mix):
    """IDM-family human drivers must not crash among themselves, else AV collisions
    include being rear-ended by an HDV's own error. (With EIDM's sigmaerror = sigma as
    well, balanced traffic gave 4 colliding HDVs in these 600 s, 17 crashes in 1200 s;
    aggressive-only traffic 30 colliding HDVs in 600 s at 1200 veh/h.)"""
    sc = ScenarioConfig(lanes=3, length_m=1000.0, density_vph=1600.0, num_avs=1, style_mix=mix,
                        warmup_s=0.0, av_window_s=600.0, max_episode_s=600.0)
    demand = [d for d in generate_demand(sc, 0) if not d.is_av]
    sim = HighwaySim(EnvConfig(scenario=sc), build_scenario(sc), demand, sumo_seed=0)
    try:
        events = sim.advance(6000)
    finally:
        sim.close()
    assert len(events.arrived) > 100
    assert events.collided == set()
