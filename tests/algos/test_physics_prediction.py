"""P-DRL's deterministic IDM + MOBIL prediction (uamp/algos/physics_prediction.py):
hand-computed cases and its accuracy against SUMO's HDVs."""

from __future__ import annotations

import math

import numpy as np
import pytest

import uamp
from uamp.algos.physics_prediction import (PhysicsParams, idm_acceleration, predicted_accels, predicted_intents,
                                           predicted_labels)
from uamp.algos.rule_based import MVCMPolicy
from uamp.config import EnvConfig
from uamp.env import features as F
from uamp.primitives import Primitive

CFG = EnvConfig()  # 3 lanes, 20 m/s, R = 100 m, K = 8, intent threshold 0.5 m/s^2
K = CFG.max_neighbors
V_LIM = CFG.scenario.speed_limit_mps
R = CFG.perception_radius_m
SQRT_AB = math.sqrt(2.6 * 4.5)  # IDM sqrt(a b)


def observe(vehicles: list[tuple[float, int, float, bool]], lanes: int = 3) -> np.ndarray:
    """The env's observation [1, D] of vehicle 0 among ``vehicles`` = (x [m], lane, speed [m/s], is_av),
    built by the env's own feature functions (accelerations 0)."""
    x, lane, v, av = (np.array(c) for c in zip(*vehicles))
    ego = np.array([0])
    hood = F.neighborhood(x, lane, v, ego, radius_m=R, k=K, lanes=lanes, neighbor_order="nearest")
    return F.observations(x, lane, v, np.zeros(len(x)), av, ego, hood.rows, hood.density, lanes=lanes,
                          speed_limit_mps=V_LIM, radius_m=R)


def predict(obs: np.ndarray, lanes: int = 3, params: PhysicsParams | None = None) -> tuple[list[int], list[float]]:
    kw = dict(lanes=lanes, speed_limit_mps=V_LIM, radius_m=R, params=params)
    labels = predicted_labels(obs, intent_threshold_mps2=CFG.intent_threshold_mps2, **kw)[0]
    return labels.tolist(), predicted_accels(obs, **kw)[0].tolist()


def idm(v: float, gap: float | None = None, v_leader: float = 0.0) -> float:
    """IDM by hand: a = 2.6 [1 - (v / 20)^4 - (s* / s)^2], s* = 2 + v + v dv / (2 sqrt(ab))."""
    free = 1 - (v / V_LIM) ** 4
    if gap is None:
        return 2.6 * free
    s_star = 2 + max(0.0, v * 1.0 + v * (v - v_leader) / (2 * SQRT_AB))
    return max(2.6 * (free - (s_star / gap) ** 2), -9.0)


def test_idm_hand_values() -> None:
    p = PhysicsParams()
    a = idm_acceleration(np.array([10.0, 15.0, 20.0, 20.0, 22.0]), np.array([1.0, 40.0, 45.0, 25.0, 1.0]),
                         np.array([0.0, 15.0, 10.0, 10.0, 0.0]), np.array([False, True, True, True, False]),
                         desired_speed_mps=V_LIM, params=p)
    # Free road at 10 m/s: 2.6 (1 - 0.5^4) = 2.4375.
    # 40 m behind an equal-speed leader at 15 m/s: s* = 17, 2.6 (1 - 0.75^4 - (17/40)^2) = 1.30772.
    # 45 m behind, closing at 10 m/s from 20: s* = 22 + 200 / (2 sqrt(11.7)) = 51.2353, 2.6 (0 - 1.29632) = -3.37043.
    # 25 m: -10.92 clipped to the emergency -9. Free above the limit at 22 m/s: 2.6 (1 - 1.1^4) = -1.20666.
    np.testing.assert_allclose(a, [2.4375, 1.30772, -3.37043, -9.0, -1.20666], atol=1e-4)
    assert a[1] == pytest.approx(idm(15.0, 40.0, 15.0)) and a[2] == pytest.approx(idm(20.0, 45.0, 10.0))


def test_hdv_closing_fast_on_a_slow_leader_decelerates() -> None:
    # HDV H at 20 m/s 50 m behind the ego at 10 m/s (gap 45 m); vehicles alongside H block both lanes.
    obs = observe([(500.0, 1, 10.0, True), (450.0, 1, 20.0, False), (450.0, 0, 20.0, False), (450.0, 2, 20.0, False)])
    labels, accels = predict(obs)
    # Slots by distance: H (50 m), then the two beside it (50.10 m each, lane 0 first).
    assert labels[:3] == [Primitive.DECELERATE, Primitive.KEEP, Primitive.KEEP] and labels[3:] == [-1] * (K - 3)
    assert accels[0] == pytest.approx(idm(20.0, 45.0, 10.0), abs=1e-4) == pytest.approx(-3.37043, abs=1e-4)
    assert accels[1] == pytest.approx(0.0, abs=1e-6) and accels[2] == pytest.approx(0.0, abs=1e-6)  # free at v0


def test_free_hdv_below_the_limit_accelerates() -> None:
    obs = observe([(500.0, 2, 20.0, True), (480.0, 0, 15.0, False)])
    labels, accels = predict(obs)
    assert labels[0] == Primitive.ACCELERATE
    assert accels[0] == pytest.approx(2.6 * (1 - 0.75 ** 4), abs=1e-4) == pytest.approx(1.77734, abs=1e-4)
    # At the limit it keeps; above it IDM brakes towards v0 = limit (1.2 m/s^2 at 22 m/s).
    assert predict(observe([(500.0, 2, 20.0, True), (480.0, 0, 20.0, False)]))[0][0] == Primitive.KEEP
    labels, accels = predict(observe([(500.0, 2, 20.0, True), (480.0, 0, 22.0, False)]))
    assert labels[0] == Primitive.DECELERATE and accels[0] == pytest.approx(-1.20666, abs=1e-4)


def test_blocked_hdv_changes_to_the_free_adjacent_lane() -> None:
    # H at 20 m/s 25 m behind the ego at 10 m/s (IDM -9); the adjacent lane is empty (free IDM 0): gain 9.
    left = observe([(500.0, 0, 10.0, True), (470.0, 0, 20.0, False)])
    assert predict(left)[0][0] == Primitive.LEFT
    assert predict(observe([(500.0, 2, 10.0, True), (470.0, 2, 20.0, False)]))[0][0] == Primitive.RIGHT
    # Both adjacent lanes equally good: the right one (the first examined) wins.
    assert predict(observe([(500.0, 1, 10.0, True), (470.0, 1, 20.0, False)]))[0][0] == Primitive.RIGHT
    # Its IDM acceleration is still that of its current lane.
    assert predict(left)[1][0] == pytest.approx(-9.0)


def test_lane_change_refused_when_the_new_follower_would_brake_too_hard() -> None:
    # As above, but an AV at 25 m/s in lane 1 just behind H: the new gap is 0 m, its IDM -9 < -b_safe.
    obs = observe([(500.0, 0, 10.0, True), (470.0, 0, 20.0, False), (465.0, 1, 25.0, True)])
    labels, accels = predict(obs)
    assert labels == [Primitive.DECELERATE, -1] + [-1] * (K - 2)
    assert accels == pytest.approx([-9.0, 0.0] + [0.0] * (K - 2))
    # An AV at 20 m/s 50 m behind H (new gap 45 m) would brake at 2.6 (0 - (22/45)^2) = -0.62: safe.
    assert idm(20.0, 45.0, 20.0) == pytest.approx(-0.62143, abs=1e-4)
    safe = observe([(500.0, 0, 10.0, True), (470.0, 0, 20.0, False), (420.0, 1, 20.0, True)])
    assert predict(safe)[0][0] == Primitive.LEFT
    # At 25 m/s it would brake at 2.6 (1 - 1.25^4 - (45.27/45)^2) = -6.38 < -4: refused.
    assert idm(25.0, 45.0, 20.0) == pytest.approx(-6.3793, abs=1e-3)
    fast = observe([(500.0, 0, 10.0, True), (470.0, 0, 20.0, False), (420.0, 1, 25.0, True)])
    assert predict(fast)[0][0] == Primitive.DECELERATE


def test_politeness_makes_a_free_hdv_leave_room_for_its_follower() -> None:
    # H at 15 m/s 30 m ahead of the ego at 15 m/s (gap 25 m), adjacent lanes empty. H's own gain is 0;
    # the ego's gain is free 1.77734 - IDM(15, 25, 15) = 1.77734 - 0.57510 = 1.20224, so the incentive is
    # p 1.20224: 0.601 > 0.1 with p = 0.5 (a lane change), 0 with p = 0 (H accelerates).
    obs = observe([(500.0, 1, 15.0, True), (530.0, 1, 15.0, False)])
    assert idm(15.0) - idm(15.0, 25.0, 15.0) == pytest.approx(1.20224, abs=1e-4)
    assert predict(obs)[0][0] == Primitive.RIGHT
    assert predict(obs, params=PhysicsParams(politeness=0.0))[0][0] == Primitive.ACCELERATE
    assert predict(obs, params=PhysicsParams(change_threshold_mps2=0.61))[0][0] == Primitive.ACCELERATE


def test_a_stopped_hdv_cannot_decelerate_and_one_lane_roads_work() -> None:
    # One lane: H stopped 1 m behind the stopped ego; IDM says -7.8 but the speed cannot go below 0.
    labels, accels = predict(observe([(500.0, 0, 0.0, True), (494.0, 0, 0.0, False)], lanes=1), lanes=1)
    assert labels[0] == Primitive.KEEP and accels[0] == pytest.approx(0.0)
    labels, _ = predict(observe([(500.0, 0, 0.0, True), (492.0, 0, 0.0, False)], lanes=1), lanes=1)
    assert labels[0] == Primitive.ACCELERATE  # gap 3 m: 2.6 (1 - (2/3)^2) = 1.44


def test_one_hot_is_zero_for_padding_and_av_slots() -> None:
    obs = np.concatenate([
        observe([(500.0, 0, 10.0, True), (470.0, 0, 20.0, False), (465.0, 1, 25.0, True)]),
        observe([(500.0, 2, 20.0, True)]),
    ])
    onehot = predicted_intents(obs, lanes=3, speed_limit_mps=V_LIM, radius_m=R,
                               intent_threshold_mps2=CFG.intent_threshold_mps2)
    assert onehot.shape == (2, K, 5) and onehot.dtype == np.float32
    assert onehot.sum(axis=-1).tolist() == [[1.0] + [0.0] * (K - 1), [0.0] * K]
    assert onehot[0, 0].tolist() == [0.0, 0.0, 1.0, 0.0, 0.0]  # decelerate
    with pytest.raises(ValueError, match=r"obs has shape \(2, 9\)"):
        predicted_intents(np.zeros((2, 9)), lanes=3, speed_limit_mps=V_LIM, radius_m=R, intent_threshold_mps2=0.5)


def test_accuracy_against_sumo_hdvs_and_the_always_keep_prior() -> None:
    """MVCM episode of the 3lane-freeflow preset (wave 1's traffic; issue 12 revisits P-DRL), seed 0: each observed HDV's predicted primitive against
    the one it performed (infos["intent_labels"]). Measured: 1094 labels (967 keep, 56 accelerate,
    41 decelerate, 21 left, 9 right); always-keep prior 0.884, IDM + MOBIL 0.217. The physics model
    does not beat the prior: v0 = limit while SUMO's HDVs cruise at their own speedFactor (41 % of the
    labelled HDVs drive above the limit and IDM brakes them), IDM's equilibrium gaps near v0 are
    longer than EIDM's, and MOBIL predicts a lane change for 25 % of the HDVs against 3 % observed.
    Its accelerations still point the right way (mean -0.87 / -0.12 / +0.34 m/s^2 for decelerate /
    keep / accelerate labels)."""
    env = uamp.make_env("3lane-freeflow", seed=0)
    cfg = env.config
    policy = MVCMPolicy(cfg)
    observations, labels = [], []
    try:
        obs, infos = env.reset(seed=0)
        while env.agents:
            actions = policy.act({a: obs[a] for a in env.agents}, {a: infos[a] for a in env.agents})
            prev = obs
            obs, _, _, _, infos = env.step(actions)
            for agent in actions:
                observations.append(prev[agent])
                labels.append(infos[agent]["intent_labels"])
    finally:
        env.close()
    o, y = np.stack(observations), np.array(labels)
    kw = dict(lanes=cfg.scenario.lanes, speed_limit_mps=cfg.scenario.speed_limit_mps, radius_m=cfg.perception_radius_m)
    pred = predicted_labels(o, intent_threshold_mps2=cfg.intent_threshold_mps2, **kw)
    accel = predicted_accels(o, **kw)
    valid = y >= 0
    assert valid.sum() >= 500
    assert (pred[valid] >= 0).all()  # every labelled HDV slot got a prediction
    accuracy = float((pred[valid] == y[valid]).mean())
    keep_prior = float((y[valid] == Primitive.KEEP).mean())
    assert 0.1 <= accuracy <= 0.4  # measured 0.217
    assert keep_prior >= 0.8  # measured 0.884
    assert accuracy < keep_prior
    mean_accel = [float(accel[y == c].mean()) for c in (Primitive.DECELERATE, Primitive.KEEP, Primitive.ACCELERATE)]
    assert mean_accel[0] < mean_accel[1] < mean_accel[2]
