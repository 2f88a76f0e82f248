"""The one PPO loop body every learning method shares: act, build a batch, update.

Seams as in Stable-Baselines3 (``collect_rollouts -> compute_returns_and_advantage
-> train``), without its class tower: :class:`PPOLearner` owns the networks,
the optimiser, the value normaliser and (``PPOConfig.obs_norm``) the input
normaliser :class:`InputNorm`; :func:`build_batch` turns finished
trajectories into chunked tensors with GAE over the variant's TD target;
:meth:`PPOLearner.update` runs the clipped-surrogate epochs. Rollouts live in
:mod:`uamp.algos.rollout`; processes and logging in :mod:`uamp.experiments.train`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor
from torch.distributions import Categorical

from uamp.algos.ppo_core import (RunningMeanStd, TDTarget, ValueNorm, compute_advantages_and_returns,
                                 normalize_advantages, normalize_numpy, ppo_losses)
from uamp.algos.ppo_config import PPOConfig
from uamp.algos.ucvl import UCVLContext
from uamp.algos.variants import Variant
from uamp.config import EnvConfig
from uamp.env import features as F
from uamp.models.intent import FEATURE_DIM, IntentPredictor, feature_dim
from uamp.models.networks import NumpySequenceNet, SequenceNet, masked_logits
from uamp.primitives import N_PRIMITIVES


class Trajectory(NamedTuple):
    """One AV's trip as the rollout recorded it; arrays over its ``T`` decisions."""

    agent: str
    obs: np.ndarray  # [T, D] float32
    critic_in: np.ndarray  # [T, C] float32
    action_mask: np.ndarray  # [T, A] int8
    actions: np.ndarray  # [T] int64
    logp: np.ndarray  # [T] float32, log pi_old(a_t | o_t)
    values: np.ndarray  # [T] float32, critic output (normalised space if the variant normalises)
    rewards: np.ndarray  # [T] float32
    terminated: bool  # the trip ended in a true terminal (arrived, collided, teleported)
    final_value: float  # critic output on the final observation (bootstrap of a time-out), else 0
    actor_h: np.ndarray  # [T, Ha] hidden state before each step
    critic_h: np.ndarray  # [T, Hc]
    intents: np.ndarray | None = None  # [T, K, A] the predictor's distributions (variants with a predictor)
    ttc_s: np.ndarray | None = None  # [T] time-to-collision with the leader at each decision [s] (inf: none)
    collided: bool = False  # the trip ended in a collision of this AV

    @property
    def length(self) -> int:
        return len(self.actions)


class Batch(NamedTuple):
    """Chunked training tensors: ``L`` steps x ``N`` chunks."""

    obs: Tensor  # [L, N, D]
    critic_in: Tensor  # [L, N, C]
    action_mask: Tensor  # [L, N, A]
    actions: Tensor  # [L, N]
    old_logp: Tensor  # [L, N]
    old_values: Tensor  # [L, N] critic space
    advantages: Tensor  # [L, N] normalised
    returns: Tensor  # [L, N] critic space (normalised if ValueNorm)
    valid: Tensor  # [L, N] 1 real step, 0 padding (the active mask)
    actor_h0: Tensor  # [N, Ha]
    critic_h0: Tensor  # [N, Hc]
    stats: dict[str, float]


class InputNorm(torch.nn.Module):
    """The running normalisation of the actor's inputs (the method's observation) and of the
    critic's (``PPOConfig.obs_norm``): one :class:`~uamp.algos.ppo_core.RunningMeanStd` each.

    Part of the learner: rollout workers get it with the weights and never update it, so every
    episode of an iteration (and its held-out check) is normalised alike; :meth:`update` folds in
    an iteration's batch in the main process, after the PPO update that batch fed (which, like the
    rollouts, used the statistics before it), and checkpoints hold it."""

    def __init__(self, actor_dim: int, critic_dim: int) -> None:
        super().__init__()
        self.actor = RunningMeanStd(actor_dim)
        self.critic = RunningMeanStd(critic_dim)

    def update(self, batch: "Batch") -> None:
        """Fold in the real steps of ``batch`` (its padding left out)."""
        real = batch.valid > 0
        self.actor.update(batch.obs[real])
        self.critic.update(batch.critic_in[real])


class Acting:
    """The learner's actor and critic frozen for acting, in numpy (:class:`NumpySequenceNet`).

    Rollouts and evaluation act one decision of a few AVs at a time, millions of times, and
    do it here; the update recomputes the same log-probabilities and values in torch, to
    float32 rounding (tests/models/test_networks.py). Take a new one after the weights change.
    """

    def __init__(self, learner: PPOLearner) -> None:
        self.actor = NumpySequenceNet(learner.actor)
        self.critic = NumpySequenceNet(learner.critic)
        norm = learner.obs_norm
        self._actor_norm = norm.actor.float32_parameters() if norm is not None else None
        self._critic_norm = norm.critic.float32_parameters() if norm is not None else None
        """(mean, std) float32 of the input normaliser, frozen with the weights (None: no normalisation)"""

    def act(self, obs: np.ndarray, action_mask: np.ndarray, actor_h: np.ndarray, rng: np.random.Generator | None,
            deterministic: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Actions and their log-probabilities for ``N`` agents; ``obs [N, D]``, ``action_mask [N, A]``,
        ``actor_h [N, Ha]`` -> (actions [N] int64, logp [N] float32, new hidden); ``rng`` samples
        (unused when ``deterministic``: the most probable allowed action). ``obs`` as the env and
        the augmentation give them: normalised here with ``PPOConfig.obs_norm``."""
        if self._actor_norm is not None:
            obs = normalize_numpy(obs, *self._actor_norm)
        logits, h = self.actor.step(obs, actor_h)
        logits = np.where(np.asarray(action_mask) > 0, logits, np.float32(-1e9))
        shifted = logits - logits.max(axis=-1, keepdims=True)
        logp_all = shifted - np.log(np.exp(shifted).sum(axis=-1, keepdims=True))
        if deterministic:
            actions = logp_all.argmax(axis=-1)
        else:
            if rng is None:
                raise ValueError("Acting.act needs an rng to sample (or deterministic=True)")
            cdf = np.cumsum(np.exp(logp_all), axis=-1)
            u = rng.random(len(cdf))[:, None] * cdf[:, -1:]
            actions = np.minimum((cdf <= u).sum(axis=-1), cdf.shape[-1] - 1)
        logp = logp_all[np.arange(len(actions)), actions]
        return actions.astype(np.int64), logp.astype(np.float32), h

    def value(self, critic_in: np.ndarray, critic_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Critic outputs ``[N]`` (normalised space if ValueNorm) and its new hidden state."""
        if self._critic_norm is not None:
            critic_in = normalize_numpy(critic_in, *self._critic_norm)
        v, h = self.critic.step(critic_in, critic_h)
        return v[:, 0], h


class PPOLearner:
    """Shared actor and critic for all AVs, with their optimiser and value normaliser."""

    def __init__(self, variant: Variant, obs_dim: int, state_dim: int, n_actions: int, config: PPOConfig,
                 predictor_features: int = FEATURE_DIM) -> None:
        """``predictor_features``: the width of the intent predictor's per-HDV input
        (:func:`uamp.models.intent.feature_dim` of the env's ``lateral_obs``)."""
        self.variant = variant
        self.predictor_features = predictor_features
        self.config = config
        self.obs_dim, self.state_dim, self.n_actions = obs_dim, state_dim, n_actions
        self.critic_dim = variant.critic.dim(obs_dim, state_dim)
        self.actor = SequenceNet(obs_dim, n_actions, config.hidden, variant.recurrent, head_gain=0.01)
        self.critic = SequenceNet(self.critic_dim, 1, config.hidden, variant.recurrent, head_gain=1.0)
        self.optimizer = torch.optim.Adam([*self.actor.parameters(), *self.critic.parameters()], lr=config.lr,
                                          eps=1e-5, foreach=True)  # one fused op per step, not one per tensor
        self.value_norm = ValueNorm() if variant.values.value_norm else None
        self.obs_norm = InputNorm(obs_dim, self.critic_dim) if config.obs_norm else None
        """the running normalisation of the actor's and critic's inputs (``PPOConfig.obs_norm``), or None"""
        self.predictor: IntentPredictor | None = None
        self.predictor_optimizer: torch.optim.Optimizer | None = None
        if variant.uses_predictor:
            self.predictor = IntentPredictor(predictor_features, hidden=config.predictor_hidden).eval()
            self.predictor_optimizer = torch.optim.Adam(self.predictor.parameters(), lr=config.predictor_lr)

    @classmethod
    def for_env(cls, variant: Variant, env_config: EnvConfig, config: PPOConfig) -> "PPOLearner":
        """The learner of ``variant`` for envs built from ``env_config``: its observation (the
        variant's augmentation), global state, primitives and intent-predictor input widths."""
        sc = env_config.scenario
        return cls(variant, variant.obs_dim(env_config), F.state_dim(sc.num_avs, sc.lanes, sc.length_m),
                   N_PRIMITIVES, config, feature_dim(env_config.lateral_obs))

    @property
    def td_target(self) -> TDTarget:
        """The TD target feeding GAE: the method's (UCVL's is chosen by ``config.ucvl_target``)."""
        return self.variant.target.function(self.config)

    # -- acting (rollouts and evaluation) --------------------------------------
    def acting(self) -> Acting:
        """A numpy copy of the current actor and critic for rollouts and evaluation (:class:`Acting`)."""
        return Acting(self)

    @torch.inference_mode()
    def value(self, critic_in: np.ndarray, critic_h: Tensor) -> tuple[np.ndarray, Tensor]:
        """Critic outputs ``[N]`` (normalised space if ValueNorm) and its new hidden state."""
        x = self.critic_input(torch.as_tensor(critic_in, dtype=torch.float32).unsqueeze(0))
        v, h = self.critic(x, critic_h, torch.zeros(1, x.shape[1]))
        return v[0, :, 0].numpy(), h

    def actor_input(self, obs: Tensor) -> Tensor:
        """The actor's input from observations ``[..., D]``: normalised with ``PPOConfig.obs_norm``."""
        return self.obs_norm.actor.normalize(obs) if self.obs_norm is not None else obs

    def critic_input(self, critic_in: Tensor) -> Tensor:
        """The critic's input from its raw inputs ``[..., C]``: normalised with ``PPOConfig.obs_norm``."""
        return self.obs_norm.critic.normalize(critic_in) if self.obs_norm is not None else critic_in

    # -- learning ---------------------------------------------------------------
    def set_progress(self, fraction_done: float) -> float:
        """Anneal the learning rate; returns the rate in force."""
        lr = self.config.lr * (1.0 - fraction_done) if self.config.lr_anneal else self.config.lr
        lr = max(lr, 0.0)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        return lr

    def update(self, batch: Batch, generator: torch.Generator) -> dict[str, float]:
        """Clipped-surrogate epochs over shuffled minibatches of chunks; then, with
        ``PPOConfig.obs_norm``, the batch is folded into the input statistics (:class:`InputNorm`):
        the epochs normalise with those the rollouts used."""
        cfg = self.config
        raw = batch
        if self.obs_norm is not None:
            batch = batch._replace(obs=self.actor_input(batch.obs), critic_in=self.critic_input(batch.critic_in))
        n_chunks = batch.actions.shape[1]
        n_mb = min(cfg.minibatches, n_chunks)
        sums: dict[str, float] = {}
        count = 0
        for _ in range(cfg.epochs):
            order = torch.randperm(n_chunks, generator=generator)
            for idx in torch.tensor_split(order, n_mb):
                stats = self._minibatch_step(batch, idx)
                for k, v in stats.items():
                    sums[k] = sums.get(k, 0.0) + v
                count += 1
        if self.obs_norm is not None:
            self.obs_norm.update(raw)
        return {k: v / count for k, v in sums.items()}

    def _minibatch_step(self, b: Batch, idx: Tensor) -> dict[str, float]:
        cfg, variant = self.config, self.variant
        starts = torch.zeros(b.actions.shape[0], len(idx))
        logits, _ = self.actor(b.obs[:, idx], b.actor_h0[idx], starts)
        logits = masked_logits(logits, b.action_mask[:, idx])
        dist = Categorical(logits=logits)
        new_logp = dist.log_prob(b.actions[:, idx])
        entropy = dist.entropy()
        values, _ = self.critic(b.critic_in[:, idx], b.critic_h0[idx], starts)
        losses = ppo_losses(new_logp, b.old_logp[:, idx], b.advantages[:, idx], entropy, values[..., 0],
                            b.old_values[:, idx], b.returns[:, idx], b.valid[:, idx], clip_eps=cfg.clip_eps,
                            value_clip_eps=variant.values.value_clip_eps, huber_delta=variant.values.huber_delta)
        loss = losses["policy_loss"] + cfg.value_coef * losses["value_loss"] - cfg.entropy_coef * losses["entropy"]
        self.optimizer.zero_grad()
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_([*self.actor.parameters(), *self.critic.parameters()],
                                                   cfg.max_grad_norm)
        self.optimizer.step()
        out = {k: float(v.detach()) for k, v in losses.items()}
        out["grad_norm"] = float(grad_norm)
        out["loss"] = float(loss.detach())
        return out

    # -- persistence --------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        state = {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                 "optimizer": self.optimizer.state_dict(),
                 "value_norm": self.value_norm.state_dict() if self.value_norm is not None else None}
        if self.obs_norm is not None:  # only then: the state of a learner without it is as it always was
            state["obs_norm"] = self.obs_norm.state_dict()
        if self.predictor is not None:
            state["predictor"] = self.predictor.state_dict()
            state["predictor_optimizer"] = self.predictor_optimizer.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        if "optimizer" in state and state["optimizer"] is not None:
            self.optimizer.load_state_dict(state["optimizer"])
        if self.value_norm is not None:
            self.value_norm.load_state_dict(state["value_norm"])
        if self.obs_norm is not None:
            if state.get("obs_norm") is None:
                raise KeyError("obs_norm: the state holds no input normalisation statistics")
            self.obs_norm.load_state_dict(state["obs_norm"])
        if self.predictor is not None:
            if "predictor" not in state:
                raise KeyError("predictor: the state holds no intent predictor")
            self.predictor.load_state_dict(state["predictor"])
            if state.get("predictor_optimizer") is not None:
                self.predictor_optimizer.load_state_dict(state["predictor_optimizer"])

    def weights(self) -> dict[str, Any]:
        """What a rollout worker needs: the networks and the value and input normalisers, no optimisers."""
        state = self.state_dict()
        state.pop("optimizer")
        state.pop("predictor_optimizer", None)
        return state

    def load_weights(self, weights: dict[str, Any]) -> None:
        """Take the :meth:`weights` of a learner of the same settings (a rollout worker's)."""
        self.load_state_dict(weights)


def build_batch(learner: PPOLearner, trajectories: list[Trajectory], ucvl: UCVLContext | None = None,
                rng: np.random.Generator | None = None) -> Batch:
    """GAE over the variant's TD target, then chunks of ``chunk_len`` steps.

    Trajectories are padded into ``[T_max, N]`` so that the targets and the GAE
    recursion run once for the whole batch; ``episode_end`` stops the recursion
    at each trip's last step, and a time-out bootstraps from its final value.
    A UCVL variant needs ``ucvl`` (the env's geometry) and ``rng`` (the joint
    intent samples): :mod:`uamp.algos.ucvl`.
    """
    if not trajectories:
        raise ValueError("no trajectories to learn from")
    cfg, variant = learner.config, learner.variant
    n = len(trajectories)
    t_max = max(tr.length for tr in trajectories)
    rewards = torch.zeros(t_max, n, dtype=torch.float64)
    values = torch.zeros(t_max, n, dtype=torch.float64)
    next_values = torch.zeros(t_max, n, dtype=torch.float64)
    terminated = torch.zeros(t_max, n, dtype=torch.float64)
    episode_end = torch.ones(t_max, n, dtype=torch.float64)  # padding steps end nothing real
    valid = torch.zeros(t_max, n, dtype=torch.float64)

    def to_value_space(x: np.ndarray) -> Tensor:
        t = torch.as_tensor(np.asarray(x, dtype=np.float64))
        return learner.value_norm.denormalize(t) if learner.value_norm is not None else t

    for j, tr in enumerate(trajectories):
        T = tr.length
        v = to_value_space(tr.values)
        rewards[:T, j] = torch.as_tensor(tr.rewards, dtype=torch.float64)
        values[:T, j] = v
        final = 0.0 if tr.terminated else float(to_value_space(np.array([tr.final_value]))[0])
        next_values[:T - 1, j] = v[1:]
        next_values[T - 1, j] = final
        terminated[T - 1, j] = 1.0 if tr.terminated else 0.0
        episode_end[:T - 1, j] = 0.0
        valid[:T, j] = 1.0
    extras, target_stats = variant.target.extras(learner, trajectories, ucvl, rng, t_max, next_values, terminated)
    advantages, returns = compute_advantages_and_returns(learner.td_target, rewards, values, next_values,
                                                         terminated, episode_end, cfg.gamma, cfg.gae_lambda,
                                                         extras)
    raw_returns = returns
    advantages = normalize_advantages(advantages, valid)
    if learner.value_norm is not None:
        learner.value_norm.update(returns, mask=valid)
        returns = learner.value_norm.normalize(returns)

    # Chunks: trip j's steps [s, s + L) with the hidden state recorded at s.
    L = cfg.chunk_len
    pieces: list[tuple[int, int]] = [(j, s) for j, tr in enumerate(trajectories) for s in range(0, tr.length, L)]
    m = len(pieces)
    example = trajectories[0]
    obs = np.zeros((L, m, example.obs.shape[1]), dtype=np.float32)
    critic_in = np.zeros((L, m, example.critic_in.shape[1]), dtype=np.float32)
    mask = np.ones((L, m, example.action_mask.shape[1]), dtype=np.int8)
    actions = np.zeros((L, m), dtype=np.int64)
    old_logp = np.zeros((L, m), dtype=np.float32)
    old_values = np.zeros((L, m), dtype=np.float32)
    adv = np.zeros((L, m), dtype=np.float32)
    ret = np.zeros((L, m), dtype=np.float32)
    val = np.zeros((L, m), dtype=np.float32)
    actor_h0 = np.zeros((m, example.actor_h.shape[1]), dtype=np.float32)
    critic_h0 = np.zeros((m, example.critic_h.shape[1]), dtype=np.float32)
    adv_np, ret_np = advantages.numpy(), returns.numpy()
    for c, (j, s) in enumerate(pieces):
        tr = trajectories[j]
        e = min(s + L, tr.length)
        k = e - s
        obs[:k, c] = tr.obs[s:e]
        critic_in[:k, c] = tr.critic_in[s:e]
        mask[:k, c] = tr.action_mask[s:e]
        actions[:k, c] = tr.actions[s:e]
        old_logp[:k, c] = tr.logp[s:e]
        old_values[:k, c] = tr.values[s:e]
        adv[:k, c] = adv_np[s:e, j]
        ret[:k, c] = ret_np[s:e, j]
        val[:k, c] = 1.0
        actor_h0[c] = tr.actor_h[s]
        critic_h0[c] = tr.critic_h[s]
    steps = int(valid.sum())
    stats = {"agent_steps": float(steps), "trajectories": float(n),
             "explained_variance": explained_variance(values, raw_returns, valid), **target_stats}
    t = torch.as_tensor
    return Batch(t(obs), t(critic_in), t(mask), t(actions), t(old_logp), t(old_values), t(adv), t(ret), t(val),
                 t(actor_h0), t(critic_h0), stats)


def explained_variance(values: Tensor, returns: Tensor, mask: Tensor) -> float:
    """1 - Var(R - V) / Var(R) over the masked entries (1 = perfect critic, <= 0 = useless)."""
    w = mask.bool()
    r, v = returns[w], values[w]
    var = float(r.var(unbiased=False)) if r.numel() > 1 else 0.0
    return math.nan if var == 0.0 else 1.0 - float((r - v).var(unbiased=False)) / var
