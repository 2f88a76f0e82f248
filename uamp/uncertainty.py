"""Proximity-aware intent uncertainty and the uncertainty-calibrated TD targets (UCVL).

This module owns the numerical core of the paper's method section, as pure
functions of arrays (no env, no SUMO, no networks):

* the per-HDV intent entropy, the proximity weights and their weighted sum
  epsilon, the radius of the uncertainty set (section "Proximity-aware
  Uncertainty Estimator");
* the nominal joint intent distribution as the product of the per-HDV
  predictions, sampled, and its restriction to the sampled support (section
  "Uncertainty-Guided Joint Intent Distribution");
* the exact inner minimum ``min_{Q in U} E_Q[V]`` over a total-variation
  ball, and the two calibrated TD targets built on it (section
  "Uncertainty-Calibrated Value Learning"), with the signature of
  :class:`uamp.algos.ppo_core.TDTarget` so that they plug into
  ``compute_advantages_and_returns`` unchanged.

Per-step work (entropy, weights, epsilon, sampling) is numpy; the batch
minimum and the TD targets are torch, so that they run on the learner's
tensors.

Equation numbers are those of the compiled paper (``paper/uamp-paper.tex``,
counting the objective J of the preliminaries as (1)):
(5) entropy, (6) proximity weights, (7) epsilon, (8) nominal joint
distribution, (9) the TV uncertainty set, (11)-(12) the value bias and its
bound ``2 eps (V_max - V_min)``, (13) the calibrated TD target, (14) the
expectation over joint intents, (15) the transition model f.

Design choices the paper leaves open (docs/design.md, "What the paper leaves open")
----------------------------------------------------------
* **epsilon is normalised by ln|A|.** Entropy (5) is in nats, in
  ``[0, ln|A|]`` (``ln 5 = 1.609`` for the five primitives), but (9) uses
  epsilon as a total-variation radius, and a TV distance never exceeds 1. We
  therefore use ``eps = sum_v w_v H_v / ln|A|``: a convex combination of
  normalised entropies, so ``eps`` lies in ``[0, 1]``, is 0 for confident
  (one-hot) predictions and 1 when every HDV's prediction is uniform, where
  the ball is the whole simplex and the target is the worst case on the
  support. Without it every eps above 1 would be the same, whole-simplex ball.
* **The proximity softmax (6) runs over the HDV neighbours only** (the nodes
  of the interaction graph are HDVs, and only they carry an entropy), so the
  weights of one ego sum to 1 and an ego with no HDV neighbour has
  ``eps = 0``.
* **The TV ball is centred on the nominal distribution on the sampled
  support.** The product distribution (8) lives on ``|A|^K`` joint intents;
  the paper evaluates the minimum "via sampling-based evaluation of joint
  actions". Our support is the most likely joint intent, every
  single-vehicle deviation from it (:func:`deviation_support_batch`), and S
  joint intents sampled from (8); we keep the distinct ones and give each its
  exact product probability renormalised on that support
  (:func:`sampled_support_batch`). The minimum over the ball around that
  distribution is then computed exactly (:func:`robust_expectation`), not by
  a heuristic. The deviations keep the support from collapsing onto one
  point when the predictor is confident, and keep the rare intents (a lane
  change) in it; as the samples cover the rest, the nominal tends to (8).
* **Two targets** (:func:`ucvl_target_literal`, :func:`ucvl_target_anchored`):
  the paper's literal (13), and one anchored on the observed next state minus
  the robustness gap, which is exactly the standard target at ``eps = 0``.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
import torch
from torch import Tensor

from uamp.checks import require_same_shape
from uamp.config import DEFAULT_ALPHA_PER_M  # the default decay of the proximity weights (6), re-exported

__all__ = [
    "DEFAULT_ALPHA_PER_M",
    "PROB_SUM_ATOL",
    "deviation_support_batch",
    "entropy_nats",
    "epsilon",
    "proximity_weights",
    "robust_expectation",
    "robust_expectation_batch",
    "sample_joint_intents",
    "sample_joint_intents_batch",
    "sampled_support",
    "sampled_support_batch",
    "ucvl_target_anchored",
    "ucvl_target_centred",
    "ucvl_target_literal",
]


PROB_SUM_ATOL: float = 1e-6
"""How far a probability vector's sum may be from 1 (float64 inputs; float32
inputs get ``4 M`` float32 ulps if that is larger, see :func:`_sum_tolerance`)."""

EXTRAS_KEYS: tuple[str, ...] = ("cf_values", "cf_probs", "eps")
"""The ``extras`` the UCVL targets read (see :func:`ucvl_target_literal`)."""


# --------------------------------------------------------------------------- validation helpers


def _sum_tolerance(dtype: np.dtype | torch.dtype, support_size: int) -> float:
    """Tolerance on ``|sum(p) - 1|``: :data:`PROB_SUM_ATOL`, or 4 ulps per term for low-precision floats.

    A float32 softmax over 64 support points can be 1e-6 off by rounding
    alone; rejecting it would make the check fire on correct data.
    """
    if isinstance(dtype, torch.dtype):
        ulp = torch.finfo(dtype).eps if dtype.is_floating_point else 0.0
    else:
        ulp = float(np.finfo(dtype).eps) if np.issubdtype(dtype, np.floating) else 0.0
    return max(PROB_SUM_ATOL, 4.0 * support_size * ulp)


def _as_float_array(name: str, x: np.ndarray | float) -> np.ndarray:
    try:
        array = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be numeric, got {type(x).__name__}: {error}") from None
    return array


def _require_shape(name: str, array: np.ndarray, expected: tuple[int, ...], expected_name: str) -> None:
    if array.shape != expected:
        raise ValueError(f"{name} has shape {array.shape} but {expected_name} has {expected}: they must match")


def _check_distribution_rows(name: str, probs: np.ndarray, rows: np.ndarray | None, tol: float) -> None:
    """Raise unless ``probs[..., :]`` is finite, non-negative and sums to 1 on the selected rows."""
    selected = probs if rows is None else probs[rows]  # [R, A]
    if selected.size == 0:
        return
    if not np.isfinite(selected).all():
        raise ValueError(f"{name} contains non-finite entries: probabilities must be finite")
    if (selected < 0.0).any():
        raise ValueError(f"{name} has a negative entry ({selected.min()!r}): probabilities must be >= 0")
    sums = selected.sum(axis=-1)
    worst = float(np.abs(sums - 1.0).max())
    if worst > tol:
        raise ValueError(f"{name} rows must sum to 1 (within {tol:g}); one sums to "
                         f"{float(sums.flat[np.abs(sums - 1.0).argmax()])!r}")


def _check_radius(name: str, eps: np.ndarray) -> None:
    if not np.isfinite(eps).all() or (eps < 0.0).any() or (eps > 1.0).any():
        bad = eps[~(np.isfinite(eps) & (eps >= 0.0) & (eps <= 1.0))].flat[0]
        raise ValueError(f"{name} = {float(bad)!r} must lie in [0, 1] (a total-variation radius)")


# --------------------------------------------------------------------------- uncertainty (5)-(7)


def entropy_nats(probs: np.ndarray) -> np.ndarray:
    """Entropy ``H = -sum_a p(a) ln p(a)`` over the last axis, in nats, with ``0 ln 0 = 0`` (eq. 5).

    Args:
        probs: ``[..., A]`` non-negative probabilities (each row a distribution;
            an all-zero padding row has entropy 0).

    Returns:
        ``[...]`` float64 entropies, in ``[0, ln A]`` for distributions.
    """
    p = _as_float_array("probs", probs)  # [..., A]
    if p.ndim == 0:
        raise ValueError("probs is a scalar: expected [..., A] with the actions on the last axis")
    if not np.isfinite(p).all() or (p < 0.0).any():
        raise ValueError("probs must be finite and >= 0")
    # where p = 0 the term is 0 (the limit of p ln p); log is only taken where p > 0.
    log_p = np.log(np.where(p > 0.0, p, 1.0))  # [..., A]
    return -(p * log_p).sum(axis=-1) + 0.0  # + 0.0 turns -0.0 into 0.0


def proximity_weights(dist_m: np.ndarray, mask: np.ndarray,
                      alpha_per_m: float = DEFAULT_ALPHA_PER_M) -> np.ndarray:
    """Proximity weights ``w_v = exp(-alpha d_v) / sum_u exp(-alpha d_u)`` over the masked neighbours (eq. 6).

    Args:
        dist_m: ``[..., K]`` Euclidean distance from the ego to each neighbour [m];
            entries outside ``mask`` are ignored (may be padding, even NaN).
        mask: ``[..., K]`` bool (or 0/1), True for the neighbours the softmax runs over
            (the HDV neighbours, see the module docstring).
        alpha_per_m: spatial decay alpha >= 0 [1/m] (0 gives equal weights).

    Returns:
        ``[..., K]`` float64 weights: summing to 1 over the masked entries, 0 elsewhere,
        and all 0 on a row whose mask is empty.
    """
    dist = _as_float_array("dist_m", dist_m)  # [..., K]
    valid = _as_mask("mask", mask, dist.shape, "dist_m")  # [..., K]
    if not (isinstance(alpha_per_m, (int, float, np.floating, np.integer)) and math.isfinite(alpha_per_m)
            and alpha_per_m >= 0.0):
        raise ValueError(f"alpha_per_m = {alpha_per_m!r} must be a finite decay rate >= 0 [1/m]")
    if dist.ndim == 0:
        raise ValueError("dist_m is a scalar: expected [..., K] with the neighbours on the last axis")
    masked = dist[valid]
    if not np.isfinite(masked).all() or (masked < 0.0).any():
        raise ValueError("dist_m must be finite and >= 0 [m] on the masked neighbours")
    logits = np.where(valid, -float(alpha_per_m) * np.where(valid, dist, 0.0), -np.inf)  # [..., K]
    # Subtract the row maximum before exp (numerically stable softmax); an empty
    # row has max -inf, replaced by 0 so that its weights come out exp(-inf) = 0.
    row_max = logits.max(axis=-1, keepdims=True)  # [..., 1]
    row_max = np.where(np.isfinite(row_max), row_max, 0.0)
    unnormalised = np.exp(logits - row_max)  # [..., K], 0 off the mask
    total = unnormalised.sum(axis=-1, keepdims=True)  # [..., 1], >= 1 on a non-empty row
    return unnormalised / np.where(total > 0.0, total, 1.0)


def _as_mask(name: str, mask: np.ndarray, shape: tuple[int, ...], shape_name: str) -> np.ndarray:
    array = np.asarray(mask)
    _require_shape(name, array, shape, shape_name)
    if array.dtype != np.bool_:
        if not np.isin(array, (0, 1)).all():
            raise ValueError(f"{name} must be boolean (or 0/1)")
        array = array.astype(bool)
    return array


def epsilon(probs: np.ndarray, dist_m: np.ndarray, mask: np.ndarray,
            alpha_per_m: float = DEFAULT_ALPHA_PER_M) -> np.ndarray:
    """The proximity-aware uncertainty radius ``eps = sum_v w_v H_v / ln|A|`` in [0, 1] (eqs. 5-7).

    The paper's (7) is ``sum_v w_v H_v`` in nats; dividing by ``ln|A|`` makes it a
    valid total-variation radius (module docstring; docs/design.md, "Uncertainty radius").

    Args:
        probs: ``[..., K, A]`` predicted intent distribution of each of K neighbours over
            the A >= 2 primitives; rows outside ``mask`` are ignored.
        dist_m: ``[..., K]`` ego-to-neighbour distance [m].
        mask: ``[..., K]`` True for the HDV neighbours (real, not padding, not an AV).
        alpha_per_m: spatial decay of the proximity weights [1/m].

    Returns:
        ``[...]`` float64 radii in [0, 1]; 0 where there is no HDV neighbour.
    """
    p = _as_float_array("probs", probs)  # [..., K, A]
    if p.ndim < 2:
        raise ValueError(f"probs has shape {p.shape}: expected [..., K, A] (neighbours, actions)")
    num_actions = p.shape[-1]
    if num_actions < 2:
        raise ValueError(f"probs has {num_actions} action(s) on its last axis: need |A| >= 2 "
                         "(ln|A| normalises the entropy)")
    valid = _as_mask("mask", mask, p.shape[:-1], "probs[..., :, 0]")  # [..., K]
    _require_shape("dist_m", np.asarray(dist_m), p.shape[:-1], "probs[..., :, 0]")
    _check_distribution_rows("probs", p, valid, _sum_tolerance(np.asarray(probs).dtype, num_actions))
    weights = proximity_weights(dist_m, valid, alpha_per_m)  # [..., K], eq. (6)
    entropy = entropy_nats(np.where(valid[..., None], p, 0.0))  # [..., K], eq. (5)
    eps = (weights * entropy).sum(axis=-1) / math.log(num_actions)  # [...], eq. (7) / ln|A|
    # Rounding can put a uniform prediction a few ulps above ln|A|.
    return np.clip(eps, 0.0, 1.0)


# --------------------------------------------------------------------------- joint intents (8)


def sample_joint_intents(probs: np.ndarray, n_samples: int, rng: np.random.Generator) -> np.ndarray:
    """Sample joint intents from the product ``P(a) = prod_v p_v(a_v)`` of the per-HDV predictions (eq. 8).

    Each HDV's intent is drawn independently (the paper's conditional
    independence given the observation); an intent of probability 0 is never drawn.

    Args:
        probs: ``[K, A]`` intent distribution of each of the K HDV neighbours.
        n_samples: S >= 1, the number of joint intents to draw.
        rng: the numpy generator to draw from (seeded by the caller).

    Returns:
        ``[S, K]`` int64 intents, column v drawn from ``probs[v]``.
    """
    p = _as_float_array("probs", probs)  # [K, A]
    if p.ndim != 2 or p.shape[1] < 1:
        raise ValueError(f"probs has shape {p.shape}: expected [K, A] (HDVs, actions)")
    _check_distribution_rows("probs", p, None, _sum_tolerance(np.asarray(probs).dtype, p.shape[1]))
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise ValueError(f"n_samples = {n_samples!r} must be an integer >= 1")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    # Inverse-CDF sampling, vectorised over HDVs. Dividing by the last entry makes
    # it exactly 1 > u, so the index stays below A, and a zero-probability intent
    # (a flat step of the CDF) is never hit -- as numpy's Generator.choice does.
    cdf = np.cumsum(p, axis=1)  # [K, A]
    cdf = cdf / cdf[:, -1:]
    u = rng.random((int(n_samples), p.shape[0]))  # [S, K]
    return (u[:, :, None] >= cdf[None, :, :]).sum(axis=2).astype(np.int64)  # [S, K]


def sampled_support(probs: np.ndarray, joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct sampled joint intents and the nominal distribution on them.

    The nominal probability of a joint intent is its exact product probability
    (8), renormalised over the distinct sampled intents: the product
    distribution conditioned on the sampled support. This is the centre of the
    TV ball (9) on which the inner minimum of (13) is taken. It is not the
    empirical frequency of the samples: the exact probabilities are known and
    have no sampling noise; the samples only choose the support. With enough
    samples the support is all ``A^K`` joint intents and the nominal is (8).

    Args:
        probs: ``[K, A]`` per-HDV intent distributions.
        joint: ``[S, K]`` integer joint intents (e.g. from :func:`sample_joint_intents`).

    Returns:
        ``(unique_joint [U, K] int64, nominal [U] float64)``: distinct rows of
        ``joint`` in lexicographic order, and probabilities summing to 1.
    """
    p = _as_float_array("probs", probs)  # [K, A]
    if p.ndim != 2:
        raise ValueError(f"probs has shape {p.shape}: expected [K, A] (HDVs, actions)")
    _check_distribution_rows("probs", p, None, _sum_tolerance(np.asarray(probs).dtype, p.shape[1]))
    intents = np.asarray(joint)
    if intents.ndim != 2 or intents.shape[1] != p.shape[0] or intents.shape[0] < 1:
        raise ValueError(f"joint has shape {intents.shape}: expected [S, K] with S >= 1 and K = {p.shape[0]} "
                         "(one column per HDV of probs)")
    if not np.issubdtype(intents.dtype, np.integer):
        raise ValueError(f"joint must hold integer intents, got dtype {intents.dtype}")
    if intents.size and (intents.min() < 0 or intents.max() >= p.shape[1]):
        raise ValueError(f"joint has an intent outside [0, {p.shape[1]}): one per action of probs")
    unique_joint = np.unique(intents.astype(np.int64), axis=0)  # [U, K]
    hdv = np.arange(p.shape[0])  # [K]
    product = p[hdv[None, :], unique_joint].prod(axis=1)  # [U], eq. (8) on the support
    total = product.sum()
    if not total > 0.0:
        raise ValueError("joint holds only intents of probability 0 under probs: nothing to renormalise")
    return unique_joint, product / total


def sample_joint_intents_batch(probs: np.ndarray, mask: np.ndarray, n_samples: int,
                               rng: np.random.Generator) -> np.ndarray:
    """:func:`sample_joint_intents` for ``N`` egos at once, each with its own HDV slots.

    Args:
        probs: ``[N, K, A]`` per-slot intent distributions; rows outside ``mask`` are ignored.
        mask: ``[N, K]`` bool, True for the HDV slots (the factors of the product (8)).
        n_samples: S >= 1 joint intents per ego.
        rng: the numpy generator to draw from.

    Returns:
        ``[N, S, K]`` int64 intents; slots outside ``mask`` hold 0.
    """
    p = _as_float_array("probs", probs)
    if p.ndim != 3:
        raise ValueError(f"probs has shape {p.shape}: expected [N, K, A] (egos, slots, actions)")
    valid = _as_mask("mask", mask, p.shape[:-1], "probs[..., 0]")
    _check_distribution_rows("probs", p, valid, _sum_tolerance(np.asarray(probs).dtype, p.shape[-1]))
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise ValueError(f"n_samples = {n_samples!r} must be an integer >= 1")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    p = np.where(valid[..., None], p, np.eye(p.shape[-1])[0])  # padding: a point mass, drawn as 0
    cdf = np.cumsum(p, axis=-1)
    cdf = cdf / cdf[..., -1:]
    u = rng.random((p.shape[0], int(n_samples), p.shape[1]))  # [N, S, K]
    joint = (u[..., None] >= cdf[:, None, :, :]).sum(axis=-1).astype(np.int64)
    return np.where(valid[:, None, :], joint, 0)


def deviation_support_batch(probs: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The most likely joint intent of each ego and every single-vehicle deviation from it.

    Sampling alone loses what matters most: with one confident neighbour all S
    samples often coincide, and a 3% lane change shows up in few steps' samples,
    so the TV ball has no other outcome to move mass to. These joint intents
    always hold them: row 0 is the mode (each HDV slot's most probable
    primitive, ties to the lower index), and row ``1 + k (A - 1) + (d - 1)``
    changes slot ``k`` alone to primitive ``(mode_k + d) mod A``. A row that
    changes a slot outside ``mask`` equals the mode (entries outside ``mask``
    hold 0), so :func:`sampled_support_batch` gives it probability 0 as a
    repeat: an ego with H HDV neighbours gets 1 + H (A - 1) distinct points,
    at most ``A K``.

    Args:
        probs: ``[N, K, A]``; mask: ``[N, K]`` HDV slots.

    Returns:
        ``[N, 1 + K (A - 1), K]`` int64 joint intents.
    """
    p = _as_float_array("probs", probs)
    if p.ndim != 3:
        raise ValueError(f"probs has shape {p.shape}: expected [N, K, A] (egos, slots, actions)")
    valid = _as_mask("mask", mask, p.shape[:-1], "probs[..., 0]")
    n, k, a = p.shape
    mode = np.where(valid, p.argmax(axis=-1), 0).astype(np.int64)  # [N, K]
    rows = np.repeat(mode[:, None, :], 1 + k * (a - 1), axis=1)  # [N, R, K]
    for slot in range(k):
        for d in range(1, a):
            r = 1 + slot * (a - 1) + (d - 1)
            rows[:, r, slot] = np.where(valid[:, slot], (mode[:, slot] + d) % a, 0)
    return rows


def sampled_support_batch(probs: np.ndarray, mask: np.ndarray, joint: np.ndarray) -> np.ndarray:
    """:func:`sampled_support` for ``N`` egos at once, keeping the sample axis.

    The nominal probability of each *distinct* sampled joint intent is its product
    probability (8) over the HDV slots, renormalised over the distinct ones; a
    repeated sample gets probability 0 at its later positions, so that
    ``[N, S]`` rows can feed the UCVL targets (``cf_probs``: 0 = not part of the
    support). An ego without an HDV slot gets an all-0 row (no counterfactuals).

    Args:
        probs: ``[N, K, A]``; mask: ``[N, K]`` HDV slots; joint: ``[N, S, K]`` intents
            (entries outside ``mask`` are ignored).

    Returns:
        ``[N, S]`` float64 nominal probabilities, rows summing to 1 or all 0.
    """
    p = _as_float_array("probs", probs)
    if p.ndim != 3:
        raise ValueError(f"probs has shape {p.shape}: expected [N, K, A] (egos, slots, actions)")
    valid = _as_mask("mask", mask, p.shape[:-1], "probs[..., 0]")
    j = np.asarray(joint)
    n, k, a = p.shape
    if j.ndim != 3 or j.shape[0] != n or j.shape[2] != k or not np.issubdtype(j.dtype, np.integer):
        raise ValueError(f"joint has shape {j.shape} and dtype {j.dtype}: expected integers of shape ({n}, S, {k})")
    j = np.where(valid[:, None, :], j, 0)
    if j.size and (j.min() < 0 or j.max() >= a):
        raise ValueError(f"joint has an intent outside [0, {a}): one per action of probs")
    factors = np.take_along_axis(p[:, None, :, :], j[..., None], axis=-1)[..., 0]  # [N, S, K]
    product = np.where(valid[:, None, :], factors, 1.0).prod(axis=-1)  # [N, S]
    # Repeats: sort each ego's samples lexicographically (stable, so the first occurrence
    # leads its group) and compare neighbours; no integer encoding, so any K works.
    s = j.shape[1]
    flat = j.reshape(n * s, k)
    ego = np.repeat(np.arange(n), s)
    order = np.lexsort([flat[:, c] for c in range(k - 1, -1, -1)] + [ego])  # last key sorts first
    same = np.zeros(n * s, dtype=bool)
    same[1:] = (ego[order][1:] == ego[order][:-1]) & (flat[order][1:] == flat[order][:-1]).all(axis=1)
    repeat = np.empty(n * s, dtype=bool)
    repeat[order] = same
    repeat = repeat.reshape(n, s)
    nominal = np.where(repeat, 0.0, product)
    nominal = np.where(valid.any(axis=1)[:, None], nominal, 0.0)
    total = nominal.sum(axis=1, keepdims=True)
    return np.divide(nominal, total, out=np.zeros_like(nominal), where=total > 0.0)


# --------------------------------------------------------------------------- the inner minimum over the TV ball (9)


def robust_expectation(values: np.ndarray, probs: np.ndarray, eps: float) -> float:
    """``min { E_Q[values] : Q a distribution on the support, TV(Q, probs) <= eps }``, exactly.

    The inner minimum of the calibrated target (13) over the uncertainty set
    (9). With ``TV(Q, P) = 1/2 ||Q - P||_1`` it is a linear programme whose
    solution has a closed form: moving mass ``m`` from outcome a to outcome b
    costs ``m`` of the TV budget and changes the expectation by
    ``m (v_b - v_a)``, so the adversary moves ``delta = min(eps, 1 - p_j)``
    onto the lowest-valued outcome ``j``, taken greedily from the
    highest-valued outcomes first. Hence

        ``min_Q E_Q[v] = E_P[v] - gap``,
        ``gap = sum_a removed_a (v_a - v_min) <= delta (v_max - v_min) <= eps (v_max - v_min)``,

    which is half the paper's bound (12), ``2 eps (V_max - V_min)`` (the
    Hölder step there does not centre the values). ``eps = 0`` gives exactly
    ``E_P[v]``; the result never increases with eps.

    Args:
        values: ``[M]`` finite values of the M support points (e.g. ``V(o~_{t+1})``).
        probs: ``[M]`` nominal probabilities, >= 0, summing to 1 within 1e-6.
            A point of probability 0 is part of the support: Q may put mass there.
        eps: TV radius in [0, 1].

    Returns:
        The minimum, a float.
    """
    v = _as_float_array("values", values)  # [M]
    p = _as_float_array("probs", probs)  # [M]
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"values has shape {v.shape}: expected a non-empty 1-D array [M]")
    if not np.isfinite(v).all():
        raise ValueError("values must be finite")
    _require_shape("probs", p, v.shape, "values")
    _check_distribution_rows("probs", p, None, _sum_tolerance(np.asarray(probs).dtype, p.size))
    radius = _as_float_array("eps", eps)
    if radius.ndim != 0:
        raise ValueError(f"eps has shape {radius.shape}: expected a scalar radius")
    _check_radius("eps", radius)

    nominal = float(p @ v)  # E_P[v]
    order = np.argsort(-v, kind="stable")  # [M], highest value first; order[-1] is an argmin
    v_sorted = v[order]  # [M]
    v_min = v_sorted[-1]
    donors = p[order].copy()  # [M], mass that can be moved; never from the argmin itself
    donors[-1] = 0.0
    moved = max(0.0, min(float(radius), 1.0 - float(p[order[-1]])))  # delta
    before = np.cumsum(donors) - donors  # [M], mass of the higher-valued donors
    removed = np.minimum(np.clip(moved - before, 0.0, None), donors)  # [M], greedy from the top
    gap = float(removed @ (v_sorted - v_min))  # >= 0
    return nominal - gap


def _nominal_and_gap(values: Tensor, probs: Tensor, eps: Tensor,
                     support: Tensor) -> tuple[Tensor, Tensor]:
    """Vectorised closed form of :func:`robust_expectation` on ``[..., M]``, without validation.

    Points outside ``support`` (``[..., M]`` bool) are not part of the support:
    Q puts no mass there and their values (padding, possibly NaN) are ignored.
    A row with an empty support has nominal 0 and gap 0.

    Returns:
        ``(E_P[values] [...], gap [...])`` with ``min_Q E_Q[values] = E_P - gap``.
    """
    has_support = support.any(dim=-1, keepdim=True)  # [..., 1]
    # Padding takes the row's highest real value: it can then never be the unique
    # argmin, and it holds no probability, so it is neither donor nor receiver.
    row_max = torch.where(support, values, torch.full_like(values, -math.inf)).amax(dim=-1, keepdim=True)
    fill = torch.where(has_support, row_max, torch.zeros_like(row_max))  # [..., 1]
    v = torch.where(support, values, fill)  # [..., M]
    p = torch.where(support, probs, torch.zeros_like(probs))  # [..., M]
    nominal = (p * v).sum(dim=-1)  # [...], E_P[v] (eq. 14 with Q = P)
    v_sorted, order = torch.sort(v, dim=-1, descending=True, stable=True)  # [..., M]
    p_sorted = torch.gather(p, -1, order)  # [..., M]
    v_min = v_sorted[..., -1:]  # [..., 1]
    donors = torch.cat([p_sorted[..., :-1], torch.zeros_like(p_sorted[..., -1:])], dim=-1)  # [..., M]
    moved = torch.minimum(eps.unsqueeze(-1), 1.0 - p_sorted[..., -1:]).clamp(min=0.0)  # [..., 1], delta
    before = donors.cumsum(dim=-1) - donors  # [..., M]
    removed = torch.minimum((moved - before).clamp(min=0.0), donors)  # [..., M]
    gap = (removed * (v_sorted - v_min)).sum(dim=-1)  # [...], >= 0
    return nominal, gap


def _check_batch(values: Tensor, probs: Tensor, eps: Tensor, support: Tensor, allow_empty_rows: bool,
                 names: tuple[str, str, str] = ("values", "probs", "eps")) -> None:
    """Validate the inputs of the batch minimum (shapes already checked); ``names`` name them in errors."""
    values_name, probs_name, eps_name = names
    if not bool(torch.isfinite(values[support]).all()):
        raise ValueError(f"{values_name} must be finite on the support")
    p = probs[support]
    if not bool(torch.isfinite(p).all()) or bool((p < 0.0).any()):
        raise ValueError(f"{probs_name} must be finite and >= 0 on the support")
    sums = torch.where(support, probs, torch.zeros_like(probs)).sum(dim=-1)  # [...]
    tol = _sum_tolerance(probs.dtype, probs.shape[-1])
    bad = (sums - 1.0).abs() > tol  # [...]
    if allow_empty_rows:
        bad &= support.any(dim=-1)  # an empty row is a step without counterfactuals
    if bool(bad.any()):
        worst = float(sums[bad].flatten()[0])
        empty = " or be all 0 (no counterfactuals)" if allow_empty_rows else ""
        raise ValueError(f"{probs_name} rows must sum to 1 (within {tol:g}){empty}; one sums to {worst!r}")
    _check_radius(eps_name, eps.detach().cpu().to(torch.float64).numpy())


def robust_expectation_batch(values: Tensor | np.ndarray, probs: Tensor | np.ndarray,
                             eps: Tensor | np.ndarray,
                             support: Tensor | np.ndarray | None = None) -> Tensor | np.ndarray:
    """:func:`robust_expectation` for a batch of rows, vectorised in torch.

    Args:
        values: ``[N, M]`` (any leading shape ``[..., M]`` works) finite values.
        probs: same shape, each row >= 0 and summing to 1 on its support.
        eps: ``[N]`` (``[...]``) TV radii in [0, 1].
        support: optional ``[N, M]`` bool; a row's support is its True points (its
            other values and probabilities are ignored). Default: every point.

    Returns:
        ``[N]`` minima, float64. A torch tensor for tensor inputs (on their
        device), a numpy array for numpy inputs.
    """
    as_numpy = not isinstance(values, Tensor)
    v = torch.as_tensor(values)
    device = v.device
    v = v.to(torch.float64)
    p_raw = torch.as_tensor(probs, device=device)
    r = torch.as_tensor(eps, device=device).to(torch.float64)
    if v.dim() < 1 or v.shape[-1] == 0:
        raise ValueError(f"values has shape {tuple(v.shape)}: expected [N, M] with M >= 1")
    if tuple(p_raw.shape) != tuple(v.shape):
        raise ValueError(f"probs has shape {tuple(p_raw.shape)} but values has {tuple(v.shape)}: they must match")
    if tuple(r.shape) != tuple(v.shape[:-1]):
        raise ValueError(f"eps has shape {tuple(r.shape)}: expected {tuple(v.shape[:-1])}, one radius per row")
    if support is None:
        s = torch.ones(v.shape, dtype=torch.bool, device=device)
    else:
        s = torch.as_tensor(support, device=device)
        if tuple(s.shape) != tuple(v.shape) or s.dtype != torch.bool:
            raise ValueError(f"support must be a bool array shaped like values {tuple(v.shape)}, "
                             f"got {s.dtype} {tuple(s.shape)}")
    _check_batch(v, p_raw, r, s, allow_empty_rows=False)
    nominal, gap = _nominal_and_gap(v, p_raw.to(torch.float64), r, s)
    result = nominal - gap  # [N]
    return result.cpu().numpy() if as_numpy else result


# --------------------------------------------------------------------------- calibrated TD targets (13)


def _ucvl_parts(rewards: Tensor, next_values: Tensor, terminated: Tensor, gamma: float,
                extras: Mapping[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
    """Validate a UCVL call; return ``(E_P[V(o~)], gap, has_counterfactuals)``, each ``[T, *B]`` float64."""
    require_same_shape(rewards=rewards, next_values=next_values, terminated=terminated)
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma = {gamma!r} must lie in [0, 1]")
    missing = [key for key in EXTRAS_KEYS if key not in extras]
    if missing:
        raise ValueError(f"extras is missing {missing}: the UCVL targets need cf_values [T, *B, S], "
                         "cf_probs [T, *B, S] and eps [T, *B]")
    cf_values, cf_probs, eps = extras["cf_values"], extras["cf_probs"], extras["eps"]
    step_shape = tuple(rewards.shape)
    if cf_values.dim() != rewards.dim() + 1 or tuple(cf_values.shape[:-1]) != step_shape:
        raise ValueError(f"extras['cf_values'] has shape {tuple(cf_values.shape)}: expected {step_shape} + (S,), "
                         "one critic value per support point")
    if tuple(cf_probs.shape) != tuple(cf_values.shape):
        raise ValueError(f"extras['cf_probs'] has shape {tuple(cf_probs.shape)} but extras['cf_values'] has "
                         f"{tuple(cf_values.shape)}: they must match")
    if tuple(eps.shape) != step_shape:
        raise ValueError(f"extras['eps'] has shape {tuple(eps.shape)}: expected {step_shape}, one radius per step")
    if not bool(torch.isfinite(cf_probs).all()) or bool((cf_probs < 0.0).any()):
        raise ValueError("extras['cf_probs'] must be finite and >= 0 (padding support points: 0)")
    support = cf_probs > 0.0  # [T, *B, S]; padding support points have probability 0
    _check_batch(cf_values, cf_probs, eps, support, allow_empty_rows=True,
                 names=("extras['cf_values']", "extras['cf_probs']", "extras['eps']"))
    has_counterfactuals = support.any(dim=-1)  # [T, *B]
    nominal, gap = _nominal_and_gap(cf_values.to(torch.float64), cf_probs.to(torch.float64),
                                    eps.to(torch.float64), support)
    return nominal, gap, has_counterfactuals


def ucvl_target_literal(rewards: Tensor, next_values: Tensor, terminated: Tensor, gamma: float,
                        extras: Mapping[str, Tensor]) -> Tensor:
    """The paper's calibrated target (13): ``y = r + gamma (1 - d) min_{Q in U} E_Q[V(o~_{t+1})]``.

    The expectation (14) runs over the sampled joint HDV intents, each with the
    critic's value of its counterfactual next observation ``o~ = f(o^, a_auto,
    a_hdv)`` (15); U is the TV ball (9) of radius eps around the nominal on
    that support. At ``eps = 0`` this is ``r + gamma (1 - d) E_P[V(o~)]``: the
    standard target only insofar as the counterfactuals average to the
    observed next state.

    A step without counterfactuals (``cf_probs`` all 0, e.g. no HDV
    neighbour) falls back to ``next_values``: the standard target.

    Args:
        rewards, next_values, terminated: ``[T, *B]`` as in :func:`uamp.algos.ppo_core.standard_td_targets`.
        gamma: discount factor in [0, 1].
        extras: ``cf_values [T, *B, S]`` critic values ``V(o~_{t+1})`` of the
            counterfactual next observations, one per support point;
            ``cf_probs [T, *B, S]`` the nominal probabilities on the support
            (a row sums to 1; padding points have probability 0, and their
            values are ignored; an all-0 row means no counterfactuals);
            ``eps [T, *B]`` the radii in [0, 1].

    Returns:
        ``[T, *B]`` targets, in the dtype of ``rewards``.
    """
    nominal, gap, has_counterfactuals = _ucvl_parts(rewards, next_values, terminated, gamma, extras)
    robust = torch.where(has_counterfactuals, nominal - gap, next_values.to(torch.float64))  # [T, *B]
    return rewards + gamma * (1.0 - terminated) * robust.to(rewards.dtype)


def ucvl_target_centred(rewards: Tensor, next_values: Tensor, terminated: Tensor, gamma: float,
                        extras: Mapping[str, Tensor]) -> Tensor:
    """A diagnostic, not the paper's: the anchored target with the batch's mean robustness gap
    taken out, ``y = r + gamma (1 - d) (V(o_{t+1}) - (gap - mean gap))``.

    The mean runs over the steps whose gap enters a target (counterfactuals, not terminal). The
    anchored gap is also a cost per decision, paid until the trip ends (docs/design.md,
    "Calibrated targets"); this form keeps where the gap is larger or smaller than on average
    and drops that cost, so that a run tells the two effects apart
    (docs/results/ucvl-stall-2lane/). A step whose gap is below the mean gets a target above the
    standard one; at ``eps = 0`` every gap is 0, and this is the standard target.

    Args and returns as :func:`ucvl_target_literal`.
    """
    _, gap, has = _ucvl_parts(rewards, next_values, terminated, gamma, extras)
    enters = has & (terminated == 0)
    if bool(enters.any()):
        gap = torch.where(has, gap - gap[enters].mean(), gap)
    return rewards + gamma * (1.0 - terminated) * (next_values - gap.to(next_values.dtype))


def ucvl_target_anchored(rewards: Tensor, next_values: Tensor, terminated: Tensor, gamma: float,
                         extras: Mapping[str, Tensor]) -> Tensor:
    """The anchored calibrated target: ``y = r + gamma (1 - d) (V(o_{t+1}) - (E_P[V(o~)] - min_Q E_Q[V(o~)]))``.

    The observed next state's value minus the robustness gap of (13) on the
    counterfactuals: the gap is >= 0, at most ``eps (max V(o~) - min V(o~))``,
    non-decreasing in eps and exactly 0 at ``eps = 0``, where this is the
    standard target ``r + gamma (1 - d) V(o_{t+1})`` bit for bit -- the
    paper's "recovers the standard Bellman backup as eps -> 0" (docs/design.md,
    "Calibrated targets"). A step without counterfactuals has gap 0.

    Args and returns as :func:`ucvl_target_literal`; ``next_values`` is V of the
    observed next observation.
    """
    _, gap, _ = _ucvl_parts(rewards, next_values, terminated, gamma, extras)  # gap is 0 without counterfactuals
    return rewards + gamma * (1.0 - terminated) * (next_values - gap.to(next_values.dtype))
