"""The transition model f of eq. 14 (uamp/algos/counterfactual.py): hand-computed
one-interval predictions, invariants, and agreement with SUMO's next observation."""

from __future__ import annotations

import numpy as np
import pytest

import uamp
from uamp.algos.counterfactual import (HDV_ACCEL_MPS2, HDV_DECEL_MPS2, counterfactual_next_obs,
                                       counterfactual_transition, ego_motion, transition_kwargs)
from uamp.algos.rule_based import MVCMPolicy, primitive_motion
from uamp.config import EnvConfig, ScenarioConfig
from uamp.env import features as F
from uamp.primitives import N_PRIMITIVES, Primitive

CFG = EnvConfig(neighbor_order="nearest", lateral_obs=False)  # wave 1's blocks; 3 lanes, 20 m/s, R = 100 m, K = 8, +2 / -3 m/s^2, 1 s, 0.1 s steps
KW = transition_kwargs(CFG)
"""the hand-computed kinematics below are checked on wave 1's distance-sorted slots; the role
slots have their own tests (the ``ROLES`` ones)"""
ROLES = {**KW, "neighbor_order": "roles"}
K = CFG.max_neighbors
LANES = CFG.scenario.lanes
V_LIM = CFG.scenario.speed_limit_mps
R = CFG.perception_radius_m
COL = F.NEIGHBOR_COLUMN
NE = len(F.EGO_FEATURES)


def observe(vehicles: list[tuple[float, int, float, float, bool]], order: str = "nearest") -> np.ndarray:
    """The env's observation [1, D] of vehicle 0 among ``vehicles`` = (x [m], lane, speed [m/s],
    accel [m/s^2], is_av), built by the env's own feature functions with neighbour order ``order``."""
    x, lane, v, a, av = (np.array(c) for c in zip(*vehicles))
    ego = np.array([0])
    hood = F.neighborhood(x, lane, v, ego, radius_m=R, k=K, lanes=LANES, neighbor_order=order)
    return F.observations(x, lane, v, a, av, ego, hood.rows, hood.density, lanes=LANES, speed_limit_mps=V_LIM,
                          radius_m=R)


def blocks(obs: np.ndarray) -> np.ndarray:
    """Neighbour blocks [..., K, 7] of observations [..., D]."""
    return F.neighbor_blocks(obs, K)


def intents(*per_slot: int, samples: int = 1) -> np.ndarray:
    """[1, S, K] joint intents: ``per_slot`` for the first slots, keep for the rest."""
    out = np.zeros((1, samples, K), dtype=np.int64)
    out[0, :, :len(per_slot)] = per_slot
    return out


def test_ego_keep_and_hdv_ahead_decelerating_closes_the_gap_by_the_exact_amount() -> None:
    obs = observe([(500.0, 1, 15.0, 0.0, True), (530.0, 1, 15.0, 0.0, False)])
    cf = counterfactual_transition(obs, np.array([Primitive.KEEP]), intents(Primitive.DECELERATE), **KW)
    nb = blocks(cf.obs)[0, 0, 0]
    # HDV: 15 m/s at -1.2 m/s^2 for 1 s with Euler steps of 0.1 s: 15 - 1.2 * 1 * 1.1 / 2 = 14.34 m; ego 15 m.
    assert nb[COL["dx"]] * R == pytest.approx(30.0 - 0.66, abs=1e-4)
    assert nb[COL["dspeed"]] * V_LIM == pytest.approx(-HDV_DECEL_MPS2, abs=1e-5)
    assert nb[COL["daccel"]] * F.ACCEL_SCALE_MPS2 == pytest.approx(-1.2, abs=1e-5)
    assert nb[COL["present"]] == 1.0 and nb[COL["dlane"]] == 0.0 and nb[COL["lane"]] == 0.5
    assert cf.source_slot[0, 0, 0] == 0
    ego = cf.obs[0, 0, :NE]
    np.testing.assert_allclose(ego, [15.0 / V_LIM, 0.0, 0.5, obs[0, 3]], atol=1e-6)
    # Continuous kinematics (step_s = 0): 15 - 1.2 / 2 = 14.4 m.
    cont = counterfactual_next_obs(obs, np.array([Primitive.KEEP]), intents(Primitive.DECELERATE),
                                   **{**KW, "step_s": 0.0})
    assert blocks(cont)[0, 0, 0, COL["dx"]] * R == pytest.approx(29.4, abs=1e-4)


def test_ego_left_moves_every_neighbour_by_minus_one_lane() -> None:
    obs = observe([(500.0, 1, 18.0, 0.0, True), (520.0, 0, 18.0, 0.0, False), (470.0, 1, 18.0, 0.0, False),
                   (540.0, 2, 18.0, 0.0, True)])
    cf = counterfactual_transition(obs, np.array([Primitive.LEFT]), intents(), **KW)
    before, after = blocks(obs)[0], blocks(cf.obs)[0, 0]
    src = cf.source_slot[0, 0]
    assert sorted(src[:3].tolist()) == [0, 1, 2] and (src[3:] == -1).all()
    np.testing.assert_allclose(after[:3, COL["dlane"]] - before[src[:3], COL["dlane"]], -1 / (LANES - 1), atol=1e-6)
    np.testing.assert_allclose(after[:3, COL["lane"]], before[src[:3], COL["lane"]], atol=1e-6)  # they kept theirs
    np.testing.assert_allclose(after[:3, COL["dx"]], before[src[:3], COL["dx"]], atol=1e-6)  # same speeds
    assert cf.obs[0, 0, 2] == pytest.approx(1.0)  # ego now on lane 2 of 0..2
    # A left on the top lane is a no-op, as in the env.
    top = observe([(500.0, 2, 18.0, 0.0, True), (520.0, 2, 18.0, 0.0, False)])
    out = counterfactual_next_obs(top, np.array([Primitive.LEFT]), intents(), **KW)
    assert out[0, 0, 2] == pytest.approx(1.0) and blocks(out)[0, 0, 0, COL["dlane"]] == 0.0


def test_hdv_lane_changes_are_clipped_to_the_road() -> None:
    obs = observe([(500.0, 1, 20.0, 0.0, True), (510.0, 0, 20.0, 0.0, False), (480.0, 2, 20.0, 0.0, False),
                   (540.0, 0, 20.0, 0.0, False)])
    # Slots by distance: (510, lane 0), (480, lane 2), (540, lane 0).
    cf = counterfactual_transition(obs, np.array([Primitive.KEEP]),
                                   intents(Primitive.RIGHT, Primitive.LEFT, Primitive.LEFT), **KW)
    after = blocks(cf.obs)[0, 0]
    lane_of = {int(s): after[j, COL["lane"]] * (LANES - 1) for j, s in enumerate(cf.source_slot[0, 0]) if s >= 0}
    assert lane_of == {0: pytest.approx(0.0), 1: pytest.approx(2.0), 2: pytest.approx(1.0)}
    dlane_of = {int(s): after[j, COL["dlane"]] * (LANES - 1) for j, s in enumerate(cf.source_slot[0, 0]) if s >= 0}
    assert dlane_of == {0: pytest.approx(-1.0), 1: pytest.approx(1.0), 2: pytest.approx(0.0)}


def test_neighbour_leaving_the_radius_becomes_padding() -> None:
    # Ego 20 m/s keeps. C 12 m ahead (lane 1) accelerates, B 30 m ahead in lane 2 decelerates,
    # A 98 m behind at 15 m/s keeps and falls back to 98 + 5 = 103 m > R.
    obs = observe([(500.0, 1, 20.0, 0.0, True), (402.0, 1, 15.0, 0.0, False), (530.0, 2, 20.0, 0.0, False),
                   (512.0, 1, 20.0, 0.0, False)])
    before = blocks(obs)[0]
    assert before[:3, COL["dx"]] * R == pytest.approx([12.0, 30.0, -98.0], abs=1e-4)  # C, B, A
    cf = counterfactual_transition(obs, np.array([Primitive.KEEP]),
                                   intents(Primitive.ACCELERATE, Primitive.DECELERATE, Primitive.KEEP), **KW)
    after = blocks(cf.obs)[0, 0]
    # C: 12 + 0.9 * 1.1 / 2 = 12.495 m; B: 30 - 1.2 * 1.1 / 2 = 29.34 m; A: padding.
    assert cf.source_slot[0, 0].tolist() == [0, 1] + [-1] * (K - 2)
    assert after[:2, COL["dx"]] * R == pytest.approx([12.495, 29.34], abs=1e-4)
    assert (after[2:] == 0.0).all()
    # Braking harder than the speed allows stops at the end of the interval (no reversing):
    # C's -30 m/s^2 becomes -20, Euler distance 20 - 20 * 0.55 = 9 m, so 12 + 9 - 20 = 1 m ahead.
    stop = counterfactual_transition(obs, np.array([Primitive.KEEP]),
                                     intents(Primitive.DECELERATE, Primitive.KEEP, Primitive.KEEP),
                                     **{**KW, "hdv_decel_mps2": 30.0})
    assert blocks(stop.obs)[0, 0, 0, COL["dx"]] * R == pytest.approx(1.0, abs=1e-4)
    assert blocks(stop.obs)[0, 0, 0, COL["dspeed"]] * V_LIM == pytest.approx(-20.0, abs=1e-4)
    assert blocks(stop.obs)[0, 0, 0, COL["daccel"]] * F.ACCEL_SCALE_MPS2 == pytest.approx(-20.0, abs=1e-4)


def test_resorting_puts_the_new_nearest_first() -> None:
    # A 20 m ahead in lane 1 at 25 m/s, B 22 m ahead in lane 0 at 15 m/s; ego 20 m/s keeps.
    obs = observe([(500.0, 1, 20.0, 0.0, True), (520.0, 1, 25.0, 0.0, False), (522.0, 0, 15.0, 0.0, False)])
    assert blocks(obs)[0, :2, COL["dx"]] * R == pytest.approx([20.0, 22.0], abs=1e-4)
    cf = counterfactual_transition(obs, np.array([Primitive.KEEP]), intents(Primitive.KEEP, Primitive.KEEP), **KW)
    # A: 25 m ahead; B: 17 m ahead, 3.2 m to the side (17.30 m) -> B first.
    assert cf.source_slot[0, 0, :2].tolist() == [1, 0]
    assert blocks(cf.obs)[0, 0, :2, COL["dx"]] * R == pytest.approx([17.0, 25.0], abs=1e-4)


def test_all_keep_with_zero_accelerations_leaves_dspeed_and_daccel_unchanged() -> None:
    rng = np.random.default_rng(3)
    vehicles = [(500.0, 1, 16.0, 0.0, True)] + [
        (500.0 + rng.uniform(-60, 60), int(rng.integers(0, LANES)), rng.uniform(10, 22), 0.0, bool(rng.random() < .3))
        for _ in range(10)]
    obs = observe(vehicles)
    cf = counterfactual_transition(obs, np.array([Primitive.KEEP]), intents(*[Primitive.KEEP] * K), **KW)
    before, after = blocks(obs)[0], blocks(cf.obs)[0, 0]
    kept = cf.source_slot[0, 0] >= 0
    src = cf.source_slot[0, 0, kept]
    assert kept.sum() == 8
    for name in ("dspeed", "daccel", "dlane", "lane", "is_av"):
        np.testing.assert_allclose(after[kept, COL[name]], before[src, COL[name]], atol=1e-6)
    # dx changes by the relative speed times the interval.
    np.testing.assert_allclose(after[kept, COL["dx"]],
                               before[src, COL["dx"]] + before[src, COL["dspeed"]] * V_LIM / R, atol=1e-6)
    np.testing.assert_allclose(cf.obs[0, 0, :NE], obs[0, :NE], atol=1e-6)


def test_av_neighbour_keeps_its_acceleration_and_its_intent_slot_is_ignored() -> None:
    obs = observe([(500.0, 1, 15.0, -1.0, True), (520.0, 1, 12.0, 2.0, True)])
    assert blocks(obs)[0, 0, COL["daccel"]] == pytest.approx(1.0)  # (2 - (-1)) / 3
    cf = counterfactual_transition(obs, np.array([Primitive.KEEP]), intents(Primitive.RIGHT), **KW)
    nb = blocks(cf.obs)[0, 0, 0]
    # AV: 12 + 2 * 1.1 / 2 = 13.1 m, ends at 14 m/s, same lane; ego holds 15 m/s (accel feature 0).
    assert nb[COL["dx"]] * R == pytest.approx(20.0 + 13.1 - 15.0, abs=1e-4)
    assert nb[COL["dspeed"]] * V_LIM == pytest.approx(-1.0, abs=1e-5)
    assert nb[COL["daccel"]] * F.ACCEL_SCALE_MPS2 == pytest.approx(2.0, abs=1e-5)
    assert nb[COL["dlane"]] == 0.0 and nb[COL["is_av"]] == 1.0
    # An AV cannot pass the speed limit: 19.5 m/s at +2 ends at 20 (rate 0.5).
    fast = observe([(500.0, 1, 15.0, 0.0, True), (520.0, 1, 19.5, 2.0, True)])
    nb = blocks(counterfactual_next_obs(fast, np.array([Primitive.KEEP]), intents(Primitive.KEEP), **KW))[0, 0, 0]
    assert nb[COL["dspeed"]] * V_LIM == pytest.approx(5.0, abs=1e-5)
    assert nb[COL["dx"]] * R == pytest.approx(20.0 + 19.5 + 0.5 * 0.55 - 15.0, abs=1e-4)


def test_ego_motion_is_the_envs_primitive_motion() -> None:
    speeds = np.array([0.0, 0.5, 1.0, 2.9, 10.0, 19.2, 19.9, 20.0])
    for action, accel in ((Primitive.KEEP, 0.0), (Primitive.ACCELERATE, CFG.accel_mps2),
                          (Primitive.DECELERATE, -CFG.decel_mps2)):
        dist, end, rate = ego_motion(speeds, np.full(len(speeds), action), speed_limit_mps=V_LIM,
                                     interval_s=1.0, accel_mps2=CFG.accel_mps2, decel_mps2=CFG.decel_mps2,
                                     step_s=0.1)
        want = np.array([primitive_motion(float(v), accel, interval_s=1.0, step_s=0.1, speed_limit_mps=V_LIM)
                         for v in speeds])
        np.testing.assert_allclose(dist, want[:, 0], atol=1e-12)
        np.testing.assert_allclose(end, want[:, 1], atol=1e-12)
        np.testing.assert_allclose(rate, end - speeds, atol=1e-12)
    # Through the observation: decelerating from 1 m/s ends at 0, accel feature -1 / 3.
    obs = observe([(500.0, 0, 1.0, 0.0, True)])
    out = counterfactual_next_obs(obs, np.array([Primitive.DECELERATE]), intents(), **KW)
    assert out[0, 0, :3] == pytest.approx([0.0, -1 / 3, 0.0], abs=1e-6)


def test_batch_shapes_sorted_padding_and_no_nans() -> None:
    rng = np.random.default_rng(0)
    n, s = 32, 16
    obs = np.concatenate([observe([(500.0, int(rng.integers(0, LANES)), rng.uniform(0, 20), rng.uniform(-3, 2), True)]
                                  + [(500.0 + rng.uniform(-120, 120), int(rng.integers(0, LANES)), rng.uniform(0, 24),
                                      rng.uniform(-4, 2.6), bool(rng.random() < .3))
                                     for _ in range(int(rng.integers(0, 14)))]) for _ in range(n)])
    hdv = rng.integers(0, N_PRIMITIVES, size=(n, s, K))
    actions = rng.integers(0, N_PRIMITIVES, size=n)
    cf = counterfactual_transition(obs, actions, hdv, **KW)
    assert cf.obs.shape == (n, s, obs.shape[1]) and cf.obs.dtype == np.float32
    assert cf.source_slot.shape == (n, s, K)
    assert np.isfinite(cf.obs).all()
    b = blocks(cf.obs)
    present = b[..., COL["present"]]
    assert set(np.unique(present)) <= {0.0, 1.0}
    assert (np.diff(present, axis=-1) <= 0).all()  # present slots first
    assert ((present == 1) == (cf.source_slot >= 0)).all()
    assert (b[present == 0] == 0).all()
    dist = np.hypot(b[..., COL["dx"]] * R, b[..., COL["dlane"]] * (LANES - 1) * 3.2)
    assert (dist[present == 1] <= R + 1e-3).all()
    gaps = np.diff(dist, axis=-1)[present[..., 1:] == 1]
    assert len(gaps) > 0 and (gaps >= -1e-3).all()  # sorted by new distance
    # Each source slot at most once per sample, and only slots that were present.
    was_present = blocks(obs)[..., COL["present"]] > 0.5
    for i in range(n):
        for j in range(s):
            src = cf.source_slot[i, j][cf.source_slot[i, j] >= 0]
            assert len(set(src.tolist())) == len(src) and was_present[i, src].all()
    # Samples differ only through the intents: identical intents give identical predictions.
    same = counterfactual_next_obs(obs, actions, np.repeat(hdv[:, :1], 3, axis=1), **KW)
    np.testing.assert_array_equal(same[:, 0], same[:, 2])
    np.testing.assert_array_equal(same[:, 0], cf.obs[:, 0])


def test_bad_inputs_are_refused_and_padding_intents_ignored() -> None:
    obs = observe([(500.0, 1, 15.0, 0.0, True), (520.0, 1, 15.0, 0.0, False), (530.0, 2, 15.0, 0.0, True)])
    pad = intents(Primitive.KEEP, -1, 99, -1, -1, -1, -1, -1)  # slot 1 is an AV, slots 2.. are padding
    out = counterfactual_next_obs(obs, np.array([Primitive.KEEP]), pad, **KW)
    assert blocks(out)[0, 0, 1, COL["dx"]] * R == pytest.approx(30.0, abs=1e-4)
    with pytest.raises(ValueError, match="hdv_intents of present HDV slots must be primitives 0..4, got \\[7\\]"):
        counterfactual_next_obs(obs, np.array([Primitive.KEEP]), intents(7), **KW)
    with pytest.raises(ValueError, match=r"hdv_intents has shape \(1, 1, 3\)"):
        counterfactual_next_obs(obs, np.array([Primitive.KEEP]), np.zeros((1, 1, 3), dtype=np.int64), **KW)
    with pytest.raises(ValueError, match="ego_actions must be primitives"):
        counterfactual_next_obs(obs, np.array([5]), intents(), **KW)
    with pytest.raises(ValueError, match=r"obs has shape \(1, 10\)"):
        counterfactual_next_obs(np.zeros((1, 10)), np.array([0]), intents(), **KW)


def test_transition_kwargs_take_the_env_config() -> None:
    assert KW == dict(lanes=3, speed_limit_mps=20.0, radius_m=100.0, interval_s=1.0, accel_mps2=2.0,
                      decel_mps2=3.0, hdv_accel_mps2=HDV_ACCEL_MPS2, hdv_decel_mps2=HDV_DECEL_MPS2, step_s=0.1,
                      neighbor_order="nearest", horizon_s=None, lateral=False,
                      lane_change_speed_mps=None)
    assert transition_kwargs(EnvConfig())["neighbor_order"] == "roles"  # the env's default
    assert transition_kwargs(EnvConfig())["lateral"] is True
    # 4 s lane changes across 3.2 m lanes: 0.8 m/s sideways; instantaneous ones have no speed.
    assert transition_kwargs(EnvConfig())["lane_change_speed_mps"] == pytest.approx(0.8)
    instant = EnvConfig(scenario=ScenarioConfig(lane_change_duration_s=0.0))
    assert transition_kwargs(instant)["lane_change_speed_mps"] is None
    assert transition_kwargs(EnvConfig(), horizon_s=3.0)["horizon_s"] == 3.0
    assert (HDV_ACCEL_MPS2, HDV_DECEL_MPS2) == (0.9, 1.2)


def test_role_slots_are_rebuilt_after_the_ego_changes_lane() -> None:
    """Ego on lane 1 goes left: its left leader becomes its leader, its leader its right leader,
    its follower its right follower; the slot order follows the roles, not the input slots."""
    obs = observe([(500.0, 1, 18.0, 0.0, True), (530.0, 1, 18.0, 0.0, False), (480.0, 1, 18.0, 0.0, False),
                   (540.0, 2, 18.0, 0.0, False), (470.0, 0, 18.0, 0.0, False)], order="roles")
    roles_in = {role: i for i, role in enumerate(F.ROLE_SLOTS)}
    # In: leader 530 (slot 0), follower 480 (1), left leader 540 (2), right follower 470 (5).
    assert blocks(obs)[0, :6, COL["present"]].tolist() == [1, 1, 1, 0, 0, 1]
    cf = counterfactual_transition(obs, np.array([Primitive.LEFT]), intents(), **ROLES)
    src = cf.source_slot[0, 0]
    assert src[F.ROLE_SLOT["leader"]] == roles_in["left_leader"]
    assert src[F.ROLE_SLOT["right_leader"]] == roles_in["leader"]
    assert src[F.ROLE_SLOT["right_follower"]] == roles_in["follower"]
    # The old right follower is two lanes right now: no role, the first rest slot.
    assert src.tolist() == [2, -1, -1, -1, 0, 1, 5, -1]
    after = blocks(cf.obs)[0, 0]
    assert after[:, COL["dx"]] * R == pytest.approx([40.0, 0, 0, 0, 30.0, -20.0, -30.0, 0], abs=1e-4)
    assert after[:, COL["dlane"]] * (LANES - 1) == pytest.approx([0, 0, 0, 0, -1, -1, -2, 0], abs=1e-6)
    assert after[:, COL["present"]].tolist() == [1, 0, 0, 0, 1, 1, 1, 0]


def test_a_follower_that_overtakes_becomes_the_leader() -> None:
    # Slots in: leader 60 m ahead at 15 m/s (slot 0), follower 2 m behind at 25 m/s (slot 1); ego 15 m/s keeps.
    obs = observe([(500.0, 1, 15.0, 0.0, True), (498.0, 1, 25.0, 0.0, False), (560.0, 1, 15.0, 0.0, False)],
                  order="roles")
    assert blocks(obs)[0, :2, COL["dx"]] * R == pytest.approx([60.0, -2.0], abs=1e-4)
    # The follower accelerates: 25 + 0.9 * 1.1 / 2 = 25.495 m against the ego's 15 m, 8.495 m ahead of it.
    cf = counterfactual_transition(obs, np.array([Primitive.KEEP]), intents(Primitive.KEEP, Primitive.ACCELERATE),
                                   **ROLES)
    assert cf.source_slot[0, 0].tolist() == [1, -1, -1, -1, -1, -1, 0, -1]  # old leader: first rest slot
    assert blocks(cf.obs)[0, 0, 0, COL["dx"]] * R == pytest.approx(8.495, abs=1e-4)
    assert blocks(cf.obs)[0, 0, 6, COL["dx"]] * R == pytest.approx(60.0, abs=1e-4)


def test_roles_are_the_envs_selection_of_the_predicted_vehicles() -> None:
    """On random traffic: the 'roles' prediction holds the same vehicles, with the same
    predicted states, as the 'nearest' one, placed by the env's own slot selection."""
    rng = np.random.default_rng(5)
    n, s = 40, 8
    obs = np.concatenate([observe([(500.0, int(rng.integers(0, LANES)), rng.uniform(0, 20), 0.0, True)]
                                  + [(500.0 + rng.uniform(-110, 110), int(rng.integers(0, LANES)),
                                      rng.uniform(0, 24), rng.uniform(-3, 2), bool(rng.random() < .3))
                                     for _ in range(int(rng.integers(0, 9)))], order="roles") for _ in range(n)])
    actions = rng.integers(0, N_PRIMITIVES, size=n)
    hdv = rng.integers(0, N_PRIMITIVES, size=(n, s, K))
    roles = counterfactual_transition(obs, actions, hdv, **ROLES)
    nearest = counterfactual_transition(obs, actions, hdv, **KW)
    near_blocks, role_blocks = blocks(nearest.obs), blocks(roles.obs)
    dx, dlane = near_blocks[..., COL["dx"]] * R, np.rint(near_blocks[..., COL["dlane"]] * (LANES - 1))
    dist = np.where(near_blocks[..., COL["present"]] > 0.5, F.slot_distance_m(dx, dlane), np.inf)
    pick = F.select_slots(dx, dlane, dist, K, "roles")  # [n, s, K] slots of the nearest prediction
    want = np.where((pick >= 0)[..., None], np.take_along_axis(near_blocks, np.maximum(pick, 0)[..., None], 2), 0.0)
    np.testing.assert_array_equal(role_blocks, want)
    np.testing.assert_array_equal(roles.obs[..., :NE], nearest.obs[..., :NE])
    src_of_pick = np.take_along_axis(nearest.source_slot, np.maximum(pick, 0), axis=2)
    np.testing.assert_array_equal(roles.source_slot, np.where(pick >= 0, src_of_pick, -1))
    assert (roles.source_slot[..., :6] >= 0).sum() > 200 and (roles.source_slot[..., :6] < 0).any()


def test_predicted_dx_matches_sumo_for_the_hdvs_actual_intents() -> None:
    """An MVCM episode of the 3lane preset (seed 0): for every AV that chose keep, each HDV
    neighbour moved by the intent it was then labelled with, and seen again in the next
    observation. Measured: 930 pairs, mean |dx error| 0.038 m (95th percentile 0.23 m, max 0.90 m)
    with the labelled intents, 0.067 m assuming constant speed (every intent 'keep')."""
    env = uamp.make_env("3lane", seed=0)
    kw = transition_kwargs(env.config)
    layout = F.ObservationLayout.for_env(env.config)
    policy = MVCMPolicy(env.config)
    errors: dict[str, list[float]] = {"labelled": [], "constant_speed": []}
    try:
        obs, infos = env.reset(seed=0)
        while env.agents:
            actions = policy.act({a: obs[a] for a in env.agents}, {a: infos[a] for a in env.agents})
            prev_obs, prev_infos = obs, infos
            obs, _, _, _, infos = env.step(actions)
            for agent, action in actions.items():
                if action != Primitive.KEEP or "exit" in infos[agent]:
                    continue
                labels = np.array(infos[agent]["intent_labels"])
                prev_ids, next_ids = prev_infos[agent]["neighbor_ids"], infos[agent]["neighbor_ids"]
                real = layout.blocks(obs[agent])
                for name, joint in (("labelled", np.maximum(labels, 0)), ("constant_speed", np.zeros(K, int))):
                    cf = counterfactual_transition(prev_obs[agent][None], np.array([Primitive.KEEP]),
                                                   joint[None, None], **kw)
                    pred = layout.blocks(cf.obs)[0, 0]
                    for slot, src in enumerate(cf.source_slot[0, 0]):
                        if src >= 0 and labels[src] >= 0 and prev_ids[src] in next_ids:
                            seen = real[next_ids.index(prev_ids[src])]
                            errors[name].append(abs(float(pred[slot, COL["dx"]] - seen[COL["dx"]])) * R)
    finally:
        env.close()
    labelled, constant = np.array(errors["labelled"]), np.array(errors["constant_speed"])
    assert len(labelled) >= 500 and len(constant) >= 500
    assert labelled.mean() < 0.2  # metres, against R = 100 m (measured 0.04)
    assert np.percentile(labelled, 95) < 1.0
    assert labelled.mean() < constant.mean()  # the intents carry information beyond constant speed


def test_f_classifies_a_scripted_cut_in_into_the_ego_as_a_crash() -> None:
    # An HDV one lane to the left, 3 m ahead (front bumpers), both at 15 m/s: cutting in (right)
    # puts its rear 2 m behind the ego's front, an overlap at once; keeping its lane does not.
    obs = observe([(500.0, 1, 15.0, 0.0, True), (503.0, 2, 15.0, 0.0, False)])
    joint = np.array([[[Primitive.RIGHT] + [0] * (K - 1), [Primitive.KEEP] + [0] * (K - 1),
                       [Primitive.LEFT] + [0] * (K - 1), [Primitive.DECELERATE] + [0] * (K - 1)]])
    cf = counterfactual_transition(obs, np.array([Primitive.KEEP]), joint, **KW)
    assert cf.crash.tolist() == [[True, False, False, False]]
    # The same cut-in 30 m ahead is no crash; neither is one behind the ego by more than a length.
    far = observe([(500.0, 1, 15.0, 0.0, True), (530.0, 2, 15.0, 0.0, False), (494.0, 2, 15.0, 0.0, False)])
    both = np.zeros((1, 1, K), dtype=np.int64)
    both[0, 0, :2] = Primitive.RIGHT
    assert not counterfactual_transition(far, np.array([Primitive.KEEP]), both, **KW).crash.any()
    # The ego's own lane change into a vehicle alongside is a crash too, with the HDV keeping.
    assert counterfactual_transition(obs, np.array([Primitive.LEFT]), joint[:, 1:2], **KW).crash.all()


def test_f_sees_a_rear_end_crash_within_its_horizon_and_not_beyond() -> None:
    # Ego at 20 m/s keeping its speed, HDV 12 m ahead at 14 m/s
    # keeping: the gap between the HDV's rear and the ego's front is 12 - 5 = 7 m and closes at
    # 6 m/s, so they touch after 7/6 = 1.17 s: no crash within one second, a crash within two.
    obs = observe([(500.0, 1, 20.0, 0.0, True), (512.0, 1, 14.0, 0.0, False)])
    keep = intents(Primitive.KEEP)
    one = counterfactual_transition(obs, np.array([Primitive.KEEP]), keep, **KW)
    two = counterfactual_transition(obs, np.array([Primitive.KEEP]), keep, **{**KW, "horizon_s": 2.0})
    assert one.crash.tolist() == [[False]] and two.crash.tolist() == [[True]]
    # After 2 s the HDV is 12 + 2 * (14 - 20) = 0 m ahead: the observation is at the horizon's end.
    assert blocks(two.obs)[0, 0, 0, COL["dx"]] * R == pytest.approx(0.0, abs=1e-4)
    # Braking (-3 m/s^2) from 20 m/s: after 2 s (Euler, 0.1 s steps) the ego went
    # 20 * 2 - 3 * 2 * 2.1 / 2 = 33.7 m, the HDV 28 m: the gap shrinks from 7 m to 1.3 m, no crash.
    brake = counterfactual_transition(obs, np.array([Primitive.DECELERATE]), keep, **{**KW, "horizon_s": 2.0})
    assert brake.crash.tolist() == [[False]]
    assert blocks(brake.obs)[0, 0, 0, COL["dx"]] * R == pytest.approx(12.0 + 28.0 - 33.7, abs=1e-4)
    # A crash on the way counts even when f's open-loop vehicles have passed through each other by
    # the end: at 20 m/s against 5 m/s, an HDV 10 m ahead is 10 - 2 * 15 = 20 m behind after 2 s.
    slow = observe([(500.0, 1, 20.0, 0.0, True), (510.0, 1, 5.0, 0.0, False)])
    through = counterfactual_transition(slow, np.array([Primitive.KEEP]), keep, **{**KW, "horizon_s": 2.0})
    assert through.crash.tolist() == [[True]]
    assert blocks(through.obs)[0, 0, 0, COL["dx"]] * R == pytest.approx(-20.0, abs=1e-4)
    with pytest.raises(ValueError, match="horizon_s = 0.0 must be a positive number of seconds"):
        counterfactual_transition(obs, np.array([Primitive.KEEP]), keep, **{**KW, "horizon_s": 0.0})


def test_a_follower_that_keeps_its_lane_never_runs_into_the_ego_in_f() -> None:
    # An HDV 6 m behind in the ego's lane at 20 m/s while the ego brakes from 20 m/s: open loop, the
    # HDV would close 3 * 1 * 1.1 / 2 = 1.65 m and overlap (front 6 - 1.65 = 4.35 m behind the ego's
    # front, less than a length); a real follower brakes, so f calls it no crash.
    obs = observe([(500.0, 1, 20.0, 0.0, True), (494.0, 1, 20.0, 0.0, False)])
    keep = intents(Primitive.KEEP)
    brake = counterfactual_transition(obs, np.array([Primitive.DECELERATE]), keep, **KW)
    assert blocks(brake.obs)[0, 0, 0, COL["dx"]] * R == pytest.approx(-6.0 + 1.65, abs=1e-4)
    assert brake.crash.tolist() == [[False]]
    # The same vehicle one lane to the right, changing into the ego's lane behind it, is a crash,
    # and so is the ego changing into the lane of a vehicle there.
    right = observe([(500.0, 1, 20.0, 0.0, True), (497.0, 0, 20.0, 0.0, False)])
    assert counterfactual_transition(right, np.array([Primitive.KEEP]), intents(Primitive.LEFT), **KW).crash.all()
    assert counterfactual_transition(right, np.array([Primitive.RIGHT]), keep, **KW).crash.all()
