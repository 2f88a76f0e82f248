"""Fast checks that PPO learns in the right direction (issue 11, "Tests that fail when learning is broken").

Each test asserts a number or a property derived by hand or from first
principles, never one read back from the code under test:

* one clipped-surrogate update at ratio 1 is gradient ascent on ``sum A log pi``,
  so it raises log pi of actions with A > 0 and lowers those with A < 0;
* the entropy bonus is ascent on the entropy, so with A = 0 the entropy rises;
* padding is multiplied by mask 0 in every mean, so its contents cannot change an update;
* chunk ``c`` of a trip starting at step ``s`` must carry the hidden state recorded before step ``s``;
* normalised advantages have mean 0 and population std 1 over the real steps;
* acting never picks a masked action, and samples from the softmax renormalised over allowed actions;
* greedy acting picks the most probable allowed action.

The actor's head is set by hand (weights 0, chosen biases) where the test needs
logits known in closed form. No SUMO is needed.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import torch

from uamp.algos.ppo import Batch, PPOConfig, PPOLearner, Trajectory, build_batch
from uamp.algos.variants import VARIANTS

OBS_DIM, STATE_DIM, N_ACTIONS = 6, 4, 5


def _learner(method: str = "ippo", **ppo) -> PPOLearner:
    torch.manual_seed(0)
    cfg = dict(hidden=(16, 16), epochs=1, minibatches=1, entropy_coef=0.0, lr=1e-3, lr_anneal=False)
    cfg.update(ppo)
    return PPOLearner(VARIANTS[method], OBS_DIM, STATE_DIM, N_ACTIONS, PPOConfig(**cfg))


def _set_head(learner: PPOLearner, bias: list[float]) -> None:
    """Logits = ``bias`` for every observation (head weights 0)."""
    with torch.no_grad():
        learner.actor.head.weight.zero_()
        learner.actor.head.bias.copy_(torch.tensor(bias))


def _log_probs(learner: PPOLearner, obs: torch.Tensor) -> torch.Tensor:
    """log pi(. | o) straight from the actor's logits (no mask), ``obs [L, N, D]`` -> ``[L, N, A]``."""
    with torch.no_grad():
        h0 = learner.actor.initial_state(obs.shape[1])
        logits, _ = learner.actor(obs, h0, torch.zeros(obs.shape[:2]))
        return torch.log_softmax(logits, dim=-1)


def _hand_batch(learner: PPOLearner, obs: torch.Tensor, actions: torch.Tensor, advantages: torch.Tensor,
                valid: torch.Tensor) -> Batch:
    """An on-policy batch (old log-probs are the current ones, so the ratio starts at 1)."""
    L, N = actions.shape
    old_logp = _log_probs(learner, obs).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    gen = torch.Generator().manual_seed(1)
    critic_in = torch.randn(L, N, learner.critic_dim, generator=gen)
    old_values = torch.zeros(L, N)
    returns = torch.randn(L, N, generator=gen)
    return Batch(obs=obs, critic_in=critic_in, action_mask=torch.ones(L, N, N_ACTIONS, dtype=torch.int8),
                 actions=actions, old_logp=old_logp, old_values=old_values, advantages=advantages,
                 returns=returns, valid=valid, actor_h0=torch.zeros(N, 0), critic_h0=torch.zeros(N, 0), stats={})


def _critic_zeros(learner: PPOLearner, obs: np.ndarray) -> np.ndarray:
    return np.zeros((len(obs), learner.critic_dim), np.float32)


def _params(learner: PPOLearner) -> list[torch.Tensor]:
    return [p.detach().clone() for p in [*learner.actor.parameters(), *learner.critic.parameters()]]


# --------------------------------------------------------------------------- the policy gradient's sign


def test_one_update_raises_logp_of_positive_advantage_actions_and_lowers_negative_ones() -> None:
    # Every sample sees the same observation; action 1 has A = +1, action 3 has A = -1.
    # At ratio 1 the surrogate's gradient w.r.t. the logits is sum_i A_i (e_{a_i} - p) = n (e_1 - e_3):
    # one ascent step makes action 1 more likely and action 3 less likely.
    learner = _learner()
    L, N = 4, 6
    o = torch.randn(OBS_DIM, generator=torch.Generator().manual_seed(3))
    obs = o.expand(L, N, OBS_DIM).clone()
    actions = torch.tensor([1, 3]).repeat(L, N // 2)  # [L, N]: alternating 1, 3
    advantages = torch.where(actions == 1, 1.0, -1.0)
    batch = _hand_batch(learner, obs, actions, advantages, torch.ones(L, N))
    before = _log_probs(learner, obs[:1, :1])[0, 0]
    learner.update(batch, torch.Generator().manual_seed(0))
    after = _log_probs(learner, obs[:1, :1])[0, 0]
    assert after[1] > before[1] + 1e-4
    assert after[3] < before[3] - 1e-4


def test_one_update_raises_the_surrogate_on_varied_observations() -> None:
    # Different observations per sample: to first order an ascent step raises sum_i A_i log pi(a_i | o_i),
    # and on average raises log pi where A > 0 and lowers it where A < 0.
    learner = _learner(lr=3e-4)
    L, N = 5, 8
    gen = torch.Generator().manual_seed(4)
    obs = torch.randn(L, N, OBS_DIM, generator=gen)
    actions = torch.randint(0, N_ACTIONS, (L, N), generator=gen)
    advantages = torch.where(torch.rand(L, N, generator=gen) < 0.5, 1.0, -1.0)
    batch = _hand_batch(learner, obs, actions, advantages, torch.ones(L, N))
    logp_before = batch.old_logp
    learner.update(batch, torch.Generator().manual_seed(0))
    logp_after = _log_probs(learner, obs).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    change = logp_after - logp_before
    assert float((advantages * change).sum()) > 0.0
    assert float(change[advantages > 0].mean()) > 0.0
    assert float(change[advantages < 0].mean()) < 0.0


# --------------------------------------------------------------------------- the entropy bonus's sign


def test_the_entropy_bonus_raises_the_entropy_when_advantages_are_zero() -> None:
    # A = 0: the surrogate has no gradient, the loss is -c * H (plus the critic's, on other weights),
    # so an update must make a peaked policy flatter.
    learner = _learner(entropy_coef=1.0, lr=1e-2)
    _set_head(learner, [3.0, 0.0, 0.0, 0.0, 0.0])
    L, N = 4, 4
    obs = torch.randn(L, N, OBS_DIM, generator=torch.Generator().manual_seed(5))
    actions = torch.zeros(L, N, dtype=torch.int64)
    batch = _hand_batch(learner, obs, actions, torch.zeros(L, N), torch.ones(L, N))

    def entropy() -> float:
        logp = _log_probs(learner, obs)
        return float(-(logp.exp() * logp).sum(-1).mean())

    # logits (3, 0, 0, 0, 0): p0 = e^3 / (e^3 + 4), H = -(p0 log p0 + 4 q log q), q = 1 / (e^3 + 4)
    p0, q = math.exp(3) / (math.exp(3) + 4), 1 / (math.exp(3) + 4)
    h_hand = -(p0 * math.log(p0) + 4 * q * math.log(q))
    assert abs(entropy() - h_hand) < 1e-5
    learner.update(batch, torch.Generator().manual_seed(0))
    assert entropy() > h_hand + 1e-3


# --------------------------------------------------------------------------- padding


def _padded_batch(learner: PPOLearner) -> Batch:
    L, N = 4, 6
    gen = torch.Generator().manual_seed(6)
    obs = torch.randn(L, N, OBS_DIM, generator=gen)
    actions = torch.randint(0, N_ACTIONS, (L, N), generator=gen)
    advantages = torch.randn(L, N, generator=gen)
    valid = torch.ones(L, N)
    valid[2:, 0] = 0.0  # chunk 0 has 2 real steps
    valid[1:, 3] = 0.0  # chunk 3 has 1
    valid[3:, 5] = 0.0  # chunk 5 has 3
    batch = _hand_batch(learner, obs, actions, advantages * valid, valid)
    return batch._replace(old_values=batch.old_values * valid, returns=batch.returns * valid)


def _garble_padding(batch: Batch) -> Batch:
    """Change every padded entry to other finite values."""
    pad = batch.valid == 0
    gen = torch.Generator().manual_seed(7)

    def swap(x: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
        m = pad.reshape(pad.shape + (1,) * (x.dim() - 2))
        return torch.where(m, other, x)

    return batch._replace(
        obs=swap(batch.obs, 50.0 * torch.randn(batch.obs.shape, generator=gen)),
        critic_in=swap(batch.critic_in, 50.0 * torch.randn(batch.critic_in.shape, generator=gen)),
        actions=swap(batch.actions, (batch.actions + 2) % N_ACTIONS),
        old_logp=swap(batch.old_logp, torch.full_like(batch.old_logp, -3.0)),
        old_values=swap(batch.old_values, torch.full_like(batch.old_values, 4.0)),
        advantages=swap(batch.advantages, torch.full_like(batch.advantages, 25.0)),
        returns=swap(batch.returns, torch.full_like(batch.returns, -40.0)),
    )


def test_an_update_ignores_the_contents_of_padding() -> None:
    # Padding enters every mean times mask 0, so changing it leaves the update the same (to 1e-7).
    learner_a = _learner(entropy_coef=0.05, epochs=2, minibatches=2)
    learner_b = copy.deepcopy(learner_a)
    batch = _padded_batch(learner_a)
    garbled = _garble_padding(batch)
    assert not torch.equal(batch.advantages, garbled.advantages)
    stats_a = learner_a.update(batch, torch.Generator().manual_seed(0))
    stats_b = learner_b.update(garbled, torch.Generator().manual_seed(0))
    for pa, pb in zip(_params(learner_a), _params(learner_b)):
        torch.testing.assert_close(pa, pb, rtol=0.0, atol=1e-7)
    for k in ("policy_loss", "value_loss", "entropy", "approx_kl"):
        assert abs(stats_a[k] - stats_b[k]) < 1e-7, k


def test_a_padded_chunk_updates_like_its_real_steps_alone() -> None:
    # One chunk with 2 real steps of 4 must update exactly like the 2-step chunk without padding.
    learner_a = _learner(entropy_coef=0.05)
    learner_b = copy.deepcopy(learner_a)
    gen = torch.Generator().manual_seed(8)
    obs = torch.randn(4, 1, OBS_DIM, generator=gen)
    actions = torch.tensor([[2], [4], [0], [0]])
    adv = torch.tensor([[1.0], [-0.5], [0.0], [0.0]])
    valid = torch.tensor([[1.0], [1.0], [0.0], [0.0]])
    padded = _hand_batch(learner_a, obs, actions, adv, valid)
    short = Batch(*(x[:2] if isinstance(x, torch.Tensor) and x.dim() >= 2 and x.shape[0] == 4 else x
                    for x in padded))
    learner_a.update(padded, torch.Generator().manual_seed(0))
    learner_b.update(short, torch.Generator().manual_seed(0))
    for pa, pb in zip(_params(learner_a), _params(learner_b)):
        torch.testing.assert_close(pa, pb, rtol=0.0, atol=1e-6)


def test_build_batch_padding_leaves_the_update_unchanged() -> None:
    # Trips of 3 and 10 steps in chunks of 4: the chunks [8, 10) and [0, 3) are padded.
    learner = _learner(chunk_len=4, entropy_coef=0.05)
    rng = np.random.default_rng(9)
    trajs = []
    for j, T in enumerate((3, 10)):
        obs = rng.normal(size=(T, OBS_DIM)).astype(np.float32)
        trajs.append(Trajectory(agent=f"av_{j}", obs=obs, critic_in=_critic_zeros(learner, obs),
                                action_mask=np.ones((T, N_ACTIONS), np.int8), actions=rng.integers(0, 5, T),
                                logp=np.full(T, -math.log(5), np.float32), values=np.zeros(T, np.float32),
                                rewards=rng.normal(size=T).astype(np.float32), terminated=True, final_value=0.0,
                                actor_h=np.zeros((T, 0), np.float32), critic_h=np.zeros((T, 0), np.float32)))
    batch = build_batch(learner, trajs)
    # chunks: (0, 0..3) -> 3 real ; (1, 0..4), (1, 4..8) -> 4 ; (1, 8..10) -> 2
    assert batch.valid.sum(0).tolist() == [3.0, 4.0, 4.0, 2.0]
    other = copy.deepcopy(learner)
    garbled = _garble_padding(batch)
    learner.update(batch, torch.Generator().manual_seed(0))
    other.update(garbled, torch.Generator().manual_seed(0))
    for pa, pb in zip(_params(learner), _params(other)):
        torch.testing.assert_close(pa, pb, rtol=0.0, atol=1e-7)


# --------------------------------------------------------------------------- recurrent chunks


def _recurrent_rollout(learner: PPOLearner, T: int, seed: int) -> Trajectory:
    """A trip acted by the recurrent actor itself, recording the hidden state before each step."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(T, OBS_DIM)).astype(np.float32)
    critic_in = rng.normal(size=(T, learner.critic_dim)).astype(np.float32)
    mask = np.ones((T, N_ACTIONS), np.int8)
    acting = learner.acting()
    ha, hc = acting.actor.initial_state(1), acting.critic.initial_state(1)
    actor_h, critic_h, actions, logps, values = [], [], [], [], []
    for t in range(T):
        actor_h.append(ha[0].copy())
        critic_h.append(hc[0].copy())
        a, lp, ha = acting.act(obs[t:t + 1], mask[t:t + 1], ha, rng)
        v, hc = acting.value(critic_in[t:t + 1], hc)
        actions.append(int(a[0]))
        logps.append(float(lp[0]))
        values.append(float(v[0]))
    return Trajectory(agent=f"av_{seed}", obs=obs, critic_in=critic_in, action_mask=mask,
                      actions=np.array(actions, np.int64), logp=np.array(logps, np.float32),
                      values=np.array(values, np.float32), rewards=rng.normal(size=T).astype(np.float32),
                      terminated=True, final_value=0.0, actor_h=np.stack(actor_h), critic_h=np.stack(critic_h))


def test_each_chunk_starts_from_the_hidden_state_recorded_at_its_first_step() -> None:
    learner = _learner("rmappo", chunk_len=3)
    with torch.no_grad():
        learner.actor.head.weight.mul_(300.0)  # make logits sensitive to the hidden state
    trajs = [_recurrent_rollout(learner, 7, seed=1), _recurrent_rollout(learner, 4, seed=2)]
    batch = build_batch(learner, trajs)
    # chunks (trip, first step): (0, 0), (0, 3), (0, 6), (1, 0), (1, 3)
    starts = [(0, 0), (0, 3), (0, 6), (1, 0), (1, 3)]
    assert batch.actor_h0.shape[0] == len(starts)
    for c, (j, s) in enumerate(starts):
        np.testing.assert_array_equal(batch.actor_h0[c].numpy(), trajs[j].actor_h[s])
        np.testing.assert_array_equal(batch.critic_h0[c].numpy(), trajs[j].critic_h[s])
    # The hidden state after step 2 is not the zero state of step 0, so a wrong h0 would show.
    assert float(np.abs(trajs[0].actor_h[3]).max()) > 1e-3
    # Replaying the chunks from their h0 reproduces the rollout's log-probabilities: ratio 1, KL 0.
    with torch.no_grad():
        logits, _ = learner.actor(batch.obs, batch.actor_h0, torch.zeros(batch.actions.shape))
        logp = torch.log_softmax(logits, -1).gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)
    real = batch.valid > 0
    torch.testing.assert_close(logp[real], batch.old_logp[real], rtol=0.0, atol=1e-4)
    stats = learner.update(batch, torch.Generator().manual_seed(0))
    assert abs(stats["approx_kl"]) < 1e-6
    assert stats["clip_fraction"] == 0.0


# --------------------------------------------------------------------------- advantage normalisation


def test_build_batch_normalises_advantages_to_hand_values() -> None:
    # gamma 0.5, lambda 1, values 0 (the value normaliser maps 0 to its mean, 0), both trips terminal:
    #   trip 0: rewards (1, 2) -> A = (1 + 0.5 * 2, 2) = (2, 2)
    #   trip 1: rewards (0, 4) -> A = (0 + 0.5 * 4, 4) = (2, 4)
    # mean 2.5, population std sqrt((3 * 0.25 + 2.25) / 4) = sqrt(3) / 2
    # normalised: (2 - 2.5) / (sqrt(3) / 2) = -1 / sqrt(3) ; (4 - 2.5) / (sqrt(3) / 2) = sqrt(3)
    learner = _learner(gamma=0.5, gae_lambda=1.0, chunk_len=4)
    trajs = []
    for j, rewards in enumerate(([1.0, 2.0], [0.0, 4.0])):
        obs = np.zeros((2, OBS_DIM), np.float32)
        trajs.append(Trajectory(agent=f"av_{j}", obs=obs, critic_in=_critic_zeros(learner, obs),
                                action_mask=np.ones((2, N_ACTIONS), np.int8), actions=np.zeros(2, np.int64),
                                logp=np.full(2, -math.log(5), np.float32), values=np.zeros(2, np.float32),
                                rewards=np.array(rewards, np.float32), terminated=True, final_value=0.0,
                                actor_h=np.zeros((2, 0), np.float32), critic_h=np.zeros((2, 0), np.float32)))
    batch = build_batch(learner, trajs)
    r3 = math.sqrt(3.0)
    expected = torch.tensor([[-1 / r3, -1 / r3], [-1 / r3, r3], [0.0, 0.0], [0.0, 0.0]])
    torch.testing.assert_close(batch.advantages, expected, rtol=0.0, atol=1e-5)


def test_build_batch_advantages_have_mean_zero_and_unit_std_over_real_steps() -> None:
    learner = _learner(chunk_len=5)
    rng = np.random.default_rng(10)
    trajs = []
    for j, T in enumerate((3, 8, 6)):
        obs = rng.normal(size=(T, OBS_DIM)).astype(np.float32)
        trajs.append(Trajectory(agent=f"av_{j}", obs=obs, critic_in=_critic_zeros(learner, obs),
                                action_mask=np.ones((T, N_ACTIONS), np.int8), actions=rng.integers(0, 5, T),
                                logp=np.full(T, -math.log(5), np.float32), values=rng.normal(size=T).astype(np.float32),
                                rewards=(10.0 + 5.0 * rng.normal(size=T)).astype(np.float32), terminated=j != 1,
                                final_value=1.5, actor_h=np.zeros((T, 0), np.float32),
                                critic_h=np.zeros((T, 0), np.float32)))
    batch = build_batch(learner, trajs)
    a = batch.advantages[batch.valid > 0].double().numpy()
    assert a.size == 3 + 8 + 6
    assert abs(a.mean()) < 1e-5
    assert abs(a.std() - 1.0) < 1e-4  # numpy's std is the population one
    assert bool((batch.advantages[batch.valid == 0] == 0).all())


# --------------------------------------------------------------------------- acting: mask and greedy


BIAS = [5.0, 4.0, 0.0, 1.0, 2.0]

def _act(learner: PPOLearner, obs: np.ndarray, mask: np.ndarray, seed: int | None,
         deterministic: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Act as rollouts and evaluation do: through the learner's numpy copy (:class:`~uamp.algos.ppo.Acting`)."""
    acting = learner.acting()
    rng = None if seed is None else np.random.default_rng(seed)
    actions, logp, _ = acting.act(obs, mask, acting.actor.initial_state(len(obs)), rng, deterministic)
    return np.asarray(actions), np.asarray(logp)


def test_acting_never_picks_a_masked_action_and_samples_the_renormalised_softmax() -> None:
    learner = _learner()
    _set_head(learner, BIAS)  # logits (5, 4, 0, 1, 2) for every observation
    n = 6000
    obs = np.random.default_rng(11).normal(size=(n, OBS_DIM)).astype(np.float32)
    mask = np.tile(np.array([0, 0, 1, 1, 1], np.int8), (n, 1))  # the two likeliest are forbidden
    actions, logp = _act(learner, obs, mask, seed=0)
    assert set(actions.tolist()) <= {2, 3, 4}
    # Over the allowed actions: p = e^z / (e^0 + e^1 + e^2) with z = 0, 1, 2.
    z = np.array([0.0, 1.0, 2.0])
    p = np.exp(z) / np.exp(z).sum()  # (0.090, 0.245, 0.665)
    freq = np.bincount(actions, minlength=5)[2:] / n
    assert np.all(np.abs(freq - p) < 4 * np.sqrt(p * (1 - p) / n) + 1e-3)
    np.testing.assert_allclose(logp, np.log(p)[actions - 2], atol=1e-5)
    # Greedy acting respects the mask too: the most probable allowed action is 4.
    greedy, glogp = _act(learner, obs[:5], mask[:5], seed=None, deterministic=True)
    assert greedy.tolist() == [4] * 5
    np.testing.assert_allclose(glogp, np.full(5, np.log(p[2])), atol=1e-5)


def test_a_per_agent_mask_is_respected_for_each_agent() -> None:
    learner = _learner()
    _set_head(learner, BIAS)
    masks = np.array([[1, 0, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 1, 1], [0, 1, 1, 1, 1]], np.int8)
    obs = np.zeros((4, OBS_DIM), np.float32)
    for seed in range(20):
        actions, _ = _act(learner, obs, masks, seed=seed)
        assert actions[0] == 0 and actions[1] == 2
        assert actions[2] in (3, 4) and actions[3] in (1, 2, 3, 4)
    greedy, _ = _act(learner, obs, masks, seed=None, deterministic=True)
    # most probable allowed action of each row, read off the biases (5, 4, 0, 1, 2)
    assert greedy.tolist() == [0, 2, 4, 1]


def test_greedy_acting_picks_the_most_probable_action() -> None:
    learner = _learner()
    _set_head(learner, [0.0, 3.0, 1.0, 2.0, -1.0])
    obs = np.random.default_rng(12).normal(size=(8, OBS_DIM)).astype(np.float32)
    mask = np.ones((8, N_ACTIONS), np.int8)
    actions, logp = _act(learner, obs, mask, seed=None, deterministic=True)
    assert actions.tolist() == [1] * 8
    # log pi(1) = 3 - log(e^0 + e^3 + e^1 + e^2 + e^-1)
    hand = 3.0 - math.log(sum(math.exp(z) for z in (0.0, 3.0, 1.0, 2.0, -1.0)))
    np.testing.assert_allclose(logp, np.full(8, hand), atol=1e-5)
