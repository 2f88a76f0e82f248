"""The numpy acting copy computes what the torch networks compute."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from uamp.algos.ppo import PPOLearner
from uamp.algos.ppo_config import PPOConfig
from uamp.algos.variants import VARIANTS
from uamp.models.networks import NumpySequenceNet, SequenceNet, masked_logits


def _randomised(net: SequenceNet, seed: int) -> SequenceNet:
    # Orthogonal init with zero biases would hide a bias or gate-order mistake: use random weights.
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.randn(p.shape, generator=gen) * 0.5)
    return net


@pytest.mark.parametrize("recurrent", [False, True])
def test_numpy_step_matches_the_module_over_a_sequence(recurrent):
    net = _randomised(SequenceNet(7, 4, (16, 12), recurrent=recurrent), seed=1)
    fast = NumpySequenceNet(net)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, 3, 7)).astype(np.float32)  # [T, B, D]
    h0 = rng.normal(size=(3, net.hidden_dim)).astype(np.float32)
    with torch.no_grad():
        want, want_h = net(torch.from_numpy(x), torch.from_numpy(h0), torch.zeros(5, 3))
    h = h0
    for t in range(5):
        out, h = fast.step(x[t], h)
        np.testing.assert_allclose(out, want[t].numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(h, want_h.numpy(), rtol=1e-5, atol=1e-5)
    assert fast.initial_state(3).shape == (3, net.hidden_dim)


def test_the_copy_is_frozen():
    net = _randomised(SequenceNet(3, 2, (4,)), seed=2)
    fast = NumpySequenceNet(net)
    x = np.ones((1, 3), np.float32)
    before, _ = fast.step(x, fast.initial_state(1))
    with torch.no_grad():
        net.head.bias.add_(1.0)
    after, _ = fast.step(x, fast.initial_state(1))
    np.testing.assert_array_equal(before, after)
    np.testing.assert_allclose(NumpySequenceNet(net).step(x, fast.initial_state(1))[0], before + 1.0, rtol=1e-6)


@pytest.mark.parametrize("method", ["ippo", "rmappo"])
def test_acting_agrees_with_the_learner_and_respects_the_mask(method):
    variant = VARIANTS[method]
    learner = PPOLearner(variant, 6, 10, 5, PPOConfig(hidden=(8,)))
    for net in (learner.actor, learner.critic):
        _randomised(net, seed=3)
    acting = learner.acting()
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(4, 6)).astype(np.float32)
    mask = np.array([[1, 1, 1, 1, 1], [1, 0, 1, 0, 1], [0, 0, 1, 0, 0], [1, 1, 0, 1, 1]], np.int8)
    h = rng.normal(size=(4, learner.actor.hidden_dim)).astype(np.float32)
    # what PPO's update computes in torch: the actor's masked log-softmax
    with torch.no_grad():
        logits, want_h = learner.actor(torch.from_numpy(obs)[None], torch.from_numpy(h), torch.zeros(1, 4))
        want_logp_all = torch.log_softmax(masked_logits(logits[0], torch.from_numpy(mask)), -1).numpy()
    got_a, got_logp, got_h = acting.act(obs, mask, h, None, deterministic=True)
    np.testing.assert_array_equal(got_a, want_logp_all.argmax(-1))
    np.testing.assert_allclose(got_logp, want_logp_all[np.arange(4), got_a], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got_h, want_h.numpy(), rtol=1e-5, atol=1e-5)
    c = rng.normal(size=(4, learner.critic_dim)).astype(np.float32)
    ch = rng.normal(size=(4, learner.critic.hidden_dim)).astype(np.float32)
    want_v, _ = learner.value(c, torch.from_numpy(ch))
    np.testing.assert_allclose(acting.value(c, ch)[0], want_v, rtol=1e-5, atol=1e-5)

    # Sampling: never a masked action, and the frequencies follow the probabilities.
    draws = np.stack([acting.act(obs, mask, h, rng)[0] for _ in range(4000)])
    assert mask[np.arange(4)[None, :].repeat(len(draws), 0), draws].all()
    probs = np.exp(want_logp_all)
    freq = np.stack([np.bincount(draws[:, i], minlength=5) / len(draws) for i in range(4)])
    np.testing.assert_allclose(freq, probs, atol=0.03)
    _, logp, _ = acting.act(obs, mask, h, np.random.default_rng(5))
    assert np.all(logp <= 0) and np.all(np.isfinite(logp))


def test_sampling_without_an_rng_is_an_error():
    learner = PPOLearner(VARIANTS["ippo"], 3, 4, 5, PPOConfig(hidden=(4,)))
    with pytest.raises(ValueError, match="rng"):
        learner.acting().act(np.zeros((1, 3), np.float32), np.ones((1, 5)), np.zeros((1, 0), np.float32), None)
