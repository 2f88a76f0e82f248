"""The transition model f of the uncertainty-calibrated TD target (paper eq. 14):
counterfactual next observations õ(t+1) = f(o_t, a_auto, a_hdv) for each sampled
joint HDV intent (docs/design.md, 'Counterfactual transition model'; the paper
does not give f).

f is a constant-acceleration kinematic prediction over one decision interval,
made in the ego frame from the observation alone, decoded and re-encoded by
the env's codec (:class:`uamp.env.features.ObservationLayout`). It returns the *physical* observation; the intent
part of the augmented observation ô(t+1) (paper eq. 9) is whatever the
predictor makes of õ(t+1), and :class:`Counterfactual.source_slot` tells the
caller which input neighbour ended up in which slot.

Assumptions (this is the model the paper left open):

1. **Ego.** It moves by its primitive exactly as :class:`uamp.env.HighwayEnv`
   applies it: ``keep`` holds min(v, v_lim); ``accelerate`` / ``decelerate``
   change the speed at ``accel_mps2`` / ``decel_mps2``, the rate clipped so the
   speed ends the interval within [0, v_lim]; ``left`` = lane + 1 and ``right``
   = lane - 1, instantaneous, at constant speed, a no-op with no lane to go to.
   Its next acceleration feature is the rate applied (0 for keep and lane changes).
2. **HDV neighbours** follow their sampled primitive for the whole interval:
   ``keep`` constant speed; ``accelerate`` +``hdv_accel_mps2``; ``decelerate``
   -``hdv_decel_mps2``, clipped so the speed ends at >= 0 (no reversing);
   ``left`` / ``right`` change lane by one, clipped to the road (a right on
   lane 0 stays), at constant speed, instantaneous or moving sideways as in SUMO
   when lane changes take time (assumption 10). There is no upper speed
   clip: SUMO's HDVs drive at up to their ``speedFactor`` times the limit. Their
   next acceleration feature is the rate applied. The rates are the *mean*
   accelerations of HDV intervals labelled accelerate / decelerate (about
   0.9 and -1.2 m/s^2, :data:`HDV_ACCEL_MPS2`), not the EIDM maxima (2.6 / 4.5):
   a label only says the mean exceeded ``intent_threshold_mps2``.
3. **AV neighbours** keep their current acceleration (from the observation),
   clipped like the ego's to end within [0, v_lim], and their lane: another
   AV's action is not known to the ego (its slot's intent is ignored).
4. **Positions** follow SUMO's default Euler update (each step moves by the
   new speed), so a constant rate ``a`` over ``T`` moves ``v T + a T (T + dt) / 2``
   with ``dt = step_s``; ``step_s = 0`` gives exact continuous kinematics.
   Use :func:`transition_kwargs` to take every constant from an ``EnvConfig``.
5. **No interaction, but crashes with the ego are seen.** Vehicles move
   independently over the horizon: nobody reacts to anybody (a vehicle may
   overtake its leader through it, a lane change is never refused for safety).
   This is the "open-loop intent" reading of eq. 14. But a successor in which
   the ego and a neighbour overlap is a crash (:attr:`Counterfactual.crash`):
   at any SUMO step of the horizon (every ``step_s``; 10 points for
   ``step_s = 0``) the two are in the same lane (under lane changes that take
   time: their bodies overlap sideways, assumption 10) with ``-L < dx < L``
   (``dx`` between front bumpers, ``L`` = ``vehicle_length_m``, SUMO's 5 m
   passenger default), the overlap SUMO itself counts with
   ``--collision.mingap-factor 0``. A cut-in right in front of the ego, or a
   lane change into a vehicle alongside, is therefore a crash, not an ordinary
   state. Two overlaps are not crashes: a follower that was behind the ego in
   its lane, the ego keeping it, even while the follower leaves that lane (it
   would brake; that f's open-loop follower runs into a braking ego is this
   model's assumption, not a risk of braking), and crashes
   between two neighbours (not the ego's).
9. **Horizon.** Everyone holds their primitive (the ego its own, HDVs their
   sampled intents, AVs their acceleration) for ``horizon_s`` (default: one
   decision interval), rates clipped so speeds end the horizon within their
   bounds, and õ is the observation at its end. A longer horizon lets a
   deviation show (over 1 s a lane change moves an HDV sideways but along the
   road by under a metre more than keeping would), at the price of treating
   õ(t + horizon) as the successor of a one-interval step.
6. **Observation rebuilt.** dx, dlane, dspeed, daccel, the neighbour lane and
   the ego features are recomputed from the predicted states. A neighbour
   whose new Euclidean distance (:func:`uamp.env.features.slot_distance_m`:
   lateral = lane difference x 3.2 m) exceeds the perception radius becomes
   padding; the remaining ones are given slots again by the env's own
   selection (:func:`uamp.env.features.select_slots`, ``neighbor_order``), from
   the predicted positions and the ego's predicted lane: under ``'nearest'``
   re-sorted by the new distance, padded at the end; under ``'roles'`` the
   role slots rebuilt (the vehicle ahead in the ego's new lane becomes its
   leader, and so on), then the rest nearest-first. Ties keep the old slot
   order. The critic therefore sees a counterfactual observation in the layout
   it was trained on. Under ``'roles'`` a vehicle can also drop out (more
   vehicles than rest slots once a role is empty), as it would in the env.
7. **Nothing is invented.** Vehicles outside the observation (beyond the radius
   or crowded out of the slots) stay unknown, so no vehicle enters, and a role
   no observed vehicle takes stays empty; leaving the road at its end cannot
   be seen from the observation either.
8. **Local density** (ego feature 3) is kept: it counts vehicles the
   observation does not hold.
10. **Lateral features and lane changes that take time** (``lateral``,
   :data:`uamp.env.features.LATERAL_FEATURES`). With ``lane_change_speed_mps`` None (SUMO's
   instantaneous lane changes, ``lane_change_duration_s = 0``) a neighbour whose sampled intent
   changes lane ends the horizon on its new lane's centre line, with no lateral speed and its
   blinker off; every other neighbour keeps its offset, lateral speed and blinker, and the crash
   check reads lanes. With a speed (lane width / ``ScenarioConfig.lane_change_duration_s``, the
   0.8 m/s of a 4 s change, :func:`transition_kwargs`), an HDV's lateral motion is kinematic, as
   SUMO drives it: every HDV moves sideways at its observed lateral speed; a sampled ``left`` /
   ``right`` continues a lane change already under way that way, or starts one at that speed
   (blinker on) from the offset it has; the lane index switches when the offset crosses half a
   lane (1.6 m), and a lane change ends on the new lane's centre line (lateral speed 0, blinker
   off). The crash check of assumption 5 then asks what SUMO asks of a continuous lane change:
   that the two bodies overlap along the road, as before, and sideways, their centres closer than
   a vehicle's width (``vehicle_width_m``, 1.8 m). Measured on SUMO 1.28 (a vehicle forced into
   the lane beside another at 0.8 m/s): the collision is reported at an offset of 1.44 m, the
   first 0.1 s step past 3.2 - 1.8 = 1.4 m; not when the manoeuvre starts, nor when its body
   crosses the marking (0.7 m), and a vehicle driving past a body that sticks 0.4 m into its
   lane does not collide with it. So a deviation only reaches the ego within the horizon if it is
   close enough sideways: from its lane's centre, 0.8 m/s takes 1.75 s to touch a vehicle on the
   centre of the next lane. A sampled change the other way reverses a change under way: in its
   first half back to the vehicle's own centre line, in its second half back to the lane it came
   from. A sampled change towards no lane (beyond the road's edge) is no change.
   AV neighbours do not move sideways (lateral speed 0; they keep their observed offset and
   blinker): an AV's lane change ends within its decision (0.8 s, docs/design.md 'Lane changes
   that show'), so at an observation it is on its centre line. The ego, as in assumption 1,
   is on its new lane's centre line from the start.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from uamp.config import EnvConfig
from uamp.env import features as F
from uamp.primitives import N_PRIMITIVES, Primitive

HDV_ACCEL_MPS2 = 0.9
"""default HDV rate under 'accelerate' [m/s^2]: mean speed change per 1 s interval of the
HDV intervals labelled accelerate (0.89, 771 intervals; 3lane preset, seeds 1-5, MVCM AVs)"""
HDV_DECEL_MPS2 = 1.2
"""default HDV rate under 'decelerate' [m/s^2]: the same for intervals labelled decelerate
(-1.23, 576 intervals, same runs)"""


class Counterfactual(NamedTuple):
    """Predicted next observations for each sampled joint intent (``[N, S, ...]``; ``[U, ...]`` for
    the pairs of :func:`counterfactual_pairs`)."""

    obs: np.ndarray
    """[N, S, D] float32, in the env's layout"""
    source_slot: np.ndarray
    """[N, S, K] int64: neighbour slot in the input observation of the vehicle now in each slot, -1 = padding"""
    crash: np.ndarray
    """[N, S] bool: the ego overlaps a neighbour at some step of the horizon (assumption 5)"""


LANE_CHANGE_MODEL = 2
"""version of f's model of lane changes that take time (assumption 10), in the grid key of every cell
whose counterfactuals use it, so that a cell computed with another model is not passed off as this
one's: 1 (no key entry) held the lateral features and changed lanes at once; 2 moves vehicles
sideways and asks for the bodies' overlap"""

VEHICLE_LENGTH_M = 5.0
"""length of every vehicle [m]: SUMO's passenger default, which no vType of the scenarios changes"""
VEHICLE_WIDTH_M = 1.8
"""width of every vehicle [m]: SUMO's passenger default, likewise"""


def transition_kwargs(config: EnvConfig, *, hdv_accel_mps2: float = HDV_ACCEL_MPS2,
                      hdv_decel_mps2: float = HDV_DECEL_MPS2, horizon_s: float | None = None) -> dict[str, Any]:
    """The keyword arguments of :func:`counterfactual_transition` for an env config
    (``horizon_s``: None = one decision interval)."""
    duration = config.scenario.lane_change_duration_s
    # role_gaps only when on: the keywords of a config without role gap features stay as they were
    roles = dict(role_gaps=True) if config.role_gap_features else {}
    return dict(lanes=config.scenario.lanes, speed_limit_mps=config.scenario.speed_limit_mps,
                radius_m=config.perception_radius_m, interval_s=config.decision_interval_s,
                accel_mps2=config.accel_mps2, decel_mps2=config.decel_mps2,
                hdv_accel_mps2=hdv_accel_mps2, hdv_decel_mps2=hdv_decel_mps2,
                step_s=config.step_length_s, neighbor_order=config.neighbor_order, horizon_s=horizon_s,
                lateral=config.lateral_obs,
                lane_change_speed_mps=F.LANE_WIDTH_M / duration if config.lateral_obs and duration > 0 else None,
                **roles)


def euler_distance_m(speed_mps: np.ndarray, rate_mps2: np.ndarray, *, interval_s: float,
                     step_s: float) -> np.ndarray:
    """Distance [m] over ``interval_s`` at a constant rate, SUMO's Euler update (assumption 4)."""
    return speed_mps * interval_s + rate_mps2 * interval_s * (interval_s + step_s) / 2.0


def clip_rate(speed_mps: np.ndarray, rate_mps2: np.ndarray, *, interval_s: float,
              speed_limit_mps: float | None) -> np.ndarray:
    """The rate clipped so the speed ends the interval in [0, limit] (no upper bound for ``None``)."""
    rate = np.maximum(rate_mps2, -np.maximum(speed_mps, 0.0) / interval_s)
    if speed_limit_mps is not None:
        rate = np.minimum(rate, np.maximum(speed_limit_mps - speed_mps, 0.0) / interval_s)
    return rate


def ego_motion(speed_mps: np.ndarray, actions: np.ndarray, *, speed_limit_mps: float, interval_s: float,
               accel_mps2: float, decel_mps2: float, step_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance [m], end speed [m/s] and rate [m/s^2] of each ego under its primitive,
    as the env applies it (vectorised :func:`uamp.algos.rule_based.primitive_motion`)."""
    accelerating = (actions == Primitive.ACCELERATE) & (speed_mps < speed_limit_mps)
    braking = (actions == Primitive.DECELERATE) & (speed_mps > 0.0)
    rate = np.where(accelerating, np.minimum(accel_mps2, (speed_limit_mps - speed_mps) / interval_s), 0.0)
    rate = np.where(braking, -np.minimum(decel_mps2, speed_mps / interval_s), rate)
    held = np.minimum(speed_mps, speed_limit_mps)  # keep (and a clipped primitive) holds min(v, limit)
    moving = accelerating | braking
    distance = np.where(moving, euler_distance_m(speed_mps, rate, interval_s=interval_s, step_s=step_s),
                        held * interval_s)
    end_speed = np.where(moving, speed_mps + rate * interval_s, held)
    return distance, end_speed, rate


def counterfactual_transition(obs: np.ndarray, ego_actions: np.ndarray, hdv_intents: np.ndarray, *, lanes: int,
                              speed_limit_mps: float, radius_m: float, interval_s: float, accel_mps2: float,
                              decel_mps2: float, hdv_accel_mps2: float, hdv_decel_mps2: float,
                              step_s: float = 0.0,
                              neighbor_order: str = EnvConfig.neighbor_order, horizon_s: float | None = None,
                              vehicle_length_m: float = VEHICLE_LENGTH_M, lateral: bool = False,
                              lane_change_speed_mps: float | None = None,
                              vehicle_width_m: float = VEHICLE_WIDTH_M, role_gaps: bool = False) -> Counterfactual:
    """Next observations [N, S, D], where each neighbour went and whether the ego crashed, for
    each of the S joint intents ``hdv_intents`` [N, S, K] (primitive per neighbour slot; ignored
    for padding and AV slots) and the egos' primitives ``ego_actions`` [N]; ``neighbor_order`` is
    the env's (``EnvConfig.neighbor_order``), the slots of ``obs`` and of the result; ``horizon_s``
    (None: ``interval_s``) how far f looks ahead; ``lateral``: the observations' blocks carry the
    lateral features (``EnvConfig.lateral_obs``); ``lane_change_speed_mps``: HDVs change lanes at
    this lateral speed [m/s] (None: instantaneously; needs ``lateral``); ``role_gaps``: the
    observations end with the role gap features (``EnvConfig.role_gap_features``), which the
    result's get from its rebuilt role slots. Module docstring.
    Every (ego, joint intent) pair of :func:`counterfactual_pairs`."""
    hdv_intents = np.asarray(hdv_intents)
    n = len(obs)
    k = F.ObservationLayout.for_obs(obs, lanes=lanes, speed_limit_mps=speed_limit_mps, radius_m=radius_m,
                                    lateral=lateral, role_gaps=role_gaps).max_neighbors
    if hdv_intents.ndim != 3 or hdv_intents.shape[0] != n or hdv_intents.shape[2] != k \
            or not np.issubdtype(hdv_intents.dtype, np.integer):
        raise ValueError(f"hdv_intents has shape {hdv_intents.shape} and dtype {hdv_intents.dtype}: "
                         f"expected integers of shape ({n}, S, {k})")
    s = hdv_intents.shape[1]
    cf = counterfactual_pairs(obs, ego_actions, np.repeat(np.arange(n), s), hdv_intents.reshape(n * s, k),
                              lanes=lanes, speed_limit_mps=speed_limit_mps, radius_m=radius_m, interval_s=interval_s,
                              accel_mps2=accel_mps2, decel_mps2=decel_mps2, hdv_accel_mps2=hdv_accel_mps2,
                              hdv_decel_mps2=hdv_decel_mps2, step_s=step_s, neighbor_order=neighbor_order,
                              horizon_s=horizon_s, vehicle_length_m=vehicle_length_m, lateral=lateral,
                              lane_change_speed_mps=lane_change_speed_mps, vehicle_width_m=vehicle_width_m,
                              role_gaps=role_gaps)
    return Counterfactual(cf.obs.reshape(n, s, -1), cf.source_slot.reshape(n, s, k), cf.crash.reshape(n, s))


def counterfactual_pairs(obs: np.ndarray, ego_actions: np.ndarray, ego_index: np.ndarray, hdv_intents: np.ndarray,
                         *, lanes: int, speed_limit_mps: float, radius_m: float, interval_s: float,
                         accel_mps2: float, decel_mps2: float, hdv_accel_mps2: float, hdv_decel_mps2: float,
                         step_s: float = 0.0, neighbor_order: str = EnvConfig.neighbor_order,
                         horizon_s: float | None = None, vehicle_length_m: float = VEHICLE_LENGTH_M,
                         lateral: bool = False, lane_change_speed_mps: float | None = None,
                         vehicle_width_m: float = VEHICLE_WIDTH_M, role_gaps: bool = False) -> Counterfactual:
    """:func:`counterfactual_transition` of ``U`` (ego, joint intent) pairs: ego ``ego_index [U]`` (a row of
    ``obs [N, D]`` and ``ego_actions [N]``) under joint intent ``hdv_intents [U, K]``. Returns the
    :class:`Counterfactual` of each pair: ``obs [U, D]``, ``source_slot [U, K]``, ``crash [U]``.

    Vehicles move independently (assumption 5): a neighbour's motion, and whether it hits the
    ego, depend on its own primitive alone. So both are computed once per ego, slot and primitive
    (``[N, A, K]``, A = 5, whatever the number of joint intents) and each pair gathers its
    vehicles' rows; only the slots and the encoding (assumption 6) need the whole joint intent.
    Each number is computed by the same operations on the same values as for one pair alone.
    """
    layout = F.ObservationLayout.for_obs(obs, lanes=lanes, speed_limit_mps=speed_limit_mps, radius_m=radius_m,
                                         lateral=lateral, role_gaps=role_gaps)
    ego_actions = np.asarray(ego_actions)
    ego_index = np.asarray(ego_index)
    hdv_intents = np.asarray(hdv_intents)
    n, k = len(obs), layout.max_neighbors
    if ego_actions.shape != (n,) or not np.issubdtype(ego_actions.dtype, np.integer):
        raise ValueError(f"ego_actions has shape {ego_actions.shape} and dtype {ego_actions.dtype}: "
                         f"expected integers of shape ({n},)")
    if ((ego_actions < 0) | (ego_actions >= N_PRIMITIVES)).any():
        raise ValueError(f"ego_actions must be primitives 0..{N_PRIMITIVES - 1}, got {np.unique(ego_actions)}")
    u = len(ego_index)
    if ego_index.ndim != 1 or not np.issubdtype(ego_index.dtype, np.integer) \
            or (u and (ego_index.min() < 0 or ego_index.max() >= n)):
        raise ValueError(f"ego_index must be integer rows 0..{n - 1} of obs, [U]; got shape {ego_index.shape}")
    if hdv_intents.shape != (u, k) or not np.issubdtype(hdv_intents.dtype, np.integer):
        raise ValueError(f"hdv_intents has shape {hdv_intents.shape} and dtype {hdv_intents.dtype}: "
                         f"expected integers of shape ({u}, {k})")
    top_lane = lanes - 1
    horizon = interval_s if horizon_s is None else float(horizon_s)
    if not (np.isfinite(horizon) and horizon > 0.0):
        raise ValueError(f"horizon_s = {horizon_s!r} must be a positive number of seconds (or None: one interval)")
    kinematic = lane_change_speed_mps is not None
    if kinematic and not (lateral and np.isfinite(lane_change_speed_mps) and lane_change_speed_mps > 0.0):
        raise ValueError(f"lane_change_speed_mps = {lane_change_speed_mps!r} must be a positive speed [m/s] "
                         "of observations with lateral features (lateral=True), or None: instantaneous lane changes")

    # Current states, ego frame (x = 0 at the ego).
    now = layout.decode(obs)
    present, is_av, is_hdv = now.present, now.is_av, now.hdv  # [N, K]
    x_m, lane, v = now.dx_m, now.lane, now.speed_mps
    bad = is_hdv[ego_index] & ((hdv_intents < 0) | (hdv_intents >= N_PRIMITIVES))
    if bad.any():
        raise ValueError(f"hdv_intents of present HDV slots must be primitives 0..{N_PRIMITIVES - 1}, "
                         f"got {np.unique(hdv_intents[bad])}")

    # Ego (assumption 1).
    ego_dist, ego_v_next, ego_rate = ego_motion(now.ego_speed_mps, ego_actions, speed_limit_mps=speed_limit_mps,
                                                interval_s=horizon, accel_mps2=accel_mps2,
                                                decel_mps2=decel_mps2, step_s=step_s)
    ego_lane_next = np.clip(now.ego_lane + (ego_actions == Primitive.LEFT) - (ego_actions == Primitive.RIGHT),
                            0, top_lane)

    # Neighbours [N, A, K], row a of each ego: every HDV under primitive a (2), AVs by their current
    # acceleration (3), whatever a.
    primitive = np.broadcast_to(np.arange(N_PRIMITIVES)[None, :, None], (n, N_PRIMITIVES, k))
    a_n = N_PRIMITIVES
    hdv_rate = np.select([primitive == Primitive.ACCELERATE, primitive == Primitive.DECELERATE],
                         [hdv_accel_mps2, -hdv_decel_mps2], 0.0)
    v3 = np.broadcast_to(v[:, None, :], (n, a_n, k))
    hdv_rate = clip_rate(v3, hdv_rate, interval_s=horizon, speed_limit_mps=None)
    av_rate = clip_rate(v, now.accel_mps2, interval_s=horizon, speed_limit_mps=speed_limit_mps)[:, None, :]
    rate = np.where(is_av[:, None, :], av_rate, np.where(is_hdv[:, None, :], hdv_rate, 0.0))
    x_next = x_m[:, None, :] + euler_distance_m(v3, rate, interval_s=horizon, step_s=step_s) \
        - ego_dist[:, None, None]
    v_next = v3 + rate * horizon
    shift = np.where(is_hdv[:, None, :], (primitive == Primitive.LEFT).astype(np.int64)
                     - (primitive == Primitive.RIGHT), 0)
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
    hits = np.zeros((n, a_n, k), dtype=bool)  # the vehicle under that primitive overlaps the ego at some step
    for tau in times:
        if kinematic:  # the bodies overlap sideways: centres closer than a vehicle's width
            lane_tau, dlat_tau, _, _ = lat.at(tau)
            beside = np.abs((lane_tau - ego_lane3) * F.LANE_WIDTH_M + dlat_tau) < vehicle_width_m
        else:
            lane_tau = lane_next  # instantaneous: the new lane over the whole horizon
            beside = lane_tau == ego_lane3
        ego_x = euler_distance_m(ego_v0, ego_rate, interval_s=tau, step_s=step_s)  # [N]
        dx = x_m[:, None, :] + euler_distance_m(v3, rate, interval_s=tau, step_s=step_s) - ego_x[:, None, None]
        hits |= (present[:, None, :] & beside & ~follower & (dx > -vehicle_length_m) & (dx < vehicle_length_m))

    # Each pair's vehicles [U, K]: their ego's row of the primitive each one takes (any row, the
    # first, for slots without an HDV, whose rows are all alike).
    pick = (ego_index[:, None], np.where(is_hdv[ego_index], hdv_intents, 0), np.arange(k)[None, :])
    crash = hits[pick].any(axis=1)

    # Rebuild the observation (assumptions 6-8).
    ego_lane_u = ego_lane_next[ego_index]
    x_u, lane_u = x_next[pick], lane_next[pick]
    dlane_next = lane_u - ego_lane_u[:, None]
    dist = F.slot_distance_m(x_u, dlane_next)
    seen = present[ego_index] & (dist <= radius_m)
    seen_dist = np.where(seen, dist, np.inf)
    source = F.select_slots(x_u, dlane_next, seen_dist, k, neighbor_order)  # [U, K]
    filled = source >= 0
    # Empty slots are zeroed by encode, but a zero keeps the sign of what it zeroed: they gather
    # the vehicles in distance order, as wave 1 did, so that 'nearest' is its result bit for bit.
    order = np.where(filled, source, np.argsort(seen_dist, axis=1, kind="stable"))
    flat_order = (order + k * np.arange(len(order))[:, None]).reshape(-1)  # one flat gather per field
    take = lambda arr: np.take(np.ascontiguousarray(arr).reshape(-1), flat_order).reshape(order.shape)  # noqa: E731
    side = {}
    if kinematic:
        side = dict(dlat_m=take(dlat_next[pick]), vlat_mps=take(vlat_next[pick]), blinker=take(blinker_next[pick]))
    elif lateral:  # assumption 10: a lane change is done at the horizon, everything else held
        changing = shift[pick] != 0
        held = lambda arr: np.where(changing, 0, arr[ego_index])  # noqa: E731
        side = dict(dlat_m=take(held(now.dlat_m)), vlat_mps=take(held(now.vlat_mps)),
                    blinker=take(held(now.blinker)))
    ego_v_u, ego_rate_u = ego_v_next[ego_index], ego_rate[ego_index]
    out = layout.encode(
        ego_speed_mps=ego_v_u, ego_accel_mps2=ego_rate_u, ego_lane=ego_lane_u, density=now.density[ego_index],
        present=filled, dx_m=take(x_u), dlane=take(dlane_next), dspeed_mps=take(v_next[pick]) - ego_v_u[:, None],
        daccel_mps2=take(rate[pick]) - ego_rate_u[:, None], lane=take(lane_u), is_av=take(is_av[ego_index]), **side)
    return Counterfactual(out, source, crash)


class _LateralMotion:
    """Kinematic lateral motion of the neighbours over the horizon (assumption 10): offsets
    [N, K] from the lane centre, lateral speeds and blinkers now, lanes now, and the sampled lane
    change [N, S, K] (+1 left, -1 right, 0 none)."""

    def __init__(self, dlat_m: np.ndarray, vlat_mps: np.ndarray, blinker: np.ndarray, lane: np.ndarray,
                 shift: np.ndarray, is_hdv: np.ndarray, *, speed_mps: float, top_lane: int) -> None:
        dlat, vlat = dlat_m[:, None, :], vlat_mps[:, None, :]
        hdv = is_hdv[:, None, :]
        # A sampled change continues one under way that way (at its speed) or starts one now; against
        # one under way it reverses it (first half: back to its own centre; second half: back to the
        # lane it came from). It is no change when it heads for a lane beyond the road's edge.
        beyond = (lane[:, None, :] + shift < 0) | (lane[:, None, :] + shift > top_lane)
        changing = hdv & (shift != 0) & ~((shift * dlat >= 0.0) & beyond)
        self.vlat = np.where(changing, shift * np.maximum(shift * vlat, speed_mps), np.where(hdv, vlat, 0.0))
        self.blinker = np.where(changing, shift, np.broadcast_to(blinker[:, None, :], shift.shape))
        # Where the manoeuvre ends, as an offset from the current lane's centre: the next lane's
        # centre while it is in its first half (moving away from its centre line, or starting),
        # its own centre in the second half, after the switch (moving back towards it).
        heading = np.sign(self.vlat)
        first_half = heading * dlat >= 0.0
        target = np.where(first_half, heading * F.LANE_WIDTH_M, 0.0)
        # No lane beyond the road's edge: a motion towards it stops on the centre line.
        edge = ((heading > 0) & (lane[:, None, :] >= top_lane)) | ((heading < 0) & (lane[:, None, :] <= 0))
        target = np.where(first_half & edge, 0.0, target)
        self.dlat0, self.lane0, self.target = np.broadcast_to(dlat, shift.shape), lane[:, None, :], target
        moving = self.vlat != 0.0
        self.end_s = np.where(moving, (target - self.dlat0) / np.where(moving, self.vlat, 1.0), np.inf)
        self.end_s = np.maximum(self.end_s, 0.0)

    def at(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Lane, offset from that lane's centre [m], lateral speed [m/s] and blinker [N, S, K] at ``tau``."""
        done = tau >= self.end_s
        y = np.where(done, np.where(np.isfinite(self.end_s), self.target, self.dlat0),
                     self.dlat0 + self.vlat * tau)  # offset from the current lane's centre
        half = F.LANE_WIDTH_M / 2.0
        step = (y > half).astype(np.int64) - (y < -half)  # the lane index switches halfway
        lane = self.lane0 + step
        dlat = y - step * F.LANE_WIDTH_M
        finished = done & np.isfinite(self.end_s)
        return lane, dlat, np.where(done, 0.0, self.vlat), np.where(finished, 0, self.blinker)


def counterfactual_next_obs(obs: np.ndarray, ego_actions: np.ndarray, hdv_intents: np.ndarray,
                            **model: Any) -> np.ndarray:
    """õ(t+1) = f(o_t, a_auto, a_hdv) (paper eq. 14): [N, S, D] float32 for ``obs`` [N, D],
    ``ego_actions`` [N] and ``hdv_intents`` [N, S, K]; ``model``: the keywords of
    :func:`counterfactual_transition` (module docstring)."""
    return counterfactual_transition(obs, ego_actions, hdv_intents, **model).obs
