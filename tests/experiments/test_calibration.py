"""``uamp calibrate`` (uamp.experiments.calibration): MVCM's figures are ``uamp eval``'s, beside
the paper's Table 1; the traffic figures count what hand-made views and positions say."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

import uamp
from uamp.algos.rule_based import MVCMPolicy
from uamp.cli import app
from uamp.config import ConfigError
from uamp.env import HighwayEnv
from uamp.env.features import ObservationLayout
from uamp.experiments.calibration import CalibrationConfig, hdv_lane_changes, hdv_within, traffic_figures
from uamp.scenarios import env_config_for


def _view(ids, lanes, x, is_av):
    return {"ids": ids, "lane": np.array(lanes), "x_m": np.array(x, dtype=float), "is_av": np.array(is_av)}


def test_hdv_lane_changes_counts_hdvs_seen_in_both_views():
    before = _view(["hdv_0", "hdv_1", "av_0", "hdv_2"], [0, 1, 1, 2], [10.0, 20.0, 30.0, 40.0],
                   [False, False, True, False])
    after = _view(["hdv_1", "hdv_0", "av_0", "hdv_3"], [0, 1, 0, 0], [33.0, 25.0, 45.0, 0.0],
                  [False, False, True, False])
    # hdv_0: lane 0 -> 1, 15 m; hdv_1: lane 1 -> 0, 13 m; av_0 is no HDV; hdv_2 left, hdv_3 entered
    assert hdv_lane_changes(before, after) == (2, 28.0)
    assert hdv_lane_changes(after, after) == (0, 0.0)


def test_hdv_within_is_the_euclidean_slot_distance():
    layout = ObservationLayout(max_neighbors=8, lanes=3, speed_limit_mps=35.0, radius_m=100.0)
    present = np.zeros((3, 8), dtype=bool)
    dx, dlane, is_av = np.zeros((3, 8)), np.zeros((3, 8)), np.zeros((3, 8), dtype=bool)
    # ego 0: an HDV 15 m ahead one lane left: sqrt(15^2 + 3.2^2) = 15.34 m
    present[0, 0], dx[0, 0], dlane[0, 0] = True, 15.0, 1
    # ego 1: an AV 5 m ahead (not an HDV), an HDV 19.8 m behind one lane right: 20.06 m
    present[1, :2], dx[1, :2], dlane[1, :2], is_av[1, 0] = True, (5.0, -19.8), (0, -1), True
    # ego 2: an HDV 19.7 m ahead one lane left: sqrt(19.7^2 + 3.2^2) = 19.96 m
    present[2, 0], dx[2, 0], dlane[2, 0] = True, 19.7, 1
    zeros = np.zeros((3, 8))
    obs = layout.encode(ego_speed_mps=np.full(3, 15.0), ego_accel_mps2=np.zeros(3), ego_lane=np.ones(3),
                        density=np.zeros(3), present=present, dx_m=dx, dlane=dlane, dspeed_mps=zeros,
                        daccel_mps2=zeros, lane=dlane + 1, is_av=is_av)
    assert hdv_within(layout.decode(obs)).tolist() == [True, False, True]
    assert hdv_within(layout.decode(obs), radius_m=15.0).tolist() == [False, False, False]


@pytest.mark.parametrize(("kw", "message"), [
    ({"episodes": 0}, "invalid episodes=0: an integer >= 1"),
    ({"seed": -1}, "invalid seed=-1: an integer >= 0"),
    ({"presets": ("5lane",)}, "invalid presets=('5lane',): one or more of 2lane, 3lane, 4lane, 2lane-freeflow, "
                              "3lane-freeflow, 4lane-freeflow"),
])
def test_calibration_config_refuses_bad_values(kw, message):
    with pytest.raises(ConfigError) as err:
        CalibrationConfig(**kw)
    assert str(err.value) == message


def test_share_of_decisions_near_an_hdv_matches_the_positions():
    """The share counted from the observation equals the one counted from SUMO's positions
    (road_view: front-to-front dx, 3.2 m per lane) in the same episode."""
    cfg = env_config_for("2lane")
    env = HighwayEnv(cfg, seed=5)
    policy = MVCMPolicy(cfg)
    decisions = near = 0
    try:
        obs, infos = env.reset(seed=5)
        while env.agents:
            view = env.road_view()
            row = {v: i for i, v in enumerate(view["ids"])}
            for agent in env.agents:
                i = row[agent]
                dist = np.hypot(view["x_m"] - view["x_m"][i], 3.2 * (view["lane"] - view["lane"][i]))
                near += bool(np.any((dist <= 20.0) & ~view["is_av"]))
                decisions += 1
            obs, _, _, _, infos = env.step(policy.act(obs, infos))
    finally:
        env.close()
    figures = traffic_figures(cfg, episodes=1, seed=5)
    assert (figures.decisions, figures.decisions_hdv_within) == (decisions, near)
    assert decisions > 100 and 0 < near < decisions


def test_one_lane_road_has_no_lane_changes():
    figures = traffic_figures(env_config_for("2lane", {"lanes": 1, "num_avs": 5, "density_vph": 800.0}),
                              episodes=1, seed=0)
    assert figures.hdv_lane_changes == 0
    assert figures.hdv_km > 1.0  # tens of HDVs over most of a 490 m road


def test_calibrate_prints_uamp_evals_figures_beside_the_papers(tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["calibrate", "--preset", "2lane", "--episodes", "1", "--json",
                                 str(tmp_path / "cal.json")])
    assert result.exit_code == 0, result.output
    assert runner.invoke(app, ["eval", "-m", "mvcm", "--scenario", "2lane", "--episodes", "1", "--json",
                               str(tmp_path / "eval.json")]).exit_code == 0
    row = json.loads((tmp_path / "cal.json").read_text())["presets"][0]
    ev = json.loads((tmp_path / "eval.json").read_text())
    assert (row["V_avg"], row["T_travel"]) == (ev["V_avg"], ev["T_travel"])
    # the paper's Table 1, MVCM on 2 lanes: 13.236 m/s and 38.40 decisions
    assert row["V_avg_deviation"] == pytest.approx(ev["V_avg"] / 13.236 - 1.0, rel=1e-12)
    assert row["T_travel_deviation"] == pytest.approx(ev["T_travel"] / 38.40 - 1.0, rel=1e-12)
    assert "13.236" in result.output and "38.40" in result.output and f"{ev['V_avg']:.3f}" in result.output
    assert 0.0 < row["share_decisions_hdv_within_20m"] < 1.0 and math.isfinite(row["hdv_lane_changes_per_veh_km"])
    # the J_acc column: uamp eval's figure beside the paper's 0.551 m/s^2
    assert row["J_acc"] == ev["J_acc"]
    assert row["J_acc_deviation"] == pytest.approx(ev["J_acc"] / 0.551 - 1.0, rel=1e-12)
    assert "0.551" in result.output and f"{ev['J_acc']:.3f}" in result.output


def test_calibrate_tries_other_primitive_magnitudes(tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["calibrate", "--preset", "2lane", "--episodes", "1", "--accel-mps2", "1",
                                 "--decel-mps2", "2", "--json", str(tmp_path / "cal.json")])
    assert result.exit_code == 0, result.output
    ev = uamp.evaluate("mvcm", "2lane", episodes=1, overrides={"accel_mps2": 1.0, "decel_mps2": 2.0})["mvcm"]
    cal = json.loads((tmp_path / "cal.json").read_text())
    assert cal["overrides"] == {"accel_mps2": 1.0, "decel_mps2": 2.0}
    assert cal["presets"][0]["primitives_mps2"] == {"accel": 1.0, "decel": 2.0}
    assert (cal["presets"][0]["V_avg"], cal["presets"][0]["J_acc"]) == (ev["V_avg"], ev["J_acc"])
    # every interval-mean acceleration is within the primitives' magnitudes
    assert cal["presets"][0]["J_acc"] <= 2.0 + 1e-9
