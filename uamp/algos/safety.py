"""The safety physics the fixed policies share: how far a primitive moves the AV, how close
two braking vehicles come, and whether a primitive leaves the AV able to stop behind a leader
that brakes as hard as it can (the safety rule of :mod:`uamp.algos.rule_based`, which MVCM,
``safe-follow`` and the primitive reference :mod:`uamp.algos.primitive_reference` all apply).

Pure functions of floats; nothing here reads an observation.
"""

from __future__ import annotations

from typing import Protocol

from uamp.config import EnvConfig
from uamp.primitives import Primitive


class SafetyMargins(Protocol):
    """What the safety rule assumes: the leader's worst-case braking and the smallest gap."""

    @property
    def leader_brake_mps2(self) -> float: ...

    @property
    def min_gap_m(self) -> float: ...


def primitive_motion(speed_mps: float, accel_mps2: float, *, interval_s: float, step_s: float,
                     speed_limit_mps: float) -> tuple[float, float]:
    """Distance [m] and end speed [m/s] of the AV over one primitive, as the env applies it:
    the rate is clipped so the speed ends the interval within [0, limit] (constant over
    the interval), keep holds min(v, limit); SUMO's Euler update moves each step by
    the new speed, hence T (T + dt) / 2 instead of T^2 / 2."""
    if accel_mps2 > 0 and speed_mps < speed_limit_mps:
        a = min(accel_mps2, (speed_limit_mps - speed_mps) / interval_s)
    elif accel_mps2 < 0 and speed_mps > 0:
        a = -min(-accel_mps2, speed_mps / interval_s)
    else:
        v = min(speed_mps, speed_limit_mps)
        return v * interval_s, v
    return speed_mps * interval_s + a * interval_s * (interval_s + step_s) / 2.0, speed_mps + a * interval_s


def braking_motion(speed_mps: float, brake_mps2: float, t_s: float) -> tuple[float, float]:
    """Distance [m] and speed [m/s] after ``t_s`` of braking at ``brake_mps2`` until standstill."""
    t = min(t_s, speed_mps / brake_mps2)
    return speed_mps * t - brake_mps2 * t * t / 2.0, speed_mps - brake_mps2 * t


def min_gap_while_braking(gap_m: float, ego_speed_mps: float, ego_brake_mps2: float,
                          leader_speed_mps: float, leader_brake_mps2: float) -> float:
    """Smallest net gap [m] when both vehicles brake at constant rates from now until they stop.

    The gap is piecewise quadratic; its minimum is at the start, at the end
    (both stopped), or where the relative speed is zero while both still move.
    """
    v_e, v_l = max(ego_speed_mps, 0.0), max(leader_speed_mps, 0.0)
    t_e, t_l = v_e / ego_brake_mps2, v_l / leader_brake_mps2
    times = [0.0, max(t_e, t_l)]
    if leader_brake_mps2 != ego_brake_mps2:
        t_eq = (v_l - v_e) / (leader_brake_mps2 - ego_brake_mps2)
        if 0.0 < t_eq < min(t_e, t_l):
            times.append(t_eq)
    return min(gap_m + braking_motion(v_l, leader_brake_mps2, t)[0] - braking_motion(v_e, ego_brake_mps2, t)[0]
               for t in times)


def primitive_is_safe(accel_mps2: float, gap_m: float, speed_mps: float, leader_speed_mps: float, *,
                      interval_s: float, step_s: float, speed_limit_mps: float, ego_brake_mps2: float,
                      params: SafetyMargins) -> bool:
    """The safety rule (:mod:`uamp.algos.rule_based`): with the leader braking at its worst-case rate from
    now on, the gap after the primitive and the closest gap of the stop that follows
    (the AV braking at ``ego_brake_mps2``) are both at least ``min_gap_m``.

    The stop is modelled at a constant rate; the env's last, clipped decelerate
    interval and its Euler steps add at most b T^2 / 8 + b T dt / 2 (0.5 m at
    3 m/s^2, 1 s, 0.1 s) to it, which ``min_gap_m`` covers.
    """
    b_l = params.leader_brake_mps2
    d_e, v_e = primitive_motion(speed_mps, accel_mps2, interval_s=interval_s, step_s=step_s,
                                speed_limit_mps=speed_limit_mps)
    d_l, v_l = braking_motion(max(leader_speed_mps, 0.0), b_l, interval_s)
    gap_after = gap_m + d_l - d_e
    if gap_after < params.min_gap_m:
        return False
    return min_gap_while_braking(gap_after, v_e, ego_brake_mps2, v_l, b_l) >= params.min_gap_m


def downgrade(action: int, speed_mps: float, gap_m: float, leader_speed_mps: float, env_config: EnvConfig,
              params: SafetyMargins) -> int:
    """A car-following ``action`` of an AV at ``speed_mps`` downgraded accelerate -> keep ->
    decelerate until :func:`primitive_is_safe` behind a leader ``gap_m`` ahead (net) at
    ``leader_speed_mps``; decelerate is the fallback."""
    cfg = env_config
    accel_of = {Primitive.ACCELERATE: cfg.accel_mps2, Primitive.KEEP: 0.0}
    while action != Primitive.DECELERATE and not primitive_is_safe(
            accel_of[action], gap_m, speed_mps, leader_speed_mps=leader_speed_mps,
            interval_s=cfg.decision_interval_s, step_s=cfg.step_length_s,
            speed_limit_mps=cfg.scenario.speed_limit_mps, ego_brake_mps2=cfg.decel_mps2, params=params):
        action = Primitive.KEEP if action == Primitive.ACCELERATE else Primitive.DECELERATE
    return int(action)
