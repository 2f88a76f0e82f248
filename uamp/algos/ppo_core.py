"""The pure numerical core of PPO: TD targets, GAE, the clipped losses and the value normaliser.

Everything here is a function of tensors (no env, no SUMO, no optimiser), so
each piece is tested against hand-computed numbers in
``tests/algos/test_ppo_core.py``. The PPO loop composes these parts; a variant
(for example the paper's uncertainty-calibrated TD target, UCVL) changes a
part, not the loop.

Conventions
-----------
* Time is the first axis: one agent's trajectory is ``[T]``, a batch of
  trajectories (agents or envs) is ``[T, B]``; any trailing batch axes
  ``[T, *B]`` work the same way. All per-step tensors of one call share a shape
  (mismatches raise instead of broadcasting, which would silently turn a
  ``[T]`` and a ``[T, 1]`` into a ``[T, T]``).
* ``terminated[t] = 1.0`` marks a true terminal of the MDP (arrival,
  collision, teleport): the bootstrap after it is 0. A time-out is *not* a
  terminal: it has ``terminated = 0`` and ``next_values[t]`` holds V of its
  final observation, so the target still bootstraps.
* ``episode_end[t] = 1.0`` marks the last step of a trajectory, terminated or
  truncated, so the GAE recursion never runs from one trajectory into the next.
* ``mask = 1.0`` for real (active) samples, ``0.0`` for padding; every mean is
  ``sum(x * mask) / max(sum(mask), 1)``.

Paper (section "Policy Optimization with Calibrated Values"):
``L(theta, phi) = E[min(r_t A_t, clip(r_t, 1-eps, 1+eps) A_t) + (V_phi(o_t) - R_t)^2]``
with ``r_t = pi_theta(a_t|o_t) / pi_theta_old(a_t|o_t)``,
``A_t = sum_l (gamma lambda)^l delta_{t+l}`` and ``delta_t = y_t - V_phi(o_t)``,
where ``y_t`` is the (pluggable) TD target. We minimise, so the surrogate is
negated; the value term is ``0.5 * MSE`` (or Huber) as in MAPPO's reference
implementation, the factor 0.5 being absorbed into the value-loss coefficient.
"""

from __future__ import annotations

from typing import Mapping, Protocol, runtime_checkable

import numpy as np
import torch
from torch import Tensor

from uamp.checks import require_same_shape

__all__ = [
    "OBS_NORM_CLIP",
    "OBS_NORM_EPSILON",
    "RunningMeanStd",
    "TDTarget",
    "ValueNorm",
    "compute_advantages_and_returns",
    "gae_from_targets",
    "huber",
    "masked_mean",
    "normalize_advantages",
    "ppo_losses",
    "standard_td_target",
    "standard_td_targets",
]

_NO_EXTRAS: Mapping[str, Tensor] = {}


def _require_unit_interval(name: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} = {value!r} must lie in [0, 1]")


def masked_mean(x: Tensor, mask: Tensor) -> Tensor:
    """``sum(x * mask) / max(sum(mask), 1)``: the mean over real samples, 0 when there are none."""
    return (x * mask).sum() / mask.sum().clamp(min=1.0)


# --------------------------------------------------------------------------- TD targets


def standard_td_targets(rewards: Tensor, next_values: Tensor, terminated: Tensor, gamma: float) -> Tensor:
    """The one-step TD target ``y_t = r_t + gamma * (1 - terminated_t) * V(s_{t+1})``.

    Args:
        rewards: ``[T]`` or ``[T, B]``, r_t.
        next_values: same shape, V(s_{t+1}); at a truncated last step, V of the final observation.
        terminated: same shape, 1.0 at a true terminal (the bootstrap is cut), else 0.0.
        gamma: discount factor in [0, 1].

    Returns:
        ``[T]`` or ``[T, B]``, y_t.
    """
    require_same_shape(rewards=rewards, next_values=next_values, terminated=terminated)
    _require_unit_interval("gamma", gamma)
    return rewards + gamma * (1.0 - terminated) * next_values


@runtime_checkable
class TDTarget(Protocol):
    """How a variant turns a rollout into the targets y_t of ``delta_t = y_t - V(s_t)``.

    ``extras`` carries whatever else the target needs, per step and shaped like
    ``rewards`` or with trailing feature axes (for UCVL, the uncertainty
    estimates); the standard target ignores it. The PPO loop calls the target
    it is given and never inspects it, so a new target needs no loop change.
    """

    def __call__(self, rewards: Tensor, next_values: Tensor, terminated: Tensor, gamma: float,
                 extras: Mapping[str, Tensor]) -> Tensor:
        ...


def standard_td_target(rewards: Tensor, next_values: Tensor, terminated: Tensor, gamma: float,
                       extras: Mapping[str, Tensor] = _NO_EXTRAS) -> Tensor:
    """:func:`standard_td_targets` with the :class:`TDTarget` signature (``extras`` is ignored)."""
    return standard_td_targets(rewards, next_values, terminated, gamma)


# --------------------------------------------------------------------------- GAE


def gae_from_targets(targets: Tensor, values: Tensor, episode_end: Tensor, gamma: float,
                     lam: float) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimation on given TD targets.

    ``delta_t = y_t - V(s_t)`` (the paper's delta with a pluggable y) and
    ``A_t = delta_t + gamma * lam * (1 - episode_end_t) * A_{t+1}``, which is the
    paper's ``A_t = sum_l (gamma lam)^l delta_{t+l}`` truncated at the end of
    each trajectory. The bootstrap of the last step lives in ``y_t`` (see
    :func:`standard_td_targets`), so truncation needs nothing here.

    Call under ``torch.no_grad()`` (or with detached values): advantages and
    returns are constants of the PPO update.

    Args:
        targets: ``[T]`` or ``[T, B]``, y_t.
        values: same shape, V(s_t) (denormalised if a :class:`ValueNorm` is used).
        episode_end: same shape, 1.0 at the last step of a trajectory (terminated or truncated).
        gamma: discount factor in [0, 1].
        lam: GAE lambda in [0, 1].

    Returns:
        ``(advantages, returns)``, both shaped like ``values``, with ``returns = advantages + values``.
    """
    require_same_shape(targets=targets, values=values, episode_end=episode_end)
    _require_unit_interval("gamma", gamma)
    _require_unit_interval("lam", lam)
    deltas = targets - values  # [T, *B]
    continues = 1.0 - episode_end  # [T, *B]
    advantages = torch.empty_like(deltas)  # [T, *B]
    next_advantage = torch.zeros_like(deltas[0])  # [*B], A_T = 0 past the rollout
    for t in range(deltas.shape[0] - 1, -1, -1):
        next_advantage = deltas[t] + gamma * lam * continues[t] * next_advantage
        advantages[t] = next_advantage
    return advantages, advantages + values


def compute_advantages_and_returns(td_target: TDTarget, rewards: Tensor, values: Tensor, next_values: Tensor,
                                   terminated: Tensor, episode_end: Tensor, gamma: float, lam: float,
                                   extras: Mapping[str, Tensor] = _NO_EXTRAS) -> tuple[Tensor, Tensor]:
    """``gae_from_targets(td_target(...), ...)``: the one place the loop meets the TD target.

    All per-step tensors are ``[T]`` or ``[T, B]``; a terminal step must also end
    its trajectory (``terminated <= episode_end``), otherwise the recursion
    would carry advantages across a terminal.
    """
    require_same_shape(rewards=rewards, values=values, next_values=next_values, terminated=terminated,
                        episode_end=episode_end)
    if bool((terminated > episode_end).any()):
        raise ValueError("terminated is 1 at a step where episode_end is 0: every terminal step must also "
                         "end its trajectory")
    targets = td_target(rewards, next_values, terminated, gamma, extras)  # [T, *B]
    return gae_from_targets(targets, values, episode_end, gamma, lam)


# --------------------------------------------------------------------------- losses


def huber(error: Tensor, delta: float) -> Tensor:
    """Elementwise Huber loss: ``0.5 e^2`` for ``|e| <= delta``, ``delta (|e| - delta / 2)`` beyond."""
    abs_error = error.abs()
    return torch.where(abs_error <= delta, 0.5 * error ** 2, delta * (abs_error - 0.5 * delta))


def ppo_losses(new_logp: Tensor, old_logp: Tensor, advantages: Tensor, entropy: Tensor, values: Tensor,
               old_values: Tensor, returns: Tensor, mask: Tensor, *, clip_eps: float,
               value_clip_eps: float | None, huber_delta: float | None) -> dict[str, Tensor]:
    """The PPO losses and diagnostics of one minibatch, every mean over the real samples of ``mask``.

    All inputs share one shape (``[N]`` flat or ``[T, B]``): log-probabilities of
    the taken actions under the current and the rollout policy, (normalised)
    advantages, the current policy's entropy, the current and the rollout
    value predictions, the return targets (in the value head's space: already
    normalised if a :class:`ValueNorm` is used) and the mask.

    Returns:
        ``policy_loss``: ``-mean(min(r A, clip(r, 1-eps, 1+eps) A))``, the paper's surrogate negated.
        ``value_loss``: ``mean(l(R - V))`` with ``l(e) = 0.5 e^2``, or Huber with ``huber_delta``; with
        ``value_clip_eps`` the MAPPO/PPO2 clipped form ``mean(max(l(R - V), l(R - V_clip)))``,
        ``V_clip = V_old + clip(V - V_old, -value_clip_eps, value_clip_eps)``.
        ``entropy``: ``mean(entropy)`` (with gradient, for the entropy bonus).
        ``approx_kl``: ``mean((r - 1) - log r)``, the low-variance unbiased KL(old || new) estimator (detached).
        ``clip_fraction``: share of samples with ``|r - 1| > clip_eps`` (detached).
        All values are 0-dim tensors.
    """
    require_same_shape(new_logp=new_logp, old_logp=old_logp, advantages=advantages, entropy=entropy,
                        values=values, old_values=old_values, returns=returns, mask=mask)
    if not clip_eps > 0.0:
        raise ValueError(f"clip_eps = {clip_eps!r} must be > 0")
    if value_clip_eps is not None and not value_clip_eps > 0.0:
        raise ValueError(f"value_clip_eps = {value_clip_eps!r} must be > 0 or None (no value clipping)")
    if huber_delta is not None and not huber_delta > 0.0:
        raise ValueError(f"huber_delta = {huber_delta!r} must be > 0 or None (squared error)")

    log_ratio = new_logp - old_logp  # [*S]
    ratio = log_ratio.exp()  # [*S], r_t(theta)
    surrogate = ratio * advantages
    clipped_surrogate = ratio.clamp(1.0 - clip_eps, 1.0 + clip_eps) * advantages
    policy_loss = -masked_mean(torch.min(surrogate, clipped_surrogate), mask)

    def value_error_loss(error: Tensor) -> Tensor:
        return 0.5 * error ** 2 if huber_delta is None else huber(error, huber_delta)

    per_sample_value_loss = value_error_loss(returns - values)  # [*S]
    if value_clip_eps is not None:
        clipped_values = old_values + (values - old_values).clamp(-value_clip_eps, value_clip_eps)
        per_sample_value_loss = torch.max(per_sample_value_loss, value_error_loss(returns - clipped_values))
    value_loss = masked_mean(per_sample_value_loss, mask)

    with torch.no_grad():
        approx_kl = masked_mean((ratio - 1.0) - log_ratio, mask)
        clip_fraction = masked_mean(((ratio - 1.0).abs() > clip_eps).to(ratio.dtype), mask)

    return {
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": masked_mean(entropy, mask),
        "approx_kl": approx_kl,
        "clip_fraction": clip_fraction,
    }


def normalize_advantages(adv: Tensor, mask: Tensor) -> Tensor:
    """``(adv - mean) / (std + 1e-8)`` with mean and std over the masked entries; padding becomes 0.

    The std is the population one (``ddof = 0``), as MAPPO's ``np.nanstd`` over
    active entries. Shapes: ``adv`` and ``mask`` alike, any shape.
    """
    if adv.shape != mask.shape:
        raise ValueError(f"mask has shape {tuple(mask.shape)} but adv has {tuple(adv.shape)}")
    mean = masked_mean(adv, mask)
    std = masked_mean((adv - mean) ** 2, mask).sqrt()
    return (adv - mean) / (std + 1e-8) * mask


# --------------------------------------------------------------------------- value normalisation


class ValueNorm(torch.nn.Module):
    """Running normaliser of value targets, as ``ValueNorm`` in MAPPO's reference implementation.

    Keeps exponential moving averages of the batch mean and mean-square with
    weight ``beta`` per :meth:`update` and a debiasing term (the running sum of
    weights, ``1 - beta^n`` after n updates) that removes the bias towards the
    zero initialisation, as in Adam. ``var = E[x^2] - E[x]^2`` is clamped to
    ``>= min_var`` so that near-constant targets are not blown up.

    Statistics have shape ``shape`` (``()``: one mean and variance for all
    entries); :meth:`update` reduces over every leading axis of its input. The
    state is three float64 buffers (float64 because ``1 - beta = 1e-5`` leaves
    few significant digits in float32), so ``state_dict`` round-trips; outputs
    have the dtype of the input.
    """

    running_mean: Tensor
    running_mean_sq: Tensor
    debiasing_term: Tensor

    def __init__(self, shape: tuple[int, ...] = (), beta: float = 0.99999, epsilon: float = 1e-5,
                 min_var: float = 1e-2) -> None:
        super().__init__()
        if not 0.0 < beta < 1.0:
            raise ValueError(f"beta = {beta!r} must lie in (0, 1)")
        self.shape = tuple(shape)
        self.beta = beta
        self.epsilon = epsilon
        self.min_var = min_var
        self.register_buffer("running_mean", torch.zeros(self.shape, dtype=torch.float64))
        self.register_buffer("running_mean_sq", torch.zeros(self.shape, dtype=torch.float64))
        self.register_buffer("debiasing_term", torch.zeros((), dtype=torch.float64))

    def _reduced_axes(self, x: Tensor) -> tuple[int, ...]:
        lead = x.dim() - len(self.shape)
        if lead < 0 or tuple(x.shape[lead:]) != self.shape:
            raise ValueError(f"input of shape {tuple(x.shape)} does not end in the statistics' shape {self.shape}")
        return tuple(range(lead))

    def running_mean_var(self) -> tuple[Tensor, Tensor]:
        """The debiased mean and variance, each of ``shape`` (float64)."""
        debias = self.debiasing_term.clamp(min=self.epsilon)
        mean = self.running_mean / debias
        mean_sq = self.running_mean_sq / debias
        var = (mean_sq - mean ** 2).clamp(min=self.min_var)
        return mean, var

    @torch.no_grad()
    def update(self, x: Tensor, mask: Tensor | None = None) -> None:
        """Fold the batch ``x`` (``[*N, *shape]``) into the statistics; ``mask`` (``[*N]``) drops padding."""
        axes = self._reduced_axes(x)
        x64 = x.detach().to(self.running_mean.device, torch.float64)
        if mask is None:
            batch_mean = x64.mean(dim=axes)
            batch_mean_sq = (x64 ** 2).mean(dim=axes)
        else:
            if tuple(mask.shape) != tuple(x.shape[:len(axes)]):
                raise ValueError(f"mask has shape {tuple(mask.shape)} but x has leading shape "
                                 f"{tuple(x.shape[:len(axes)])}")
            m = mask.detach().to(x64).reshape(mask.shape + (1,) * len(self.shape))
            count = m.sum(dim=axes)
            if not bool((count > 0).all()):
                return  # nothing real to learn from
            batch_mean = (x64 * m).sum(dim=axes) / count
            batch_mean_sq = (x64 ** 2 * m).sum(dim=axes) / count
        weight = self.beta
        self.running_mean.mul_(weight).add_(batch_mean * (1.0 - weight))
        self.running_mean_sq.mul_(weight).add_(batch_mean_sq * (1.0 - weight))
        self.debiasing_term.mul_(weight).add_(1.0 - weight)

    def normalize(self, x: Tensor) -> Tensor:
        """``(x - mean) / sqrt(var)``, shaped and typed like ``x``."""
        self._reduced_axes(x)
        mean, var = self.running_mean_var()
        return ((x.to(torch.float64) - mean) / var.sqrt()).to(x.dtype)

    def denormalize(self, x: Tensor) -> Tensor:
        """``x * sqrt(var) + mean``, the inverse of :meth:`normalize`, shaped and typed like ``x``."""
        self._reduced_axes(x)
        mean, var = self.running_mean_var()
        return (x.to(torch.float64) * var.sqrt() + mean).to(x.dtype)


# --------------------------------------------------------------------------- input normalisation

OBS_NORM_CLIP = 10.0
"""normalised inputs are clipped to +-this (Stable-Baselines3's VecNormalize ``clip_obs``)"""
OBS_NORM_EPSILON = 1e-8
"""added to the variance before its square root, so a constant feature is not divided by 0"""


class RunningMeanStd(torch.nn.Module):
    """Per-feature running mean and variance of every row seen, and the normalisation they give:
    ``clip((x - mean) / sqrt(var + epsilon), -clip, clip)`` (PPOConfig.obs_norm; docs/design.md,
    "Input normalisation").

    :meth:`update` folds in a batch ``[N, D]`` by the parallel algorithm of Chan et al. (the
    ``RunningMeanStd`` of OpenAI Baselines and Stable-Baselines3), so after any sequence of
    batches the statistics are the mean and the population variance (ddof 0) of all their rows,
    to float64 rounding. Before the first batch there are no samples: mean 0 and variance 1,
    which leaves inputs as they are (Baselines starts from a count of 1e-4 instead, which weighs
    that prior in a little; here the first batch replaces it). The state is three float64 buffers
    (``mean``, ``var``, ``count``), so ``state_dict`` round-trips through checkpoints.

    Normalising is float32 arithmetic on the float32 mean and ``sqrt(var + epsilon)`` of
    :meth:`float32_parameters`, the same operations in torch (:meth:`normalize`) and numpy
    (:meth:`normalize_numpy`), so the two give the same bits.
    """

    mean: Tensor
    var: Tensor
    count: Tensor

    def __init__(self, dim: int, epsilon: float = OBS_NORM_EPSILON, clip: float = OBS_NORM_CLIP) -> None:
        super().__init__()
        if not (isinstance(dim, int) and dim >= 0):
            raise ValueError(f"dim = {dim!r} must be an integer >= 0")
        if not (epsilon > 0.0 and clip > 0.0):
            raise ValueError(f"epsilon = {epsilon!r} and clip = {clip!r} must be positive")
        self.dim, self.epsilon, self.clip = dim, float(epsilon), float(clip)
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: Tensor | np.ndarray) -> None:
        """Fold the rows of ``x`` ``[N, D]`` into the statistics (no rows: nothing changes)."""
        x64 = torch.as_tensor(np.asarray(x, dtype=np.float64) if not isinstance(x, Tensor) else x,
                              dtype=torch.float64)
        if x64.dim() != 2 or x64.shape[1] != self.dim:
            raise ValueError(f"x has shape {tuple(x64.shape)}: expected [N, {self.dim}]")
        n = x64.shape[0]
        if n == 0:
            return
        batch_mean = x64.mean(dim=0)
        batch_var = x64.var(dim=0, unbiased=False)
        if float(self.count) == 0.0:  # no samples yet: the batch's own moments, exactly
            self.mean.copy_(batch_mean)
            self.var.copy_(batch_var)
            self.count.fill_(float(n))
            return
        count = self.count.clone()
        total = count + n
        delta = batch_mean - self.mean
        m2 = self.var * count + batch_var * n + delta ** 2 * count * n / total
        self.mean.add_(delta * n / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def float32_parameters(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, sqrt(var + epsilon)) ``[D]`` as float32 arrays: what normalising subtracts and divides by."""
        with torch.no_grad():
            return (self.mean.numpy().astype(np.float32),
                    np.sqrt(self.var.numpy() + self.epsilon).astype(np.float32))

    def normalize(self, x: Tensor) -> Tensor:
        """``x [..., D]`` normalised and clipped, float32."""
        mean, std = (torch.from_numpy(a) for a in self.float32_parameters())
        return ((x.to(torch.float32) - mean) / std).clamp(-self.clip, self.clip)

    def normalize_numpy(self, x: np.ndarray) -> np.ndarray:
        """:meth:`normalize` in numpy, bit for bit (float32)."""
        return normalize_numpy(x, *self.float32_parameters(), self.clip)


def normalize_numpy(x: np.ndarray, mean: np.ndarray, std: np.ndarray, clip: float = OBS_NORM_CLIP) -> np.ndarray:
    """``clip((x - mean) / std, -clip, clip)`` in float32, with the float32 ``mean`` and ``std`` of
    :meth:`RunningMeanStd.float32_parameters` (a frozen copy for acting)."""
    z = (np.asarray(x, dtype=np.float32) - mean) / std
    return np.clip(z, np.float32(-clip), np.float32(clip))
