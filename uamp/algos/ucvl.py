"""Uncertainty-calibrated value learning in the PPO loop (paper eqs. 8-14, appendix algorithm).

For every recorded step ``t`` of an AV, with its augmented observation ô_t,
its primitive a_t and the predictor's distributions p_t^v of its HDV
neighbours:

1. ε_t from the distributions and the slot distances (eqs. 5-7,
   :func:`uamp.uncertainty.epsilon`);
2. the support: the most likely joint HDV intent, every single-vehicle
   deviation from it (:func:`uamp.uncertainty.deviation_support_batch`) and
   S joint intents sampled from the product distribution (8), with the
   nominal distribution on their distinct values
   (:func:`uamp.uncertainty.sampled_support_batch`); ``support='samples'``
   keeps the samples alone (wave 1);
3. for each, the counterfactual next observation õ_{t+1} = f(o_t, a_t, a_hdv)
   and whether the ego crashed on the way
   (:func:`uamp.algos.counterfactual.counterfactual_transition`);
4. the critic's value of each õ_{t+1}, or the crash's terminal value (the
   collision reward, ``-RewardConfig.collision``: nothing follows a crash) for
   a successor in which the ego crashed; the critic's intent part is the distribution
   the vehicle now in each slot had at t (carried by ``source_slot``): the
   predictor's next output would need the LSTM stepped on a state that never
   happened, and over one decision the distributions change little;
5. ``cf_values``, ``cf_probs`` and ``eps`` as the ``extras`` of the UCVL TD
   targets (:func:`uamp.uncertainty.ucvl_target_anchored` or
   :func:`~uamp.uncertainty.ucvl_target_literal`), which feed GAE unchanged.

The critic must see the local (augmented) observation, as the paper's
``V_phi(ô_t, i)``: a counterfactual global state cannot be built from one
AV's observation, and a recurrent critic has no state for a step that never
happened. :class:`uamp.algos.variants.Variant` enforces both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch

from uamp import metrics
from uamp.algos.counterfactual import counterfactual_pairs, ego_motion, transition_kwargs
from uamp.algos.ppo_config import UCVL_SUPPORTS  # the supports of the nominal distribution, re-exported
from uamp.algos.ppo_core import TDTarget
from uamp.config import EnvConfig
from uamp.env import features as F
from uamp.models.intent import hdv_mask, slot_distances_m
from uamp.primitives import N_PRIMITIVES
from uamp.uncertainty import (deviation_support_batch, epsilon, robust_expectation_batch, sample_joint_intents_batch,
                              sampled_support_batch, ucvl_target_anchored, ucvl_target_centred,
                              ucvl_target_literal)

UCVL_TARGETS: dict[str, TDTarget] = {"anchored": ucvl_target_anchored, "literal": ucvl_target_literal,
                                     "centred": ucvl_target_centred}
"""the calibrated TD targets by name (:data:`uamp.algos.ppo_config.UCVL_TARGET_NAMES`, the names the
settings accept): V(o') minus the robustness gap, the paper's eq. 13 as printed, or (a diagnostic, not
the paper's) V(o') minus the gap's departure from the batch's mean gap"""

CRITIC_CHUNK = 32768
"""counterfactual observations per critic forward pass (bounds memory)"""


@dataclass(frozen=True)
class UCVLContext:
    """What the counterfactuals need beyond the learner: the env's geometry and the method's settings."""

    transition: dict[str, Any]
    """keyword arguments of counterfactual_transition (transition_kwargs of the env config)"""
    radius_m: float
    lanes: int
    max_neighbors: int
    samples: int
    """S, joint intents sampled per step"""
    alpha_per_m: float
    """spatial decay of the proximity weights [1/m]"""
    append_intents: bool
    """the observation carries the distributions (augment 'intent'), so õ gets them too"""
    length_m: float = 1000.0
    """road length: the critic's progress input advances by the ego's distance / length"""
    support: str = "deviations"
    """one of :data:`UCVL_SUPPORTS`"""
    crash_value: float | None = None
    """value of a successor in which the ego crashed (None: the critic's, as wave 1)"""

    def __post_init__(self) -> None:
        if self.support not in UCVL_SUPPORTS:
            raise ValueError(f"support = {self.support!r}: one of {', '.join(UCVL_SUPPORTS)}")

    @classmethod
    def for_env(cls, config: EnvConfig, *, samples: int, alpha_per_m: float, append_intents: bool,
                support: str = "deviations", horizon_s: float | None = None,
                crashes: bool = True) -> "UCVLContext":
        """``crashes``: a successor in which the ego crashed is worth the collision reward."""
        return cls(transition_kwargs(config, horizon_s=horizon_s), config.perception_radius_m,
                   config.scenario.lanes, config.max_neighbors, samples, alpha_per_m, append_intents,
                   config.scenario.length_m, support, -float(config.reward.collision) if crashes else None)

    @classmethod
    def for_method(cls, config: EnvConfig, ppo: Any, *, append_intents: bool) -> "UCVLContext":
        """The context of a method's ``PPOConfig`` (its samples, decay, support, horizon and crashes)."""
        return cls.for_env(config, samples=ppo.ucvl_samples, alpha_per_m=ppo.uncertainty_alpha_per_m,
                           append_intents=append_intents, support=ppo.ucvl_support, horizon_s=ppo.ucvl_horizon_s,
                           crashes=ppo.ucvl_crashes)

    @property
    def base_dim(self) -> int:
        """Width of the physical observation (the env's, role gap features included)."""
        return F.obs_dim(self.max_neighbors, self.transition["lateral"], self.transition.get("role_gaps", False))

    def blocks(self, obs: np.ndarray) -> np.ndarray:
        """The ego and neighbour blocks of physical observations ``[M, base_dim]``: what the intent
        predictor's functions (the HDV mask, the slot distances) read."""
        return F.without_role_gaps(obs, self.max_neighbors, self.transition["lateral"])


class Counterfactuals(NamedTuple):
    """Per step: the radius, the support and the critic on it."""

    eps: np.ndarray  # [M] float64 in [0, 1]
    cf_probs: np.ndarray  # [M, W] nominal on the distinct support points, 0 = repeat / none
    cf_values: np.ndarray  # [M, W] V(õ) in value space (denormalised); the crash value where crash
    joint: np.ndarray  # [M, W, K] the support's joint intents (0 outside HDV slots): deviations, then samples
    crash: np.ndarray  # [M, W] bool, the ego crashed on the way to õ

    @property
    def has_support(self) -> np.ndarray:
        return self.cf_probs.sum(axis=1) > 0.0

    def nominal_and_robust(self) -> tuple[np.ndarray, np.ndarray]:
        """``E_P[V(õ)]`` and ``min_{Q in U} E_Q[V(õ)]`` per step; NaN where there is no HDV neighbour."""
        has = self.has_support
        nominal = np.full(len(self.eps), np.nan)
        robust = np.full(len(self.eps), np.nan)
        if has.any():
            p, v = self.cf_probs[has], self.cf_values[has]
            nominal[has] = (p * v).sum(axis=1)
            robust[has] = robust_expectation_batch(v, p, self.eps[has], support=p > 0.0)
        return nominal, robust


def step_epsilon(obs: np.ndarray, probs: np.ndarray, ctx: UCVLContext) -> np.ndarray:
    """ε of each step ``[M]`` from the physical observations ``[M, D0+]`` and distributions ``[M, K, A]``."""
    base = ctx.blocks(np.asarray(obs)[:, :ctx.base_dim])
    mask = hdv_mask(base, ctx.transition["lateral"])
    dist = slot_distances_m(base, radius_m=ctx.radius_m, lanes=ctx.lanes, lateral=ctx.transition["lateral"])
    p = np.where(mask[..., None], probs, 0.0)
    return epsilon(p, np.where(mask, dist, 0.0), mask, ctx.alpha_per_m)


def counterfactuals(critic_value, critic_in: np.ndarray, actions: np.ndarray, probs: np.ndarray,
                    ctx: UCVLContext, rng: np.random.Generator) -> Counterfactuals:
    """The UCVL quantities of ``M`` steps.

    Args:
        critic_value: ``x [B, C] -> V [B]`` in value space (denormalised).
        critic_in: ``[M, C]`` the critic's inputs: the (augmented) observation, physical
            part first, then the progress along the road (the last column; see
            :meth:`uamp.algos.variants.Variant.critic_inputs`).
        actions: ``[M]`` the primitives taken.
        probs: ``[M, K, A]`` the predictor's distributions at each step.
        ctx: geometry and settings.
        rng: draws the joint intents.
    """
    critic_in = np.asarray(critic_in, dtype=np.float32)
    obs, progress = critic_in[:, :-1], critic_in[:, -1]
    m = len(obs)
    k, n_a, s = ctx.max_neighbors, N_PRIMITIVES, ctx.samples
    if probs.shape != (m, k, n_a):
        raise ValueError(f"probs has shape {probs.shape}: expected ({m}, {k}, {n_a})")
    base = obs[:, :ctx.base_dim]
    mask = hdv_mask(ctx.blocks(base), ctx.transition["lateral"])
    probs = np.where(mask[..., None], np.asarray(probs, dtype=np.float64), 0.0)
    # Float32 softmax rows: renormalise in float64 so the sum checks hold to 1e-12.
    sums = probs.sum(axis=-1, keepdims=True)
    probs = np.where(mask[..., None], probs / np.where(sums > 0, sums, 1.0), 0.0)
    eps = step_epsilon(base, probs, ctx)
    joint = sample_joint_intents_batch(probs, mask, s, rng)  # drawn first: 'samples' draws as wave 1 did
    if ctx.support == "deviations":
        joint = np.concatenate([deviation_support_batch(probs, mask), joint], axis=1)
    s = joint.shape[1]  # W, the support's width
    cf_probs = sampled_support_batch(probs, mask, joint)
    # f and the critic once per distinct support point of a step: a repeated joint intent (a
    # sample equal to the mode or to a deviation, a deviation of a slot without an HDV) has the
    # same successor, its value the same number. f ignores the intents outside the HDV slots.
    first = first_equal_point(np.where(mask[:, None, :], joint, 0))  # [M, W]
    pair = np.flatnonzero(first.reshape(-1) == np.arange(m * s))  # the distinct points, step-major [U]
    pair_step = pair // s
    cf = counterfactual_pairs(base, np.asarray(actions, dtype=np.int64), pair_step, joint.reshape(m * s, k)[pair],
                              **ctx.transition)
    x = cf.obs  # [U, D0]
    if ctx.append_intents:
        src = cf.source_slot  # [U, K]
        carried = np.take_along_axis(probs[pair_step], np.maximum(src, 0)[..., None], axis=1)
        carried = np.where((src >= 0)[..., None], carried, 0.0).astype(np.float32)
        x = np.concatenate([x, carried.reshape(len(pair), k * n_a)], axis=1)
    if x.shape[1] != obs.shape[1]:
        raise ValueError(f"counterfactual observations have width {x.shape[1]} but the critic's inputs have "
                         f"{obs.shape[1]} + 1: UCVL needs a critic on the local observation and progress")
    tk = ctx.transition
    layout = F.ObservationLayout(ctx.max_neighbors, ctx.lanes, tk["speed_limit_mps"], ctx.radius_m, tk["lateral"],
                                 tk.get("role_gaps", False))
    ego_dist, _, _ = ego_motion(layout.decode(base).ego_speed_mps, np.asarray(actions),
                                speed_limit_mps=tk["speed_limit_mps"], interval_s=tk["interval_s"],
                                accel_mps2=tk["accel_mps2"], decel_mps2=tk["decel_mps2"], step_s=tk["step_s"])
    progress_next = np.minimum(progress + ego_dist / ctx.length_m, 1.0).astype(np.float32)
    flat = np.concatenate([x, progress_next[pair_step, None]], axis=1)
    values = np.concatenate([critic_value(flat[i:i + CRITIC_CHUNK]) for i in range(0, len(flat), CRITIC_CHUNK)]) \
        if len(flat) else np.zeros(0)
    # Every point takes its first equal point's successor: the index of that point among the distinct ones.
    distinct_index = np.full(m * s, -1, dtype=np.int64)
    distinct_index[pair] = np.arange(len(pair))
    of_point = distinct_index[first.reshape(-1)].reshape(m, s)
    values = values.astype(np.float64)[of_point] if len(pair) else np.zeros((m, s))
    crash = cf.crash[of_point] if len(pair) else np.zeros((m, s), dtype=bool)
    if ctx.crash_value is not None:
        values = np.where(crash, ctx.crash_value, values)
    return Counterfactuals(eps, cf_probs, values, joint, crash)


def first_equal_point(joint: np.ndarray) -> np.ndarray:
    """``[M, W]`` int64: for each point ``w`` of each step's support ``joint [M, W, K]``, the flat index
    ``m W + w'`` of the first point ``w' <= w`` of the same step with the same joint intent."""
    m, w, k = joint.shape
    flat = joint.reshape(m * w, k)
    step = np.repeat(np.arange(m), w)
    # Sort each step's points lexicographically; the sort is stable, so the first point of a group
    # of equal ones leads it (no integer encoding of the rows, so any K and A work).
    order = np.lexsort([flat[:, c] for c in range(k - 1, -1, -1)] + [step])  # the last key sorts first
    same = np.zeros(m * w, dtype=bool)
    same[1:] = (step[order][1:] == step[order][:-1]) & (flat[order][1:] == flat[order][:-1]).all(axis=1)
    leader = order[np.flatnonzero(~same)][np.cumsum(~same) - 1]  # each sorted point's group leader
    first = np.empty(m * w, dtype=np.int64)
    first[order] = leader
    return first.reshape(m, w)


def learner_critic_value(learner) -> Any:
    """``x [B, D] -> V [B]`` (value space) of a :class:`~uamp.algos.ppo.PPOLearner`'s feed-forward critic."""
    def value(x: np.ndarray) -> np.ndarray:
        v, _ = learner.value(x, learner.critic.initial_state(len(x)))
        t = torch.as_tensor(v, dtype=torch.float64)
        if learner.value_norm is not None:
            t = learner.value_norm.denormalize(t)
        return t.numpy()
    return value


def ucvl_extras(learner: Any, trajectories: list[Any], ctx: UCVLContext, rng: np.random.Generator,
                t_max: int, next_values: torch.Tensor, terminated: torch.Tensor
                ) -> tuple[dict[str, torch.Tensor], dict[str, float]]:
    """The UCVL target's extras for :func:`uamp.algos.ppo.build_batch`: ``cf_values``, ``cf_probs``
    ``[T_max, N, S]`` and ``eps`` ``[T_max, N]`` of every real step of ``trajectories``, and
    the diagnostics (``ucvl/...``)."""
    for tr in trajectories:
        if tr.intents is None:
            raise ValueError(f"trajectory of {tr.agent} has no intent distributions: UCVL needs the predictor's")
    critic_in = np.concatenate([tr.critic_in for tr in trajectories])
    cf = counterfactuals(learner_critic_value(learner), critic_in,
                         np.concatenate([tr.actions for tr in trajectories]),
                         np.concatenate([tr.intents for tr in trajectories]), ctx, rng)
    n, s = len(trajectories), cf.cf_values.shape[1]
    # Step i of the concatenation is decision t of trajectory j: its place in the [T_max, N] batch.
    lengths = np.array([tr.length for tr in trajectories])
    j = torch.from_numpy(np.repeat(np.arange(n), lengths))
    t = torch.from_numpy(np.arange(len(j)) - np.repeat(np.cumsum(lengths) - lengths, lengths))
    cf_values = torch.zeros(t_max, n, s, dtype=torch.float64)
    cf_probs = torch.zeros(t_max, n, s, dtype=torch.float64)
    eps = torch.zeros(t_max, n, dtype=torch.float64)
    cf_values[t, j] = torch.from_numpy(cf.cf_values)
    cf_probs[t, j] = torch.from_numpy(cf.cf_probs)
    eps[t, j] = torch.from_numpy(cf.eps)
    nominal, robust = cf.nominal_and_robust()
    has = cf.has_support
    # The observed next value of every step, in step order (for how far the counterfactuals sit from it).
    observed = next_values[t, j].numpy()
    live = (1.0 - terminated[t, j]).numpy() > 0.5
    sel = has & live
    stats = {"ucvl/eps_mean": float(cf.eps.mean()), "ucvl/eps_p90": float(np.quantile(cf.eps, 0.9)),
             "ucvl/support_mean": float((cf.cf_probs > 0).sum(axis=1)[has].mean()) if has.any() else 0.0,
             "ucvl/crash_mass_mean": float((cf.cf_probs * cf.crash).sum(axis=1)[has].mean()) if has.any() else 0.0,
             "ucvl/crash_steps": float(((cf.cf_probs > 0) & cf.crash).any(axis=1).mean()),
             "ucvl/gap_mean": float((nominal - robust)[sel].mean()) if sel.any() else 0.0,
             "ucvl/cf_minus_observed": float((nominal - observed)[sel].mean()) if sel.any() else 0.0}
    ttc = np.concatenate([tr.ttc_s if tr.ttc_s is not None else np.full(tr.length, np.inf) for tr in trajectories])
    soon = np.concatenate([crash_soon(tr.length, tr.collided) for tr in trajectories])
    stats.update(gap_diagnostics(nominal - robust, nominal, sel, ttc, soon))
    return {"cf_values": cf_values, "cf_probs": cf_probs, "eps": eps}, stats


TTC_NEAR_S = 5.0
"""a step whose time-to-collision with the leader is below this is 'near' in the gap diagnostics [s]"""
CRASH_SOON_STEPS = 3
"""the gap's crash AUC asks whether it rises in the last decisions (this many) before a collision"""


def crash_soon(length: int, collided: bool) -> np.ndarray:
    """``[length]`` bool: the decisions of a trip that lie within :data:`CRASH_SOON_STEPS` of its
    end, if it ended in a collision."""
    return (np.arange(length) >= length - CRASH_SOON_STEPS) if collided else np.zeros(length, dtype=bool)


def gap_diagnostics(gap: np.ndarray, nominal: np.ndarray, sel: np.ndarray, ttc_s: np.ndarray,
                    soon: np.ndarray) -> dict[str, float]:
    """Does the robustness gap matter where it should? Over the steps ``sel``: the gap relative to
    the value, ``sum(gap) / sum(|E_P V(õ)|)``, on steps whose time-to-collision with the leader
    ``ttc_s`` is below :data:`TTC_NEAR_S` and on the others; and the ROC AUC of the gap as a score
    for ``soon`` (:func:`crash_soon`: the AV collides within :data:`CRASH_SOON_STEPS` decisions;
    NaN without both kinds of step)."""
    ttc = np.asarray(ttc_s, dtype=np.float64)
    soon = np.asarray(soon, dtype=bool)
    out: dict[str, float] = {}
    for name, part in (("near", ttc < TTC_NEAR_S), ("far", ttc >= TTC_NEAR_S)):
        on = sel & part
        scale = float(np.abs(nominal[on]).sum())
        out[f"ucvl/gap_rel_{name}"] = float(gap[on].sum()) / scale if scale > 0 else math.nan
        out[f"ucvl/steps_{name}"] = float(on.sum())
        out[f"ucvl/gap_sum_{name}"] = float(gap[on].sum())  # the ratio's two sums, so that runs pool them
        out[f"ucvl/value_sum_{name}"] = scale
    out["ucvl/gap_crash_auc"] = metrics.roc_auc(gap[sel], soon[sel]) if sel.any() else math.nan
    out["ucvl/steps_before_crash"] = float((sel & soon).sum())
    return out


def training_gap_summary(rows: list[dict[str, Any]], last_fraction: float = 0.5) -> dict[str, float | None] | None:
    """The gap diagnostics of a training run, from its metrics rows (``metrics.jsonl``), over the
    last ``last_fraction`` of its iterations (the critic and the policy of the first ones are
    untrained): the gap relative to the value at TTC < 5 s and otherwise, pooled over those
    iterations (the sum of the gaps over the sum of |E_P V(õ)|), and the crash AUC of the gap, the
    mean of each iteration's (an AUC ranks steps of one critic) weighted by its steps before a
    crash. A figure without steps to score is None; the whole summary is None for a run without
    UCVL diagnostics."""
    if not 0.0 < last_fraction <= 1.0:
        raise ValueError(f"last_fraction = {last_fraction!r} must be in (0, 1]")
    rows = [r for r in rows if "ucvl/gap_sum_near" in r]
    if not rows:
        return None
    first = int(math.floor(len(rows) * (1.0 - last_fraction)))
    part = rows[first:]
    out: dict[str, float | None] = {"iterations": float(len(part)), "first_iteration": float(part[0].get("iteration", 0)),
                             "last_iteration": float(part[-1].get("iteration", 0))}
    for name in ("near", "far"):
        value = sum(r[f"ucvl/value_sum_{name}"] for r in part)
        out[f"gap_rel_{name}"] = sum(r[f"ucvl/gap_sum_{name}"] for r in part) / value if value > 0 else None
        out[f"steps_{name}"] = float(sum(r[f"ucvl/steps_{name}"] for r in part))
    scored = [(r["ucvl/gap_crash_auc"], r["ucvl/steps_before_crash"]) for r in part
              if r.get("ucvl/gap_crash_auc") is not None and math.isfinite(r["ucvl/gap_crash_auc"])
              and r["ucvl/steps_before_crash"] > 0]
    weight = sum(w for _, w in scored)
    out["gap_crash_auc"] = sum(a * w for a, w in scored) / weight if weight > 0 else None
    out["steps_before_crash"] = float(weight)
    return out
