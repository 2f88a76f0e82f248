"""PPO's hyper-parameters, shared by every learning method (docs/design.md, "The PPO loop").

One frozen dataclass: the command line's ``uamp train`` options, checkpoints,
grid cells and rollout workers all read their defaults from here.
"""

from __future__ import annotations

from dataclasses import dataclass

from uamp.algos.ucvl import UCVL_TARGETS
from uamp.config import ConfigError
from uamp.models.intent import PredictorConfig
from uamp.uncertainty import DEFAULT_ALPHA_PER_M

__all__ = ["PPOConfig"]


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
    # -- the paper's method (variants with a learned predictor / UCVL) --
    ucvl_target: str = "anchored"
    """UCVL TD target: 'anchored' (V(o_t+1) minus the robustness gap) or 'literal' (paper eq. 13)"""
    ucvl_samples: int = 16
    """joint HDV intents sampled per step for the calibrated target"""
    uncertainty_alpha_per_m: float = DEFAULT_ALPHA_PER_M
    """spatial decay alpha of the proximity weights of epsilon [1/m]"""
    predictor_hidden: int = PredictorConfig.hidden
    """intent predictor LSTM / attention width"""
    predictor_lr: float = 3e-3
    """Adam learning rate of the online intent predictor training"""
    predictor_epochs: int = 2
    """passes over each iteration's labelled rollouts to train the predictor online (0: frozen)"""

    def __post_init__(self) -> None:
        checks = {"lr": self.lr > 0, "gamma": 0 <= self.gamma <= 1, "gae_lambda": 0 <= self.gae_lambda <= 1,
                  "clip_eps": self.clip_eps > 0, "epochs": self.epochs >= 1, "minibatches": self.minibatches >= 1,
                  "chunk_len": self.chunk_len >= 1,
                  "max_grad_norm": self.max_grad_norm > 0,
                  "ucvl_target": self.ucvl_target in UCVL_TARGETS, "ucvl_samples": self.ucvl_samples >= 1,
                  "uncertainty_alpha_per_m": self.uncertainty_alpha_per_m > 0,
                  "predictor_hidden": self.predictor_hidden >= 1, "predictor_lr": self.predictor_lr > 0,
                  "predictor_epochs": self.predictor_epochs >= 0}
        for name, ok in checks.items():
            if not ok:
                allowed = f"one of {', '.join(UCVL_TARGETS)}" if name == "ucvl_target" else \
                    "see uamp.algos.ppo.PPOConfig"
                raise ConfigError(f"ppo.{name}", getattr(self, name), allowed)
