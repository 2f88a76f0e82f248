"""P-DRL's deterministic physics-based prediction of each observed HDV's next
manoeuvre (paper appendix "Baseline Details": "physics-informed behavior
prediction models ... deterministic"), from one observation alone.

The paper does not give P-DRL's models. A user of P-DRL would calibrate the
physics model to the traffic it meets, so this one is the scenario's own human
model, SUMO's EIDM car following and LC2013 lane changing
(:mod:`uamp.scenarios.styles`), with the scenario's parameters, and it predicts
what the env labels: the manoeuvre performed over the next decision interval
(:func:`uamp.env.features.intent_labels`). Nothing in it is fitted to labels.

* **Car following: IIDM**, the improved IDM (Treiber & Kesting 2013) that
  SUMO's EIDM computes, with ``z = s* / s``::

      s* = s0 + max(0, v T + v dv / (2 sqrt(a_max b)))
      v <= v0:  a = a_max (1 - z^2)                       if z >= 1
                a = a_free (1 - z^(2 a_max / a_free))     otherwise, a_free = a_max (1 - (v / v0)^delta)
      v >  v0:  a = a_free + a_max (1 - z^2)              if z >= 1
                a = a_free                                otherwise, a_free = -b (1 - (v0 / v)^(a_max delta / b))

  ``s`` = dx to the leader - vehicle length, ``dv`` = v - v_leader. Unlike
  plain IDM, a vehicle at its desired speed behind a leader at the
  equilibrium gap keeps its speed (plain IDM brakes it: its free term is 0 at
  v0, its interaction term never is). The leader of a neighbour is the
  nearest *observed* vehicle ahead of it in its lane, the ego included; with
  none the road is taken as free (vehicles outside the observation are
  unknown). The result is clipped to [-9 m/s^2 (SUMO's passenger
  ``emergencyDecel``), a_max].
* **Desired speed from the observed state.** SUMO draws each HDV's desired
  speed from the scenario's speed-factor distribution (13.9 ± 3.7 m/s on the
  calibrated presets), so one v0 for all HDVs cannot be right: with v0 = the
  mix's mean every HDV cruising below it at its own desired speed is
  predicted to accelerate (accuracy 0.18 on 3lane, "Known limits"). The
  observation holds each vehicle's speed v and acceleration a, and on a free
  road IIDM's ``a = a_max (1 - (v / v0)^delta)`` gives v0 =
  v (1 - a / a_max)^(-1/delta) for a >= 0 (v0 = v when not accelerating).
  Behind an observed leader in IIDM's interaction regime (s* >= s) the
  acceleration does not depend on v0, so there the desired speed is only known
  to be at least that and the mix's mean desired speed: v0 = max(that, limit ×
  mean speed factor). v0 is kept within SUMO's speed-factor cut [0.2, 2] ×
  limit.
* **The interval.** Labels are interval means, (v_after - v_before) / 1 s,
  while IIDM gives an instantaneous acceleration that EIDM does not apply at
  once: the driver reacts after EIDM's reaction time (``treaction`` 0.5 s)
  and raises the acceleration by at most EIDM's ``jerkmax`` 3 m/s^3 (twice that
  while still braking). So every observed vehicle is driven through the
  interval in SUMO steps (0.1 s, Euler like SUMO): HDVs hold their observed
  acceleration for the reaction time, then follow IIDM behind their observed
  leader under the jerk bound; AVs, the ego included, keep their acceleration
  (their next primitive is what is being decided); nobody changes lane. The
  predicted acceleration is the interval's mean, as the label's. Instantaneous
  IIDM scores 1.2 points less (0.894 against 0.906 on 3lane, design seeds).
* **Lane changes: LC2013's speed-gain rule.** LC2013 accumulates, every step,
  the relative gain g = (v_safe,left - v_safe,own) / max(v_safe,left, 10 m/s)
  (each v_safe the speed EIDM deems safe behind that lane's leader, at most
  v0) and changes left once the sum passes 0.2 / lcSpeedGain. The sum's past
  is not in one observation, so the prediction is the change LC2013 makes
  within one interval from an empty sum: left if g × interval >= 0.2 /
  lcSpeedGain and the gaps are safe (new leader and new follower each at
  least EIDM's secure gap / lcAssertive, gaps net of minGap). Right changes
  never complete within one interval from an empty motive (speed gain to the
  right needs ten times the sum, ``lcSpeedGainRight`` 0.1; keep-right at
  least 5 s of a free right lane), so none is predicted. LC2013's condition
  of 20 s of road ahead is not checked (the observation holds no position on
  the road).
* **A lane change under way** (observations with lateral features,
  ``EnvConfig.lateral_obs``): kinematics, not behaviour. SUMO switches a
  vehicle's lane index when its offset from the lane's centre passes half a
  lane, so an HDV moving away from its centre line (offset and lateral speed
  of one sign) whose offset + lateral speed x interval reaches 1.6 m changes
  lane in the interval, to that side. This wins over everything else.

From accelerations to primitives, as the env labels what HDVs did: a
predicted lane change wins; else accelerate if the predicted mean acceleration
exceeds ``intent_threshold_mps2``, decelerate if it is below minus it, else
keep. The prediction is made for HDV slots only; padding and AV slots are
zeros (one-hot) or 0 (accelerations).

Parameters (:meth:`PhysicsParams.for_scenario`): a_max = accel, b = decel,
T = tau (SUMO's passenger defaults 2.6 m/s², 4.5 m/s², 1 s, which the HDV
vTypes leave), delta 4 and the reaction time and jerk bound (EIDM's
defaults), vehicle length 5 m, the speed-factor distribution of the scenario,
and s0 = minGap, lcSpeedGain and lcAssertive of the styles. The observation
does not tell an HDV's style (``infos["neighbor_styles"]`` does, but that is
the env's ground truth, which no other method sees), so the style parameters
are the mix-weighted means: defined for every mix (the most common style
would jump at a majority), and IIDM's equilibrium gap is linear in s0, so the
mean s0 gives the mix's mean gap. On the balanced mix they are within 10 % of
the normal style's (s0 2.04 against 2.0 m, lcSpeedGain 1.1 against 1.0);
each HDV's true style instead changed the accuracy by at most 0.002 (design
seeds).

Known limits. Design seeds (MVCM episodes 1000-1009 of each preset) shaped
the model; the figures here are held-out seeds 0-9, labelled as
``tests/algos/test_physics_prediction.py`` records them (accuracy over the
labelled HDV intervals; always-keep is also the majority class; "textbook" is
the IDM + MOBIL this module had before: v0 = limit, a_max 2.6, b 4.5, T 1,
s0 2, MOBIL p 0.5, Δa_th 0.1, b_safe 4)::

    preset           labels   this model   always keep   textbook   no lane changes   constant acceleration
    2lane            14306    0.844        0.744         0.162      0.848             0.839
    3lane            11249    0.878        0.817         0.096      0.883             0.879
    4lane             9709    0.902        0.868         0.053      0.904             0.900
    3lane-freeflow   14632    0.883        0.829         0.281      0.884             0.880

The gain over always-keep comes from the accelerations, and mostly from
starting at the observed one: thresholding the observed acceleration alone
("constant acceleration") scores within 0.005 of the model. The textbook
parameters failed for the reasons above: v0 = limit (35 m/s on the
calibrated presets, where HDVs desire 13.9) makes IDM predict acceleration
almost everywhere, and on 3lane-freeflow, whose HDVs desire 20 ± 2 m/s, 33 %
of the labelled HDV intervals start above the limit (41 % in seed 0), where
it predicts braking. One v0 for all at the mix's mean scores 0.18 on 3lane
instantaneous and 0.76 with the interval modelled (design seeds), still
below always-keep. Predicted lane changes (0.2-1.4 % of the labels) are right
in 10-20 % of cases, 10-21 times the base rate of left changes, so they carry
information a policy can use, at a cost of 0.1-0.5 points of accuracy
against predicting none (column "no lane changes"). Of the remaining errors
36-51 % are onsets the observation does not show yet (an HDV labelled
accelerate or decelerate, predicted keep), 13-21 % braking predicted that
did not come, and 11-40 % lane changes (right ones are never predicted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uamp.config import SPEED_FACTOR_MAX, SPEED_FACTOR_MIN, STYLES, EnvConfig, ScenarioConfig
from uamp.env import features as F
from uamp.primitives import N_PRIMITIVES, Primitive
from uamp.scenarios.styles import DRIVING_STYLES
from uamp.scenarios.build import LANE_WIDTH_M

EMERGENCY_DECEL_MPS2 = 9.0
"""hardest braking a prediction may ask for [m/s^2] (SUMO passenger emergencyDecel)"""
LC2013_CHANGE_THRESHOLD = 0.2
"""LC2013's speed-gain sum for a change to the left, times lcSpeedGain [s] (myChangeProbThresholdLeft)"""
LC2013_GAIN_MIN_SPEED_MPS = 10.0
"""LC2013 divides a speed gain by at least this speed [m/s] (RELGAIN_NORMALIZATION_MIN_SPEED)"""


@dataclass(frozen=True)
class PhysicsParams:
    """The human model's parameters (module docstring); defaults are SUMO's for a passenger car
    with SUMO's default desired speeds, :meth:`for_scenario` the scenario's."""

    max_accel_mps2: float = 2.6
    """IIDM a_max [m/s^2] (SUMO passenger accel; the HDV vTypes leave it)"""
    comfort_decel_mps2: float = 4.5
    """IIDM b [m/s^2] (SUMO passenger decel)"""
    time_headway_s: float = 1.0
    """IIDM T [s] (SUMO tau)"""
    min_gap_m: float = 2.5
    """IIDM s0 [m] (SUMO minGap; the styles set theirs)"""
    delta: float = 4.0
    """IIDM acceleration exponent (EIDM default)"""
    vehicle_length_m: float = 5.0
    """L: subtracted from dx to give the net gap [m] (SUMO passenger length)"""
    mean_speed_factor: float = 1.0
    """mean desired speed / limit over the HDVs (SUMO's default normc(1, 0.1, 0.2, 2))"""
    reaction_time_s: float = 0.5
    """how long an HDV holds the acceleration under way [s] (EIDM treaction)"""
    max_jerk_mps3: float = 3.0
    """fastest rise of an HDV's acceleration [m/s^3], twice that while braking (EIDM jerkmax)"""
    lc_speed_gain: float = 1.0
    """LC2013 lcSpeedGain: a change to the left needs a gain sum of 0.2 / lcSpeedGain"""
    lc_assertive: float = 1.0
    """LC2013 lcAssertive: gaps down to the secure gap / lcAssertive are accepted"""

    def __post_init__(self) -> None:
        for name in ("max_accel_mps2", "comfort_decel_mps2", "time_headway_s", "delta", "mean_speed_factor",
                     "max_jerk_mps3", "lc_speed_gain", "lc_assertive"):
            if not getattr(self, name) > 0:
                raise ValueError(f"invalid {name}={getattr(self, name)!r}: a positive number")
        for name in ("min_gap_m", "vehicle_length_m", "reaction_time_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"invalid {name}={getattr(self, name)!r}: a non-negative number")

    @classmethod
    def for_scenario(cls, scenario: ScenarioConfig) -> PhysicsParams:
        """The scenario's human model: its desired speeds and the mix-weighted style parameters
        (module docstring: the observation does not tell the style)."""
        styles = [DRIVING_STYLES[s] for s in STYLES]
        mix = scenario.style_mix

        def weighted(attr: str) -> float:
            return float(sum(share * getattr(style, attr) for share, style in zip(mix, styles)))

        return cls(min_gap_m=weighted("min_gap_m"), lc_speed_gain=weighted("lc_speed_gain"),
                   lc_assertive=weighted("lc_assertive"),
                   mean_speed_factor=truncated_normal_mean(scenario.hdv_speed_factor, scenario.hdv_speed_dev,
                                                           SPEED_FACTOR_MIN, SPEED_FACTOR_MAX))


def truncated_normal_mean(mean: float, dev: float, low: float, high: float) -> float:
    """Mean of normal(``mean``, ``dev``) redrawn outside [``low``, ``high``], as SUMO draws
    ``normc`` speed factors."""
    if dev <= 0:
        return min(max(mean, low), high)
    lo, hi = (low - mean) / dev, (high - mean) / dev
    pdf = [math.exp(-z * z / 2) / math.sqrt(2 * math.pi) for z in (lo, hi)]
    cdf = [0.5 * (1 + math.erf(z / math.sqrt(2))) for z in (lo, hi)]
    return mean + dev * (pdf[0] - pdf[1]) / (cdf[1] - cdf[0])


def _desired_gap_m(speed_mps: np.ndarray, leader_speed_mps: np.ndarray, p: PhysicsParams) -> np.ndarray:
    """IIDM's s* [m]."""
    # np.sqrt, not math.sqrt: a numpy float64 scalar makes float32 speeds give float64, as they always did
    two_sqrt_ab = 2.0 * np.sqrt(p.max_accel_mps2 * p.comfort_decel_mps2)
    return _desired_gap_of(np.maximum(speed_mps, 0.0), leader_speed_mps, p, two_sqrt_ab)


def _desired_gap_of(v: np.ndarray, leader_speed_mps: np.ndarray, p: PhysicsParams, two_sqrt_ab: np.float64
                    ) -> np.ndarray:
    """s* for speeds already floored at 0."""
    return p.min_gap_m + np.maximum(0.0, v * p.time_headway_s + v * (v - leader_speed_mps) / two_sqrt_ab)


def iidm_acceleration(speed_mps: np.ndarray, gap_m: np.ndarray, leader_speed_mps: np.ndarray,
                      has_leader: np.ndarray, desired_speed_mps: np.ndarray, params: PhysicsParams) -> np.ndarray:
    """IIDM acceleration [m/s^2], elementwise (module docstring); no interaction where
    ``has_leader`` is False. Gaps are floored at 1 cm so overlaps brake as hard as allowed."""
    return _iidm(np.maximum(speed_mps, 0.0), gap_m, leader_speed_mps, has_leader,
                 np.maximum(desired_speed_mps, 1e-3), params)


def _iidm(v: np.ndarray, gap_m: np.ndarray, leader_speed_mps: np.ndarray, has_leader: np.ndarray,
          v0: np.ndarray, p: PhysicsParams) -> np.ndarray:
    """:func:`iidm_acceleration` for speeds floored at 0 and desired speeds at 1 mm/s, the floors
    taken once by a caller that steps the same vehicles many times (``_predict``)."""
    a_max, b = p.max_accel_mps2, p.comfort_decel_mps2
    z = np.where(has_leader, _desired_gap_of(v, leader_speed_mps, p, 2.0 * np.sqrt(a_max * b))
                 / np.maximum(gap_m, 0.01), 0.0)
    below = v <= v0
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        a_free = np.where(below, a_max * (1.0 - (v / v0) ** p.delta),
                          -b * (1.0 - (v0 / np.maximum(v, 1e-3)) ** (a_max * p.delta / b)))
        # z < 1 below v0: the free term, damped; it vanishes with a_free (z^inf = 0 for z < 1)
        damped = np.where(a_free > 0, a_free * (1.0 - z ** (2.0 * a_max / np.maximum(a_free, 1e-12))), 0.0)
    interaction = a_max * (1.0 - z ** 2)
    accel = np.where(below, np.where(z >= 1, interaction, damped), np.where(z >= 1, a_free + interaction, a_free))
    return np.minimum(np.maximum(accel, -EMERGENCY_DECEL_MPS2), a_max)


def desired_speeds(speed_mps: np.ndarray, accel_mps2: np.ndarray, interacting: np.ndarray, *,
                   speed_limit_mps: float, params: PhysicsParams) -> np.ndarray:
    """Each vehicle's desired speed v0 [m/s] as its observed state tells it (module docstring):
    IIDM's free-road term solved for v0, at least the mix's mean where ``interacting`` (an
    observed leader closer than s*), within SUMO's speed-factor cut."""
    p = params
    ratio = np.clip(accel_mps2 / p.max_accel_mps2, 0.0, 1.0 - 1e-9)
    v0 = np.maximum(speed_mps, 0.0) * (1.0 - ratio) ** (-1.0 / p.delta)
    v0 = np.where(interacting, np.maximum(v0, p.mean_speed_factor * speed_limit_mps), v0)
    return np.clip(v0, SPEED_FACTOR_MIN * speed_limit_mps, SPEED_FACTOR_MAX * speed_limit_mps)


def safe_follow_speed(gap_m: np.ndarray, leader_speed_mps: np.ndarray, params: PhysicsParams) -> np.ndarray:
    """The speed [m/s] EIDM deems safe at net gap ``gap_m`` (bumper gap - minGap) behind a leader
    (SUMO's ``MSCFModel_EIDM::maximumSafeFollowSpeed``): the root of
    x^2 + (T 2 sqrt(a b) - v_l) x - sqrt(1 + b / (2 a)) gap 2 sqrt(a b) = 0; 0 for gap <= 0."""
    p = params
    two_sqrt_ab = 2.0 * math.sqrt(p.max_accel_mps2 * p.comfort_decel_mps2)
    lin = p.time_headway_s * two_sqrt_ab - leader_speed_mps
    const = math.sqrt(1.0 + p.comfort_decel_mps2 / (2.0 * p.max_accel_mps2)) * np.maximum(gap_m, 0.0) * two_sqrt_ab
    return np.where(gap_m > 0, (-lin + np.sqrt(lin ** 2 + 4.0 * const)) / 2.0, 0.0)


def secure_gap_m(speed_mps: np.ndarray, leader_speed_mps: np.ndarray, params: PhysicsParams) -> np.ndarray:
    """The net gap [m] EIDM needs to change lanes in front of or behind someone
    (``MSCFModel_EIDM::getSecureGap``): max(0, v T + v dv / (2 sqrt(a b))) / sqrt(1 + b / a)."""
    p = params
    s = np.maximum(0.0, speed_mps * p.time_headway_s + speed_mps * (speed_mps - leader_speed_mps)
                   / (2.0 * math.sqrt(p.max_accel_mps2 * p.comfort_decel_mps2)))
    return s / math.sqrt(1.0 + p.comfort_decel_mps2 / p.max_accel_mps2)


def _gather(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """values[n, index[n, ...]] for values [N, M] and index [N, ...] (index -1 gives values[n, -1]).
    Plain fancy indexing: on the few rows of one decision, ``np.take_along_axis`` spent ten times as
    long building its index as this takes."""
    rows = np.arange(values.shape[0]).reshape((-1,) + (1,) * (index.ndim - 1))
    return values[rows, index]


def _predict(obs: np.ndarray, config: EnvConfig, params: PhysicsParams) -> tuple[np.ndarray, np.ndarray]:
    """Predicted primitive [N, K] (-1 off HDV slots) and interval-mean acceleration [N, K] (0 off
    HDV slots)."""
    sc = config.scenario
    layout = F.ObservationLayout.for_obs(obs, lanes=sc.lanes, speed_limit_mps=sc.speed_limit_mps,
                                         radius_m=config.perception_radius_m, lateral=config.lateral_obs,
                                         role_gaps=config.role_gap_features)
    seen = layout.decode(obs)
    n, k = seen.present.shape
    m = k + 1  # vehicle 0 is the ego, 1..K the neighbour slots
    p = params
    present = np.concatenate([np.ones((n, 1), dtype=bool), seen.present], axis=1)  # [N, M]
    hdv = np.concatenate([np.zeros((n, 1), dtype=bool), seen.hdv], axis=1)
    x = np.concatenate([np.zeros((n, 1)), seen.dx_m], axis=1)
    lane = np.concatenate([seen.ego_lane[:, None], seen.lane], axis=1)
    v = np.concatenate([seen.ego_speed_mps[:, None], seen.speed_mps], axis=1)
    a = np.concatenate([seen.ego_accel_mps2[:, None], seen.accel_mps2], axis=1)

    # Leader and follower of every vehicle i in lane(i) + offset, offsets (-1, 0, +1): [N, M, 3].
    dx = x[:, None, :] - x[:, :, None]  # [N, i, j] = x_j - x_i
    others = present[:, None, :] & ~np.eye(m, dtype=bool)[None]
    offsets = np.array([-1, 0, 1])
    in_lane = others[..., None] & (lane[:, None, :, None] == lane[:, :, None, None] + offsets)  # [N, i, j, 3]
    ahead = np.where(in_lane & (dx[..., None] > 0), dx[..., None], np.inf)
    behind = np.where(in_lane & (dx[..., None] <= 0), dx[..., None], -np.inf)
    leader = np.where(np.isfinite(ahead.min(axis=2)), ahead.argmin(axis=2), -1)  # [N, M, 3]
    follower = np.where(np.isfinite(behind.max(axis=2)), behind.argmax(axis=2), -1)

    own = leader[..., 1]
    has_leader = own >= 0
    li = np.where(has_leader, own, 0)
    gap = _gather(x, li) - x - p.vehicle_length_m
    interacting = has_leader & (_desired_gap_m(v, _gather(v, li), p) >= gap)
    v0 = desired_speeds(v, a, interacting, speed_limit_mps=sc.speed_limit_mps, params=p)

    # The interval in SUMO steps: reaction, then IIDM under the jerk bound; AVs keep their acceleration.
    dt = config.step_length_s
    xt, vt, at = x.copy(), v.copy(), a.copy()
    rows, v0_floored, jerk_step = np.arange(n)[:, None], np.maximum(v0, 1e-3), p.max_jerk_mps3 * dt
    for step in range(config.substeps):
        if step * dt < p.reaction_time_s - 1e-9:
            wanted = at  # still reacting: IIDM's wish is not acted on
        else:
            wanted = _iidm(np.maximum(vt, 0.0), xt[rows, li] - xt - p.vehicle_length_m, vt[rows, li], has_leader,
                           v0_floored, p)
            rise = jerk_step * np.where(at + jerk_step < 0, 2.0, 1.0)
            wanted = np.where(wanted > at, np.minimum(wanted, at + rise), wanted)
        v_next = np.maximum(vt + np.where(hdv, wanted, a) * dt, 0.0)
        at = (v_next - vt) / dt
        xt, vt = xt + v_next * dt, v_next
    accel = (vt - v) / config.decision_interval_s

    threshold = config.intent_threshold_mps2
    labels = np.where(accel > threshold, Primitive.ACCELERATE,
                      np.where(accel < -threshold, Primitive.DECELERATE, Primitive.KEEP))

    # LC2013's speed gain to the left within one interval (module docstring).
    def lane_safe_speed(col: int) -> np.ndarray:
        lead = leader[..., col]
        has = lead >= 0
        j = np.where(has, lead, 0)
        net_gap = _gather(x, j) - x - p.vehicle_length_m - p.min_gap_m
        return np.where(has, np.minimum(v0, safe_follow_speed(net_gap, _gather(v, j), p)), v0)

    left_safe = lane_safe_speed(2)
    gain = (left_safe - lane_safe_speed(1)) / np.maximum(left_safe, LC2013_GAIN_MIN_SPEED_MPS)
    wants = (lane + 1 < sc.lanes) & (gain * config.decision_interval_s >= LC2013_CHANGE_THRESHOLD / p.lc_speed_gain)
    new_lead, new_follow = leader[..., 2], follower[..., 2]
    jl, jf = np.where(new_lead >= 0, new_lead, 0), np.where(new_follow >= 0, new_follow, 0)
    front_gap = _gather(x, jl) - x - p.vehicle_length_m - p.min_gap_m
    back_gap = x - _gather(x, jf) - p.vehicle_length_m - p.min_gap_m
    safe = ((new_lead < 0) | (front_gap >= secure_gap_m(v, _gather(v, jl), p) / p.lc_assertive)) & \
           ((new_follow < 0) | (back_gap >= secure_gap_m(_gather(v, jf), v, p) / p.lc_assertive))
    labels = np.where(wants & safe, Primitive.LEFT, labels)
    if layout.lateral:  # a lane change under way (module docstring)
        dlat, vlat = seen.dlat_m, seen.vlat_mps
        leaving = (dlat * vlat > 0) & (np.abs(dlat + vlat * config.decision_interval_s) >= LANE_WIDTH_M / 2)
        under_way = np.where(leaving, np.where(vlat > 0, Primitive.LEFT, Primitive.RIGHT), -1)
        under_way = np.concatenate([np.full((n, 1), -1), under_way], axis=1)
        labels = np.where(under_way >= 0, under_way, labels)
    return np.where(hdv, labels, -1)[:, 1:], np.where(hdv, accel, 0.0)[:, 1:]


def predicted_labels(obs: np.ndarray, config: EnvConfig, params: PhysicsParams | None = None) -> np.ndarray:
    """Predicted primitive of each neighbour slot [N, K] int64, -1 for padding and AV slots;
    ``params`` default to the scenario's (:meth:`PhysicsParams.for_scenario`)."""
    return _predict(obs, config, params or PhysicsParams.for_scenario(config.scenario))[0]


def predicted_intents(obs: np.ndarray, config: EnvConfig, params: PhysicsParams | None = None) -> np.ndarray:
    """One-hot deterministic intents [N, K, N_PRIMITIVES] float32 (in
    :class:`~uamp.primitives.Primitive` order), all zeros for padding and AV slots."""
    labels = predicted_labels(obs, config, params)
    return (labels[..., None] == np.arange(N_PRIMITIVES)).astype(np.float32)


def predicted_accels(obs: np.ndarray, config: EnvConfig, params: PhysicsParams | None = None) -> np.ndarray:
    """Predicted mean acceleration of each neighbour slot over the next interval in its current
    lane [N, K] [m/s^2], 0 for padding and AV slots (for inspection; the intents threshold it)."""
    return _predict(obs, config, params or PhysicsParams.for_scenario(config.scenario))[1]
