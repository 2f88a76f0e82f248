"""P-DRL's deterministic physics-based prediction of each observed HDV's next
manoeuvre (paper appendix "Baseline Details": "physics-informed behavior
prediction models ... deterministic"), from one observation alone.

The paper does not give P-DRL's models; we use the textbook pair:

* **Longitudinal: IDM** (Treiber, Hennecke & Helbing 2000)::

      a = a_max [1 - (v / v0)^delta - (s* / s)^2],   s* = s0 + max(0, v T + v dv / (2 sqrt(a_max b)))

  ``s`` = dx to the leader - vehicle length, ``dv`` = v - v_leader (closing
  speed). The leader of a neighbour is the nearest *observed* vehicle ahead of
  it in its lane, the ego included; with none the road ahead is taken as free
  (only ``a_max [1 - (v / v0)^delta]``): vehicles outside the observation are
  unknown. The result is clipped to [-9 m/s^2 (SUMO's passenger
  ``emergencyDecel``), a_max] and so that the speed cannot fall below 0 over
  the interval.
* **Lateral: MOBIL** (Kesting, Treiber & Helbing 2007, symmetric rule). A
  neighbour c changes to an adjacent lane if (safety) the new follower n there
  would not have to brake harder than ``b_safe`` and c itself would not either,
  and (incentive)::

      (ã_c - a_c) + p [(ã_n - a_n) + (ã_o - a_o)] > Δa_th

  where ``a`` / ``ã`` are IDM accelerations before / after the change and
  ``o`` is c's old follower. Unobserved followers contribute nothing. With both
  adjacent lanes qualifying the larger incentive wins (a tie goes right). A
  vehicle alongside in the target lane (dx = 0) counts as the new follower at
  a gap of minus one vehicle length, so the change is refused.

Parameters (:class:`PhysicsParams`)::

    a_max  = 2.6 m/s^2      IDM maximum acceleration     SUMO passenger default accel
    b      = 4.5 m/s^2      IDM comfortable deceleration SUMO passenger default decel
    T      = 1.0 s          IDM time headway             SUMO default tau
    s0     = 2 m            IDM jam distance             minGap of our 'normal' HDV style
    delta  = 4              IDM acceleration exponent    Treiber et al. 2000
    v0     = speed limit    IDM desired speed            (SUMO HDVs scatter around it by speedFactor)
    L      = 5 m            vehicle length               SUMO passenger default
    p      = 0.5            MOBIL politeness             Kesting et al. 2007 (range 0..0.5)
    Δa_th  = 0.1 m/s^2      MOBIL changing threshold     Kesting et al. 2007
    b_safe = 4.0 m/s^2      MOBIL safe deceleration      Kesting et al. 2007

From accelerations to primitives, as the env labels what HDVs did
(:func:`uamp.env.features.intent_labels`): a predicted lane change wins; else
accelerate if the IDM acceleration exceeds ``intent_threshold_mps2``,
decelerate if it is below minus it, else keep. The prediction is made for HDV
slots only; padding and AV slots are zeros (one-hot) or 0 (accelerations).

Known limits (measured in ``tests/algos/test_physics_prediction.py``): on the
3lane preset driven by MVCM (seed 0) the prediction is right for 21.7 % of the
labelled HDV intervals, the always-keep prior for 88.4 %. The IDM acceleration
is instantaneous while labels are interval means; SUMO's EIDM HDVs carry driver
errors and a ``speedFactor`` (41 % of them drive above the limit, where IDM with
v0 = limit brakes); IDM's equilibrium gaps near v0 are far longer than EIDM's;
and MOBIL, with its politeness term and a partly observed road, predicts a lane
change for 25 % of the HDVs where LC2013 makes 3 %. On seeds 1-3 (5188 labels,
prior 0.776) the accuracy is 0.24 with these parameters, 0.33 with
Δa_th = 1 m/s^2, and 0.46 with no lane changes and v0 = max(limit, v): the
parameters are the cited ones, not tuned to SUMO.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uamp.env import features as F
from uamp.primitives import N_PRIMITIVES, Primitive

EMERGENCY_DECEL_MPS2 = 9.0
"""hardest braking a prediction may ask for [m/s^2] (SUMO passenger emergencyDecel)"""

@dataclass(frozen=True)
class PhysicsParams:
    """IDM and MOBIL parameters (module docstring); v0 is the speed limit."""

    max_accel_mps2: float = 2.6
    """IDM a_max [m/s^2] (SUMO passenger accel)"""
    comfort_decel_mps2: float = 4.5
    """IDM b [m/s^2] (SUMO passenger decel)"""
    time_headway_s: float = 1.0
    """IDM T [s] (SUMO tau)"""
    min_gap_m: float = 2.0
    """IDM s0 [m] (minGap of the 'normal' HDV style)"""
    delta: float = 4.0
    """IDM acceleration exponent"""
    vehicle_length_m: float = 5.0
    """L: subtracted from dx to give the net gap [m]"""
    politeness: float = 0.5
    """MOBIL p"""
    change_threshold_mps2: float = 0.1
    """MOBIL Δa_th [m/s^2]"""
    safe_decel_mps2: float = 4.0
    """MOBIL b_safe [m/s^2]"""

    def __post_init__(self) -> None:
        for name in ("max_accel_mps2", "comfort_decel_mps2", "time_headway_s", "delta", "safe_decel_mps2"):
            if not getattr(self, name) > 0:
                raise ValueError(f"invalid {name}={getattr(self, name)!r}: a positive number")
        for name in ("min_gap_m", "vehicle_length_m", "politeness", "change_threshold_mps2"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"invalid {name}={getattr(self, name)!r}: a non-negative number")


def idm_acceleration(speed_mps: np.ndarray, gap_m: np.ndarray, leader_speed_mps: np.ndarray,
                     has_leader: np.ndarray, *, desired_speed_mps: float, params: PhysicsParams) -> np.ndarray:
    """IDM acceleration [m/s^2], elementwise (module docstring); no interaction term where
    ``has_leader`` is False. Gaps are floored at 1 cm so overlaps brake as hard as allowed."""
    p = params
    v = np.maximum(speed_mps, 0.0)
    free = 1.0 - (v / desired_speed_mps) ** p.delta
    closing = v - leader_speed_mps
    s_star = p.min_gap_m + np.maximum(
        0.0, v * p.time_headway_s + v * closing / (2.0 * np.sqrt(p.max_accel_mps2 * p.comfort_decel_mps2)))
    s = np.maximum(np.where(has_leader, gap_m, 1.0), 0.01)
    interaction = np.where(has_leader, (s_star / s) ** 2, 0.0)
    return np.clip(p.max_accel_mps2 * (free - interaction), -EMERGENCY_DECEL_MPS2, p.max_accel_mps2)


def _gather(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """values[n, index[n, ...]] for values [N, M] and index [N, ...] (index -1 gives values[n, -1])."""
    n = values.shape[0]
    return np.take_along_axis(values, index.reshape(n, -1), axis=1).reshape(index.shape)


def _predict(obs: np.ndarray, *, lanes: int, speed_limit_mps: float, radius_m: float,
             intent_threshold_mps2: float, interval_s: float,
             params: PhysicsParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predicted primitive [N, K] (-1 off HDV slots), IDM acceleration [N, K] and HDV mask [N, K]."""
    layout = F.ObservationLayout.for_obs(obs, lanes=lanes, speed_limit_mps=speed_limit_mps, radius_m=radius_m)
    seen = layout.decode(obs)
    n, k = seen.present.shape
    m = k + 1  # vehicle 0 is the ego, 1..K the neighbour slots
    p = params
    present = np.concatenate([np.ones((n, 1), dtype=bool), seen.present], axis=1)  # [N, M]
    is_hdv = seen.hdv  # [N, K]
    x = np.concatenate([np.zeros((n, 1)), seen.dx_m], axis=1)
    lane = np.concatenate([seen.ego_lane[:, None], seen.lane], axis=1)
    v = np.concatenate([seen.ego_speed_mps[:, None], seen.speed_mps], axis=1)

    # Leader and follower of every vehicle i in lane(i) + offset, offsets (-1, 0, +1): [N, M, 3].
    dx = x[:, None, :] - x[:, :, None]  # [N, i, j] = x_j - x_i
    others = present[:, None, :] & ~np.eye(m, dtype=bool)[None]
    offsets = np.array([-1, 0, 1])
    in_lane = others[..., None] & (lane[:, None, :, None] == lane[:, :, None, None] + offsets)  # [N, i, j, 3]
    ahead = np.where(in_lane & (dx[..., None] > 0), dx[..., None], np.inf)
    behind = np.where(in_lane & (dx[..., None] <= 0), dx[..., None], -np.inf)
    leader = np.where(np.isfinite(ahead.min(axis=2)), ahead.argmin(axis=2), -1)  # [N, M, 3]
    follower = np.where(np.isfinite(behind.max(axis=2)), behind.argmax(axis=2), -1)

    v0 = speed_limit_mps

    def idm(i: np.ndarray, lead: np.ndarray) -> np.ndarray:
        """IDM of vehicles ``i`` behind vehicles ``lead`` (index arrays [N, ...], lead -1 = none)."""
        has = lead >= 0
        li = np.where(has, lead, 0)
        gap = _gather(x, li) - _gather(x, i) - p.vehicle_length_m
        return idm_acceleration(_gather(v, i), gap, _gather(v, li), has, desired_speed_mps=v0, params=p)

    me = np.broadcast_to(np.arange(m), (n, m))
    a_now = idm(me, leader[..., 1])  # [N, M]
    old_follower = follower[..., 1]
    has_old = old_follower >= 0
    oi = np.where(has_old, old_follower, 0)
    # Old follower: behind me now, behind my leader after I leave.
    gain_old = np.where(has_old, idm(oi, leader[..., 1]) - _gather(a_now, oi), 0.0)
    best_gain = np.full((n, m), -np.inf)
    best_move = np.zeros((n, m), dtype=np.int64)
    for col, move in ((0, Primitive.RIGHT), (2, Primitive.LEFT)):
        target = lane + offsets[col]
        new_follower = follower[..., col]
        has_new = new_follower >= 0
        ni = np.where(has_new, new_follower, 0)
        a_me = idm(me, leader[..., col])
        a_new_follower = idm(ni, me)
        safe = (a_me >= -p.safe_decel_mps2) & (~has_new | (a_new_follower >= -p.safe_decel_mps2))
        gain_new = np.where(has_new, a_new_follower - _gather(a_now, ni), 0.0)
        incentive = a_me - a_now + p.politeness * (gain_new + gain_old)
        ok = (target >= 0) & (target < lanes) & safe & (incentive > p.change_threshold_mps2)
        better = ok & (incentive > best_gain)
        best_gain = np.where(better, incentive, best_gain)
        best_move = np.where(better, move, best_move)

    # Interval-mean acceleration cannot stop a vehicle below 0 m/s.
    accel = np.maximum(a_now, -np.maximum(v, 0.0) / interval_s)[:, 1:]
    labels = np.where(accel > intent_threshold_mps2, Primitive.ACCELERATE,
                      np.where(accel < -intent_threshold_mps2, Primitive.DECELERATE, Primitive.KEEP))
    labels = np.where(np.isfinite(best_gain[:, 1:]), best_move[:, 1:], labels)
    return np.where(is_hdv, labels, -1), np.where(is_hdv, accel, 0.0), is_hdv


def predicted_labels(obs: np.ndarray, *, lanes: int, speed_limit_mps: float, radius_m: float,
                     intent_threshold_mps2: float, interval_s: float = 1.0,
                     params: PhysicsParams | None = None) -> np.ndarray:
    """Predicted primitive of each neighbour slot [N, K] int64, -1 for padding and AV slots."""
    return _predict(obs, lanes=lanes, speed_limit_mps=speed_limit_mps, radius_m=radius_m,
                    intent_threshold_mps2=intent_threshold_mps2, interval_s=interval_s,
                    params=params or PhysicsParams())[0]


def predicted_intents(obs: np.ndarray, *, lanes: int, speed_limit_mps: float, radius_m: float,
                      intent_threshold_mps2: float, interval_s: float = 1.0,
                      params: PhysicsParams | None = None) -> np.ndarray:
    """One-hot deterministic intents [N, K, N_PRIMITIVES] float32 (in
    :class:`~uamp.primitives.Primitive` order), all zeros for padding and AV slots."""
    labels = predicted_labels(obs, lanes=lanes, speed_limit_mps=speed_limit_mps, radius_m=radius_m,
                              intent_threshold_mps2=intent_threshold_mps2, interval_s=interval_s, params=params)
    return (labels[..., None] == np.arange(N_PRIMITIVES)).astype(np.float32)


def predicted_accels(obs: np.ndarray, *, lanes: int, speed_limit_mps: float, radius_m: float,
                     interval_s: float = 1.0, params: PhysicsParams | None = None) -> np.ndarray:
    """IDM acceleration of each neighbour slot in its current lane [N, K] [m/s^2], 0 for
    padding and AV slots (for inspection; the intents threshold it)."""
    return _predict(obs, lanes=lanes, speed_limit_mps=speed_limit_mps, radius_m=radius_m,
                    intent_threshold_mps2=0.0, interval_s=interval_s, params=params or PhysicsParams())[1]
