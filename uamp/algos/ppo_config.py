"""PPO's hyper-parameters, shared by every learning method (docs/design.md, "The PPO loop").

One frozen dataclass: the command line's ``uamp train`` options, checkpoints,
grid cells and rollout workers all read their defaults from here. It imports
nothing heavy (no torch), so that the command line builds its options quickly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from uamp.config import DEFAULT_ALPHA_PER_M, PREDICTOR_HIDDEN, ConfigError

__all__ = ["PPOConfig", "UCVL_SUPPORTS", "UCVL_TARGET_NAMES"]

UCVL_TARGET_NAMES: tuple[str, ...] = ("anchored", "literal", "centred")
"""the calibrated TD targets by name (the functions: :data:`uamp.algos.ucvl.UCVL_TARGETS`)"""
UCVL_SUPPORTS: tuple[str, ...] = ("deviations", "samples")
"""the support of the nominal distribution: the mode, its single deviations and the samples; or the samples alone"""


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters (defaults after MAPPO's and CleanRL's)."""

    lr: float = 5e-4
    """Adam learning rate, annealed linearly to 0 over the run when lr_anneal"""
    lr_anneal: bool = True
    """decay the learning rate linearly to 0 over total_steps"""
    gamma: float = 0.99
    """discount factor per decision (1 s)"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_eps: float = 0.2
    """PPO ratio clipping"""
    epochs: int = 5
    """passes over each batch"""
    minibatches: int = 4
    """minibatches per epoch"""
    entropy_coef: float = 0.01
    """weight of the entropy bonus"""
    value_coef: float = 0.5
    """weight of the value loss"""
    max_grad_norm: float = 0.5
    """gradient clipping (global norm)"""
    chunk_len: int = 10
    """length of the sequence chunks trained on (recurrent variants backpropagate through them)"""
    hidden: tuple[int, ...] = (128, 128)
    """hidden layer widths of actor and critic (MAPPO's reference uses 64; 64 peaked as high on
    3lane but then fell from 1.0 to 0.8 held-out success by 600k steps, 128 stayed at 0.975)"""
    obs_norm: bool = False
    """normalise the actor's and the critic's inputs per feature by their running mean and std
    (clip to +-10, as SB3's VecNormalize), every feature, masks and one-hots included; the statistics
    are updated from each iteration's batch after its update, and saved in checkpoints"""
    # -- the paper's method (variants with a learned predictor / UCVL) --
    ucvl_target: str = "anchored"
    """UCVL TD target: 'anchored' (V(o_t+1) minus the robustness gap), 'literal' (paper eq. 13) or 'centred'
    (anchored with the batch's mean gap taken out: a diagnostic, not the paper's; docs/design.md)"""
    ucvl_samples: int = 16
    """joint HDV intents sampled per step for the calibrated target"""
    ucvl_support: str = "deviations"
    """support of the nominal distribution: 'deviations' (the most likely joint intent, each single-vehicle
    deviation from it, and the samples) or 'samples' (the samples alone, wave 1)"""
    ucvl_horizon_s: float | None = None
    """how far the counterfactual transition f looks ahead [s]; None: one decision interval"""
    ucvl_crashes: bool = True
    """a counterfactual successor in which the ego crashed is worth the collision reward, not the critic's
    value (false: wave 1)"""
    uncertainty_alpha_per_m: float = DEFAULT_ALPHA_PER_M
    """spatial decay alpha of the proximity weights of epsilon [1/m]"""
    predictor_hidden: int = PREDICTOR_HIDDEN
    """intent predictor LSTM / attention width"""
    predictor_lr: float = 3e-3
    """Adam learning rate of the online intent predictor training"""
    predictor_epochs: int = 2
    """passes over each iteration's labelled rollouts to train the predictor online (0: frozen)"""

    def __post_init__(self) -> None:
        def number(x: object) -> bool:
            return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

        def integer(x: object) -> bool:
            return isinstance(x, int) and not isinstance(x, bool)

        checks = (
            ("lr", number(self.lr) and self.lr > 0, "a positive learning rate"),
            ("lr_anneal", isinstance(self.lr_anneal, bool), "true or false"),
            ("gamma", number(self.gamma) and 0 <= self.gamma <= 1, "a discount from 0 to 1"),
            ("gae_lambda", number(self.gae_lambda) and 0 <= self.gae_lambda <= 1, "a lambda from 0 to 1"),
            ("clip_eps", number(self.clip_eps) and self.clip_eps > 0, "a positive clip range"),
            ("epochs", integer(self.epochs) and self.epochs >= 1, "an integer >= 1"),
            ("minibatches", integer(self.minibatches) and self.minibatches >= 1, "an integer >= 1"),
            ("entropy_coef", number(self.entropy_coef) and self.entropy_coef >= 0, "a weight >= 0"),
            ("value_coef", number(self.value_coef) and self.value_coef > 0, "a positive weight"),
            ("max_grad_norm", number(self.max_grad_norm) and self.max_grad_norm > 0, "a positive norm"),
            ("chunk_len", integer(self.chunk_len) and self.chunk_len >= 1, "an integer >= 1"),
            ("hidden", isinstance(self.hidden, tuple) and len(self.hidden) >= 1
             and all(integer(h) and h >= 1 for h in self.hidden), "one or more layer widths, integers >= 1"),
            ("obs_norm", isinstance(self.obs_norm, bool), "true or false"),
            ("ucvl_target", self.ucvl_target in UCVL_TARGET_NAMES, f"one of {', '.join(UCVL_TARGET_NAMES)}"),
            ("ucvl_samples", integer(self.ucvl_samples) and self.ucvl_samples >= 1, "an integer >= 1"),
            ("ucvl_support", self.ucvl_support in UCVL_SUPPORTS, f"one of {', '.join(UCVL_SUPPORTS)}"),
            ("ucvl_horizon_s", self.ucvl_horizon_s is None or (number(self.ucvl_horizon_s)
                                                                and 0 < self.ucvl_horizon_s <= 10),
             "a horizon in seconds, > 0 and <= 10, or null (one decision interval)"),
            ("ucvl_crashes", isinstance(self.ucvl_crashes, bool), "true or false"),
            ("uncertainty_alpha_per_m", number(self.uncertainty_alpha_per_m) and self.uncertainty_alpha_per_m > 0,
             "a positive decay rate in 1/m"),
            ("predictor_hidden", integer(self.predictor_hidden) and self.predictor_hidden >= 1, "an integer >= 1"),
            ("predictor_lr", number(self.predictor_lr) and self.predictor_lr > 0, "a positive learning rate"),
            ("predictor_epochs", integer(self.predictor_epochs) and self.predictor_epochs >= 0, "an integer >= 0"),
        )
        for name, ok, allowed in checks:
            if not ok:
                raise ConfigError(f"ppo.{name}", getattr(self, name), allowed)
