"""The intent predictor (paper eqs. 2-4): inputs from hand-built observations, the
interaction graph's edges, forward shapes and masking, the tracker's per-vehicle
state by identity, and predictor files."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from uamp.env import features as F
from uamp.models.intent import (FEATURE_DIM, INTENT_FEATURES, GraphAttention, IntentPredictor, IntentTracker,
                                _lstm_shell, state_runs,
                                NumpyIntentPredictor, PredictorConfig, PredictorError, hdv_mask, intent_probs, interaction_graph,
                                load_predictor, neighbor_features, save_predictor, slot_distances_m)
from uamp.scenarios.build import LANE_WIDTH_M

R_M, LANES, V_LIM = 100.0, 3, 20.0


def observation(ego: tuple[float, int, float, float], others: list[tuple[float, int, float, float, bool]],
                k: int) -> np.ndarray:
    """One observation [D] built by the env's own function: ego (x_m, lane, speed, accel),
    others (x_m, lane, speed, accel, is_av) in slot order, padded to ``k`` slots."""
    rows = [ego, *[o[:4] for o in others]]
    x, lane, speed, accel = (np.array(c, dtype=float) for c in zip(*rows))
    is_av = np.array([True, *[o[4] for o in others]])
    nbr = np.full((1, k), -1, dtype=np.int64)
    nbr[0, :len(others)] = np.arange(1, len(others) + 1)
    return F.observations(x, lane.astype(np.int64), speed, accel, is_av, np.array([0]), nbr, np.array([0.3]),
                          lanes=LANES, speed_limit_mps=V_LIM, radius_m=R_M)[0]


# ego at x = 100 m in lane 1, 15 m/s, +0.6 m/s^2; six slots.
EGO = (100.0, 1, 15.0, 0.6)
OTHERS = [
    (110.0, 1, 18.0, 1.5, False),   # s0 HDV
    (150.0, 2, 12.0, -3.0, False),  # s1 HDV, exactly 40 m from s0, one lane over
    (105.0, 1, 15.0, 0.0, True),    # s2 AV: never a node
    (80.0, 0, 16.0, 0.0, False),    # s3 HDV, 30 m behind s0, one lane over
    (85.0, 2, 14.0, 0.0, False),    # s4 HDV, 25 m from s0; 5 m from s3 but two lanes apart
]
K = 6  # s5 is padding


def test_neighbor_features_are_the_observation_block_plus_own_speed_and_accel():
    obs = observation(EGO, OTHERS, K)[None]
    f = neighbor_features(obs, K)
    assert f.shape == (1, K, FEATURE_DIM) and f.dtype == np.float32
    assert INTENT_FEATURES == ("dx", "dlane", "dspeed", "daccel", "lane", "speed", "accel")
    np.testing.assert_allclose(f[0, 0], [10 / R_M, 0.0, 3 / V_LIM, 0.9 / 3, 0.5, 18 / V_LIM, 1.5 / 3], atol=1e-6)
    np.testing.assert_allclose(f[0, 1], [50 / R_M, 0.5, -3 / V_LIM, -3.6 / 3, 1.0, 12 / V_LIM, -1.0], atol=1e-6)
    assert np.all(f[0, 5] == 0.0)  # padding
    with pytest.raises(ValueError, match="max_neighbors = 8"):
        neighbor_features(obs, 8)


def test_interaction_graph_links_nearby_hdvs_within_one_lane():
    obs = observation(EGO, OTHERS, K)[None]
    adj = interaction_graph(obs, radius_m=R_M, lanes=LANES)
    expected = {(0, 1), (0, 3), (0, 4)}
    edges = {(int(u), int(v)) for u, v in zip(*np.nonzero(adj[0])) if u < v}
    assert edges == expected
    assert np.array_equal(adj[0], adj[0].T) and not adj[0].diagonal().any()
    assert not adj[0, 2].any() and not adj[0, :, 2].any()  # the AV has no edge
    assert hdv_mask(obs)[0].tolist() == [True, True, False, True, True, False]
    # 40.5 m apart: no longer linked; lane reach 2 links s3 and s4 (5 m apart, two lanes).
    far = observation(EGO, [(110.0, 1, 18.0, 1.5, False), (150.5, 2, 12.0, -3.0, False)], 2)[None]
    assert not interaction_graph(far, radius_m=R_M, lanes=LANES).any()
    wide = interaction_graph(obs, radius_m=R_M, lanes=LANES, lane_reach=2)
    assert wide[0, 3, 4] and wide[0, 1, 3] == False  # noqa: E712 - 70 m apart stays unlinked


def test_slot_distances_are_euclidean_with_lane_width():
    obs = observation(EGO, OTHERS, K)[None]
    d = slot_distances_m(obs, radius_m=R_M, lanes=LANES)[0]
    np.testing.assert_allclose(d[:5], [10.0, math.hypot(50.0, LANE_WIDTH_M), 5.0, math.hypot(20.0, LANE_WIDTH_M),
                                       math.hypot(15.0, LANE_WIDTH_M)], rtol=1e-5)
    assert d[5] == np.inf


def _inputs(obs: np.ndarray):
    cfg = PredictorConfig(max_neighbors=K, radius_m=R_M, lanes=LANES)
    feats, mask, adj = cfg.graph_inputs(obs)
    return torch.from_numpy(feats), torch.from_numpy(mask), torch.from_numpy(adj)


def test_forward_shapes_and_masked_slots_get_zero_probability_and_state():
    torch.manual_seed(0)
    model = IntentPredictor(FEATURE_DIM, hidden=16)
    obs = np.stack([observation(EGO, OTHERS, K), observation(EGO, OTHERS[:1], K)])
    feats, mask, adj = _inputs(obs)
    logits, hc = model(feats, model.initial_state(2, K), mask, adj)
    assert logits.shape == (2, K, 5) and hc.shape == (2, K, 32)
    probs = intent_probs(logits, mask)
    np.testing.assert_allclose(probs.sum(-1).detach().numpy(), mask.float().numpy(), atol=1e-6)
    assert torch.all(probs[0, [2, 5]] == 0) and torch.all(probs[1, 1:] == 0)
    assert torch.all(hc[~mask] == 0) and torch.all(logits[~mask] == 0)


def test_attention_only_mixes_graph_neighbours():
    torch.manual_seed(1)
    model = IntentPredictor(FEATURE_DIM, hidden=16)
    obs = observation(EGO, OTHERS, K)[None]
    feats, mask, adj = _inputs(obs)
    hc = model.initial_state(1, K)
    base, _ = model(feats, hc, mask, adj)
    moved = feats.clone()
    moved[0, 3, 5] += 0.5  # s3's speed: s3 is linked to s0 only
    out, _ = model(moved, hc, mask, adj)
    changed = (out - base).abs().amax(-1)[0]
    assert changed[0] > 1e-6 and changed[3] > 1e-6
    assert changed[1] == 0 and changed[4] == 0  # not linked to s3
    _, alpha = GraphAttention(16)(torch.randn(1, K, 16), adj)
    np.testing.assert_allclose(alpha.sum(-1)[0].detach().numpy(), [1, 1, 0, 1, 1, 0], atol=1e-6)


def _step_inputs(slots: list[tuple[str, tuple[float, int, float, float, bool]]]):
    obs = observation(EGO, [s for _, s in slots], K)
    ids = tuple([v for v, _ in slots] + [""] * (K - len(slots)))
    return obs, {"neighbor_ids": ids}


def test_tracker_keys_states_by_vehicle_identity():
    torch.manual_seed(2)
    model = IntentPredictor(FEATURE_DIM, hidden=8).eval()
    cfg = PredictorConfig(hidden=8, max_neighbors=K, radius_m=R_M, lanes=LANES)
    tracker = IntentTracker(model, cfg)
    a, b, c = (110.0, 1, 18.0, 1.5, False), (130.0, 1, 19.0, 0.5, False), (90.0, 0, 14.0, -1.0, False)
    o1, i1 = _step_inputs([("A", a), ("B", b)])
    p1 = tracker.step({"av_0": o1, "av_1": o1}, {"av_0": i1, "av_1": i1})
    assert set(tracker.states) == {("av_0", "A"), ("av_0", "B"), ("av_1", "A"), ("av_1", "B")}
    state_b = tracker.states[("av_0", "B")].copy()
    assert p1["av_0"].shape == (K, 5) and np.all(p1["av_0"][2:] == 0)

    # Step 2: B moves to slot 0, A leaves, C enters in slot 1; av_1 has left the road.
    o2, i2 = _step_inputs([("B", b), ("C", c)])
    p2 = tracker.step({"av_0": o2}, {"av_0": i2})
    assert set(tracker.states) == {("av_0", "B"), ("av_0", "C")}
    feats, mask, adj = _inputs(o2[None])
    carried = model.initial_state(1, K)
    carried[0, 0] = torch.from_numpy(state_b)
    with torch.no_grad():
        expect = intent_probs(model(feats, carried, mask, adj)[0], mask)[0].numpy()
        fresh = intent_probs(model(feats, model.initial_state(1, K), mask, adj)[0], mask)[0].numpy()
    np.testing.assert_allclose(p2["av_0"], expect, atol=1e-6)
    assert np.abs(p2["av_0"][0] - fresh[0]).max() > 1e-4  # B's carried state matters

    # Step 3: A comes back: a fresh state, not the one it had before it left.
    o3, i3 = _step_inputs([("A", a)])
    p3 = tracker.step({"av_0": o3}, {"av_0": i3})
    feats, mask, adj = _inputs(o3[None])
    with torch.no_grad():
        fresh_a = intent_probs(model(feats, model.initial_state(1, K), mask, adj)[0], mask)[0].numpy()
    np.testing.assert_allclose(p3["av_0"], fresh_a, atol=1e-6)
    assert set(tracker.states) == {("av_0", "A")}
    tracker.reset()
    assert tracker.states == {}
    with pytest.raises(ValueError, match="neighbor_ids"):
        tracker.step({"av_0": o3}, {"av_0": {}})


def test_the_numpy_copy_computes_what_the_module_computes():
    """The tracker's numpy predictor against the torch module: distributions and states to float32
    rounding, on random inputs with padding slots, edges to padding and a node without edges."""
    torch.manual_seed(4)
    model = IntentPredictor(10, hidden=16).eval()
    rng = np.random.default_rng(4)
    b, k = 5, 6
    feats = rng.normal(size=(b, k, 10)).astype(np.float32)
    hc = rng.normal(size=(b, k, 32)).astype(np.float32)
    mask = rng.random((b, k)) < 0.7
    mask[0] = [True, False, False, False, False, False]  # one node, no edges
    adj = rng.random((b, k, k)) < 0.5
    with torch.no_grad():
        logits, hc_t = model(torch.from_numpy(feats), torch.from_numpy(hc), torch.from_numpy(mask), torch.from_numpy(adj))
        probs_t = intent_probs(logits, torch.from_numpy(mask)).numpy()
    probs, hc_np = NumpyIntentPredictor(model).step(feats, hc, mask, adj)
    assert probs.dtype == hc_np.dtype == np.float32
    np.testing.assert_allclose(probs, probs_t, atol=2e-6)
    np.testing.assert_allclose(hc_np, hc_t.numpy(), atol=2e-6)
    np.testing.assert_allclose(probs[mask].sum(-1), 1.0, atol=1e-5)
    assert np.all(probs[~mask] == 0) and np.all(hc_np[~mask] == 0)


def test_the_tracker_takes_new_weights_at_reset():
    torch.manual_seed(5)
    model = IntentPredictor(FEATURE_DIM, hidden=8).eval()
    cfg = PredictorConfig(hidden=8, max_neighbors=K, radius_m=R_M, lanes=LANES)
    tracker = IntentTracker(model, cfg)
    o, i = _step_inputs([("A", (110.0, 1, 18.0, 1.5, False))])
    before = tracker.step({"av_0": o}, {"av_0": i}, commit=False)["av_0"]
    with torch.no_grad():
        model.decoder[2].bias += torch.tensor([3.0, 0.0, 0.0, 0.0, 0.0])
    assert np.array_equal(tracker.step({"av_0": o}, {"av_0": i}, commit=False)["av_0"], before)  # a frozen copy
    tracker.reset()
    after = tracker.step({"av_0": o}, {"av_0": i}, commit=False)["av_0"]
    feats, mask, adj = _inputs(o[None])
    with torch.no_grad():
        expect = intent_probs(model(feats, model.initial_state(1, K), mask, adj)[0], mask)[0].numpy()
    np.testing.assert_allclose(after, expect, atol=2e-6)
    assert after[0, 0] > before[0, 0] + 0.1  # the raised keep logit shows


def test_state_runs_follow_the_carried_states_worked_by_hand():
    """T = 3 decisions of B = 2 egos with K = 3 slots. Ego 0: vehicle P in slot 0 at every step
    (carried in from step -1's slot 2), Q in slot 1 at t = 0, slot 2 at t = 1, gone at t = 2;
    R new in slot 1 at t = 2. Ego 1: S at t = 0 only, T new at t = 1 and t = 2 in slot 0 (then 1).
    A slot whose previous slot held no HDV starts afresh (ego 1, t = 1, slot 0)."""
    mask = np.zeros((3, 2, 3), dtype=bool)
    prev = np.full((3, 2, 3), -1)
    mask[:, 0, 0] = True
    prev[:, 0, 0] = [2, 0, 0]            # P: from step -1's slot 2, then slot 0 to slot 0
    mask[0, 0, 1], mask[1, 0, 2] = True, True
    prev[1, 0, 2] = 1                    # Q: slot 1 -> slot 2
    mask[2, 0, 1] = True                 # R: new
    mask[0, 1, 2] = True                 # S: new at t = 0, not carried in
    mask[1, 1, 0], mask[2, 1, 1] = True, True
    prev[1, 1, 0] = 1                    # slot 1 held no HDV at t = 0: a zero state, a new run
    prev[2, 1, 1] = 0                    # T: slot 0 -> slot 1
    runs = state_runs(prev, mask)
    # cells in (t, b, k) order, flat index (t * 2 + b) * 3 + k
    assert runs.cells.tolist() == [0, 1, 5, 6, 8, 9, 12, 13, 16]
    # runs numbered by their first cell: P (0), Q (1), S (5), T (9), R (13)
    assert runs.run.tolist() == [0, 1, 2, 0, 1, 3, 0, 4, 3]
    assert runs.position.tolist() == [0, 0, 0, 1, 1, 0, 2, 0, 1]
    assert runs.lengths.tolist() == [3, 2, 1, 2, 1]
    assert runs.carried_from.tolist() == [2, -1, -1, -1, -1]  # P from ego 0's slot 2 (b K + k = 2)
    assert runs.last.tolist() == [0, 4, -1, -1, 3, -1]  # at t = 2: P, R in ego 0; T in ego 1's slot 1
    prev_bad = prev.copy()
    prev_bad[1, 0, 2] = 0  # Q's slot 2 would also take P's state
    with pytest.raises(ValueError, match="two slots"):
        state_runs(prev_bad, mask)


def test_unroll_is_forward_stepped_through_the_decisions():
    """unroll against forward called once per decision, the state carried slot to slot by gather
    (prev_slot) and zeroed where fresh: logits, final states and the gradients of a loss."""
    torch.manual_seed(6)
    rng = np.random.default_rng(6)
    t_n, b_n, k, f = 7, 4, 5, 10
    model = IntentPredictor(f, hidden=8)
    mask = rng.random((t_n, b_n, k)) < 0.6
    mask[:, 3] = False  # an ego with no HDV at all
    prev = np.full((t_n, b_n, k), -1)
    for t in range(t_n):  # each slot takes the state of a distinct random slot of the step before
        for b in range(b_n):
            perm = rng.permutation(k)
            prev[t, b] = np.where(rng.random(k) < 0.7, perm, -1)
    feats = torch.from_numpy(rng.normal(size=(t_n, b_n, k, f)).astype(np.float32))
    adj = torch.from_numpy(rng.random((t_n, b_n, k, k)) < 0.5)
    hc0 = torch.from_numpy(rng.normal(size=(b_n, k, 16)).astype(np.float32)) \
        * torch.from_numpy(rng.random((b_n, k, 1)) < 0.7)
    m, p = torch.from_numpy(mask), torch.from_numpy(prev)

    hc, steps = hc0, []
    for t in range(t_n):
        src = torch.gather(hc, 1, p[t].clamp(min=0).unsqueeze(-1).expand(-1, -1, 16)) * (p[t] >= 0).unsqueeze(-1)
        logits_t, hc = model(feats[t], src, m[t], adj[t])
        steps.append(logits_t)
    ref_logits, ref_hc = torch.stack(steps), hc
    ref_logits.square().sum().backward()
    ref_grads = [q.grad.clone() for q in model.parameters()]
    model.zero_grad()

    _lstm_shell.cache_clear()
    rng_state = torch.get_rng_state()
    logits, hc_end = model.unroll(feats, hc0, m, adj, state_runs(prev, mask))
    assert torch.equal(torch.get_rng_state(), rng_state)  # building the fused LSTM draws nothing
    logits.square().sum().backward()
    np.testing.assert_allclose(logits.detach().numpy(), ref_logits.detach().numpy(), atol=1e-6)
    np.testing.assert_allclose(hc_end.detach().numpy(), ref_hc.detach().numpy(), atol=1e-6)
    assert torch.all(logits[~m] == 0) and torch.all(hc_end[~m[-1]] == 0)
    for q, g in zip(model.parameters(), ref_grads):
        np.testing.assert_allclose(q.grad.numpy(), g.numpy(), rtol=1e-5, atol=1e-5)
    # no HDV anywhere: zero logits, zero states
    none = np.zeros_like(mask)
    logits, hc_end = model.unroll(feats, hc0, torch.from_numpy(none), adj, state_runs(prev, none))
    assert torch.all(logits == 0) and torch.all(hc_end == 0)


def test_predictor_file_round_trip_and_refusals(tmp_path):
    torch.manual_seed(3)
    cfg = PredictorConfig(hidden=8, max_neighbors=K, radius_m=R_M, lanes=LANES)
    model = cfg.build()
    path = save_predictor(tmp_path / "p.pt", model, cfg, extra={"label_prior": np.array([0.8, 0.1, 0.1, 0, 0])})
    loaded, cfg2, extra = load_predictor(path)
    assert cfg2 == cfg and extra["label_prior"] == [0.8, 0.1, 0.1, 0, 0]
    feats, mask, adj = _inputs(observation(EGO, OTHERS, K)[None])
    hc = model.initial_state(1, K)
    with torch.no_grad():
        assert torch.equal(model(feats, hc, mask, adj)[0], loaded(feats, hc, mask, adj)[0])
    assert not list(tmp_path.glob(".p.pt.*"))  # no temporary file left behind

    data = path.read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(PredictorError, match="cut.pt: it is corrupted or not a uamp intent predictor"):
        load_predictor(tmp_path / "cut.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pt")
    with pytest.raises(PredictorError, match="is not a uamp intent predictor"):
        load_predictor(tmp_path / "other.pt")
    torch.save({"format": "uamp-intent-predictor", "version": 1, "obj": PredictorConfig()}, tmp_path / "code.pt")
    with pytest.raises(PredictorError, match="corrupted or not a uamp intent predictor"):  # weights_only refuses
        load_predictor(tmp_path / "code.pt")
    with pytest.raises(PredictorError, match="does not exist"):
        load_predictor(tmp_path / "missing.pt")
