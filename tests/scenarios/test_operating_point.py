"""The presets at the paper's operating point and wave 1's presets kept as ``*-freeflow``
(docs/design.md, "Operating point", "Road and demand", "Driving styles"): the desired-speed
knobs show in the HDVs' speeds as derived by hand, the freeflow presets are wave 1 exactly,
bad values are one-line errors, and HDV-only traffic does not crash at high density."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from uamp.algos.rule_based import MVCMPolicy
from uamp.config import ConfigError, EnvConfig, ScenarioConfig
from uamp.experiments.evaluate import run_episodes, summarize_runs
from uamp.scenarios import PRESETS, env_config_for, load_preset
from uamp.scenarios import styles as styles_mod
from uamp.scenarios.build import Departure, build_scenario, generate_demand
from uamp.scenarios.styles import DRIVING_STYLES
from uamp.sim.highway import HighwaySim


def _hdv_only(sc: ScenarioConfig, seed: int) -> list[Departure]:
    """The demand of ``sc`` with its AVs driven by humans: each AV becomes a normal-style HDV
    (ScenarioConfig requires an AV; this keeps the total flow at density_vph)."""
    normal = DRIVING_STYLES["normal"]
    return [Departure(f"hdv_av{d.veh_id}", d.depart_s, d.lane, normal.vtype_id, "normal") if d.is_av else d
            for d in generate_demand(sc, seed)]


def _free_speeds(sc: ScenarioConfig, seed: int, steps: int) -> np.ndarray:
    """Each HDV's highest speed over ``steps`` SUMO steps (read every second) [m/s]: in sparse
    traffic every vehicle enters at its desired speed and drives it until it meets a slower
    one, so this is its desired speed (EIDM exceeds speedFactor x limit by 1 mm/s at most)."""
    sim = HighwaySim(EnvConfig(scenario=sc), build_scenario(sc), _hdv_only(sc, seed), sumo_seed=seed)
    best: dict[str, float] = {}
    try:
        for _ in range(steps // 10):
            sim.advance(10)
            snap = sim.snapshot()
            for vid, v in zip(snap.ids, snap.speed_mps.tolist()):
                best[vid] = max(best.get(vid, 0.0), v)
    finally:
        sim.close()
    return np.array(list(best.values()))


def _sparse(**fields) -> ScenarioConfig:
    """4 lanes, 300 veh/h, 1500 s of demand: about 125 HDVs that rarely meet."""
    return ScenarioConfig(**{"lanes": 4, "length_m": 500.0, "density_vph": 300.0, "num_avs": 1, "warmup_s": 0.0,
                             "av_window_s": 1500.0, "max_episode_s": 1500.0, **fields})


def test_a_fixed_speed_factor_is_every_hdvs_free_speed():
    # speedFactor 0.6 with no spread on a 25 m/s road: every HDV desires 0.6 x 25 = 15 m/s.
    speeds = _free_speeds(_sparse(speed_limit_mps=25.0, hdv_speed_factor=0.6, hdv_speed_dev=0.0), seed=0,
                          steps=15_000)
    assert len(speeds) > 100
    assert speeds.max() <= 15.0 + 0.001
    assert np.mean(np.abs(speeds - 15.0) < 0.01) > 0.95, np.round(np.sort(speeds)[:10], 2)


def _truncated_normal_moments(mean: float, sd: float, low: float, high: float) -> tuple[float, float]:
    """Mean and standard deviation of normal(mean, sd) redrawn outside [low, high] (SUMO's normc)."""
    a, b = (low - mean) / sd, (high - mean) / sd
    pdf = [math.exp(-z * z / 2) / math.sqrt(2 * math.pi) for z in (a, b)]
    mass = 0.5 * (math.erf(b / math.sqrt(2)) - math.erf(a / math.sqrt(2)))
    shift = (pdf[0] - pdf[1]) / mass
    var = 1 + (a * pdf[0] - b * pdf[1]) / mass - shift ** 2
    return mean + sd * shift, sd * math.sqrt(var)


@pytest.mark.parametrize(("limit", "factor", "dev"), [(20.0, 1.0, 0.1), (35.0, 0.38, 0.12)])
def test_the_desired_speed_distribution_shows_in_the_free_speeds(limit, factor, dev):
    # Wave 1's SUMO default, (1, 0.1) at 20 m/s: 20 +- 2 m/s, hardly cut. The presets' (0.38, 0.12)
    # at 35 m/s: normal(13.3, 4.2) m/s redrawn below 0.2 x 35 = 7 m/s (1.5 sd below the mean),
    # so mean 13.3 + 4.2 x 0.139 = 13.88 m/s and sd 4.2 x 0.879 = 3.69 m/s.
    expected_mean, expected_sd = _truncated_normal_moments(factor * limit, dev * limit, 0.2 * limit, 2.0 * limit)
    if factor == 0.38:
        assert (round(expected_mean, 2), round(expected_sd, 2)) == (13.88, 3.69)
    speeds = _free_speeds(_sparse(speed_limit_mps=limit, hdv_speed_factor=factor, hdv_speed_dev=dev), seed=1,
                          steps=15_000)
    n = len(speeds)
    assert n > 100
    # about 4 standard errors: sd / sqrt(n) for the mean, sd / sqrt(2n) for the sd
    assert speeds.mean() == pytest.approx(expected_mean, abs=4 * expected_sd / math.sqrt(n))
    assert speeds.std(ddof=1) == pytest.approx(expected_sd, abs=4 * expected_sd / math.sqrt(2 * n))
    assert speeds.min() >= 0.2 * limit - 0.001 and speeds.max() <= 2.0 * limit + 0.001


@pytest.mark.parametrize("lanes", [2, 3, 4])
def test_freeflow_presets_are_wave_1s_presets(lanes):
    # wave 1's ScenarioConfig defaults, typed out, with only `lanes` set by its preset
    wave1 = dict(lanes=lanes, length_m=1000.0, speed_limit_mps=20.0, density_vph=1200.0, num_avs=10,
                 style_mix=(0.2, 0.6, 0.2), warmup_s=60.0, av_window_s=90.0, max_episode_s=200.0)
    cfg = env_config_for(f"{lanes}lane-freeflow")
    sc = cfg.scenario
    assert {k: getattr(sc, k) for k in wave1} == wave1
    assert (sc.hdv_speed_factor, sc.hdv_speed_dev) == (1.0, 0.1)  # SUMO's passenger default
    # what the AVs see and earn is wave 1's too, so that a wave-1 checkpoint meets its inputs
    assert cfg.neighbor_order == "nearest"
    assert (cfg.reward.efficiency_exponent, cfg.reward.arrival) == (1.0, 5.0)


def test_freeflow_3lane_reproduces_wave_1s_mvcm_figures():
    # `uamp eval -m mvcm --scenario 3lane --episodes 3 --json` on wave 1's code (SUMO 1.28.0)
    cfg = env_config_for("3lane-freeflow")
    s = summarize_runs({0: run_episodes(MVCMPolicy(cfg), cfg, episodes=3, seed=0)})
    assert (s["V_avg"], s["T_travel"], s["J_acc"], s["min_ttc_s"]) == \
        (19.23423332613536, 52.13333333333333, 0.6108411726278747, 9.026977953030837)
    assert (s["av_trips"], s["collisions"], s["R_success"]) == (30, 0, 1.0)


def test_sumo_default_speed_factor_written_out_changes_nothing(tmp_path, monkeypatch):
    """The freeflow vTypes write speedFactor normc(1,0.1,0.2,2); wave 1 wrote none. SUMO's
    default gives every vehicle the same speeds, step for step."""
    sc = ScenarioConfig(lanes=3, length_m=400.0, density_vph=1600.0, num_avs=1, warmup_s=0.0, av_window_s=120.0,
                        max_episode_s=120.0)

    def trace(cache: str) -> list[tuple[list[str], list[float]]]:
        built = build_scenario(sc, cache_dir=tmp_path / cache)
        sim = HighwaySim(EnvConfig(scenario=sc), built, _hdv_only(sc, 3), sumo_seed=3)
        out = []
        try:
            for _ in range(120):
                sim.advance(10)
                snap = sim.snapshot()
                out.append((snap.ids, snap.speed_mps.tolist()))
        finally:
            sim.close()
        return out

    written = trace("written")
    original = styles_mod.DrivingStyle.vtype_attributes

    def without_speed_factor(self, **kw):
        attrs = original(self, **kw)
        assert attrs.pop("speedFactor") == "normc(1,0.1,0.2,2)"
        return attrs

    monkeypatch.setattr(styles_mod.DrivingStyle, "vtype_attributes", without_speed_factor)
    assert trace("sumo-default") == written
    assert sum(len(ids) for ids, _ in written) > 500  # about 9 vehicles on the road at each of 120 reads


@pytest.mark.parametrize(("field", "value", "allowed"), [
    ("hdv_speed_factor", 0.1, "a multiple of the speed limit from 0.2 to 2 (SUMO's cut of the speed factor)"),
    ("hdv_speed_factor", 2.5, "a multiple of the speed limit from 0.2 to 2 (SUMO's cut of the speed factor)"),
    ("hdv_speed_factor", float("nan"), "a multiple of the speed limit from 0.2 to 2 (SUMO's cut of the speed factor)"),
    ("hdv_speed_factor", "fast", "a multiple of the speed limit from 0.2 to 2 (SUMO's cut of the speed factor)"),
    ("hdv_speed_dev", -0.01, "a standard deviation from 0 to 1 (a multiple of the limit)"),
    ("hdv_speed_dev", 1.5, "a standard deviation from 0 to 1 (a multiple of the limit)"),
    ("hdv_speed_dev", True, "a standard deviation from 0 to 1 (a multiple of the limit)"),
])
def test_bad_speed_distribution_is_a_one_line_error(field, value, allowed):
    with pytest.raises(ConfigError) as err:
        replace(ScenarioConfig(), **{field: value})
    assert str(err.value) == f"invalid {field}={value!r}: {allowed}"
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=f"invalid {field}="):
        env_config_for("3lane", {field: value})


def test_presets_are_the_paper_layouts_and_their_freeflow_twins():
    assert PRESETS == ("2lane", "3lane", "4lane", "2lane-freeflow", "3lane-freeflow", "4lane-freeflow")
    for lanes in (2, 3, 4):
        preset = load_preset(f"{lanes}lane")
        assert preset == {"lanes": lanes, "length_m": 490.0, "speed_limit_mps": 35.0, "hdv_speed_factor": 0.38,
                          "hdv_speed_dev": 0.12}
        # the limit is above IPPO's 22.579 m/s on 4 lanes (paper Table 1)
        assert preset["speed_limit_mps"] > 22.579


HDV_ONLY_S = 600.0
"""simulated time of the crash test [s]"""


@pytest.mark.parametrize("preset", PRESETS)
def test_hdv_only_traffic_is_crash_free_at_high_density(preset):
    """1600 veh/h of HDVs only for 600 s: SUMO's collision list stays empty and the demand flows."""
    sc = replace(env_config_for(preset).scenario, density_vph=1600.0, num_avs=1, warmup_s=0.0,
                 av_window_s=HDV_ONLY_S, max_episode_s=HDV_ONLY_S)
    demand = _hdv_only(sc, seed=7)
    assert not any(d.is_av for d in demand)
    # Poisson at 1600 veh/h over 600 s: 266.7 vehicles expected, standard deviation 16.3
    assert 266.7 - 4 * 16.3 < len(demand) < 266.7 + 4 * 16.3
    cfg = EnvConfig(scenario=sc)
    sim = HighwaySim(cfg, build_scenario(sc), demand, sumo_seed=7)
    try:
        events = sim.advance(int(round(HDV_ONLY_S / cfg.step_length_s)))
        on_road = len(sim.snapshot().ids)
        end_s = sim.time_s
    finally:
        sim.close()
    assert end_s == pytest.approx(HDV_ONLY_S)
    assert events.collided == set() and events.teleported == set()
    # Every vehicle got in except those whose departure was in the last seconds, and all but
    # those still on the road at the end arrived: the demand flows, no jam at the entry.
    assert len(events.departed) >= len(demand) - 10
    assert len(events.arrived) == len(events.departed) - on_road
