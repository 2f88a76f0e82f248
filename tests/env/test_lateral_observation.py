"""Lane changes that show before the lane index switches: HDV lane changes last
(``ScenarioConfig.lane_change_duration_s``), the observation carries each neighbour's
lateral offset, lateral speed and blinker, and an AV's own lane change still ends
within its decision (docs/design.md, 'Lane changes that show')."""

from __future__ import annotations

import numpy as np
import pytest

import uamp
from uamp.config import ConfigError, EnvConfig, ScenarioConfig
from uamp.env import features as F
from uamp.primitives import Primitive
from uamp.scenarios.build import LANE_WIDTH_M, build_scenario
from uamp.sim.highway import sumo_args


def _lane_changes_seen_before(env, episodes: int) -> list[tuple[int, float, float, int]]:
    """Per HDV lane change labelled in an AV's infos: (direction +1 left / -1 right, the decoded
    dlat [m], vlat [m/s] and blinker of that vehicle's slot in the AV's previous observation)."""
    layout = F.ObservationLayout.for_env(env.config)
    seen = []
    for episode in range(episodes):
        obs, infos = env.reset(seed=episode)
        prev = {a: (layout.decode(o[None]), infos[a]["neighbor_ids"]) for a, o in obs.items()}
        while env.agents:
            obs, _, _, _, infos = env.step({a: Primitive.KEEP for a in env.agents})
            for agent, info in infos.items():
                if agent in prev:
                    before, ids = prev[agent]
                    for slot, label in enumerate(info["intent_labels"]):
                        if label in (Primitive.LEFT, Primitive.RIGHT) and ids[slot]:
                            seen.append((1 if label == Primitive.LEFT else -1, float(before.dlat_m[0, slot]),
                                         float(before.vlat_mps[0, slot]), int(before.blinker[0, slot])))
            prev = {a: (layout.decode(o[None]), infos[a]["neighbor_ids"]) for a, o in obs.items()
                    if "neighbor_ids" in infos[a]}
    return seen


def test_an_hdv_lane_change_shows_in_the_observation_before_its_lane_index_switches():
    env = uamp.make_env("3lane", style_mix="aggressive")
    try:
        seen = _lane_changes_seen_before(env, episodes=3)
    finally:
        env.close()
    assert len(seen) >= 10, f"only {len(seen)} HDV lane changes labelled: the test sees too little traffic"
    direction, dlat, vlat, blinker = (np.array(c) for c in zip(*seen))
    # A 4 s manoeuvre switches the lane index after 2 s: one decision earlier the vehicle has
    # moved sideways for at least 1 s at 3.2 m / 4 s = 0.8 m/s, towards the side it changes to,
    # blinking that way. SUMO makes a few exceptions (measured: 3 of 222 on these seeds, a change
    # with no motion before it and one reversed half-way), so the share is asserted, with the
    # physics of the rest exact.
    shown = (direction * vlat > 0.5) & (direction * dlat >= 0.8 * 1.0 - 0.05) & (blinker == direction)
    assert shown.mean() >= 0.95, f"{(~shown).sum()} of {len(shown)} lane changes did not show"
    assert np.allclose(np.abs(vlat[shown]), 0.8, atol=1e-6)
    assert np.all(np.abs(dlat) <= LANE_WIDTH_M / 2 + 1e-6)


def test_instantaneous_lane_changes_show_no_lateral_motion():
    env = uamp.make_env("3lane", style_mix="aggressive", lane_change_duration_s=0.0)
    try:
        seen = _lane_changes_seen_before(env, episodes=2)
    finally:
        env.close()
    assert len(seen) >= 5
    _, dlat, vlat, _ = (np.array(c) for c in zip(*seen))
    assert not dlat.any() and not vlat.any()


def test_an_av_lane_change_ends_within_its_decision(small):
    env = uamp.make_env("3lane", **small)
    try:
        obs, infos = env.reset(seed=2)
        done = 0
        for _ in range(40):
            if not env.agents:
                break
            wanted = {a: int(infos[a]["lane"]) + 1 for a in env.agents if infos[a]["action_mask"][Primitive.LEFT]}
            obs, _, _, _, infos = env.step({a: Primitive.LEFT if a in wanted else Primitive.KEEP
                                            for a in env.agents})
            if env._sim is None:
                break
            vehicle = env._sim.api.vehicle
            for agent, lane in wanted.items():
                if agent in env.agents:
                    assert infos[agent]["lane"] == lane
                    assert vehicle.getLateralLanePosition(agent) == pytest.approx(0.0, abs=1e-9)
                    assert vehicle.getLateralSpeed(agent) == pytest.approx(0.0, abs=1e-9)
                    done += 1
        assert done >= 3
    finally:
        env.close()


def test_the_observation_width_and_what_a_freeflow_preset_keeps():
    cfg = EnvConfig()
    assert F.ObservationLayout.for_env(cfg).dim == 4 + cfg.max_neighbors * 10
    wave1 = uamp.make_env("3lane-freeflow")
    try:
        assert wave1.config.lateral_obs is False and wave1.config.scenario.lane_change_duration_s == 0
        assert wave1.observation_space(wave1.possible_agents[0]).shape == (4 + wave1.config.max_neighbors * 7,)
        built = build_scenario(wave1.config.scenario)
        assert "--lanechange.duration" not in sumo_args(wave1.config, built, 0)
        assert "maxSpeedLat" not in built.vtypes_file.read_text()
    finally:
        wave1.close()
    built = build_scenario(cfg.scenario)
    args = sumo_args(cfg, built, 0)
    assert args[args.index("--lanechange.duration") + 1] == "4"
    assert 'maxSpeedLat="4"' in built.vtypes_file.read_text()


def test_codec_round_trips_the_lateral_features():
    layout = F.ObservationLayout(2, 3, 35.0, 100.0, lateral=True)
    fields = dict(ego_speed_mps=np.array([10.0]), ego_accel_mps2=np.array([0.0]), ego_lane=np.array([1]),
                  density=np.array([0.2]), present=np.array([[True, False]]), dx_m=np.array([[20.0, 0.0]]),
                  dlane=np.array([[1, 0]]), dspeed_mps=np.array([[1.0, 0.0]]), daccel_mps2=np.array([[0.0, 0.0]]),
                  lane=np.array([[2, 0]]), is_av=np.array([[False, False]]))
    obs = layout.encode(**fields, dlat_m=np.array([[-1.2, 0.7]]), vlat_mps=np.array([[-0.8, 0.3]]),
                        blinker=np.array([[-1, 1]]))
    assert obs.shape == (1, 4 + 2 * 10)
    back = layout.decode(obs)
    assert back.dlat_m[0, 0] == pytest.approx(-1.2, abs=1e-6) and back.vlat_mps[0, 0] == pytest.approx(-0.8, abs=1e-6)
    assert back.blinker[0].tolist() == [-1, 0]  # padding is zeros
    assert back.dlat_m[0, 1] == 0.0
    # Stored scaled: offset / half a lane, lateral speed / 1 m/s.
    block = layout.blocks(obs)[0, 0]
    assert block[F.NEIGHBOR_COLUMN["dlat"]] == pytest.approx(-1.2 / 1.6, abs=1e-6)
    with pytest.raises(ValueError, match="needs dlat_m, vlat_mps and blinker"):
        layout.encode(**fields)
    with pytest.raises(ValueError, match="without lateral features"):
        F.ObservationLayout(2, 3, 35.0, 100.0).encode(**fields, dlat_m=np.zeros((1, 2)),
                                                      vlat_mps=np.zeros((1, 2)), blinker=np.zeros((1, 2)))


def test_decisions_shorter_than_an_av_lane_change_are_refused_while_lane_changes_last():
    with pytest.raises(ConfigError, match=r"decision_interval_s.*at least 0.8 s"):
        EnvConfig(step_length_s=0.1, decision_interval_s=0.5)
    EnvConfig(scenario=ScenarioConfig(lane_change_duration_s=0.0), step_length_s=0.1, decision_interval_s=0.5)
    with pytest.raises(ConfigError, match="lane_change_duration_s"):
        ScenarioConfig(lane_change_duration_s=-1.0)
