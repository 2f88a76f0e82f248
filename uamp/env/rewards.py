"""Named reward terms (paper section 2, 'Reward Function': the reward "encourages efficient
travel, penalizes collisions with large negative values, discourages uncomfortable
maneuvers"), weighted by :class:`~uamp.config.RewardConfig` and reported term by term in
``infos[agent]["rewards"]`` (docs/design.md, "Reward").

Per AV and decision, with v the speed after the interval, a = (v - v_prev) / 1 s and
j = (a - a_prev) / 1 s (see :func:`reward_terms`)::

    efficiency  +w_e * clip(v / v_lim, 0, 1)^p
    collision   -w_c          once, on the step the AV collided
    arrival     +w_arr        once, on arrival without collision (w_arr = 0 by default)
    accel       -w_acc * (a / 3 m/s^2)^2
    jerk        -w_j * (j / 3 m/s^3)^2

the weights being RewardConfig's ``efficiency``, ``collision``, ``arrival``, ``accel`` and
``jerk``, p its ``efficiency_exponent``.

**A faster safe trip earns more undiscounted return** (p = 2, the default). Take an AV
that drives the remaining distance D to the goal at a constant speed v, 0 < v <= v_lim,
from its first decision, decisions Δt apart. Each interval moves it v Δt, so it arrives
during decision T(v) with D / (v Δt) <= T(v) < D / (v Δt) + 1. After every decision its
speed is v (the exit step pays the speed before the step, also v) and a = j = 0, so its
return is G(v) = T(v) w_e (v / v_lim)^p + w_arr, and by the bounds on T(v)

    w_e D v^(p-1) / (Δt v_lim^p)  <=  G(v) - w_arr  <  w_e D v^(p-1) / (Δt v_lim^p) + w_e (v / v_lim)^p.

For v1 < v2 the lower bound of G(v2) minus the upper bound of G(v1) gives, at p = 2,

    G(v2) - G(v1)  >  (w_e / v_lim^2) * [ (D / Δt) (v2 - v1) - v1^2 ]  >=  0   if  v2 - v1 >= v1^2 Δt / D:

the faster trip earns more as soon as the speeds differ by more than the rounding of a
trip to whole decisions (v1^2 Δt / D = 0.4 m/s at v1 = 20 m/s on D = 1000 m, 0.8 m/s on
500 m); it earns about w_e D (v2 - v1) / (Δt v_lim^2) more. At p = 1 (wave 1's reward) the
same bounds put G(v) - w_arr within [w_e D / (Δt v_lim), w_e D / (Δt v_lim) + w_e) at every
speed: only the rounding separates a fast trip from a slow one, and the arrival bonus is the
same for both. Beyond constant speeds: for any trip with speeds v_t <= v_lim covering D,
sum_t (v_t / v_lim)^2 <= sum_t v_t / v_lim, which is about D / (Δt v_lim), so no trip earns
more efficiency than one at the limit throughout. (Discounting also favours speed, at every
p >= 1: the discounted sum w_e (v / v_lim)^p (1 - γ^T) / (1 - γ) increases with v.)

Why a power of the speed and not a cost per decision: the efficiency term stays >= 0, so
ending a trip early never gains efficiency return, whereas a time cost makes a crash pay
once the cost of the decisions it saves exceeds the collision penalty.

Why no arrival bonus by default: it is not in the paper's reward; with p = 2 reaching the
goal already pays (a trip that stops short forgoes the efficiency of the distance left), and
a bonus equal for every arriving trip does not separate fast from slow. The term stays a
named term, reported (0.0) in every ``infos[a]["rewards"]``, and ``arrival = 5.0`` with
``efficiency_exponent = 1.0`` reproduces wave 1's reward exactly.
"""

from __future__ import annotations

from uamp.config import RewardConfig
from uamp.env.features import ACCEL_SCALE_MPS2
from uamp.metrics import REWARD_TERMS  # the terms' names: a Trip carries its return term by term

__all__ = ["REWARD_TERMS", "reward_terms"]


def reward_terms(cfg: RewardConfig, *, speed_mps: float, speed_limit_mps: float, accel_mps2: float,
                 jerk_mps3: float, collided: bool, arrived: bool) -> dict[str, float]:
    """Weighted terms of one AV's reward for one decision; their sum is the reward.

    efficiency  +w * clip(v / v_lim, 0, 1)^p   travel fast, up to the limit (p = efficiency_exponent)
    collision   -w if the AV crashed            paid once, on the step it crashed
    arrival     +w if it reached the goal without collision
    accel       -w * (a / 3 m/s^2)^2            comfort
    jerk        -w * (j / 3 m/s^3)^2            comfort
    """
    speed_share = min(max(speed_mps / speed_limit_mps, 0.0), 1.0)
    return {
        "efficiency": cfg.efficiency * speed_share ** cfg.efficiency_exponent,
        "collision": -cfg.collision if collided else 0.0,
        "arrival": cfg.arrival if (arrived and not collided) else 0.0,
        "accel": -cfg.accel * (accel_mps2 / ACCEL_SCALE_MPS2) ** 2,
        "jerk": -cfg.jerk * (jerk_mps3 / ACCEL_SCALE_MPS2) ** 2,
    }
