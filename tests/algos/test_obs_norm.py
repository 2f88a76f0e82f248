"""Running normalisation of the actor's and critic's inputs (PPOConfig.obs_norm; docs/design.md,
"Input normalisation"): statistics against hand-computed means and variances and numpy's over the
batches seen, the clipped normalisation, torch and numpy giving the same bits, the learner's
update folding in each batch after its epochs, and the state in and out of checkpoints."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from uamp.algos.ppo import Acting, PPOConfig, PPOLearner, Trajectory, build_batch
from uamp.algos.ppo_core import OBS_NORM_CLIP, OBS_NORM_EPSILON, RunningMeanStd
from uamp.algos.variants import VARIANTS

SMALL = PPOConfig(hidden=(16, 16), epochs=1, minibatches=2, chunk_len=4, obs_norm=True)


def test_running_statistics_are_the_hand_computed_mean_and_variance_of_every_row_seen() -> None:
    rms = RunningMeanStd(3)
    assert rms.mean.tolist() == [0.0] * 3 and rms.var.tolist() == [1.0] * 3 and float(rms.count) == 0.0
    # three batches; column 0 counts 1, 3 | 5 | 7, column 1 is 2 then 2 then 2, column 2 a padding
    # slot's flag, zero twice and then one
    rms.update(np.array([[1.0, 2.0, 0.0], [3.0, 2.0, 0.0]]))
    assert rms.mean.tolist() == [2.0, 2.0, 0.0] and rms.var.tolist() == [1.0, 0.0, 0.0]  # the first batch's, exactly
    rms.update(np.array([[5.0, 2.0, 0.0]]))
    rms.update(torch.tensor([[7.0, 2.0, 1.0]]))
    # mean of 1, 3, 5, 7 = 4; population variance ((-3)^2 + (-1)^2 + 1^2 + 3^2) / 4 = 5
    np.testing.assert_allclose(rms.mean.numpy(), [4.0, 2.0, 0.25], rtol=0, atol=1e-15)
    np.testing.assert_allclose(rms.var.numpy(), [5.0, 0.0, 0.1875], rtol=0, atol=1e-15)
    assert float(rms.count) == 4.0
    rms.update(np.zeros((0, 3)))  # nothing seen, nothing changed
    assert float(rms.count) == 4.0
    # random batches of random sizes: numpy's mean and var (ddof 0) over all their rows
    rng = np.random.default_rng(0)
    rms = RunningMeanStd(5)
    rows = []
    for n in (1, 7, 30, 2, 100):
        batch = rng.normal(3.0, 2.0, (n, 5)) * np.array([1.0, 10.0, 0.1, 1.0, 0.0])
        rows.append(batch)
        rms.update(batch)
    seen = np.concatenate(rows)
    np.testing.assert_allclose(rms.mean.numpy(), seen.mean(axis=0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(rms.var.numpy(), seen.var(axis=0), rtol=1e-12, atol=1e-12)
    assert float(rms.count) == len(seen)
    with pytest.raises(ValueError, match=r"x has shape \(2, 4\): expected \[N, 5\]"):
        rms.update(np.zeros((2, 4)))


def test_normalisation_is_clipped_and_the_same_bits_in_torch_and_numpy() -> None:
    rms = RunningMeanStd(3)
    x0 = np.array([[1.0, 2.0, 0.0], [3.0, 2.0, 0.0]], dtype=np.float32)
    # before any batch: the identity (var 1, sqrt(1 + 1e-8) is 1 in float32), then the clip
    assert np.array_equal(rms.normalize_numpy(np.array([[0.5, -20.0, 30.0]])), np.array([[0.5, -10.0, 10.0]]))
    rms.update(x0)
    got = rms.normalize_numpy(np.array([[4.0, 2.0, 0.0], [2.0, 2.5, -1e-3]], dtype=np.float32))
    # column 0: (4 - 2) / 1 = 2 and 0; column 1 is constant (var 0): its value is 0 and any other
    # is clipped; column 2 likewise, a tiny deviation already past the clip
    std0 = np.sqrt(1.0 + OBS_NORM_EPSILON)
    np.testing.assert_allclose(got, [[2.0 / std0, 0.0, 0.0], [0.0, OBS_NORM_CLIP, -OBS_NORM_CLIP]], rtol=1e-6)
    assert got.dtype == np.float32
    rng = np.random.default_rng(1)
    rms = RunningMeanStd(40)
    rms.update(rng.normal(0.0, 3.0, (64, 40)))
    x = rng.normal(0.0, 15.0, (200, 40)).astype(np.float32)  # some beyond 10 std: clipped
    fast = rms.normalize_numpy(x)
    slow = rms.normalize(torch.from_numpy(x)).numpy()
    assert fast.dtype == slow.dtype == np.float32
    assert np.array_equal(fast.view(np.uint32), slow.view(np.uint32))
    assert (np.abs(fast) <= OBS_NORM_CLIP).all() and (np.abs(fast) == OBS_NORM_CLIP).any()


def _trajectories(rng: np.random.Generator, obs_dim: int, critic_dim: int, lengths: list[int]) -> list[Trajectory]:
    out = []
    for j, t in enumerate(lengths):
        obs = rng.normal(1.0, 2.0, (t, obs_dim)).astype(np.float32)
        obs[:, 0] = 1.0  # a flag that is always on (a present slot): constant, normalised to 0
        out.append(Trajectory(
            agent=f"av_{j}", obs=obs, critic_in=np.concatenate([obs, rng.random((t, critic_dim - obs_dim))],
                                                               axis=1).astype(np.float32),
            action_mask=np.ones((t, 5), dtype=np.int8), actions=rng.integers(0, 5, t),
            logp=np.full(t, np.log(0.2), dtype=np.float32), values=rng.normal(0, 1, t).astype(np.float32),
            rewards=rng.normal(0, 1, t).astype(np.float32), terminated=bool(j % 2), final_value=0.0,
            actor_h=np.zeros((t, 0), dtype=np.float32), critic_h=np.zeros((t, 0), dtype=np.float32)))
    return out


def test_the_learner_folds_each_batch_in_after_its_epochs_which_normalise_as_the_rollouts_did() -> None:
    obs_dim, state_dim = 6, 4
    torch.manual_seed(0)
    learner = PPOLearner(VARIANTS["ippo"], obs_dim, state_dim, 5, SMALL)
    assert learner.obs_norm is not None and learner.critic_dim == obs_dim + 1
    rng = np.random.default_rng(2)
    seen_obs, seen_critic = [], []
    for it, lengths in enumerate(([5, 3, 9], [4], [7, 7])):
        trajectories = _trajectories(rng, obs_dim, learner.critic_dim, lengths)
        batch = build_batch(learner, trajectories)
        before = {k: v.clone() for k, v in learner.obs_norm.state_dict().items()}
        # what the epochs feed the networks: the batch normalised with the statistics before it
        fed: list[torch.Tensor] = []
        hook = learner.actor.register_forward_pre_hook(lambda _m, args: fed.append(args[0].detach().clone()))
        try:
            learner.update(batch, torch.Generator().manual_seed(it))
        finally:
            hook.remove()
        frozen = RunningMeanStd(obs_dim)
        frozen.load_state_dict({k.removeprefix("actor."): v for k, v in before.items() if k.startswith("actor.")})
        want = frozen.normalize(batch.obs)
        n_chunks = batch.actions.shape[1]
        order = torch.randperm(n_chunks, generator=torch.Generator().manual_seed(it))  # update's one epoch
        minibatches = torch.tensor_split(order, min(SMALL.minibatches, n_chunks))
        assert len(fed) == len(minibatches)
        for f, idx in zip(fed, minibatches):
            assert torch.equal(f, want[:, idx])
        if it == 0:  # no statistics yet: the inputs as they are, but for the clip
            assert torch.equal(want, batch.obs.clamp(-OBS_NORM_CLIP, OBS_NORM_CLIP))
        seen_obs += [tr.obs for tr in trajectories]
        seen_critic += [tr.critic_in for tr in trajectories]
        all_obs, all_critic = np.concatenate(seen_obs).astype(np.float64), np.concatenate(seen_critic).astype(np.float64)
        # the statistics: numpy's over every real step of the batches seen, padding left out
        np.testing.assert_allclose(learner.obs_norm.actor.mean.numpy(), all_obs.mean(axis=0), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(learner.obs_norm.actor.var.numpy(), all_obs.var(axis=0), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(learner.obs_norm.critic.mean.numpy(), all_critic.mean(axis=0), rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(learner.obs_norm.critic.var.numpy(), all_critic.var(axis=0), rtol=1e-10,
                                   atol=1e-12)
        assert float(learner.obs_norm.actor.count) == len(all_obs) == float(learner.obs_norm.critic.count)
    assert learner.obs_norm.actor.var[0] == 0.0  # the constant flag


def test_acting_normalises_as_the_torch_networks_and_the_state_round_trips() -> None:
    obs_dim, state_dim = 6, 4
    torch.manual_seed(1)
    learner = PPOLearner(VARIANTS["rmappo"], obs_dim, state_dim, 5, SMALL)
    rng = np.random.default_rng(3)
    learner.obs_norm.actor.update(rng.normal(2.0, 3.0, (50, obs_dim)))
    learner.obs_norm.critic.update(rng.normal(-1.0, 0.5, (50, learner.critic_dim)))
    obs = rng.normal(2.0, 3.0, (7, obs_dim)).astype(np.float32)
    critic_in = rng.normal(-1.0, 0.5, (7, learner.critic_dim)).astype(np.float32)
    acting = learner.acting()
    h = acting.actor.initial_state(7)
    actions, logp, _ = acting.act(obs, np.ones((7, 5)), h, None, deterministic=True)
    with torch.no_grad():
        logits, _ = learner.actor(learner.actor_input(torch.from_numpy(obs)).unsqueeze(0), learner.actor.initial_state(7),
                                  torch.zeros(1, 7))
    np.testing.assert_allclose(logp, torch.log_softmax(logits[0], -1).numpy()[np.arange(7), actions], atol=1e-5)
    assert np.array_equal(actions, logits[0].argmax(-1).numpy())
    v_np, _ = acting.value(critic_in, acting.critic.initial_state(7))
    v_torch, _ = learner.value(critic_in, learner.critic.initial_state(7))
    np.testing.assert_allclose(v_np, v_torch, atol=1e-5)
    # without its statistics the actor sees other inputs: the normalisation is really applied
    raw_logits, _ = acting.actor.step(obs, h)
    assert not np.allclose(raw_logits, logits[0].numpy(), atol=1e-3)
    # the statistics are part of the learner's state (and of a worker's weights)
    state = learner.state_dict()
    assert set(state["obs_norm"]) == {f"{p}.{b}" for p in ("actor", "critic") for b in ("mean", "var", "count")}
    assert "obs_norm" in learner.weights()
    other = PPOLearner(VARIANTS["rmappo"], obs_dim, state_dim, 5, SMALL)
    other.load_weights(learner.weights())
    for key, value in learner.obs_norm.state_dict().items():
        assert torch.equal(value, other.obs_norm.state_dict()[key]), key
    with pytest.raises(KeyError, match="obs_norm"):
        other.load_state_dict({k: v for k, v in state.items() if k != "obs_norm"})
    # a learner without the option has the state it always had
    off = PPOLearner(VARIANTS["rmappo"], obs_dim, state_dim, 5, dataclasses.replace(SMALL, obs_norm=False))
    assert off.obs_norm is None and "obs_norm" not in off.state_dict()
    assert Acting(off)._actor_norm is None
    with pytest.raises(Exception, match="ppo.obs_norm"):
        PPOConfig(obs_norm=1)


def test_padding_enters_neither_the_statistics_nor_the_update() -> None:
    import copy

    obs_dim, state_dim = 6, 4
    torch.manual_seed(4)
    a = PPOLearner(VARIANTS["ippo"], obs_dim, state_dim, 5, SMALL)
    rng = np.random.default_rng(5)
    a.obs_norm.actor.update(rng.normal(0.0, 1.0, (20, obs_dim)))
    a.obs_norm.critic.update(rng.normal(0.0, 1.0, (20, a.critic_dim)))
    b = copy.deepcopy(a)
    batch = build_batch(a, _trajectories(rng, obs_dim, a.critic_dim, [5, 3, 6]))  # chunks of 4: padded
    pad = (batch.valid == 0)[..., None]
    assert pad.any()
    gen = torch.Generator().manual_seed(6)
    garbled = batch._replace(obs=torch.where(pad, 50.0 * torch.randn(batch.obs.shape, generator=gen), batch.obs),
                             critic_in=torch.where(pad, 50.0 * torch.randn(batch.critic_in.shape, generator=gen),
                                                   batch.critic_in))
    a.update(batch, torch.Generator().manual_seed(0))
    b.update(garbled, torch.Generator().manual_seed(0))
    for key, value in a.obs_norm.state_dict().items():
        assert torch.equal(value, b.obs_norm.state_dict()[key]), key
    assert float(a.obs_norm.actor.count) == 20 + 14
    for pa, pb in zip([*a.actor.parameters(), *a.critic.parameters()], [*b.actor.parameters(), *b.critic.parameters()]):
        torch.testing.assert_close(pa, pb, rtol=0.0, atol=1e-7)
