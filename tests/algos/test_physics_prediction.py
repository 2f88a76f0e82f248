"""P-DRL's deterministic physics-based prediction (uamp/algos/physics_prediction.py): the scenario's
own human model with its parameters, hand-computed cases, and its accuracy against SUMO's HDVs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import uamp
from uamp.algos.physics_prediction import (PhysicsParams, desired_speeds, iidm_acceleration, predicted_accels,
                                           predicted_intents, predicted_labels, truncated_normal_mean)
from uamp.algos.rule_based import MVCMPolicy
from uamp.config import EnvConfig, ScenarioConfig
from uamp.env import features as F
from uamp.primitives import Primitive
from uamp.scenarios import env_config_for
from uamp.scenarios.build import build_scenario, generate_demand
from uamp.scenarios.styles import DRIVING_STYLES
from uamp.sim.highway import HighwaySim

CFG = EnvConfig(lateral_obs=False)  # blocks without lateral features; 3 lanes, 20 m/s, R = 100 m, K = 8, threshold 0.5 m/s^2, SUMO's speed factors (1, 0.1)
K = CFG.max_neighbors
V_LIM = CFG.scenario.speed_limit_mps
R = CFG.perception_radius_m
P = PhysicsParams.for_scenario(CFG.scenario)  # balanced mix: s0 2.04 m, lcSpeedGain 1.1, lcAssertive 1.06
SQRT_AB = math.sqrt(2.6 * 4.5)


def observe(vehicles: list[tuple[float, int, float, float, bool]], lanes: int = 3) -> np.ndarray:
    """The env's observation [1, D] of vehicle 0 among ``vehicles`` = (x [m], lane, speed [m/s],
    acceleration [m/s^2], is_av), built by the env's own feature functions."""
    x, lane, v, a, av = (np.array(c) for c in zip(*vehicles))
    ego = np.array([0])
    hood = F.neighborhood(x, lane, v, ego, radius_m=R, k=K, lanes=lanes, neighbor_order="nearest")
    return F.observations(x, lane, v, a, av, ego, hood.rows, hood.density, lanes=lanes,
                          speed_limit_mps=V_LIM, radius_m=R)


def predict(obs: np.ndarray, params: PhysicsParams = P, config: EnvConfig = CFG) -> tuple[list[int], list[float]]:
    return predicted_labels(obs, config, params)[0].tolist(), predicted_accels(obs, config, params)[0].tolist()


def iidm(v: float, v0: float, gap: float | None = None, v_leader: float = 0.0, s0: float = 2.04) -> float:
    """IIDM by hand (Treiber & Kesting 2013), a_max 2.6, b 4.5, T 1, delta 4."""
    z = 0.0 if gap is None else (s0 + max(0.0, v + v * (v - v_leader) / (2 * SQRT_AB))) / gap
    if v <= v0:
        free = 2.6 * (1 - (v / v0) ** 4)
        a = 2.6 * (1 - z * z) if z >= 1 else (free * (1 - z ** (2 * 2.6 / free)) if free > 0 else 0.0)
    else:
        free = -4.5 * (1 - (v0 / v) ** (2.6 * 4 / 4.5))
        a = free + 2.6 * (1 - z * z) if z >= 1 else free
    return min(max(a, -9.0), 2.6)


def interval_mean(v: float, a: float, v0: float, leader: tuple[float, float, float] | None = None) -> float:
    """One HDV through the 1 s interval by hand: 5 steps of 0.1 s at its observed acceleration ``a``
    (EIDM's 0.5 s reaction), then IIDM, rising by at most 0.3 m/s^2 a step (0.6 while braking);
    ``leader`` = (gap [m], speed [m/s], acceleration [m/s^2]) moves at constant acceleration."""
    gap, vl, al = leader if leader else (math.inf, 0.0, 0.0)
    v_start = v
    for step in range(10):
        want = a if step < 5 else iidm(v, v0, None if leader is None else gap, vl)
        if step >= 5 and want > a:
            want = min(want, a + (0.6 if a + 0.3 < 0 else 0.3))
        v_next = max(v + want * 0.1, 0.0)
        vl_next = max(vl + al * 0.1, 0.0)
        a = (v_next - v) / 0.1
        gap += (vl_next - v_next) * 0.1
        v, vl = v_next, vl_next
    return v - v_start


def test_iidm_hand_values() -> None:
    p = PhysicsParams(min_gap_m=2.0)
    v = np.array([10.0, 22.0, 15.0, 15.0, 15.0, 22.0, 20.0])
    gap = np.array([1.0, 1.0, 10.0, 34.0, 34.0, 12.0, 0.5])
    vl = np.array([0.0, 0.0, 15.0, 15.0, 15.0, 22.0, 10.0])
    has = np.array([False, False, True, True, True, True, True])
    v0 = np.array([20.0, 20.0, 20.0, 20.0, 15.0, 20.0, 20.0])
    a = iidm_acceleration(v, gap, vl, has, v0, p)
    # Free at 10 of 20 m/s: 2.6 (1 - 0.5^4) = 2.4375. Free at 22 above v0 = 20: -4.5 (1 - (20/22)^(10.4/4.5)) = -0.88969.
    # 10 m behind an equal-speed leader at 15 m/s: s* = 17, z = 1.7, 2.6 (1 - 2.89) = -4.914.
    # 34 m: z = 0.5, a_free = 2.6 (1 - 0.75^4) = 1.77734, a = 1.77734 (1 - 0.5^(5.2 / 1.77734)) = 1.54346.
    # The same at v = v0 = 15: 0 (plain IDM would brake, 2.6 (0 - 0.25) = -0.65).
    # Above v0 at z = 24 / 12 = 2: -0.88969 + 2.6 (1 - 4) = -8.68969. An overlap: -9.
    np.testing.assert_allclose(a, [2.4375, -0.88969, -4.914, 1.54346, 0.0, -8.68969, -9.0], atol=1e-4)
    assert a[3] == pytest.approx(iidm(15.0, 20.0, 34.0, 15.0, s0=2.0))


def test_params_are_the_scenarios_mix() -> None:
    # balanced 0.2 / 0.6 / 0.2: minGap 0.2 1.6 + 0.6 2.0 + 0.2 2.6 = 2.04 m, lcSpeedGain 0.4 + 0.6 + 0.1 = 1.1,
    # lcAssertive 0.3 + 0.6 + 0.16 = 1.06. Speed factor normal(0.38, 0.12) redrawn outside [0.2, 2]:
    # 0.38 + 0.12 phi(-1.5) / (1 - Phi(-1.5)) = 0.38 + 0.12 0.129518 / 0.933193 = 0.396655, 13.88 m/s of 35.
    preset = PhysicsParams.for_scenario(env_config_for("3lane").scenario)
    assert (preset.min_gap_m, preset.lc_speed_gain, preset.lc_assertive) == pytest.approx((2.04, 1.1, 1.06))
    assert preset.mean_speed_factor == pytest.approx(0.396655, abs=1e-6)
    assert preset.mean_speed_factor * 35.0 == pytest.approx(13.88, abs=0.01)
    assert (preset.max_accel_mps2, preset.comfort_decel_mps2, preset.time_headway_s) == (2.6, 4.5, 1.0)
    aggressive = PhysicsParams.for_scenario(ScenarioConfig(style_mix="aggressive"))  # 0.6 / 0.3 / 0.1
    assert (aggressive.min_gap_m, aggressive.lc_speed_gain) == pytest.approx((1.82, 1.55))
    assert aggressive.mean_speed_factor == pytest.approx(1.0, abs=1e-6)  # SUMO's (1, 0.1): the cut is 8 sd away
    assert truncated_normal_mean(0.5, 0.0, 0.2, 2.0) == 0.5
    with pytest.raises(ValueError, match=r"invalid lc_speed_gain=0: a positive number"):
        PhysicsParams(lc_speed_gain=0)


def test_params_are_what_sumo_drives_the_hdvs_with() -> None:
    """The parameters the model takes from SUMO's defaults and the styles are those SUMO's HDVs have."""
    cfg = env_config_for("3lane")
    demand = generate_demand(cfg.scenario, 0)
    sim = HighwaySim(cfg, build_scenario(cfg.scenario), demand, sumo_seed=0)
    default = PhysicsParams()
    try:
        vt = sim.api.vehicletype
        for name, style in DRIVING_STYLES.items():
            t = style.vtype_id
            assert (vt.getAccel(t), vt.getDecel(t), vt.getTau(t), vt.getLength(t)) == (
                default.max_accel_mps2, default.comfort_decel_mps2, default.time_headway_s, default.vehicle_length_m)
            assert vt.getMinGap(t) == style.min_gap_m
        sim.advance(600)
        seen: dict[str, str] = {}
        for vid in sim.api.vehicle.getIDList():
            seen.setdefault(sim.api.vehicle.getTypeID(vid), vid)
        for name, style in DRIVING_STYLES.items():
            vid = seen[style.vtype_id]
            lc = {key: float(sim.api.vehicle.getParameter(vid, f"laneChangeModel.{key}"))
                  for key in ("lcSpeedGain", "lcAssertive", "lcSpeedGainRight")}
            # lcSpeedGainRight 0.1: speed gain to the right needs ten times the sum (no right change predicted)
            assert lc == {"lcSpeedGain": style.lc_speed_gain, "lcAssertive": style.lc_assertive,
                          "lcSpeedGainRight": 0.1}, name
    finally:
        sim.close()


def test_desired_speed_from_the_observed_state() -> None:
    p = PhysicsParams(mean_speed_factor=0.7)  # mean desired speed 14 m/s at a 20 m/s limit
    v0 = desired_speeds(np.array([10.0, 10.0, 10.0, 30.0, 2.0, 10.0]), np.array([0.0, 1.3, 1.3, 0.0, 0.0, -2.0]),
                        np.array([False, False, True, False, False, False]), speed_limit_mps=V_LIM, params=p)
    # Not accelerating: v0 = v. At 1.3 = a_max / 2: 10 / 0.5^(1/4) = 11.892, behind a leader in reach at least 14.
    # Within SUMO's cut [0.2, 2] x 20 m/s: 30 stays, 2 becomes 4. Braking: v0 = v.
    np.testing.assert_allclose(v0, [10.0, 11.8921, 14.0, 30.0, 4.0, 10.0], atol=1e-4)


def test_an_hdv_cruising_at_its_own_desired_speed_keeps() -> None:
    # A free HDV at 10 m/s, not accelerating, on a 20 m/s road whose HDVs desire 20 on average:
    # one v0 for all would predict it to accelerate (2.6 (1 - 0.5^4) = 2.44); it keeps.
    labels, accels = predict(observe([(500.0, 2, 20.0, 0.0, True), (480.0, 0, 10.0, 0.0, False)]))
    assert labels[0] == Primitive.KEEP and accels[0] == pytest.approx(0.0, abs=1e-6)
    # Accelerating at 1.3: v0 = 11.892, so it goes on accelerating, less and less, 0.5 s after it reacts.
    labels, accels = predict(observe([(500.0, 2, 20.0, 0.0, True), (480.0, 0, 10.0, 1.3, False)]))
    expected = interval_mean(10.0, 1.3, 10.0 / 0.5 ** 0.25)
    assert labels[0] == Primitive.ACCELERATE and accels[0] == pytest.approx(expected, abs=1e-6)
    assert 0.9 < expected < 1.3


def test_the_interval_mean_lags_the_instantaneous_acceleration() -> None:
    # HDV H at 10 m/s, 15 m behind the ego at 10 m/s in the leftmost lane (gap 10 m < s* = 2.04 + 10 = 12.04 m:
    # in reach, so v0 = max(10, 20)), not braking yet. IIDM says 2.6 (1 - 1.204^2) = -1.169: decelerate.
    # Over the interval H brakes only after reacting (0.5 s), and the gap does not close: mean -0.42, keep.
    obs = observe([(500.0, 2, 10.0, 0.0, True), (485.0, 2, 10.0, 0.0, False)])
    assert iidm(10.0, 20.0, 10.0, 10.0) == pytest.approx(-1.169, abs=1e-3)
    labels, accels = predict(obs)
    expected = interval_mean(10.0, 0.0, 20.0, leader=(10.0, 10.0, 0.0))
    assert accels[0] == pytest.approx(expected, abs=1e-6) and -0.45 < expected < -0.4
    assert labels[0] == Primitive.KEEP
    # Without a reaction time it brakes from the start: decelerate, though less than -1.169 on average as its
    # braking opens the gap.
    labels, accels = predict(obs, dataclasses.replace(P, reaction_time_s=0.0))
    assert labels[0] == Primitive.DECELERATE and -1.0 < accels[0] < -0.5
    # Already braking at 2 m/s^2, H keeps braking through the reaction time: decelerate.
    labels, accels = predict(observe([(500.0, 2, 10.0, 0.0, True), (485.0, 2, 10.0, -2.0, False)]))
    assert labels[0] == Primitive.DECELERATE
    assert accels[0] == pytest.approx(interval_mean(10.0, -2.0, 20.0, leader=(10.0, 10.0, 0.0)), abs=1e-6)
    # AVs, the ego included, keep their acceleration through the interval: behind the ego braking at 3 m/s^2,
    # H reacts and brakes harder than behind a steady ego.
    labels, accels = predict(observe([(500.0, 2, 10.0, -3.0, True), (485.0, 2, 10.0, 0.0, False)]))
    expected = interval_mean(10.0, 0.0, 20.0, leader=(10.0, 10.0, -3.0))
    assert labels[0] == Primitive.DECELERATE and accels[0] == pytest.approx(expected, abs=1e-6) and expected < -1.0


def test_acceleration_rises_no_faster_than_the_jerk_bound() -> None:
    # A free HDV braking at 3 m/s^2 at 15 m/s: v0 = 15 (not accelerating), IIDM wants 0 after the reaction;
    # the acceleration rises by at most 2 x 3 m/s^3 x 0.1 s a step while braking: -3 -> -2.4 -> ... -> 0.
    labels, accels = predict(observe([(500.0, 2, 20.0, 0.0, True), (480.0, 0, 15.0, -3.0, False)]))
    # 5 steps at -3 (-1.5 m/s), then -2.4, -1.8, -1.2, -0.6, 0 (-0.6 m/s): mean -2.1 m/s^2.
    assert accels[0] == pytest.approx(-2.1, abs=1e-6) == pytest.approx(interval_mean(15.0, -3.0, 15.0), abs=1e-6)
    assert labels[0] == Primitive.DECELERATE


def test_a_stopped_hdv_cannot_decelerate_and_one_lane_roads_work() -> None:
    one_lane = EnvConfig(scenario=ScenarioConfig(lanes=1), lateral_obs=False)
    obs = observe([(500.0, 0, 0.0, 0.0, True), (494.0, 0, 0.0, -3.0, False)], lanes=1)
    labels, accels = predict(obs, P, one_lane)
    assert labels[0] == Primitive.KEEP and accels[0] == pytest.approx(0.0)


def test_stuck_hdv_changes_left_for_speed_as_lc2013_does() -> None:
    # H at 10 m/s 15 m behind the ego at 10 m/s (gap 10 m < s* = 12.04 m: in reach, so v0 = max(10, 20) = 20).
    # Its own lane's safe speed (EIDM): net gap 10 - 2.04 = 7.96 m, x^2 + (6.8411 - 10) x - 1.36580 7.96 6.8411 = 0:
    # x = 10.3469 m/s. The left lane is free: 20 m/s. Gain (20 - 10.3469) / 20 = 0.48265 >= 0.2 / 1.1.
    lin, const = 2 * SQRT_AB - 10.0, math.sqrt(1 + 4.5 / 5.2) * 7.96 * 2 * SQRT_AB
    own_safe = (-lin + math.sqrt(lin ** 2 + 4 * const)) / 2
    assert own_safe == pytest.approx(10.3469, abs=1e-4)
    gain = (20.0 - own_safe) / 20.0
    scene = [(500.0, 0, 10.0, 0.0, True), (485.0, 0, 10.0, 0.0, False)]
    assert predict(observe(scene))[0][0] == Primitive.LEFT
    # Its acceleration is still that of its current lane.
    assert predict(observe(scene))[1][0] == pytest.approx(interval_mean(10.0, 0.0, 20.0, leader=(10.0, 10.0, 0.0)))
    # A less eager driver: lcSpeedGain 0.4 needs 0.2 / 0.4 = 0.5 > 0.48265; 0.42 needs 0.476.
    assert gain < 0.2 / 0.4 and gain > 0.2 / 0.42
    # Otherwise its interval mean, -0.42 m/s^2, says keep (test_the_interval_mean_lags_...).
    assert predict(observe(scene), dataclasses.replace(P, lc_speed_gain=0.4))[0][0] == Primitive.KEEP
    assert predict(observe(scene), dataclasses.replace(P, lc_speed_gain=0.42))[0][0] == Primitive.LEFT
    # No lane to the left, and right changes are never predicted (they never complete within an interval).
    assert predict(observe([(500.0, 2, 10.0, 0.0, True), (485.0, 2, 10.0, 0.0, False)]))[0][0] == Primitive.KEEP


def test_lane_change_refused_below_the_secure_gap() -> None:
    # As above, with an AV at 15 m/s in the left lane behind H. EIDM's secure gap behind H:
    # (15 + 15 x 5 / (2 sqrt(11.7))) / sqrt(1 + 4.5 / 2.6) = 15.711 m, / lcAssertive 1.06 = 14.822 m.
    secure = (15 + 15 * 5 / (2 * SQRT_AB)) / math.sqrt(1 + 4.5 / 2.6) / 1.06
    assert secure == pytest.approx(14.822, abs=1e-3)
    for x_follower, expected in ((485.0 - 7.04 - 14.7, Primitive.KEEP), (485.0 - 7.04 - 14.9, Primitive.LEFT)):
        # net gap = 485 - x_follower - 5 m - minGap 2.04 m: 14.7 (refused) or 14.9 m (accepted)
        scene = [(500.0, 0, 10.0, 0.0, True), (485.0, 0, 10.0, 0.0, False), (x_follower, 1, 15.0, 0.0, True)]
        assert predict(observe(scene))[0][0] == expected, x_follower
    # A vehicle alongside in the target lane blocks the change.
    alongside = [(500.0, 0, 10.0, 0.0, True), (485.0, 0, 10.0, 0.0, False), (485.0, 1, 10.0, 0.0, True)]
    assert predict(observe(alongside))[0][0] != Primitive.LEFT


def test_one_hot_is_zero_for_padding_and_av_slots() -> None:
    obs = np.concatenate([
        observe([(500.0, 1, 10.0, 0.0, True), (450.0, 1, 20.0, -2.0, False), (465.0, 2, 25.0, 0.0, True)]),
        observe([(500.0, 2, 20.0, 0.0, True)]),
    ])
    onehot = predicted_intents(obs, CFG)
    assert onehot.shape == (2, K, 5) and onehot.dtype == np.float32
    assert onehot[0].sum(axis=-1).tolist() == [0.0, 1.0] + [0.0] * (K - 2)  # slot 0: the AV (35.4 m away)
    assert onehot[0, 1].tolist() == [0.0, 0.0, 1.0, 0.0, 0.0]  # decelerate
    assert onehot[1].sum() == 0.0
    with pytest.raises(ValueError, match=r"obs has shape \(2, 9\)"):
        predicted_intents(np.zeros((2, 9)), CFG)


def _mvcm_labels(preset: str, seeds: tuple[int, ...]) -> tuple[EnvConfig, np.ndarray, np.ndarray]:
    """Observations [T, D] and the HDV intent labels of the interval after each [T, K] (-1 off HDV slots)
    of MVCM episodes: each observed HDV's manoeuvre as the env labels it (infos["intent_labels"])."""
    observations, labels = [], []
    for seed in seeds:
        env = uamp.make_env(preset, seed=seed)
        policy = MVCMPolicy(env.config)
        try:
            obs, infos = env.reset(seed=seed)
            while env.agents:
                actions = policy.act({a: obs[a] for a in env.agents}, {a: infos[a] for a in env.agents})
                prev = obs
                obs, _, _, _, infos = env.step(actions)
                for agent in actions:
                    observations.append(prev[agent])
                    labels.append(infos[agent]["intent_labels"])
        finally:
            env.close()
    return env.config, np.stack(observations), np.array(labels)


@pytest.mark.parametrize("preset", ["2lane", "3lane", "4lane", "3lane-freeflow"])
def test_accuracy_reaches_always_keep_on_held_out_labels(preset: str) -> None:
    """Held-out labels (seeds 0-2; the model was designed on seeds 1000-1009): the physics model is
    right at least as often as the always-keep prior. Measured in the module docstring (seeds 0-9)."""
    cfg, o, y = _mvcm_labels(preset, (0, 1, 2))
    pred = predicted_labels(o, cfg)
    accel = predicted_accels(o, cfg)
    valid = y >= 0
    assert valid.sum() >= 1500
    assert (pred[valid] >= 0).all()  # every labelled HDV slot got a prediction
    accuracy = float((pred[valid] == y[valid]).mean())
    keep = float((y[valid] == Primitive.KEEP).mean())
    counts = np.bincount(y[valid], minlength=5).tolist()
    assert accuracy >= keep, f"{preset}: physics {accuracy:.4f} < always-keep {keep:.4f} on {valid.sum()} labels {counts}"
    # the predicted interval means point the way the vehicles went
    mean_accel = [float(accel[y == c].mean()) for c in (Primitive.DECELERATE, Primitive.KEEP, Primitive.ACCELERATE)]
    assert mean_accel[0] < -0.3 < mean_accel[1] < 0.3 < mean_accel[2], mean_accel
