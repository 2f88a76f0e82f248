"""UCVL in the loop: counterfactual values, the calibrated targets through build_batch, variant rules."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from uamp.algos.counterfactual import counterfactual_transition
from uamp.algos.ppo import PPOConfig, PPOLearner, Trajectory, build_batch
from uamp.algos.ucvl import UCVLContext, counterfactuals, step_epsilon
from uamp.algos.augment import AUGMENTATIONS
from uamp.algos.variants import VARIANTS, CentralCritic, LocalCritic, UCVLTarget, Variant
from uamp.config import build_env_config
from uamp.env import features as F
from uamp.models.intent import hdv_mask, slot_distances_m
from uamp.scenarios import load_preset
from uamp.uncertainty import epsilon, robust_expectation, sample_joint_intents_batch, sampled_support_batch

K = 8
CFG = build_env_config(None, load_preset("3lane-freeflow"))  # its hand values use the 20 m/s limit


def _road_obs(rng: np.random.Generator, n_egos: int = 3, n_vehicles: int = 14) -> np.ndarray:
    """Observations of ``n_egos`` AVs on a random 3-lane road, in the env's layout."""
    x = np.sort(rng.uniform(0, 200, n_vehicles))
    lane = rng.integers(0, 3, n_vehicles)
    speed = rng.uniform(10, 22, n_vehicles)
    accel = rng.uniform(-1.5, 1.5, n_vehicles)
    is_av = np.zeros(n_vehicles, dtype=bool)
    egos = np.arange(2, 2 + 3 * n_egos, 3)[:n_egos]
    is_av[egos] = True
    is_av[1] = True  # one AV neighbour as well
    nb = F.neighborhood(x, lane, speed, egos, radius_m=100.0, k=K, lanes=3)
    return F.observations(x, lane, speed, accel, is_av, egos, nb.rows, nb.density, lanes=3, speed_limit_mps=20.0,
                          radius_m=100.0)


def _probs(rng: np.random.Generator, obs: np.ndarray, one_hot: bool = False) -> np.ndarray:
    p = rng.dirichlet(np.ones(5), size=(len(obs), K))
    if one_hot:
        p = np.eye(5)[p.argmax(axis=-1)]
    return (p * hdv_mask(obs)[..., None]).astype(np.float32)


def _with_progress(obs: np.ndarray, progress: np.ndarray) -> np.ndarray:
    return np.concatenate([obs, np.asarray(progress, dtype=np.float32).reshape(-1, 1)], axis=1)


def _ctx(append: bool, samples: int = 8, **kw) -> UCVLContext:
    return UCVLContext.for_env(CFG, samples=samples, alpha_per_m=0.05, append_intents=append, **kw)


def test_counterfactual_values_are_the_critic_on_f_of_the_sampled_intents():
    rng = np.random.default_rng(0)
    obs = _road_obs(rng)
    probs = _probs(rng, obs)
    actions = np.array([0, 1, 2])
    ctx = _ctx(append=False, support="samples", crashes=False)  # wave 1's: the samples alone, no crashes
    seen = []

    def critic(x):
        seen.append(x.copy())
        return 10.0 * x[:, 0] + x[:, 5]  # ego speed and the nearest slot's dx

    progress = np.array([0.1, 0.5, 0.99], dtype=np.float32)
    cf = counterfactuals(critic, _with_progress(obs, progress), actions, probs, ctx, np.random.default_rng(7))
    mask = hdv_mask(obs)
    assert mask.sum() >= 6  # the road gives every ego HDV neighbours
    # eps: eq. 7 / ln 5 of the same distributions and slot distances
    dist = slot_distances_m(obs, radius_m=100.0, lanes=3)
    np.testing.assert_allclose(cf.eps, epsilon(probs.astype(np.float64), np.where(mask, dist, 0.0), mask, 0.05),
                               rtol=1e-6)
    np.testing.assert_allclose(step_epsilon(obs, probs, ctx), cf.eps, rtol=1e-6)
    assert ((cf.eps > 0.2) & (cf.eps < 1.0)).all()
    # the same samples, support and transition, computed by hand
    p64 = probs.astype(np.float64)
    p64 = np.where(mask[..., None], p64 / np.maximum(p64.sum(-1, keepdims=True), 1e-30), 0.0)
    joint = sample_joint_intents_batch(p64, mask, 8, np.random.default_rng(7))
    np.testing.assert_array_equal(cf.joint, joint)
    np.testing.assert_allclose(cf.cf_probs, sampled_support_batch(p64, mask, joint), rtol=1e-12)
    nxt = counterfactual_transition(obs, actions, joint, **ctx.transition).obs
    np.testing.assert_allclose(cf.cf_values, 10.0 * nxt[..., 0] + nxt[..., 5], rtol=1e-6)
    # the critic sees each step's distinct joint intents once (a repeated sample has the same successor)
    distinct = [len(np.unique(joint[i], axis=0)) for i in range(3)]
    assert len(seen) == 1 and seen[0].shape == (sum(distinct), obs.shape[1] + 1) and sum(distinct) < 3 * 8
    # the progress input moves on by the ego's distance under its primitive, at most to the end
    from uamp.algos.counterfactual import ego_motion

    tk = ctx.transition
    dist, _, _ = ego_motion(obs[:, 0].astype(np.float64) * 20.0, actions, speed_limit_mps=20.0,
                            interval_s=tk["interval_s"], accel_mps2=tk["accel_mps2"], decel_mps2=tk["decel_mps2"],
                            step_s=tk["step_s"])
    np.testing.assert_allclose(seen[0][:, -1], np.repeat(np.minimum(progress + dist / 1000.0, 1.0), distinct),
                               rtol=1e-6)
    assert seen[0][-1, -1] == 1.0
    # nominal and robust: E_P and the exact TV-ball minimum on the support
    nominal, robust = cf.nominal_and_robust()
    for i in range(3):
        on = cf.cf_probs[i] > 0
        assert nominal[i] == pytest.approx(float((cf.cf_probs[i] * cf.cf_values[i]).sum()), rel=1e-12)
        assert robust[i] == pytest.approx(robust_expectation(cf.cf_values[i][on], cf.cf_probs[i][on],
                                                             float(cf.eps[i])), rel=1e-12)
        assert robust[i] <= nominal[i] + 1e-12


def test_counterfactual_observations_carry_the_intents_of_the_vehicle_now_in_each_slot():
    rng = np.random.default_rng(1)
    base = _road_obs(rng)
    probs = _probs(rng, base)
    aug = np.concatenate([base, probs.reshape(len(base), -1)], axis=1)
    ctx = _ctx(append=True, samples=4)
    seen = []
    cf = counterfactuals(lambda x: seen.append(x.copy()) or np.zeros(len(x)), _with_progress(aug, np.zeros(3)),
                         np.array([3, 4, 0]), probs, ctx, np.random.default_rng(2))
    w = cf.joint.shape[1]
    assert w == 1 + K * 4 + 4  # the mode, its single deviations, the samples
    # the critic sees each step's distinct joint intents once, in the order they first appear
    points = [(i, s) for i in range(3) for s in range(w)
              if not any(np.array_equal(cf.joint[i, s], cf.joint[i, r]) for r in range(s))]
    assert len(seen) == 1 and len(seen[0]) == len(points) < 3 * w
    d0 = F.obs_dim(K)
    src = counterfactual_transition(base, np.array([3, 4, 0]), cf.joint, **ctx.transition).source_slot
    carried = seen[0][:, d0:-1].reshape(len(points), K, 5)
    for row, (i, s) in enumerate(points):
        for slot in range(K):
            expected = probs[i, src[i, s, slot]] if src[i, s, slot] >= 0 else np.zeros(5)
            np.testing.assert_allclose(carried[row, slot], expected, atol=1e-6)


def test_an_ego_without_hdv_neighbours_has_no_counterfactuals_and_zero_radius():
    obs = np.zeros((1, F.obs_dim(K)), dtype=np.float32)
    obs[0, 0] = 0.9
    cf = counterfactuals(lambda x: np.ones(len(x)), _with_progress(obs, np.zeros(1)), np.array([0]),
                         np.zeros((1, K, 5), np.float32), _ctx(False), np.random.default_rng(0))
    assert cf.eps[0] == 0.0 and (cf.cf_probs == 0).all() and not cf.has_support[0]
    nominal, robust = cf.nominal_and_robust()
    assert np.isnan(nominal[0]) and np.isnan(robust[0])


def _trajectories(rng, learner_obs_dim, one_hot, lengths=(4, 6)):
    out = []
    for j, T in enumerate(lengths):
        base = np.concatenate([_road_obs(rng, n_egos=1) for _ in range(T)])
        probs = _probs(rng, base, one_hot=one_hot)
        obs = np.concatenate([base, probs.reshape(T, -1)], axis=1).astype(np.float32)
        assert obs.shape[1] == learner_obs_dim
        out.append(Trajectory(agent=f"av_{j}", obs=obs, critic_in=_with_progress(obs, np.linspace(0.1, 0.6, T)), action_mask=np.ones((T, 5), np.int8),
                              actions=rng.integers(0, 5, T), logp=np.full(T, -1.6, np.float32),
                              values=rng.normal(size=T).astype(np.float32),
                              rewards=rng.normal(size=T).astype(np.float32), terminated=j == 0,
                              final_value=0.0 if j == 0 else 0.3, actor_h=np.zeros((T, 0), np.float32),
                              critic_h=np.zeros((T, 0), np.float32), intents=probs))
    return out


def _learner(method: str, **ppo) -> PPOLearner:
    torch.manual_seed(0)
    cfg = PPOConfig(hidden=(16, 16), chunk_len=10, **ppo)
    return PPOLearner(VARIANTS[method], F.obs_dim(K) + 5 * K, 10, 5, cfg)


def test_at_zero_uncertainty_the_anchored_target_is_exactly_the_standard_one():
    rng = np.random.default_rng(4)
    uamp, plain = _learner("uamp"), _learner("uamp-no-ucvl")
    plain.critic.load_state_dict(uamp.critic.state_dict())
    trs = _trajectories(rng, uamp.obs_dim, one_hot=True)
    a = build_batch(uamp, trs, _ctx(True), np.random.default_rng(0))
    b = build_batch(plain, trs)
    assert a.stats["ucvl/eps_mean"] == 0.0 and a.stats["ucvl/gap_mean"] == 0.0
    assert torch.equal(a.returns, b.returns) and torch.equal(a.advantages, b.advantages)
    # with uncertain predictions the calibrated target is lower somewhere, never higher
    trs = _trajectories(rng, uamp.obs_dim, one_hot=False)
    a = build_batch(uamp, trs, _ctx(True), np.random.default_rng(0))
    b = build_batch(plain, trs)
    assert a.stats["ucvl/eps_mean"] > 0.1 and a.stats["ucvl/gap_mean"] > 0.0
    valid = a.valid.bool()
    # returns are normalised by each learner's own running statistics: compare them raw
    ra, rb = uamp.value_norm.denormalize(a.returns.double()), plain.value_norm.denormalize(b.returns.double())
    assert bool((ra[valid] <= rb[valid] + 1e-5).all())
    assert bool((ra[valid] < rb[valid] - 1e-5).any())


@pytest.mark.parametrize("target", ["anchored", "literal"])
def test_the_calibrated_targets_reach_the_returns(target):
    rng = np.random.default_rng(5)
    learner = _learner("uamp", gae_lambda=0.0, gamma=0.9, ucvl_target=target)
    trs = _trajectories(rng, learner.obs_dim, one_hot=False)
    # the same counterfactuals by hand, with the critic and value normaliser as the batch finds them
    # (the batch draws them for all steps at once, in trajectory order, before it updates the normaliser)
    from uamp.algos.ucvl import learner_critic_value

    cf = counterfactuals(learner_critic_value(learner), np.concatenate([t.critic_in for t in trs]),
                         np.concatenate([t.actions for t in trs]), np.concatenate([t.intents for t in trs]),
                         _ctx(True), np.random.default_rng(11))
    raw = lambda v: learner.value_norm.denormalize(torch.as_tensor(np.asarray(v, np.float64))).numpy()  # noqa: E731
    next_raw = [raw(np.append(t.values[1:], t.final_value)) for t in trs]
    batch = build_batch(learner, trs, _ctx(True), np.random.default_rng(11))
    returns = learner.value_norm.denormalize(batch.returns.double()).numpy()
    nominal, robust = cf.nominal_and_robust()
    start = 0
    for j, tr in enumerate(trs):
        T = tr.length
        alive = np.ones(T)
        if tr.terminated:
            alive[-1] = 0.0
        gap = (nominal - robust)[start:start + T]
        boot = next_raw[j] - gap if target == "anchored" else robust[start:start + T]
        expected = tr.rewards + 0.9 * alive * boot
        # lambda = 0: each return is its TD target
        np.testing.assert_allclose(returns[:T, j], expected, rtol=1e-5, atol=1e-5)
        start += T


def test_ucvl_needs_the_predictor_a_local_feed_forward_critic_and_its_context():
    with pytest.raises(ValueError, match="UCVL needs the intent predictor"):
        Variant("x", LocalCritic(), recurrent=False, target=UCVLTarget())
    with pytest.raises(ValueError, match="decentralised and feed-forward"):
        Variant("x", CentralCritic(), recurrent=False, augmentation=AUGMENTATIONS["intent"], target=UCVLTarget())
    with pytest.raises(ValueError, match="decentralised and feed-forward"):
        Variant("x", LocalCritic(), recurrent=True, augmentation=AUGMENTATIONS["intent"], target=UCVLTarget())
    learner = _learner("uamp")
    trs = _trajectories(np.random.default_rng(0), learner.obs_dim, one_hot=False)
    with pytest.raises(ValueError, match="needs its UCVLContext"):
        build_batch(learner, trs)
    with pytest.raises(ValueError, match="has no intent distributions"):
        build_batch(learner, [trs[0]._replace(intents=None)], _ctx(True), np.random.default_rng(0))
    from uamp.config import ConfigError

    with pytest.raises(ConfigError, match="ucvl_target='robust'.*anchored, literal"):
        PPOConfig(ucvl_target="robust")


def _scripted_obs(vehicles: list[tuple[float, int, float, bool]]) -> np.ndarray:
    """The observation [1, D] of vehicle 0 among ``vehicles`` = (x [m], lane, speed [m/s], is_av)."""
    x, lane, v, av = (np.array(c) for c in zip(*vehicles))
    ego = np.array([0])
    hood = F.neighborhood(x, lane, v, ego, radius_m=100.0, k=K, lanes=3, neighbor_order=CFG.neighbor_order)
    return F.observations(x, lane, v, np.zeros(len(x)), av, ego, hood.rows, hood.density, lanes=3,
                          speed_limit_mps=20.0, radius_m=100.0)


def _support(cf, i: int, hdv_slots: list[int]) -> dict[tuple[int, ...], float]:
    """Ego ``i``'s support: the HDV slots' intents of each point with nominal probability > 0."""
    return {tuple(int(cf.joint[i, w, s]) for s in hdv_slots): float(cf.cf_probs[i, w])
            for w in range(cf.joint.shape[1]) if cf.cf_probs[i, w] > 0}


def test_the_support_holds_the_most_likely_intent_and_every_single_deviation():
    # Two HDVs and an AV around the ego; the HDVs' distributions are given by hand.
    obs = _scripted_obs([(500.0, 1, 15.0, True), (520.0, 1, 15.0, False), (480.0, 2, 15.0, False),
                         (530.0, 0, 15.0, True)])
    mask = hdv_mask(obs)[0]
    hdv = [int(s) for s in np.flatnonzero(mask)]
    assert len(hdv) == 2
    p = np.zeros((1, K, 5), np.float32)
    p[0, hdv[0]] = [0.7, 0.1, 0.1, 0.05, 0.05]
    p[0, hdv[1]] = [0.05, 0.8, 0.05, 0.05, 0.05]
    cf = counterfactuals(lambda x: np.zeros(len(x)), _with_progress(obs, np.zeros(1)), np.array([0]), p,
                         _ctx(False, samples=3), np.random.default_rng(0))
    support = _support(cf, 0, hdv)
    mode = (0, 1)
    singles = {mode} | {(a, 1) for a in range(5)} | {(0, b) for b in range(5)}
    assert len(singles) == 9 and singles <= set(support) and len(support) <= 9 + 3
    # the nominal distribution: the product (8) renormalised on the support's distinct points
    prod = {j: float(p[0, hdv[0], j[0]]) * float(p[0, hdv[1], j[1]]) for j in support}
    total = sum(prod.values())
    for j, q in support.items():
        assert q == pytest.approx(prod[j] / total, rel=1e-9)
    # the same holds on random roads: each ego with H HDV neighbours has its 1 + 4 H points
    rng = np.random.default_rng(5)
    road = _road_obs(rng, n_egos=3)
    probs = _probs(rng, road)
    cf = counterfactuals(lambda x: np.zeros(len(x)), _with_progress(road, np.zeros(3)), np.array([0, 3, 4]), probs,
                         _ctx(False, samples=2), np.random.default_rng(1))
    for i in range(3):
        slots = [int(s) for s in np.flatnonzero(hdv_mask(road)[i])]
        m = tuple(int(probs[i, s].argmax()) for s in slots)
        want = {m} | {m[:n] + (a,) + m[n + 1:] for n in range(len(slots)) for a in range(5)}
        assert len(want) == 1 + 4 * len(slots) and want <= set(_support(cf, i, slots))


def test_the_minimum_over_the_support_equals_a_linear_programme_on_it():
    from scipy.optimize import linprog

    rng = np.random.default_rng(2)
    road = _road_obs(rng, n_egos=3)
    probs = _probs(rng, road)
    cf = counterfactuals(lambda x: 10.0 * x[:, 0] + 40.0 * x[:, 5] - 3.0 * x[:, 6], _with_progress(road, np.zeros(3)),
                         np.array([1, 2, 3]), probs, _ctx(False, samples=4), np.random.default_rng(3))
    _, robust = cf.nominal_and_robust()
    for i in range(3):
        on = cf.cf_probs[i] > 0
        v, p, eps = cf.cf_values[i][on], cf.cf_probs[i][on], float(cf.eps[i])
        w = len(v)
        assert np.ptp(v) > 0.1 and 0.0 < eps < 1.0  # a minimum with something to move
        # min v.q over q >= 0, sum q = 1, 1/2 |q - p|_1 <= eps, with t >= |q - p| (variables q, t)
        eye = np.eye(w)
        a_ub = np.block([[eye, -eye], [-eye, -eye], [np.zeros((1, w)), np.ones((1, w))]])
        b_ub = np.concatenate([p, -p, [2.0 * eps]])
        lp = linprog(np.concatenate([v, np.zeros(w)]), A_ub=a_ub, b_ub=b_ub,
                     A_eq=np.concatenate([np.ones(w), np.zeros(w)])[None], b_eq=[1.0], bounds=(0, None),
                     method="highs")
        assert lp.status == 0
        assert robust[i] == pytest.approx(lp.fun, abs=1e-7)


@pytest.mark.parametrize("crashes", [True, False])
def test_a_counterfactual_cut_in_into_the_ego_is_worth_the_crash_not_the_critics_value(crashes):
    # One HDV one lane to the left, 3 m ahead, both at 15 m/s: only its cut-in (right) overlaps the ego.
    obs = _scripted_obs([(500.0, 1, 15.0, True), (503.0, 2, 15.0, False)])
    slot = int(np.flatnonzero(hdv_mask(obs)[0])[0])
    p = np.zeros((1, K, 5), np.float32)
    p[0, slot] = [0.9, 0.02, 0.03, 0.01, 0.04]  # keep, accelerate, decelerate, left, right
    cf = counterfactuals(lambda x: np.full(len(x), 40.0), _with_progress(obs, np.zeros(1)), np.array([0]), p,
                         _ctx(False, samples=4, crashes=crashes), np.random.default_rng(0))
    crash_value = -CFG.reward.collision
    assert crash_value == -20.0
    support = _support(cf, 0, [slot])
    assert set(support) == {(a,) for a in range(5)}  # one HDV: its five intents, each once
    for w in range(cf.joint.shape[1]):
        if cf.cf_probs[0, w] > 0:
            cut_in = cf.joint[0, w, slot] == 4
            assert bool(cf.crash[0, w]) == cut_in
            assert cf.cf_values[0, w] == (crash_value if cut_in and crashes else 40.0)
    nominal, robust = cf.nominal_and_robust()
    eps = float(cf.eps[0])
    assert 0.0 < eps < 0.96
    if crashes:  # E_P = 0.96 * 40 + 0.04 * (-20); the adversary moves eps of the 40s onto the crash
        assert nominal[0] == pytest.approx(0.96 * 40.0 - 0.04 * 20.0, rel=1e-9)
        assert robust[0] == pytest.approx(nominal[0] - eps * 60.0, rel=1e-9)
    else:  # the critic alone: every successor is worth 40, and no ball moves that
        assert nominal[0] == pytest.approx(40.0) and robust[0] == pytest.approx(40.0)


def test_the_gap_diagnostics_split_by_time_to_collision_and_score_the_steps_before_a_crash():
    from uamp.algos.ucvl import crash_soon, gap_diagnostics

    # Two trips: the first (4 steps) ends in a collision, the second (3 steps) does not.
    assert crash_soon(4, True).tolist() == [False, True, True, True] and not crash_soon(3, False).any()
    soon = np.concatenate([crash_soon(4, True), crash_soon(3, False)])
    ttc = np.array([9.0, 4.0, 2.0, 1.0, np.inf, 3.0, 8.0])
    gap = np.array([0.0, 1.0, 3.0, 0.5, 0.2, 0.1, 0.0])
    nominal = np.array([10.0, -10.0, 20.0, 10.0, 40.0, 10.0, 30.0])
    sel = np.array([True, True, True, True, True, True, False])  # the last step has no counterfactuals
    out = gap_diagnostics(gap, nominal, sel, ttc, soon)
    # near (TTC < 5 s): steps 1, 2, 3, 5: (1 + 3 + 0.5 + 0.1) / (10 + 20 + 10 + 10); far: steps 0, 4
    assert out["ucvl/gap_rel_near"] == pytest.approx(4.6 / 50.0)
    assert out["ucvl/gap_rel_far"] == pytest.approx(0.2 / 50.0)
    assert (out["ucvl/steps_near"], out["ucvl/steps_far"]) == (4.0, 2.0)
    # crash within 3 decisions: steps 1, 2, 3 (gaps 1, 3, 0.5) against 0, 4, 5 (0, 0.2, 0.1): 9 of 9 pairs
    assert out["ucvl/steps_before_crash"] == 3.0
    assert out["ucvl/gap_crash_auc"] == pytest.approx(1.0)
    gap[4] = 2.0  # one step far from any crash now outranks two of the three before it
    assert gap_diagnostics(gap, nominal, sel, ttc, soon)["ucvl/gap_crash_auc"] == pytest.approx(7 / 9)
    # the ratio's sums, which a run pools over iterations
    assert (out["ucvl/gap_sum_near"], out["ucvl/value_sum_near"]) == (pytest.approx(4.6), pytest.approx(50.0))
    assert (out["ucvl/gap_sum_far"], out["ucvl/value_sum_far"]) == (pytest.approx(0.2), pytest.approx(50.0))


def test_a_training_runs_gap_summary_pools_its_last_half():
    from uamp.algos.ucvl import training_gap_summary

    def row(it, gap_near, value_near, auc, before, steps=10.0):
        return {"iteration": it, "ucvl/gap_sum_near": gap_near, "ucvl/value_sum_near": value_near,
                "ucvl/gap_sum_far": 1.0, "ucvl/value_sum_far": 100.0, "ucvl/steps_near": steps,
                "ucvl/steps_far": 2 * steps, "ucvl/gap_crash_auc": auc, "ucvl/steps_before_crash": before}

    # Four iterations; the first two (untrained) are left out. Near: (3 + 1) / (20 + 60) = 0.05,
    # not the mean of the ratios (0.15 and 0.0167); the AUC weighs 0.9 by 3 steps and 0.5 by 1:
    # (2.7 + 0.5) / 4 = 0.8. A NaN AUC (no crash in an iteration) and rows without UCVL are skipped.
    rows = [row(1, 50.0, 10.0, 0.1, 5), row(2, 50.0, 10.0, 0.1, 5), {"iteration": 2.5},
            row(3, 3.0, 20.0, 0.9, 3), row(4, 1.0, 60.0, 0.5, 1)]
    out = training_gap_summary(rows)
    assert out["gap_rel_near"] == pytest.approx(0.05) and out["gap_rel_far"] == pytest.approx(0.01)
    assert out["gap_crash_auc"] == pytest.approx(0.8) and out["steps_before_crash"] == 4.0
    assert (out["first_iteration"], out["last_iteration"], out["iterations"]) == (3, 4, 2)
    assert (out["steps_near"], out["steps_far"]) == (20.0, 40.0)
    rows.append(row(5, 0.0, 10.0, None, 0))  # metrics.jsonl stores a NaN AUC as null
    rows.append(row(6, 0.0, 10.0, 0.7, 2))
    # six now: the last three, 4 to 6; iteration 5 has no AUC and weighs nothing
    later = training_gap_summary(rows)
    assert later["first_iteration"] == 4 and later["gap_crash_auc"] == pytest.approx((0.5 + 1.4) / 3)
    assert training_gap_summary(rows, last_fraction=1.0)["first_iteration"] == 1
    assert training_gap_summary([{"iteration": 1}]) is None
    # nothing to score: None (JSON's null), not NaN
    empty = training_gap_summary([row(1, 0.0, 0.0, float("nan"), 0)])
    assert empty["gap_rel_near"] is None and empty["gap_crash_auc"] is None and empty["gap_rel_far"] == 0.01
    with pytest.raises(ValueError, match="last_fraction"):
        training_gap_summary(rows, last_fraction=0.0)
