"""Named reward terms (paper section 2, 'Reward Function'), weighted by
:class:`~uamp.config.RewardConfig` and reported term by term in
``infos[agent]["rewards"]``."""

from __future__ import annotations

from uamp.config import RewardConfig
from uamp.env.features import ACCEL_SCALE_MPS2

REWARD_TERMS: tuple[str, ...] = ("efficiency", "collision", "arrival", "accel", "jerk")


def reward_terms(cfg: RewardConfig, *, speed_mps: float, speed_limit_mps: float, accel_mps2: float,
                 jerk_mps3: float, collided: bool, arrived: bool) -> dict[str, float]:
    """Weighted terms of one AV's reward for one decision; their sum is the reward.

    efficiency  +w * v / v_lim          travel fast, up to the limit
    collision   -w if the AV crashed    paid once, on the step it crashed
    arrival     +w if it reached the goal without collision
    accel       -w * (a / 3 m/s^2)^2    comfort
    jerk        -w * (j / 3 m/s^3)^2    comfort
    """
    return {
        "efficiency": cfg.efficiency * min(max(speed_mps / speed_limit_mps, 0.0), 1.0),
        "collision": -cfg.collision if collided else 0.0,
        "arrival": cfg.arrival if (arrived and not collided) else 0.0,
        "accel": -cfg.accel * (accel_mps2 / ACCEL_SCALE_MPS2) ** 2,
        "jerk": -cfg.jerk * (jerk_mps3 / ACCEL_SCALE_MPS2) ** 2,
    }
