"""The intent predictor's row recorder: the columns of a hand-built two-step episode,
labels aligned with the decision they follow, episodes restarting track ids, the
protocol's refusals, and the rollout wrapper."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uamp.config import build_env_config, to_dict
from uamp.env import features as F
from uamp.models.intent_rows import (ARRAYS, DATA_FORMAT, DATA_VERSION, STYLE_CODE, IntentRowRecorder,
                                     rows_dataset)
from uamp.scenarios import load_preset
from uamp.scenarios.build import LANE_WIDTH_M

K, R_M, V_LIM = 3, 100.0, 20.0
CFG = build_env_config(None, {**load_preset("3lane"), "max_neighbors": K, "neighbor_order": "nearest",
                                "lateral_obs": False})  # hand-built observations without lateral features
LW = LANE_WIDTH_M


def observe(vehicles: dict[str, tuple[float, int, float, float]], slots: dict[str, list[str]]) -> np.ndarray:
    """Observations [N, D] of the egos in ``slots`` (ego -> neighbour ids in slot order), built by the
    env's own function from ``vehicles`` (id -> x_m, lane, speed_mps, accel_mps2); ids ``av_*`` are AVs."""
    ids = list(vehicles)
    x, lane, speed, accel = (np.array(c, dtype=float) for c in zip(*vehicles.values()))
    nbr = np.full((len(slots), K), -1, dtype=np.int64)
    for i, others in enumerate(slots.values()):
        nbr[i, :len(others)] = [ids.index(v) for v in others]
    return F.observations(x, lane.astype(np.int64), speed, accel, np.array([v.startswith("av_") for v in ids]),
                          np.array([ids.index(a) for a in slots]), nbr, np.zeros(len(slots)),
                          lanes=3, speed_limit_mps=V_LIM, radius_m=R_M)


def info(ids: tuple[str, ...], styles: tuple[str, ...], labels: tuple[int, ...]) -> dict:
    return {"neighbor_ids": ids, "neighbor_styles": styles, "intent_labels": labels}


# Step 0: av_0 sees h7 (aggressive) and av_1; av_1 sees h7 and h9 (cautious), 50 m apart (no edge).
STEP0_VEHICLES = {"av_0": (100.0, 1, 15.0, 0.0), "av_1": (130.0, 0, 15.0, 0.0), "h7": (110.0, 1, 18.0, 1.5),
                  "h9": (160.0, 2, 12.0, 0.0)}
STEP0_SLOTS = {"av_0": ["h7", "av_1"], "av_1": ["h7", "h9"]}
STEP0_INFOS = {"av_0": info(("h7", "av_1", ""), ("aggressive", "", ""), (-1, -1, -1)),
               "av_1": info(("h7", "h9", ""), ("aggressive", "cautious", ""), (-1, -1, -1))}
# Step 1: av_0 has left (its exit infos label the interval it drove); av_1 sees h9 and the new h5,
# 39 m apart one lane over (an edge). Its intent_labels describe step 0's neighbours (h7, h9).
STEP1_VEHICLES = {"av_1": (145.0, 0, 15.0, 0.0), "h9": (175.0, 2, 12.0, 0.0), "h5": (136.0, 1, 16.0, 0.0)}
STEP1_SLOTS = {"av_1": ["h9", "h5"]}
STEP1_INFOS = {"av_0": info(("h7", "av_1", ""), ("aggressive", "", ""), (1, 3, -1)),  # 3 on the AV slot: masked
               "av_1": info(("h9", "h5", ""), ("cautious", "normal", ""), (2, 4, -1))}
STEP2_INFOS = {"av_1": info(("h9", "h5", ""), ("cautious", "normal", ""), (0, -1, -1))}  # h5 left: no label


def probs_of(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).dirichlet(np.ones(5), size=(n, K)).astype(np.float32)


def record_two_steps(recorder: IntentRowRecorder, p0: np.ndarray | None = None, p1: np.ndarray | None = None) -> None:
    recorder.record(["av_0", "av_1"], observe(STEP0_VEHICLES, STEP0_SLOTS), STEP0_INFOS, probs=p0)
    recorder.label(STEP1_INFOS)
    recorder.record(["av_1"], observe(STEP1_VEHICLES, STEP1_SLOTS), STEP1_INFOS, probs=p1)
    recorder.label(STEP2_INFOS)


def test_two_hand_built_steps_give_the_expected_columns():
    rec = IntentRowRecorder(CFG)
    p0, p1 = probs_of(2, 0), probs_of(1, 1)
    record_two_steps(rec, p0, p1)
    rows = rec.arrays()
    assert rec.rows == 3 and list(rows) == list(ARRAYS)
    assert all(rows[n].dtype == d and rows[n].ndim == nd and len(rows[n]) == 3 for n, (d, nd) in ARRAYS.items())
    assert rows["episode"].tolist() == [0, 0, 0]
    assert rows["ego"].tolist() == [0, 1, 1] and rows["step"].tolist() == [0, 0, 1]
    # per-episode ids in order of first sight, AVs included: h7 0, av_1 1, h9 2, h5 3
    assert rows["track_ids"].tolist() == [[0, 1, -1], [0, 2, -1], [2, 3, -1]]
    assert rows["styles"].tolist() == [[0, -1, -1], [0, 2, -1], [2, 1, -1]]
    assert STYLE_CODE == {"aggressive": 0, "normal": 1, "cautious": 2}
    assert rows["hdv_mask"].tolist() == [[True, False, False], [True, True, False], [True, True, False]]
    expected_dist = [[10.0, math.hypot(30.0, LW), math.inf],
                     [math.hypot(20.0, LW), math.hypot(30.0, 2 * LW), math.inf],
                     [math.hypot(30.0, 2 * LW), math.hypot(9.0, LW), math.inf]]
    np.testing.assert_allclose(rows["dist_m"], expected_dist, rtol=1e-5)
    # h7 seen by av_0: dx 10 m, same lane, +3 m/s, +1.5 m/s^2, lane 1 of 0..2, 18 m/s, 1.5 m/s^2
    np.testing.assert_allclose(rows["features"][0, 0], [0.1, 0.0, 3 / V_LIM, 0.5, 0.5, 18 / V_LIM, 0.5], atol=1e-6)
    # av_1 seen by av_0: 30 m ahead, one lane right, same speed; the predictor masks it, the row keeps it
    np.testing.assert_allclose(rows["features"][0, 1], [0.3, -0.5, 0.0, 0.0, 0.0, 15 / V_LIM, 0.0], atol=1e-6)
    assert not rows["features"][:, 2].any()  # padding
    assert not rows["adjacency"][:2].any()  # one HDV, then two 50 m apart
    assert rows["adjacency"][2].tolist() == [[False, True, False], [True, False, False], [False] * 3]
    assert rows["labels"].tolist() == [[1, -1, -1], [2, 4, -1], [0, -1, -1]]
    probs, labels = rec.predicted()
    assert labels.dtype == np.int64 and labels.tolist() == [1, 2, 4, 0]  # labelled HDV slots only
    np.testing.assert_array_equal(probs, np.stack([p0[0, 0], p0[1, 0], p0[1, 1], p1[0, 0]]))


def test_labels_are_the_intents_of_the_interval_after_their_decision():
    """Row t takes the labels of the infos that follow it, never those that arrived with its own
    observation (which describe the interval before t)."""
    rec = IntentRowRecorder(CFG)
    rec.record(["av_0", "av_1"], observe(STEP0_VEHICLES, STEP0_SLOTS), STEP0_INFOS)
    assert rec.rows == 2
    with pytest.raises(RuntimeError, match="no labels yet"):
        rec.arrays()
    with pytest.raises(RuntimeError, match="no labels yet"):
        rec.record(["av_1"], observe(STEP1_VEHICLES, STEP1_SLOTS), STEP1_INFOS)
    rec.label(STEP1_INFOS)
    rec.record(["av_1"], observe(STEP1_VEHICLES, STEP1_SLOTS), STEP1_INFOS)  # carries labels (2, 4, -1)
    rec.label({"av_1": info(("h9", "h5", ""), ("cautious", "normal", ""), (3, -1, -1))})
    assert rec.arrays()["labels"].tolist() == [[1, -1, -1], [2, 4, -1], [3, -1, -1]]
    with pytest.raises(RuntimeError, match="no decision to label"):
        rec.label(STEP2_INFOS)
    probs, labels = rec.predicted()  # recorded without probs: nothing predicted
    assert probs.shape == (0, 5) and probs.dtype == np.float32 and labels.shape == (0,)


def test_graph_inputs_of_the_predictor_are_recorded_as_given():
    obs = observe(STEP0_VEHICLES, STEP0_SLOTS)
    computed = IntentRowRecorder(CFG)
    computed.record(["av_0", "av_1"], obs, STEP0_INFOS)
    computed.label(STEP1_INFOS)
    feats, mask, adj = (np.full((2, K, 7), 0.25, np.float32), np.array([[True, False, False], [False] * 3]),
                        np.zeros((2, K, K), bool))
    given = IntentRowRecorder(CFG)
    given.record(["av_0", "av_1"], obs, STEP0_INFOS, inputs=(feats, mask, adj))
    given.label(STEP1_INFOS)
    a, b = computed.arrays(), given.arrays()
    assert (b["features"] == 0.25).all() and not (a["features"] == 0.25).all()
    assert b["labels"].tolist() == [[1, -1, -1], [-1, -1, -1]]  # the given HDV mask decides what is labelled
    assert np.array_equal(a["dist_m"], b["dist_m"]) and np.array_equal(a["track_ids"], b["track_ids"])
    with pytest.raises(ValueError, match="1 agents, 2 observations and graph inputs of 2 rows"):
        given.record(["av_0"], obs, STEP0_INFOS, inputs=(feats, mask, adj))


def test_each_episode_restarts_track_ids_and_decision_indices():
    rec = IntentRowRecorder(CFG)
    record_two_steps(rec)
    rec.start_episode(4)
    rec.record(["av_1"], observe(STEP1_VEHICLES, STEP1_SLOTS), STEP1_INFOS)
    with pytest.raises(RuntimeError, match="previous episode has no labels"):
        rec.start_episode(5)
    rec.label(STEP2_INFOS)
    rows = rec.arrays()
    assert rows["episode"].tolist() == [0, 0, 0, 4] and rows["step"].tolist() == [0, 0, 1, 0]
    assert rows["track_ids"][3].tolist() == [0, 1, -1]  # h9, h5 numbered afresh
    ds = rec.dataset(seed=3)
    assert ds.rows == 4 and ds.meta == {"format": DATA_FORMAT, "version": DATA_VERSION, "env_config": to_dict(CFG),
                                        "seed": 3}


def test_an_empty_recording_has_the_layouts_shapes():
    rows = IntentRowRecorder(CFG).arrays()
    assert {n: (a.shape, a.dtype) for n, a in rows.items()} == {
        "features": ((0, K, 7), np.float32), "adjacency": ((0, K, K), np.bool_), "hdv_mask": ((0, K), np.bool_),
        "track_ids": ((0, K), np.int32), "labels": ((0, K), np.int8), "styles": ((0, K), np.int8),
        "dist_m": ((0, K), np.float32), "episode": ((0,), np.int32), "ego": ((0,), np.int32),
        "step": ((0,), np.int32)}


def test_a_rollouts_rows_become_a_dataset_of_one_episode():
    rec = IntentRowRecorder(CFG)
    record_two_steps(rec)
    ds = rows_dataset(rec.arrays(), CFG, episode=7)
    assert ds.episode.tolist() == [7, 7, 7] and ds.episode.dtype == np.int32
    assert ds.labelled.sum() == 4 and ds.meta == {"format": DATA_FORMAT, "version": DATA_VERSION,
                                                  "env_config": to_dict(CFG)}
