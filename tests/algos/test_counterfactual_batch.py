"""The counterfactual batch against a per-point computation: f of each (ego, joint intent) alone, by
the direct formulation (every vehicle's motion for its own primitive), and the critic on each
point's successor alone. The batch shares a vehicle's motion among the joint intents that hold its
primitive and evaluates f and the critic once per distinct point of a step; neither may change a
number.
"""

from __future__ import annotations

import numpy as np
import pytest

from uamp import primitives as P
from uamp.algos import counterfactual as C
from uamp.algos.ucvl import UCVLContext, counterfactuals, first_equal_point
from uamp.config import build_env_config
from uamp.env import features as F
from uamp.models.intent import hdv_mask
from uamp.scenarios import env_config_for, load_preset
from uamp.uncertainty import deviation_support_batch, sample_joint_intents_batch

K = 8
MODELS = {
    # the paper cells' f: role slots, lateral features, 4-s lane changes that move sideways
    "roles-kinematic": env_config_for("3lane", {}),
    # wave 1's: nearest slots, no lateral features, instantaneous lane changes
    "nearest": build_env_config(None, load_preset("3lane-freeflow")),
}
MODELS["lateral-instant"] = build_env_config(MODELS["roles-kinematic"], {"lane_change_duration_s": 0.0})


def per_point_transition(obs: np.ndarray, ego_action: int, hdv_intents: np.ndarray, *, lanes: int,
                         speed_limit_mps: float, radius_m: float, interval_s: float, accel_mps2: float,
                         decel_mps2: float, hdv_accel_mps2: float, hdv_decel_mps2: float, step_s: float,
                         neighbor_order: str, horizon_s: float | None, lateral: bool,
                         lane_change_speed_mps: float | None, vehicle_length_m: float = C.VEHICLE_LENGTH_M,
                         vehicle_width_m: float = C.VEHICLE_WIDTH_M) -> C.Counterfactual:
    """The reference: f of one ego ``obs [D]`` under one joint intent ``hdv_intents [K]``, each
    vehicle's motion computed for its own primitive, as f was written before it shared the motion
    of a vehicle's primitive among the joint intents that hold it (the code of commit 9b70c6f, on
    N = S = 1). Returns obs [D], source_slot [K], crash (a bool)."""
    layout = F.ObservationLayout.for_obs(obs[None], lanes=lanes, speed_limit_mps=speed_limit_mps,
                                         radius_m=radius_m, lateral=lateral)
    obs = obs[None]
    ego_actions = np.array([ego_action])
    hdv_intents = np.asarray(hdv_intents)[None, None]
    n, k, s = 1, layout.max_neighbors, 1
    top_lane = lanes - 1
    horizon = interval_s if horizon_s is None else float(horizon_s)
    kinematic = lane_change_speed_mps is not None
    _LateralMotion = C._LateralMotion
    ego_motion, clip_rate, euler_distance_m = C.ego_motion, C.clip_rate, C.euler_distance_m
    Primitive = P.Primitive

    # Current states, ego frame (x = 0 at the ego).
    now = layout.decode(obs)
    present, is_av, is_hdv = now.present, now.is_av, now.hdv  # [N, K]
    x_m, lane, v = now.dx_m, now.lane, now.speed_mps

    # Ego (assumption 1).
    ego_dist, ego_v_next, ego_rate = ego_motion(now.ego_speed_mps, ego_actions, speed_limit_mps=speed_limit_mps,
                                                interval_s=horizon, accel_mps2=accel_mps2,
                                                decel_mps2=decel_mps2, step_s=step_s)
    ego_lane_next = np.clip(now.ego_lane + (ego_actions == Primitive.LEFT) - (ego_actions == Primitive.RIGHT),
                            0, top_lane)

    # Neighbours [N, S, K]: HDVs by their sampled intent (2), AVs by their current acceleration (3).
    hdv_rate = np.select([hdv_intents == Primitive.ACCELERATE, hdv_intents == Primitive.DECELERATE],
                         [hdv_accel_mps2, -hdv_decel_mps2], 0.0)
    v3 = np.broadcast_to(v[:, None, :], (n, s, k))
    hdv_rate = clip_rate(v3, hdv_rate, interval_s=horizon, speed_limit_mps=None)
    av_rate = clip_rate(v, now.accel_mps2, interval_s=horizon, speed_limit_mps=speed_limit_mps)[:, None, :]
    rate = np.where(is_av[:, None, :], av_rate, np.where(is_hdv[:, None, :], hdv_rate, 0.0))
    x_next = x_m[:, None, :] + euler_distance_m(v3, rate, interval_s=horizon, step_s=step_s) \
        - ego_dist[:, None, None]
    v_next = v3 + rate * horizon
    shift = np.where(is_hdv[:, None, :], (hdv_intents == Primitive.LEFT).astype(np.int64)
                     - (hdv_intents == Primitive.RIGHT), 0)
    if kinematic:  # assumption 10: lateral motion at the observed speed, or a lane change at lane_change_speed_mps
        lat = _LateralMotion(now.dlat_m, now.vlat_mps, now.blinker, lane, shift, is_hdv,
                             speed_mps=lane_change_speed_mps, top_lane=top_lane)
        lane_next, dlat_next, vlat_next, blinker_next = lat.at(horizon)
    else:
        shift = np.where((lane[:, None, :] + shift < 0) | (lane[:, None, :] + shift > top_lane), 0, shift)  # no lane
        lane_next = lane[:, None, :] + shift

    # Crashes with the ego (assumption 5): the neighbour and the ego share a lane (the ego's, at
    # once) and overlap along the road, checked at every step of the horizon.
    ego_speed = now.ego_speed_mps
    ego_held = (ego_rate == 0.0)  # keep / lane change / a clipped primitive: min(v, limit) held
    ego_v0 = np.where(ego_held, np.minimum(ego_speed, speed_limit_mps), ego_speed)
    n_checks = max(1, int(round(horizon / step_s))) if step_s > 0 else 10
    times = horizon * np.arange(1, n_checks + 1) / n_checks  # [C]
    ego_lane3 = ego_lane_next[:, None, None]
    # A follower behind the ego in its lane, the ego keeping that lane, would brake: it is not hit by
    # the ego, and f's open-loop follower running into a braking ego is f's assumption, not a risk.
    # That holds while it leaves the lane too (SUMO's follower still follows the ego then), and under
    # instantaneous lane changes one that left shares no lane with the ego.
    follower = ((lane == now.ego_lane[:, None]) & (x_m < 0.0) & (ego_lane_next == now.ego_lane)[:, None])[:, None, :]
    crash = np.zeros((n, s), dtype=bool)
    for tau in times:
        if kinematic:  # the bodies overlap sideways: centres closer than a vehicle's width
            lane_tau, dlat_tau, _, _ = lat.at(tau)
            beside = np.abs((lane_tau - ego_lane3) * F.LANE_WIDTH_M + dlat_tau) < vehicle_width_m
        else:
            lane_tau = lane_next  # instantaneous: the new lane over the whole horizon
            beside = lane_tau == ego_lane3
        ego_x = euler_distance_m(ego_v0, ego_rate, interval_s=tau, step_s=step_s)  # [N]
        dx = x_m[:, None, :] + euler_distance_m(v3, rate, interval_s=tau, step_s=step_s) - ego_x[:, None, None]
        crash |= (present[:, None, :] & beside & ~follower
                  & (dx > -vehicle_length_m) & (dx < vehicle_length_m)).any(axis=2)

    # Rebuild the observation (assumptions 6-8).
    dlane_next = lane_next - ego_lane_next[:, None, None]
    dist = F.slot_distance_m(x_next, dlane_next)
    seen = present[:, None, :] & (dist <= radius_m)
    seen_dist = np.where(seen, dist, np.inf)
    source = F.select_slots(x_next, dlane_next, seen_dist, k, neighbor_order)  # [N, S, K]
    filled = source >= 0
    # Empty slots are zeroed by encode, but a zero keeps the sign of what it zeroed: they gather
    # the vehicles in distance order, as wave 1 did, so that 'nearest' is its result bit for bit.
    order = np.where(filled, source, np.argsort(seen_dist, axis=2, kind="stable"))
    take = lambda arr: np.take_along_axis(arr, order, axis=2)  # noqa: E731
    side = {}
    if kinematic:
        side = dict(dlat_m=take(dlat_next), vlat_mps=take(vlat_next), blinker=take(blinker_next))
    elif lateral:  # assumption 10: a lane change is done at the horizon, everything else held
        changing = shift != 0
        held = lambda arr: np.where(changing, 0, arr[:, None, :])  # noqa: E731
        side = dict(dlat_m=take(held(now.dlat_m)), vlat_mps=take(held(now.vlat_mps)),
                    blinker=take(held(now.blinker)))
    out = layout.encode(
        ego_speed_mps=ego_v_next[:, None], ego_accel_mps2=ego_rate[:, None], ego_lane=ego_lane_next[:, None],
        density=now.density[:, None], present=filled, dx_m=take(x_next), dlane=take(dlane_next),
        dspeed_mps=take(v_next) - ego_v_next[:, None, None], daccel_mps2=take(rate) - ego_rate[:, None, None],
        lane=take(lane_next), is_av=take(np.broadcast_to(is_av[:, None, :], (n, s, k))), **side)
    return C.Counterfactual(out[0, 0], source[0, 0], bool(crash[0, 0]))


def road(rng: np.random.Generator, config, n_egos: int = 6, n_vehicles: int = 40,
         length_m: float = 200.0) -> np.ndarray:
    """Observations of ``n_egos`` AVs on a random road of ``config``'s geometry: dense (40 vehicles
    on 200 m), so that neighbours sit within a car length of the egos and some joint intents
    crash; vehicles part-way through lane changes when the observations carry lateral features."""
    sc = config.scenario
    x = np.sort(rng.uniform(0, length_m, n_vehicles))
    lane = rng.integers(0, sc.lanes, n_vehicles)
    speed = rng.uniform(0.3, 1.0, n_vehicles) * sc.speed_limit_mps
    accel = rng.uniform(-2.0, 2.0, n_vehicles)
    is_av = rng.random(n_vehicles) < 0.2
    egos = rng.choice(n_vehicles, n_egos, replace=False)
    is_av[egos] = True
    side = {}
    if config.lateral_obs:
        vlat = rng.choice([0.0, 0.8, -0.8], n_vehicles) * ~is_av
        side = dict(lat_m=np.where(vlat != 0, rng.uniform(-1.5, 1.5, n_vehicles), 0.0), lat_speed_mps=vlat,
                    blinker=np.sign(vlat).astype(np.int64))
    nb = F.neighborhood(x, lane, speed, egos, radius_m=config.perception_radius_m, k=K, lanes=sc.lanes,
                        neighbor_order=config.neighbor_order)
    return F.observations(x, lane, speed, accel, is_av, egos, nb.rows, nb.density, lanes=sc.lanes,
                          speed_limit_mps=sc.speed_limit_mps, radius_m=config.perception_radius_m, **side)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_the_batched_transition_is_f_of_each_point_alone(model):
    config = MODELS[model]
    kw = C.transition_kwargs(config)
    rng = np.random.default_rng(11)
    # a normal road, and a jam of overlapping vehicles where even the farthest slots can be hit
    obs = np.concatenate([road(rng, config), road(rng, config, n_egos=4, n_vehicles=30, length_m=40.0)])
    n = len(obs)
    actions = rng.integers(0, P.N_PRIMITIVES, n)
    joint = rng.integers(0, P.N_PRIMITIVES, (n, 12, K))
    joint[:, 6:] = joint[:, :6]  # repeated points
    junk = ~hdv_mask(obs, config.lateral_obs)[:, None, :] & (rng.random(joint.shape) < 0.5)
    joint = np.where(junk, -7, joint)  # f ignores the intents of slots without an HDV
    cf = C.counterfactual_transition(obs, actions, joint, **kw)
    for i in range(n):
        for s in range(joint.shape[1]):
            want = per_point_transition(obs[i], int(actions[i]), joint[i, s], **kw)
            np.testing.assert_array_equal(cf.obs[i, s], want.obs)
            np.testing.assert_array_equal(cf.source_slot[i, s], want.source_slot)
            assert cf.crash[i, s] == want.crash, (i, s)
    assert cf.crash.any() and not cf.crash.all()  # the road makes both kinds of successor
    assert hdv_mask(obs, config.lateral_obs).sum() >= 3 * n
    # any pairs, in any order: the rows of the same points
    order = rng.permutation(n * joint.shape[1])[:30]
    pairs = C.counterfactual_pairs(obs, actions, order // joint.shape[1], joint.reshape(-1, K)[order], **kw)
    np.testing.assert_array_equal(pairs.obs, cf.obs.reshape(n * joint.shape[1], -1)[order])
    np.testing.assert_array_equal(pairs.crash, cf.crash.reshape(-1)[order])


def test_first_equal_point_finds_each_points_first_copy():
    joint = np.array([[[0, 1], [2, 0], [0, 1], [2, 0], [0, 1]],
                      [[0, 1], [0, 0], [0, 0], [3, 3], [0, 1]]])
    assert first_equal_point(joint).tolist() == [[0, 1, 0, 1, 0], [5, 6, 6, 8, 5]]


@pytest.mark.parametrize("model", ["roles-kinematic", "nearest"])
def test_the_counterfactual_batch_is_the_critic_on_each_points_successor(model):
    """counterfactuals against each (step, support point) alone: its successor by the reference f,
    with the intents the vehicle now in each slot had and the progress moved on, then the critic,
    or the crash value where the ego crashed."""
    config = MODELS[model]
    rng = np.random.default_rng(5)
    obs = road(rng, config)
    n = len(obs)
    mask = hdv_mask(obs, config.lateral_obs)
    probs = rng.dirichlet(np.full(5, 0.3), size=(n, K)) * mask[..., None]
    probs[0, mask[0]] = np.eye(5)[0]  # a confident step: its samples all repeat the mode
    actions = rng.integers(0, P.N_PRIMITIVES, n)
    progress = rng.uniform(0.0, 1.0, n).astype(np.float32)
    aug = np.concatenate([obs, probs.reshape(n, -1).astype(np.float32), progress[:, None]], axis=1)
    weights = rng.normal(size=aug.shape[1])

    def critic(x: np.ndarray) -> np.ndarray:  # a nonlinear function of every input, row by row
        return np.tanh(x.astype(np.float64) * weights).sum(axis=1) * 7.0

    ctx = UCVLContext.for_env(config, samples=6, alpha_per_m=0.05, append_intents=True)
    cf = counterfactuals(critic, aug, actions, probs.astype(np.float32), ctx, np.random.default_rng(3))
    # the support, drawn independently: the same rng, the mode and its single deviations first
    p = np.where(mask[..., None], probs.astype(np.float32).astype(np.float64), 0.0)
    p = np.where(mask[..., None], p / np.where(p.sum(-1, keepdims=True) > 0, p.sum(-1, keepdims=True), 1.0), 0.0)
    joint = np.concatenate([deviation_support_batch(p, mask),
                            sample_joint_intents_batch(p, mask, 6, np.random.default_rng(3))], axis=1)
    np.testing.assert_array_equal(cf.joint, joint)
    kw = ctx.transition
    tk = C.transition_kwargs(config)
    speed = F.ObservationLayout.for_env(config).decode(obs).ego_speed_mps
    for i in range(n):
        dist, _, _ = C.ego_motion(speed[i:i + 1], actions[i:i + 1], speed_limit_mps=tk["speed_limit_mps"],
                                  interval_s=tk["interval_s"], accel_mps2=tk["accel_mps2"],
                                  decel_mps2=tk["decel_mps2"], step_s=tk["step_s"])
        moved = np.float32(min(progress[i] + dist[0] / config.scenario.length_m, 1.0))
        for s in range(joint.shape[1]):
            nxt = per_point_transition(obs[i], int(actions[i]), joint[i, s], **kw)
            carried = np.where((nxt.source_slot >= 0)[:, None], p[i][np.maximum(nxt.source_slot, 0)], 0.0)
            x = np.concatenate([nxt.obs, carried.astype(np.float32).reshape(-1), [moved]])
            want = ctx.crash_value if nxt.crash else critic(x[None])[0]
            assert cf.crash[i, s] == nxt.crash
            assert cf.cf_values[i, s] == pytest.approx(want, rel=1e-12, abs=1e-12), (i, s)
    assert cf.crash.any() and (cf.cf_values != ctx.crash_value).any()
    assert len(np.unique(joint[0], axis=0)) == 1 + 4 * mask[0].sum()  # the confident step's repeats
