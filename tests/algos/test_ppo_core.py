"""The PPO core (uamp/algos/ppo_core.py) against hand-computed numbers.

Tensors are float64 so that hand arithmetic matches to ~1e-12.
"""

from __future__ import annotations

import math
from typing import Mapping

import pytest
import torch
from torch import Tensor
from torch.testing import assert_close

from uamp.algos.ppo_core import (TDTarget, ValueNorm, compute_advantages_and_returns, gae_from_targets, huber,
                                 masked_mean, normalize_advantages, ppo_losses, standard_td_target,
                                 standard_td_targets)

GAMMA = 0.9
LAM = 0.8  # gamma * lam = 0.72


def t(*xs: float) -> Tensor:
    return torch.tensor(xs, dtype=torch.float64)


# A 3-step trajectory: rewards r, V(s_t), V(s_{t+1}).
R3 = t(1.0, 2.0, 3.0)
V3 = t(0.5, 1.0, 1.5)
NEXT_V3 = t(1.0, 1.5, 2.0)
END3 = t(0.0, 0.0, 1.0)


# --------------------------------------------------------------------------- TD targets


def test_td_targets_cut_the_bootstrap_only_at_a_terminal() -> None:
    # y = r + 0.9 * (1 - term) * V'
    # y_0 = 1 + 0.9 * 1.0 = 1.9 ; y_1 = 2 + 0.9 * 1.5 = 3.35 ; y_2 = 3 + 0 (terminal) = 3.0
    assert_close(standard_td_targets(R3, NEXT_V3, t(0, 0, 1), GAMMA), t(1.9, 3.35, 3.0))
    # truncated (time-out) last step: y_2 = 3 + 0.9 * 2.0 = 4.8
    assert_close(standard_td_targets(R3, NEXT_V3, t(0, 0, 0), GAMMA), t(1.9, 3.35, 4.8))


def test_td_target_function_has_the_protocol_signature_and_ignores_extras() -> None:
    target: TDTarget = standard_td_target  # statically checked against the Protocol
    assert isinstance(target, TDTarget)
    y = target(R3, NEXT_V3, t(0, 0, 1), GAMMA, {"sigma": t(9.0, 9.0, 9.0)})
    assert_close(y, t(1.9, 3.35, 3.0))


# --------------------------------------------------------------------------- GAE


def test_gae_three_steps_with_terminal_by_hand() -> None:
    # deltas = y - V = (1.9 - 0.5, 3.35 - 1.0, 3.0 - 1.5) = (1.4, 2.35, 1.5)
    # A_2 = 1.5
    # A_1 = 2.35 + 0.72 * 1.5    = 2.35 + 1.08   = 3.43
    # A_0 = 1.4  + 0.72 * 3.43   = 1.4  + 2.4696 = 3.8696
    # returns = A + V = (4.3696, 4.43, 3.0)
    y = standard_td_targets(R3, NEXT_V3, t(0, 0, 1), GAMMA)
    adv, ret = gae_from_targets(y, V3, END3, GAMMA, LAM)
    assert_close(adv, t(3.8696, 3.43, 1.5))
    assert_close(ret, t(4.3696, 4.43, 3.0))


def test_gae_truncated_last_step_bootstraps_from_next_values() -> None:
    # y_2 = 3 + 0.9 * 2.0 = 4.8 -> delta_2 = 4.8 - 1.5 = 3.3
    # A_2 = 3.3
    # A_1 = 2.35 + 0.72 * 3.3   = 2.35 + 2.376   = 4.726
    # A_0 = 1.4  + 0.72 * 4.726 = 1.4  + 3.40272 = 4.80272
    adv, ret = compute_advantages_and_returns(standard_td_target, R3, V3, NEXT_V3, t(0, 0, 0), END3, GAMMA, LAM)
    assert_close(adv, t(4.80272, 4.726, 3.3))
    assert_close(ret, t(5.30272, 5.726, 4.8))


def test_gae_with_lambda_one_is_the_discounted_return_minus_value() -> None:
    # lam = 1, terminal at the end: A_t + V_t = sum_k gamma^k r_{t+k}
    # G_2 = 3 ; G_1 = 2 + 0.9 * 3 = 4.7 ; G_0 = 1 + 0.9 * 4.7 = 5.23
    adv, ret = compute_advantages_and_returns(standard_td_target, R3, V3, NEXT_V3, t(0, 0, 1), END3, GAMMA, 1.0)
    assert_close(ret, t(5.23, 4.7, 3.0))
    assert_close(adv, t(5.23 - 0.5, 4.7 - 1.0, 3.0 - 1.5))


def test_gae_equals_the_papers_sum_of_discounted_deltas() -> None:
    # A_t = sum_l (gamma lam)^l delta_{t+l} within one trajectory (paper, section on PPO)
    gen = torch.Generator().manual_seed(0)
    deltas = torch.randn(6, generator=gen, dtype=torch.float64)
    values = torch.randn(6, generator=gen, dtype=torch.float64)
    end = t(0, 0, 0, 0, 0, 1)
    adv, _ = gae_from_targets(deltas + values, values, end, GAMMA, LAM)
    expected = torch.stack([sum((GAMMA * LAM) ** l * deltas[k + l] for l in range(6 - k)) for k in range(6)])
    assert_close(adv, expected)


def test_two_concatenated_trajectories_do_not_leak() -> None:
    # trajectory A: 2 steps ending in a terminal; trajectory B: 2 steps ending in a time-out.
    rewards = t(1.0, 1.0, 2.0, 2.0)
    values = t(0.0, 1.0, 0.5, 0.5)
    next_values = t(1.0, 7.0, 0.5, 1.0)  # 7.0 is V after A's terminal: must not be used
    terminated = t(0, 1, 0, 0)
    end = t(0, 1, 0, 1)
    # A: y = (1 + 0.9 * 1.0, 1 + 0) = (1.9, 1.0); delta = (1.9, 0.0)
    #    A_1 = 0.0 ; A_0 = 1.9 + 0.72 * 0.0 = 1.9
    # B: y = (2 + 0.9 * 0.5, 2 + 0.9 * 1.0) = (2.45, 2.9); delta = (1.95, 2.4)
    #    A_3 = 2.4 ; A_2 = 1.95 + 0.72 * 2.4 = 1.95 + 1.728 = 3.678
    adv, ret = compute_advantages_and_returns(standard_td_target, rewards, values, next_values, terminated, end,
                                              GAMMA, LAM)
    assert_close(adv, t(1.9, 0.0, 3.678, 2.4))
    assert_close(ret, t(1.9, 1.0, 4.178, 2.9))
    # changing B leaves A's advantages untouched
    adv_b_changed, _ = compute_advantages_and_returns(standard_td_target, t(1.0, 1.0, 50.0, -50.0), values,
                                                      next_values, terminated, end, GAMMA, LAM)
    assert_close(adv_b_changed[:2], t(1.9, 0.0))


def test_batched_time_first_equals_each_column() -> None:
    gen = torch.Generator().manual_seed(1)
    rewards = torch.randn(5, 3, generator=gen, dtype=torch.float64)  # [T, B]
    values = torch.randn(5, 3, generator=gen, dtype=torch.float64)
    next_values = torch.randn(5, 3, generator=gen, dtype=torch.float64)
    terminated = torch.tensor([[0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=torch.float64)
    end = torch.tensor([[0, 0, 0], [1, 0, 1], [0, 0, 0], [0, 1, 0], [1, 1, 1]], dtype=torch.float64)
    adv, ret = compute_advantages_and_returns(standard_td_target, rewards, values, next_values, terminated, end,
                                              GAMMA, LAM)
    assert adv.shape == ret.shape == (5, 3)
    for b in range(3):
        adv_b, ret_b = compute_advantages_and_returns(standard_td_target, rewards[:, b], values[:, b],
                                                      next_values[:, b], terminated[:, b], end[:, b], GAMMA, LAM)
        assert_close(adv[:, b], adv_b)
        assert_close(ret[:, b], ret_b)


def test_custom_td_target_shifts_advantages_by_the_discounted_sum_of_its_change() -> None:
    shift = 0.5

    def pessimistic(rewards: Tensor, next_values: Tensor, terminated: Tensor, gamma: float,
                    extras: Mapping[str, Tensor]) -> Tensor:
        return standard_td_targets(rewards, next_values, terminated, gamma) - extras["penalty"]

    target: TDTarget = pessimistic
    penalty = torch.full((3,), shift, dtype=torch.float64)
    base, _ = compute_advantages_and_returns(standard_td_target, R3, V3, NEXT_V3, t(0, 0, 1), END3, GAMMA, LAM)
    adv, ret = compute_advantages_and_returns(target, R3, V3, NEXT_V3, t(0, 0, 1), END3, GAMMA, LAM,
                                              extras={"penalty": penalty})
    # every delta drops by 0.5, so A_t drops by 0.5 * sum_{l < T - t} 0.72^l:
    # A_2: 0.5 ; A_1: 0.5 * 1.72 = 0.86 ; A_0: 0.5 * (1 + 0.72 + 0.5184) = 0.5 * 2.2384 = 1.1192
    assert_close(base - adv, t(1.1192, 0.86, 0.5))
    assert_close(adv, t(3.8696 - 1.1192, 3.43 - 0.86, 1.5 - 0.5))
    assert_close(ret, adv + V3)


def test_shape_and_consistency_errors_name_the_problem() -> None:
    with pytest.raises(ValueError, match=r"next_values has shape \(3, 1\) but rewards has \(3,\)"):
        standard_td_targets(R3, NEXT_V3[:, None], t(0, 0, 1), GAMMA)
    with pytest.raises(ValueError, match="every terminal step must also end its trajectory"):
        compute_advantages_and_returns(standard_td_target, R3, V3, NEXT_V3, t(1, 0, 1), END3, GAMMA, LAM)
    with pytest.raises(ValueError, match=r"lam = 1.5 must lie in \[0, 1\]"):
        gae_from_targets(R3, V3, END3, GAMMA, 1.5)


# --------------------------------------------------------------------------- losses

# Three real samples and one padding sample with absurd numbers that would dominate if counted.
# ratios r = (1.5, 0.5, 1.0, e^5)
OLD_LOGP = t(-1.0, -1.0, -1.0, -1.0)
NEW_LOGP = OLD_LOGP + torch.log(t(1.5, 0.5, 1.0, math.exp(5.0)))
ADV = t(2.0, 1.0, -1.0, 100.0)
ENTROPY = t(1.0, 2.0, 3.0, 100.0)
VALUES = t(1.0, 2.0, 3.0, 100.0)
OLD_VALUES = t(0.5, 2.5, 3.5, -100.0)
RETURNS = t(2.0, 2.0, 5.0, -100.0)
MASK = t(1.0, 1.0, 1.0, 0.0)


def losses(**overrides: object) -> dict[str, Tensor]:
    kwargs: dict = dict(new_logp=NEW_LOGP, old_logp=OLD_LOGP, advantages=ADV, entropy=ENTROPY, values=VALUES,
                        old_values=OLD_VALUES, returns=RETURNS, mask=MASK, clip_eps=0.2, value_clip_eps=None,
                        huber_delta=None)
    kwargs.update(overrides)
    return ppo_losses(**kwargs)


def test_policy_loss_clips_ratios_by_hand() -> None:
    out = losses()
    # sample 0: r = 1.5, A = 2  -> min(3.0, 1.2 * 2 = 2.4) = 2.4 (clipped)
    # sample 1: r = 0.5, A = 1  -> min(0.5, 0.8 * 1 = 0.8) = 0.5 (pessimistic: unclipped)
    # sample 2: r = 1.0, A = -1 -> -1.0
    # policy_loss = -(2.4 + 0.5 - 1.0) / 3 = -1.9 / 3
    assert_close(out["policy_loss"], torch.tensor(-1.9 / 3, dtype=torch.float64))
    # |r - 1| = (0.5, 0.5, 0.0) > 0.2 -> 2 of 3
    assert_close(out["clip_fraction"], torch.tensor(2 / 3, dtype=torch.float64))
    # (r - 1) - log r = (0.5 - ln 1.5, -0.5 - ln 0.5, 0) = (0.0945348919, 0.1931471806, 0)
    assert_close(out["approx_kl"], torch.tensor((0.0945348918918356 + 0.1931471805599453) / 3,
                                                dtype=torch.float64))
    # entropy over real samples: (1 + 2 + 3) / 3
    assert_close(out["entropy"], torch.tensor(2.0, dtype=torch.float64))


def test_policy_gradient_is_zero_where_the_ratio_is_clipped() -> None:
    new_logp = NEW_LOGP.clone().requires_grad_(True)
    losses(new_logp=new_logp)["policy_loss"].backward()
    # d/dlogp of -(r A)/3 is -r A / 3 where unclipped: sample 1: -0.5 * 1 / 3 ; sample 2: -1 * -1 / 3
    assert_close(new_logp.grad, t(0.0, -0.5 / 3, 1.0 / 3, 0.0))


def test_value_loss_squared_error_by_hand() -> None:
    # errors R - V = (1, 0, 2); 0.5 * (1 + 0 + 4) / 3 = 2.5 / 3
    assert_close(losses()["value_loss"], torch.tensor(2.5 / 3, dtype=torch.float64))


def test_value_loss_huber_by_hand() -> None:
    # delta 1: |1| <= 1 -> 0.5 ; 0 -> 0 ; |2| > 1 -> 1 * (2 - 0.5) = 1.5 ; mean 2.0 / 3
    assert_close(losses(huber_delta=1.0)["value_loss"], torch.tensor(2.0 / 3, dtype=torch.float64))
    assert_close(huber(t(-3.0, 0.5), 2.0), t(2.0 * (3.0 - 1.0), 0.125))


def test_value_loss_clipped_by_hand() -> None:
    # V - V_old = (0.5, -0.5, -0.5) -> clip to +-0.2 -> V_clip = (0.7, 2.3, 3.3)
    # unclipped 0.5 e^2: (0.5 * 1^2, 0, 0.5 * 2^2)          = (0.5, 0, 2.0)
    # clipped 0.5 e^2:   (0.5 * 1.3^2, 0.5 * 0.3^2, 0.5 * 1.7^2) = (0.845, 0.045, 1.445)
    # max: (0.845, 0.045, 2.0) -> mean 2.89 / 3
    assert_close(losses(value_clip_eps=0.2)["value_loss"], torch.tensor(2.89 / 3, dtype=torch.float64))


def test_value_loss_clipped_huber_by_hand() -> None:
    # Huber delta 1 on errors unclipped (1, 0, 2) -> (0.5, 0, 1.5)
    #               on clipped (1.3, -0.3, 1.7)   -> (1.3 - 0.5, 0.045, 1.7 - 0.5) = (0.8, 0.045, 1.2)
    # max: (0.8, 0.045, 1.5) -> mean 2.345 / 3
    out = losses(value_clip_eps=0.2, huber_delta=1.0)
    assert_close(out["value_loss"], torch.tensor(2.345 / 3, dtype=torch.float64))


def test_clipped_value_gradient_flows_only_through_the_unclipped_branch() -> None:
    values = VALUES.clone().requires_grad_(True)
    losses(values=values, value_clip_eps=0.2)["value_loss"].backward()
    # samples 0, 1 take the clipped branch (saturated clamp: no gradient);
    # sample 2 takes 0.5 (R - V)^2 -> d/dV = -(R - V) / 3 = -2 / 3
    assert_close(values.grad, t(0.0, 0.0, -2.0 / 3, 0.0))


def test_mask_excludes_padding_and_an_empty_mask_gives_zeros() -> None:
    real = ppo_losses(NEW_LOGP[:3], OLD_LOGP[:3], ADV[:3], ENTROPY[:3], VALUES[:3], OLD_VALUES[:3], RETURNS[:3],
                      MASK[:3], clip_eps=0.2, value_clip_eps=0.2, huber_delta=None)
    padded = losses(value_clip_eps=0.2)
    for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction"):
        assert_close(padded[key], real[key])
    empty = losses(mask=torch.zeros(4, dtype=torch.float64))
    assert [float(v) for v in empty.values()] == [0.0] * 5
    assert_close(masked_mean(t(1.0, 2.0, 4.0), t(1.0, 0.0, 1.0)), torch.tensor(2.5, dtype=torch.float64))


def test_normalize_advantages_uses_masked_mean_and_population_std() -> None:
    # real entries (1, 3, 5): mean 3, population std sqrt((4 + 0 + 4) / 3) = sqrt(8 / 3)
    out = normalize_advantages(t(1.0, 3.0, 5.0, 1000.0), t(1.0, 1.0, 1.0, 0.0))
    s = math.sqrt(8.0 / 3.0) + 1e-8
    assert_close(out, t(-2.0 / s, 0.0, 2.0 / s, 0.0))
    assert_close(masked_mean(out, t(1.0, 1.0, 1.0, 0.0)), torch.tensor(0.0, dtype=torch.float64))
    # a single real entry has std 0: it normalises to 0, not inf
    assert_close(normalize_advantages(t(7.0, 9.0), t(1.0, 0.0)), t(0.0, 0.0))


# --------------------------------------------------------------------------- ValueNorm


def test_value_norm_debiases_from_the_first_update() -> None:
    norm = ValueNorm()
    norm.update(t(1.0, 2.0, 3.0, 4.0))
    mean, var = norm.running_mean_var()
    # one update: the debiased mean is the batch mean, not (1 - beta) * 2.5
    # var = E[x^2] - E[x]^2 = 7.5 - 6.25 = 1.25
    assert_close(mean, torch.tensor(2.5, dtype=torch.float64))
    assert_close(var, torch.tensor(1.25, dtype=torch.float64))
    assert_close(norm.normalize(t(2.5, 3.5)), t(0.0, 1.0 / math.sqrt(1.25)))


def test_value_norm_two_batches_weighted_by_beta() -> None:
    beta = 0.99999
    norm = ValueNorm()
    norm.update(t(0.0, 2.0))  # mean 1, mean-square 2
    norm.update(t(4.0, 6.0))  # mean 5, mean-square 26
    # running = (1 - beta) * (beta * m1 + m2), debias = (1 - beta) * (beta + 1)
    # mean = (beta * 1 + 5) / (1 + beta) ; mean_sq = (beta * 2 + 26) / (1 + beta)
    mean_hand = (beta * 1.0 + 5.0) / (1.0 + beta)
    var_hand = (beta * 2.0 + 26.0) / (1.0 + beta) - mean_hand ** 2
    mean, var = norm.running_mean_var()
    assert_close(mean, torch.tensor(mean_hand, dtype=torch.float64))
    assert_close(var, torch.tensor(var_hand, dtype=torch.float64))
    # with eps = 1 - beta = 1e-5: mean = (6 - eps) / (2 - eps) = 3 + eps + O(eps^2), the newer batch
    # weighing slightly more; var = 5 - O(eps^2): almost the pooled mean 3 and variance 5
    assert abs(mean_hand - (3.0 + 1e-5)) < 1e-9
    assert abs(var_hand - 5.0) < 1e-9


def test_value_norm_converges_to_the_streams_mean_and_std() -> None:
    gen = torch.Generator().manual_seed(2)
    norm = ValueNorm()
    for _ in range(200):
        norm.update(5.0 + 2.0 * torch.randn(500, generator=gen))  # float32 stream, N(5, 2^2)
    mean, var = norm.running_mean_var()
    assert abs(float(mean) - 5.0) < 0.02
    assert abs(math.sqrt(float(var)) - 2.0) < 0.02
    x = torch.tensor([-3.0, 0.0, 5.0, 12.5])
    out = norm.denormalize(norm.normalize(x))
    assert out.dtype == torch.float32
    assert_close(out, x)


def test_value_norm_clamps_the_variance_and_respects_the_mask() -> None:
    norm = ValueNorm()
    norm.update(t(3.0, 3.0, 3.0))  # variance 0 -> clamped to 1e-2, std 0.1
    assert_close(norm.normalize(t(3.0, 3.5)), t(0.0, 5.0))
    masked = ValueNorm()
    masked.update(t(1.0, 3.0, 1000.0), mask=t(1.0, 1.0, 0.0))
    mean, var = masked.running_mean_var()
    assert_close(mean, torch.tensor(2.0, dtype=torch.float64))  # (1 + 3) / 2
    assert_close(var, torch.tensor(1.0, dtype=torch.float64))  # (1 + 9) / 2 - 4
    masked.update(t(50.0), mask=t(0.0))  # nothing real: no update
    assert_close(masked.running_mean_var()[0], torch.tensor(2.0, dtype=torch.float64))


def test_value_norm_per_feature_statistics() -> None:
    norm = ValueNorm(shape=(2,))
    norm.update(torch.tensor([[[0.0, 10.0]], [[2.0, 30.0]]], dtype=torch.float64))  # [T=2, B=1, 2]
    mean, var = norm.running_mean_var()
    assert_close(mean, t(1.0, 20.0))
    assert_close(var, t(1.0, 100.0))
    with pytest.raises(ValueError, match=r"does not end in the statistics' shape \(2,\)"):
        norm.normalize(t(1.0, 2.0, 3.0))


def test_value_norm_state_dict_round_trips() -> None:
    norm = ValueNorm()
    norm.update(t(1.0, 2.0, 3.0, 4.0))
    norm.update(t(10.0, 20.0))
    state = norm.state_dict()
    assert sorted(state) == ["debiasing_term", "running_mean", "running_mean_sq"]
    restored = ValueNorm()
    restored.load_state_dict(state)
    x = t(-1.0, 0.0, 7.0)
    assert_close(restored.normalize(x), norm.normalize(x), rtol=0.0, atol=0.0)
    assert_close(restored.denormalize(x), norm.denormalize(x), rtol=0.0, atol=0.0)
    # before any update: mean 0, var clamped to 1e-2 (MAPPO's behaviour), so normalize multiplies by 10
    assert_close(ValueNorm().normalize(t(1.0, -2.0)), t(10.0, -20.0))


def test_advantages_stop_at_a_truncated_end_not_only_at_a_terminal():
    # two trajectories in one column: the first truncated at t = 1 (episode_end 1, terminated 0), the second
    # terminated at t = 3; a reward of 1 at t = 2 only. With V = 0 everywhere, gamma = lam = 1: the second
    # trajectory's advantages are 1 at t = 2 and 0 at t = 3; nothing may flow back into the first (masked on
    # terminated instead, A_1 = A_0 = 1)
    rewards, zeros = t(0.0, 0.0, 1.0, 0.0), t(0.0, 0.0, 0.0, 0.0)
    adv, ret = compute_advantages_and_returns(standard_td_target, rewards, zeros, zeros, terminated=t(0, 0, 0, 1),
                                              episode_end=t(0, 1, 0, 1), gamma=1.0, lam=1.0)
    assert_close(adv, t(0.0, 0.0, 1.0, 0.0))
    assert_close(ret, t(0.0, 0.0, 1.0, 0.0))
