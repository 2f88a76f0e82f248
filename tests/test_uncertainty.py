"""Uncertainty and the UCVL targets (uamp/uncertainty.py) against hand-computed numbers and an LP solver.

The closed-form minimum over the TV ball is checked against
``scipy.optimize.linprog`` on random cases; the targets are checked by hand
and through ``compute_advantages_and_returns``, the way the PPO loop calls them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.optimize import linprog
from torch import Tensor

from uamp.algos.ppo_core import compute_advantages_and_returns, gae_from_targets, standard_td_targets
from uamp.uncertainty import (DEFAULT_ALPHA_PER_M, entropy_nats, epsilon, proximity_weights, robust_expectation,
                              robust_expectation_batch, sample_joint_intents, sampled_support,
                              ucvl_target_anchored, ucvl_target_centred, ucvl_target_literal)

GAMMA = 0.9
LN5 = math.log(5.0)


def random_case(rng: np.random.Generator, num_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Values (with occasional ties) and a distribution (with occasional zeros) on ``num_points`` points."""
    values = rng.normal(0.0, 3.0, num_points)
    if rng.random() < 0.3:
        values = np.round(values)  # ties between outcomes
    probs = rng.dirichlet(np.full(num_points, 0.7))
    if num_points > 1 and rng.random() < 0.3:
        probs[rng.integers(num_points)] = 0.0  # a support point Q may move mass onto
        probs /= probs.sum()
    return values, probs


def lp_minimum(values: np.ndarray, probs: np.ndarray, eps: float) -> float:
    """min v.Q over Q >= 0, sum Q = 1, slack t >= |Q - p|, sum t <= 2 eps (i.e. TV(Q, p) <= eps)."""
    m = values.size
    eye = np.eye(m)
    cost = np.concatenate([values, np.zeros(m)])  # x = [Q, t]
    a_ub = np.block([[eye, -eye],  # Q - t <= p
                     [-eye, -eye],  # -Q - t <= -p
                     [np.zeros((1, m)), np.ones((1, m))]])  # sum t <= 2 eps
    b_ub = np.concatenate([probs, -probs, [2.0 * eps]])
    a_eq = np.concatenate([np.ones(m), np.zeros(m)])[None, :]
    result = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=[1.0], bounds=[(0.0, None)] * (2 * m),
                     method="highs", options={"primal_feasibility_tolerance": 1e-10,
                                              "dual_feasibility_tolerance": 1e-10})
    assert result.status == 0, result.message
    return float(result.fun)


# --------------------------------------------------------------------------- entropy, weights, epsilon (eqs. 5-7)


def test_entropy_of_uniform_is_ln5_and_of_one_hot_is_zero() -> None:
    assert entropy_nats(np.full(5, 0.2)) == pytest.approx(LN5, abs=1e-12)
    np.testing.assert_array_equal(entropy_nats(np.eye(5)), np.zeros(5))  # 0 ln 0 = 0, 1 ln 1 = 0
    # [0.5, 0.5, 0, 0, 0]: -2 * 0.5 ln 0.5 = ln 2; an all-zero padding row: 0.
    np.testing.assert_allclose(entropy_nats(np.array([[0.5, 0.5, 0.0, 0.0, 0.0], [0.0] * 5])),
                               [math.log(2.0), 0.0], atol=1e-15)


def test_proximity_weights_by_hand() -> None:
    # alpha 0.1, d = (0, 10): exp(0) : exp(-1), i.e. 1 / (1 + e^-1) = 0.7310585786 and e^-1 / (1 + e^-1).
    w = proximity_weights(np.array([0.0, 10.0]), np.array([True, True]), alpha_per_m=0.1)
    np.testing.assert_allclose(w, [1.0 / (1.0 + math.exp(-1.0)), math.exp(-1.0) / (1.0 + math.exp(-1.0))],
                               rtol=0, atol=1e-15)
    assert w[0] == pytest.approx(0.7310585786300049, abs=1e-15)
    # Masked entries (padding, even NaN distances) get 0 and do not change the others.
    w_padded = proximity_weights(np.array([0.0, 10.0, np.nan]), np.array([1, 1, 0]), alpha_per_m=0.1)
    np.testing.assert_allclose(w_padded, [w[0], w[1], 0.0], atol=1e-15)
    # An empty mask gives all zeros; alpha = 0 gives equal weights.
    np.testing.assert_array_equal(proximity_weights(np.array([3.0, 4.0]), np.array([False, False])), [0.0, 0.0])
    np.testing.assert_allclose(proximity_weights(np.array([1.0, 50.0, 90.0]), np.ones(3, bool), 0.0),
                               [1 / 3] * 3, atol=1e-15)
    # Far-apart distances do not overflow (the softmax subtracts the row maximum).
    w_far = proximity_weights(np.array([[5000.0, 5010.0]]), np.ones((1, 2), bool), 0.1)
    np.testing.assert_allclose(w_far, [w], atol=1e-12)


def test_epsilon_two_hdvs_by_hand() -> None:
    # HDV 0 at 0 m, split between two primitives: H = ln 2; HDV 1 at 20 m, uniform: H = ln 5.
    # alpha 0.05: w = (1, e^-1) / (1 + e^-1). Slot 2 is an AV and slot 3 padding (masked out, NaN).
    probs = np.array([[0.5, 0.5, 0.0, 0.0, 0.0],
                      [0.2, 0.2, 0.2, 0.2, 0.2],
                      [1.0, 0.0, 0.0, 0.0, 0.0],
                      [np.nan] * 5])
    dist_m = np.array([0.0, 20.0, 1.0, np.nan])
    hdv = np.array([True, True, False, False])
    w0, w1 = 1.0 / (1.0 + math.exp(-1.0)), math.exp(-1.0) / (1.0 + math.exp(-1.0))
    expected = (w0 * math.log(2.0) + w1 * LN5) / LN5  # = 0.7310586 * 0.4306766 + 0.2689414 = 0.5837912
    eps = epsilon(probs, dist_m, hdv, alpha_per_m=0.05)
    assert eps.shape == ()
    assert float(eps) == pytest.approx(expected, abs=1e-12)
    assert float(eps) == pytest.approx(0.5837912, abs=1e-7)
    assert DEFAULT_ALPHA_PER_M == 0.05
    assert float(epsilon(probs, dist_m, hdv)) == pytest.approx(expected, abs=1e-12)


def test_epsilon_is_one_for_uniform_predictions_and_zero_without_hdvs() -> None:
    # Batch of 3 egos, K = 4 neighbours: all uniform; all one-hot; no HDV neighbour at all.
    probs = np.stack([np.full((4, 5), 0.2), np.eye(5)[[0, 1, 2, 3]], np.full((4, 5), 0.2)])  # [3, 4, 5]
    dist_m = np.array([[5.0, 10.0, 30.0, 80.0]] * 3)  # [3, 4]
    mask = np.array([[True] * 4, [True] * 4, [False] * 4])
    eps = epsilon(probs, dist_m, mask)
    assert eps.shape == (3,)
    np.testing.assert_allclose(eps, [1.0, 0.0, 0.0], atol=1e-12)
    assert 0.0 <= eps.min() and eps.max() <= 1.0


# --------------------------------------------------------------------------- the minimum over the TV ball (eq. 9, 13)


def test_robust_expectation_by_hand() -> None:
    # v = (0, 1), p = (0.5, 0.5), eps 0.3: move 0.3 from value 1 to value 0 -> 0.2 * 1 = 0.2.
    assert robust_expectation(np.array([0.0, 1.0]), np.array([0.5, 0.5]), 0.3) == pytest.approx(0.2, abs=1e-15)
    # v = (3, 1, 2), p = (0.2, 0.3, 0.5), eps 0.4: E_P = 0.6 + 0.3 + 1.0 = 1.9; move 0.2 from v=3 and
    # then 0.2 from v=2 onto v=1: 1.9 - 0.2 * 2 - 0.2 * 1 = 1.3.
    assert robust_expectation(np.array([3.0, 1.0, 2.0]), np.array([0.2, 0.3, 0.5]), 0.4) == pytest.approx(1.3)
    # eps beyond 1 - p(argmin) puts all the mass on the worst outcome.
    assert robust_expectation(np.array([3.0, 1.0, 2.0]), np.array([0.2, 0.3, 0.5]), 0.9) == pytest.approx(1.0)
    # A zero-probability outcome is in the support: the adversary may move mass there.
    assert robust_expectation(np.array([5.0, -1.0]), np.array([1.0, 0.0]), 0.25) == pytest.approx(3.5)


def test_robust_expectation_equals_the_lp_optimum_on_random_cases() -> None:
    rng = np.random.default_rng(20240611)
    worst = 0.0
    for case in range(250):
        values, probs = random_case(rng, int(rng.integers(2, 7)))
        eps = float(rng.choice([0.0, 1.0])) if case % 10 == 0 else float(rng.random())
        closed_form = robust_expectation(values, probs, eps)
        worst = max(worst, abs(closed_form - lp_minimum(values, probs, eps)))
    assert worst <= 1e-9


def test_eps_zero_gives_exactly_the_nominal_expectation() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        values, probs = random_case(rng, int(rng.integers(1, 7)))
        assert robust_expectation(values, probs, 0.0) == float(probs @ values)
    values, probs = random_case(rng, 4)
    batch = robust_expectation_batch(torch.tensor(values[None]), torch.tensor(probs[None]), torch.zeros(1))
    assert float(batch[0]) == float((torch.tensor(probs) * torch.tensor(values)).sum())


def test_robust_expectation_never_increases_with_eps() -> None:
    rng = np.random.default_rng(2)
    grid = np.linspace(0.0, 1.0, 21)
    for _ in range(50):
        values, probs = random_case(rng, int(rng.integers(2, 7)))
        curve = np.array([robust_expectation(values, probs, float(e)) for e in grid])
        assert np.all(np.diff(curve) <= 1e-12)
        assert curve[-1] == pytest.approx(values.min(), abs=1e-12)  # eps = 1: the worst outcome


def test_gap_is_within_the_papers_bound_and_within_half_of_it() -> None:
    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(300):
        values, probs = random_case(rng, int(rng.integers(2, 7)))
        eps = float(rng.random())
        gap = float(probs @ values) - robust_expectation(values, probs, eps)
        spread = values.max() - values.min()
        assert 0.0 <= gap + 1e-12
        assert gap <= 2.0 * eps * spread + 1e-12  # the paper's bound (12)
        assert gap <= eps * spread + 1e-12  # the closed form's tighter bound
        if spread > 0 and eps > 0:
            ratios.append(gap / (eps * spread))
    assert max(ratios) <= 1.0 + 1e-12
    # The tighter bound is attained: two points, enough mass on the top one.
    gap = 0.5 - robust_expectation(np.array([0.0, 1.0]), np.array([0.5, 0.5]), 0.3)
    assert gap == pytest.approx(0.3 * (1.0 - 0.0), abs=1e-15)


def test_batch_agrees_with_scalar_in_torch_and_numpy() -> None:
    rng = np.random.default_rng(4)
    m = 6
    values, probs, eps = np.zeros((200, m)), np.zeros((200, m)), rng.random(200)
    for row in range(200):
        values[row], probs[row] = random_case(rng, m)
    scalar = np.array([robust_expectation(values[i], probs[i], float(eps[i])) for i in range(200)])
    batch_torch = robust_expectation_batch(torch.tensor(values), torch.tensor(probs), torch.tensor(eps))
    batch_numpy = robust_expectation_batch(values, probs, eps)
    assert isinstance(batch_torch, Tensor) and batch_torch.shape == (200,)
    assert isinstance(batch_numpy, np.ndarray) and batch_numpy.shape == (200,)
    np.testing.assert_allclose(batch_torch.numpy(), scalar, rtol=0, atol=1e-12)
    np.testing.assert_allclose(batch_numpy, scalar, rtol=0, atol=1e-12)


def test_batch_support_mask_ignores_padding_points() -> None:
    # Row 0: 3 real points and 2 padding points (NaN values, probability 0) excluded from the support.
    values = torch.tensor([[3.0, 1.0, 2.0, float("nan"), -100.0]], dtype=torch.float64)
    probs = torch.tensor([[0.2, 0.3, 0.5, 0.0, 0.0]], dtype=torch.float64)
    support = torch.tensor([[True, True, True, False, False]])
    result = robust_expectation_batch(values, probs, torch.tensor([0.4], dtype=torch.float64), support)
    assert float(result[0]) == pytest.approx(1.3, abs=1e-12)  # as in test_robust_expectation_by_hand


# --------------------------------------------------------------------------- joint intents (eq. 8)


def test_sampled_support_sums_to_one_and_is_the_product_renormalised() -> None:
    probs = np.array([[0.7, 0.3, 0.0], [0.1, 0.1, 0.8]])
    joint = np.array([[0, 2], [1, 2], [0, 2], [0, 0]])
    unique_joint, nominal = sampled_support(probs, joint)
    np.testing.assert_array_equal(unique_joint, [[0, 0], [0, 2], [1, 2]])
    # products 0.7 * 0.1 = 0.07, 0.7 * 0.8 = 0.56, 0.3 * 0.8 = 0.24; sum 0.87.
    np.testing.assert_allclose(nominal, np.array([0.07, 0.56, 0.24]) / 0.87, rtol=0, atol=1e-15)
    assert nominal.sum() == pytest.approx(1.0, abs=1e-15)


def test_sampling_converges_to_the_product_distribution() -> None:
    rng = np.random.default_rng(5)
    probs = np.array([[0.5, 0.2, 0.1, 0.1, 0.1],
                      [0.05, 0.05, 0.6, 0.2, 0.1],
                      [0.2, 0.2, 0.2, 0.2, 0.2]])  # K = 3 HDVs, 125 joint intents, the rarest 0.0005
    joint = sample_joint_intents(probs, 40_000, rng)
    assert joint.shape == (40_000, 3) and joint.dtype == np.int64
    # Marginals: frequencies within 0.01 (> 4 standard errors) of each HDV's prediction.
    for v in range(3):
        frequencies = np.bincount(joint[:, v], minlength=5) / joint.shape[0]
        np.testing.assert_allclose(frequencies, probs[v], atol=0.01)
    unique_joint, nominal = sampled_support(probs, joint)
    assert unique_joint.shape == (125, 3)  # the whole product space is covered
    product = probs[0][:, None, None] * probs[1][None, :, None] * probs[2][None, None, :]  # [5, 5, 5]
    np.testing.assert_allclose(nominal, product[tuple(unique_joint.T)], rtol=0, atol=1e-14)
    assert nominal.sum() == pytest.approx(1.0, abs=1e-14)
    # Joint frequencies approach the product too (independence across HDVs).
    counts = np.zeros((5, 5, 5))
    np.add.at(counts, tuple(joint.T), 1.0)
    assert np.abs(counts / joint.shape[0] - product).max() <= 0.01


def test_sampling_never_draws_a_zero_probability_intent_and_is_seeded() -> None:
    probs = np.array([[0.0, 0.5, 0.0, 0.5, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0]])
    joint = sample_joint_intents(probs, 5000, np.random.default_rng(6))
    assert set(np.unique(joint[:, 0]).tolist()) == {1, 3}
    assert set(np.unique(joint[:, 1]).tolist()) == {4}
    again = sample_joint_intents(probs, 5000, np.random.default_rng(6))
    np.testing.assert_array_equal(joint, again)
    _, nominal = sampled_support(probs, joint)
    np.testing.assert_allclose(nominal, [0.5, 0.5], atol=1e-15)


# --------------------------------------------------------------------------- the calibrated TD targets (eq. 13)


def ucvl_extras(cf_values: list[list[float]], cf_probs: list[list[float]], eps: list[float],
                dtype: torch.dtype = torch.float64) -> dict[str, Tensor]:
    return {"cf_values": torch.tensor(cf_values, dtype=dtype), "cf_probs": torch.tensor(cf_probs, dtype=dtype),
            "eps": torch.tensor(eps, dtype=dtype)}


# T = 3 steps, S = 3 support points (the third is padding at step 0).
REWARDS = torch.tensor([1.0, 2.0, 0.5], dtype=torch.float64)
NEXT_VALUES = torch.tensor([5.0, 6.0, 7.0], dtype=torch.float64)
TERMINATED = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
EXTRAS = ucvl_extras(cf_values=[[4.0, 8.0, float("nan")], [0.0, 0.0, 0.0], [1.0, 2.0, 3.0]],
                     cf_probs=[[0.5, 0.5, 0.0], [0.0, 0.0, 0.0], [0.2, 0.3, 0.5]],
                     eps=[0.2, 0.7, 0.5])


def test_ucvl_targets_by_hand() -> None:
    # Step 0: E_P[V~] = 6, min_Q moves 0.2 from 8 to 4: 6 - 0.2 * 4 = 5.2, gap 0.8.
    #   literal  y = 1 + 0.9 * 5.2 = 5.68 ; anchored y = 1 + 0.9 * (5 - 0.8) = 4.78.
    # Step 1: no counterfactuals (cf_probs all 0): both fall back to 2 + 0.9 * 6 = 7.4.
    # Step 2: terminal: y = r = 0.5 whatever the counterfactuals.
    literal = ucvl_target_literal(REWARDS, NEXT_VALUES, TERMINATED, GAMMA, EXTRAS)
    anchored = ucvl_target_anchored(REWARDS, NEXT_VALUES, TERMINATED, GAMMA, EXTRAS)
    torch.testing.assert_close(literal, torch.tensor([5.68, 7.4, 0.5], dtype=torch.float64), rtol=0, atol=1e-12)
    torch.testing.assert_close(anchored, torch.tensor([4.78, 7.4, 0.5], dtype=torch.float64), rtol=0, atol=1e-12)


def test_ucvl_targets_plug_into_compute_advantages_and_returns() -> None:
    values = torch.tensor([4.0, 5.0, 6.0], dtype=torch.float64)
    episode_end = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    for target in (ucvl_target_literal, ucvl_target_anchored):
        adv, ret = compute_advantages_and_returns(target, REWARDS, values, NEXT_VALUES, TERMINATED, episode_end,
                                                  GAMMA, 0.8, EXTRAS)
        expected_adv, expected_ret = gae_from_targets(target(REWARDS, NEXT_VALUES, TERMINATED, GAMMA, EXTRAS),
                                                      values, episode_end, GAMMA, 0.8)
        torch.testing.assert_close(adv, expected_adv, rtol=0, atol=0)
        torch.testing.assert_close(ret, expected_ret, rtol=0, atol=0)
    # Anchored, by hand: deltas (4.78 - 4, 7.4 - 5, 0.5 - 6) = (0.78, 2.4, -5.5); gamma lam = 0.72:
    # A_2 = -5.5, A_1 = 2.4 - 0.72 * 5.5 = -1.56, A_0 = 0.78 - 0.72 * 1.56 = -0.3432.
    adv, _ = compute_advantages_and_returns(ucvl_target_anchored, REWARDS, values, NEXT_VALUES, TERMINATED,
                                            episode_end, GAMMA, 0.8, EXTRAS)
    torch.testing.assert_close(adv, torch.tensor([-0.3432, -1.56, -5.5], dtype=torch.float64), rtol=0, atol=1e-12)


def test_anchored_target_at_eps_zero_is_exactly_the_standard_target() -> None:
    rng = torch.Generator().manual_seed(7)
    shape = (16, 4)  # [T, B], float32 as on the learner
    rewards = torch.randn(shape, generator=rng)
    next_values = torch.randn(shape, generator=rng)
    terminated = (torch.rand(shape, generator=rng) < 0.2).float()
    cf_probs = torch.rand(shape + (8,), generator=rng)
    cf_probs[0, 0] = 0.0  # one step without counterfactuals
    cf_probs = cf_probs / cf_probs.sum(dim=-1, keepdim=True).clamp(min=1e-30)
    extras = {"cf_values": torch.randn(shape + (8,), generator=rng), "cf_probs": cf_probs,
              "eps": torch.zeros(shape)}
    anchored = ucvl_target_anchored(rewards, next_values, terminated, GAMMA, extras)
    standard = standard_td_targets(rewards, next_values, terminated, GAMMA)
    assert anchored.dtype == torch.float32
    assert torch.equal(anchored, standard)
    # The literal form at eps = 0 is the standard target on the counterfactuals' mean instead.
    literal = ucvl_target_literal(rewards, next_values, terminated, GAMMA, extras)
    mean_cf = (extras["cf_values"].double() * cf_probs.double()).sum(-1)
    mean_cf[0, 0] = next_values[0, 0].double()  # the fallback
    torch.testing.assert_close(literal, (rewards.double() + GAMMA * (1 - terminated.double()) * mean_cf).float())


def test_targets_never_increase_with_eps_and_gap_is_bounded() -> None:
    rng = torch.Generator().manual_seed(8)
    shape = (10, 3)
    rewards, next_values = torch.randn(shape, generator=rng, dtype=torch.float64), torch.randn(
        shape, generator=rng, dtype=torch.float64)
    terminated = torch.zeros(shape, dtype=torch.float64)
    cf_values = torch.randn(shape + (5,), generator=rng, dtype=torch.float64)
    cf_probs = torch.rand(shape + (5,), generator=rng, dtype=torch.float64)
    cf_probs = cf_probs / cf_probs.sum(-1, keepdim=True)
    previous_literal = previous_anchored = None
    for eps in np.linspace(0.0, 1.0, 21):
        extras = {"cf_values": cf_values, "cf_probs": cf_probs, "eps": torch.full(shape, float(eps),
                                                                                 dtype=torch.float64)}
        literal = ucvl_target_literal(rewards, next_values, terminated, GAMMA, extras)
        anchored = ucvl_target_anchored(rewards, next_values, terminated, GAMMA, extras)
        if previous_literal is not None:
            assert bool((literal <= previous_literal + 1e-12).all())
            assert bool((anchored <= previous_anchored + 1e-12).all())
        standard = standard_td_targets(rewards, next_values, terminated, GAMMA)
        spread = cf_values.amax(-1) - cf_values.amin(-1)
        gap = (standard - anchored) / GAMMA
        assert bool((gap >= -1e-12).all()) and bool((gap <= eps * spread + 1e-12).all())
        previous_literal, previous_anchored = literal, anchored
    # eps = 1: the literal target backs up the worst counterfactual.
    torch.testing.assert_close(literal, rewards + GAMMA * cf_values.amin(-1), rtol=0, atol=1e-12)


def test_float32_probabilities_from_a_renormalised_support_are_accepted() -> None:
    probs = np.random.default_rng(9).dirichlet(np.ones(64))
    extras = {"cf_values": torch.zeros(1, 64), "cf_probs": torch.tensor(probs[None], dtype=torch.float32),
              "eps": torch.tensor([0.3])}
    y = ucvl_target_anchored(torch.ones(1), torch.ones(1), torch.zeros(1), GAMMA, extras)
    assert float(y[0]) == pytest.approx(1.0 + GAMMA, abs=1e-6)  # equal values: no gap


# --------------------------------------------------------------------------- bad inputs


@pytest.mark.parametrize(("values", "probs", "eps", "message"), [
    ([1.0, 2.0], [0.5, 0.6], 0.1, "probs rows must sum to 1"),
    ([1.0, 2.0], [1.2, -0.2], 0.1, "probs has a negative entry"),
    ([1.0, 2.0], [0.5, 0.5], 1.5, "eps = 1.5 must lie in [0, 1]"),
    ([1.0, 2.0], [0.5, 0.5], -0.1, "eps = -0.1 must lie in [0, 1]"),
    ([1.0, 2.0], [0.5, 0.5], float("nan"), "eps = nan must lie in [0, 1]"),
    ([1.0, 2.0, 3.0], [0.5, 0.5], 0.1, "probs has shape (2,) but values has (3,)"),
    ([1.0, float("inf")], [0.5, 0.5], 0.1, "values must be finite"),
    ([], [], 0.1, "values has shape (0,)"),
])
def test_robust_expectation_rejects_bad_inputs(values: list[float], probs: list[float], eps: float,
                                               message: str) -> None:
    with pytest.raises(ValueError) as error:
        robust_expectation(np.array(values), np.array(probs), eps)
    assert message in str(error.value)


def test_batch_rejects_bad_inputs() -> None:
    values, probs = torch.zeros(2, 3), torch.full((2, 3), 1 / 3)
    with pytest.raises(ValueError, match=r"eps has shape \(3,\): expected \(2,\)"):
        robust_expectation_batch(values, probs, torch.zeros(3))
    with pytest.raises(ValueError, match=r"eps = 2.0 must lie in \[0, 1\]"):
        robust_expectation_batch(values, probs, torch.tensor([0.0, 2.0]))
    with pytest.raises(ValueError, match="probs rows must sum to 1"):
        robust_expectation_batch(values, probs * 0.5, torch.zeros(2))
    with pytest.raises(ValueError, match="support must be a bool array"):
        robust_expectation_batch(values, probs, torch.zeros(2), torch.ones(2, 3))


def test_uncertainty_functions_reject_bad_inputs() -> None:
    probs, dist, mask = np.full((2, 5), 0.2), np.array([1.0, 2.0]), np.array([True, True])
    with pytest.raises(ValueError, match="alpha_per_m = -0.1 must be"):
        epsilon(probs, dist, mask, alpha_per_m=-0.1)
    with pytest.raises(ValueError, match=r"mask has shape \(3,\)"):
        epsilon(probs, dist, np.ones(3, bool))
    with pytest.raises(ValueError, match=r"dist_m has shape \(1,\)"):
        epsilon(probs, np.array([1.0]), mask)
    with pytest.raises(ValueError, match="dist_m must be finite and >= 0"):
        epsilon(probs, np.array([1.0, -2.0]), mask)
    with pytest.raises(ValueError, match="probs rows must sum to 1"):
        epsilon(np.full((2, 5), 0.3), dist, mask)
    with pytest.raises(ValueError, match=r"need \|A\| >= 2"):
        epsilon(np.ones((2, 1)), dist, mask)
    with pytest.raises(ValueError, match="probs must be finite and >= 0"):
        entropy_nats(np.array([0.5, -0.5]))
    with pytest.raises(ValueError, match="n_samples = 0 must be an integer >= 1"):
        sample_joint_intents(probs, 0, np.random.default_rng(0))
    with pytest.raises(TypeError, match="rng must be a numpy.random.Generator, got int"):
        sample_joint_intents(probs, 3, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"joint has an intent outside \[0, 5\)"):
        sampled_support(probs, np.array([[0, 5]]))
    with pytest.raises(ValueError, match=r"joint has shape \(1, 3\): expected \[S, K\]"):
        sampled_support(probs, np.array([[0, 1, 2]]))


def test_ucvl_targets_reject_bad_extras() -> None:
    def call(extras: dict[str, Tensor]) -> Tensor:
        return ucvl_target_literal(REWARDS, NEXT_VALUES, TERMINATED, GAMMA, extras)

    with pytest.raises(ValueError, match=r"extras is missing \['cf_values'\]"):
        call({k: v for k, v in EXTRAS.items() if k != "cf_values"})
    with pytest.raises(ValueError, match=r"extras\['eps'\] = 1.5 must lie in \[0, 1\]"):
        call({**EXTRAS, "eps": torch.tensor([0.2, 1.5, 0.0], dtype=torch.float64)})
    bad_probs = EXTRAS["cf_probs"].clone()
    bad_probs[2] = torch.tensor([0.2, 0.2, 0.2])
    with pytest.raises(ValueError, match=r"extras\['cf_probs'\] rows must sum to 1 .* or be all 0"):
        call({**EXTRAS, "cf_probs": bad_probs})
    with pytest.raises(ValueError, match=r"extras\['cf_probs'\] has shape \(3, 2\)"):
        call({**EXTRAS, "cf_probs": EXTRAS["cf_probs"][:, :2]})
    with pytest.raises(ValueError, match=r"extras\['cf_values'\] has shape \(3,\)"):
        call({**EXTRAS, "cf_values": EXTRAS["cf_values"][:, 0]})
    bad_values = EXTRAS["cf_values"].clone()
    bad_values[0, 0] = float("nan")  # on the support (probability 0.5)
    with pytest.raises(ValueError, match=r"extras\['cf_values'\] must be finite on the support"):
        call({**EXTRAS, "cf_values": bad_values})
    with pytest.raises(ValueError, match="gamma = 1.5 must lie in"):
        ucvl_target_anchored(REWARDS, NEXT_VALUES, TERMINATED, 1.5, EXTRAS)


# --------------------------------------------------------------------------- batched sampling and support


def _random_probs(rng, n, k, a=5):
    p = rng.dirichlet(np.ones(a) * 0.5, size=(n, k))
    return p


def test_batched_joint_intents_follow_each_slots_distribution_and_skip_padding():
    from uamp.uncertainty import sample_joint_intents_batch

    probs = np.zeros((2, 3, 5))
    probs[0, 0] = [0.7, 0.3, 0.0, 0.0, 0.0]
    probs[0, 1] = [0.0, 0.0, 0.0, 0.0, 1.0]
    probs[1, 0] = [0.2, 0.2, 0.2, 0.2, 0.2]
    mask = np.array([[True, True, False], [True, False, False]])
    joint = sample_joint_intents_batch(probs, mask, 20000, np.random.default_rng(0))
    assert joint.shape == (2, 20000, 3)
    assert abs(np.mean(joint[0, :, 0] == 0) - 0.7) < 0.015 and set(np.unique(joint[0, :, 0])) == {0, 1}
    assert (joint[0, :, 1] == 4).all()
    assert (joint[0, :, 2] == 0).all() and (joint[1, :, 1:] == 0).all()  # padding slots hold 0
    counts = np.bincount(joint[1, :, 0], minlength=5) / 20000
    np.testing.assert_allclose(counts, 0.2, atol=0.015)


def test_batched_support_matches_the_single_ego_support():
    from uamp.uncertainty import sample_joint_intents_batch, sampled_support, sampled_support_batch

    rng = np.random.default_rng(3)
    probs = _random_probs(rng, 6, 4)
    mask = rng.random((6, 4)) < 0.7
    mask[0] = False  # an ego without HDV neighbours
    joint = sample_joint_intents_batch(probs, mask, 12, rng)
    nominal = sampled_support_batch(probs, mask, joint)
    assert nominal.shape == (6, 12)
    assert (nominal[0] == 0).all()
    for i in range(1, 6):
        cols = np.flatnonzero(mask[i])
        unique, expected = sampled_support(probs[i, cols], joint[i][:, cols])
        got = nominal[i][nominal[i] > 0]
        np.testing.assert_allclose(np.sort(got), np.sort(expected), rtol=1e-12)
        assert len(got) == len(unique) and abs(nominal[i].sum() - 1.0) < 1e-12
        # the first occurrence of each distinct joint intent carries its probability, repeats carry 0
        codes = [tuple(row) for row in joint[i][:, cols]]
        firsts = {c: codes.index(c) for c in set(codes)}
        assert {j for j in range(12) if nominal[i, j] > 0} == set(firsts.values())


def test_batched_support_refuses_a_malformed_joint():
    from uamp.uncertainty import sampled_support_batch

    probs = np.full((2, 3, 5), 0.2)
    mask = np.ones((2, 3), dtype=bool)
    with pytest.raises(ValueError, match=r"joint has shape \(2, 4\)"):
        sampled_support_batch(probs, mask, np.zeros((2, 4), dtype=np.int64))
    with pytest.raises(ValueError, match="outside \\[0, 5\\)"):
        sampled_support_batch(probs, mask, np.full((2, 1, 3), 7))


def test_batched_support_keeps_distinct_joint_intents_apart_for_many_slots():
    from uamp.uncertainty import sampled_support_batch

    k = 29  # 5^28 overflows a 64-bit code of the joint intent
    probs = np.full((1, k, 5), 0.2)
    mask = np.ones((1, k), dtype=bool)
    a = np.zeros(k, dtype=np.int64)
    a[28] = 1
    wrapped = (5 ** 28) % (2 ** 64)
    b = np.array([(wrapped // 5 ** i) % 5 for i in range(k)], dtype=np.int64)
    b[28] = 0
    nominal = sampled_support_batch(probs, mask, np.stack([a, b, a])[None])
    np.testing.assert_allclose(nominal, [[0.5, 0.5, 0.0]])


def test_the_centred_target_takes_the_mean_gap_of_the_steps_it_enters_out_by_hand() -> None:
    # Gaps: step 0 0.8 (as above); step 1 none; step 2: E_P = 0.2 + 0.6 + 1.5 = 2.3, min_Q moves 0.5
    # from 3 to 1: 1.3, gap 1.0; step 3 is terminal, so its gap enters no target. Mean 0.9 over 0 and 2:
    #   y0 = 1 + 0.9 (5 - (0.8 - 0.9)) = 5.59 ; y1 = 2 + 0.9 * 6 = 7.4 ; y2 = 0.5 + 0.9 (7 - 0.1) = 6.71 ; y3 = 3.
    rewards = torch.tensor([1.0, 2.0, 0.5, 3.0], dtype=torch.float64)
    next_values = torch.tensor([5.0, 6.0, 7.0, 1.0], dtype=torch.float64)
    terminated = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    extras = ucvl_extras(cf_values=[[4.0, 8.0, 0.0], [0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [0.0, 10.0, 0.0]],
                         cf_probs=[[0.5, 0.5, 0.0], [0.0, 0.0, 0.0], [0.2, 0.3, 0.5], [0.5, 0.5, 0.0]],
                         eps=[0.2, 0.7, 0.5, 0.4])
    centred = ucvl_target_centred(rewards, next_values, terminated, GAMMA, extras)
    torch.testing.assert_close(centred, torch.tensor([5.59, 7.4, 6.71, 3.0], dtype=torch.float64), rtol=0, atol=1e-12)
    # against the anchored target: the same plus gamma * mean gap where a gap enters
    anchored = ucvl_target_anchored(rewards, next_values, terminated, GAMMA, extras)
    torch.testing.assert_close(centred - anchored, torch.tensor([0.81, 0.0, 0.81, 0.0], dtype=torch.float64),
                               rtol=0, atol=1e-12)
    # at eps = 0 it is the standard target
    zero = dict(extras, eps=torch.zeros(4, dtype=torch.float64))
    torch.testing.assert_close(ucvl_target_centred(rewards, next_values, terminated, GAMMA, zero),
                               rewards + GAMMA * (1.0 - terminated) * next_values, rtol=0, atol=0)
