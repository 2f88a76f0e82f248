"""Bad settings are refused before SUMO starts, with a ConfigError naming the field;
and no SUMO process outlives its env (docs/design.md, "Contract")."""

from __future__ import annotations

import contextlib

import pytest

import uamp
from uamp.config import ConfigError, ScenarioConfig
from uamp.sim import session

BAD_SETTINGS = [
    # (overrides, field the error must name, a fragment of what is allowed)
    ({"lanes": 0}, "lanes", "an integer from 1 to 6"),
    ({"lanes": 7}, "lanes", "an integer from 1 to 6"),
    ({"density_vph": -100.0}, "density_vph", "a positive rate"),
    ({"density_vph": "rush hour"}, "density_vph", "one of ['high', 'low', 'medium']"),
    ({"style_mix": (0.5, 0.3, 0.1)}, "style_mix", "summing to 1"),
    ({"style_mix": "sporty"}, "style_mix", "balanced"),
    ({"num_avs": 31}, "num_avs", "at most 30"),  # 1200 veh/h over the 90 s AV window
    ({"num_avs": 21, "density_vph": 800}, "num_avs", "at most 20"),
    # The demand ends at the horizon: a 60 s episode holds 20 vehicles at 1200 veh/h,
    # not the 30 of the 90 s window (this passed validation and failed at reset before).
    ({"num_avs": 25, "length_m": 300, "warmup_s": 20, "max_episode_s": 60}, "num_avs", "at most 20"),
    ({"num_avs": 0}, "num_avs", "an integer >= 1"),
    ({"lane_count": 3}, "lane_count", "not a setting; allowed:"),
    ({"reward.collision": -1.0}, "reward.collision", "non-negative"),
    ({"reward.speed": 1.0}, "reward.speed", "not a setting"),
    ({"reward.efficiency_exponent": 0.5}, "reward.efficiency_exponent", "a number >= 1"),
    ({"neighbor_order": "distance"}, "neighbor_order", "'roles' or 'nearest'"),
    ({"max_neighbors": 5}, "max_neighbors", "at least 6 with neighbor_order='roles'"),
    ({"backend": "sumo-web"}, "backend", "'libsumo' or 'traci'"),
    ({"collision_action": "teleport"}, "collision_action", "hide crashes"),
    ({"decision_interval_s": 0.25}, "decision_interval_s", "multiple of step_length_s"),
]


@pytest.mark.parametrize(("overrides", "field", "allowed"), BAD_SETTINGS,
                         ids=[f"{f}={next(iter(o.values()))}" for o, f, _ in BAD_SETTINGS])
def test_bad_setting_raises_config_error_naming_the_field(overrides, field, allowed, sumo_children):
    with pytest.raises(ConfigError) as caught:
        uamp.make_env("3lane", **overrides)
    err = caught.value
    assert isinstance(err, ValueError)
    assert err.field_name == field
    assert str(err).startswith(f"invalid {field}=")
    assert allowed in str(err)
    if field == "lane_count":
        assert "lanes" in err.allowed and "density_vph" in err.allowed  # lists the real names
    # Refused before anything started: no libsumo simulation, no SUMO child process.
    assert not [s for s in session._live_sessions if not s.closed]
    assert sumo_children() == []


def test_unknown_preset_names_the_scenario_and_the_presets(sumo_children):
    with pytest.raises(ConfigError, match=r"invalid scenario='5lane': one of 2lane, 3lane, 4lane") as caught:
        uamp.make_env("5lane")
    assert caught.value.field_name == "scenario"
    assert sumo_children() == []


def test_density_and_style_names_resolve():
    assert [ScenarioConfig(density_vph=name, num_avs=5).density_vph for name in ("low", "medium", "high")] \
        == [800.0, 1200.0, 1600.0]
    env = uamp.make_env("3lane", density_vph="high", style_mix="aggressive")  # no SUMO until reset
    assert env.config.scenario.density_vph == 1600.0
    assert env.config.scenario.style_mix == (0.6, 0.3, 0.1)
    assert ScenarioConfig(style_mix="cautious").style_mix == (0.1, 0.3, 0.6)
    assert ScenarioConfig(style_mix="balanced").style_mix == (0.2, 0.6, 0.2)
    env.close()  # closing an env that never started is fine


def test_traci_sumo_process_is_gone_after_an_exception_and_double_close(small, sumo_children):
    env = uamp.make_env("3lane", backend="traci", **small)
    assert sumo_children() == []
    with pytest.raises(RuntimeError, match="boom"):
        with contextlib.closing(env):
            env.reset(seed=1)
            env.step({a: 0 for a in env.agents})
            running = sumo_children()
            assert len(running) == 1 and running[0].startswith("sumo[")  # the check can see SUMO
            raise RuntimeError("boom")
    assert sumo_children() == []
    env.close()  # twice is fine
    env.close()
    assert sumo_children() == []


def test_libsumo_env_runs_in_process_and_close_twice_is_fine(small, sumo_children):
    env = uamp.make_env("3lane", **small)
    try:
        env.reset(seed=1)
        assert sumo_children() == []  # libsumo: SUMO is a library in this process
        assert [s.backend for s in session._live_sessions if not s.closed] == ["libsumo"]
    finally:
        env.close()
    env.close()
    assert not [s for s in session._live_sessions if not s.closed]
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        env.step({})
