"""Intent predictor experiments: metrics against hand-computed values, the dataset
format, sequence bookkeeping, recording from the env, learning above the
majority class on held-out traffic, and the ``intent`` commands."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import types
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import uamp.cli.intent as C
from uamp.algos.ppo import PPOConfig, PPOLearner
from uamp.algos.rollout import run_episode
from uamp.algos.rule_based import MVCMPolicy
from uamp.algos.variants import VARIANTS
from uamp.config import build_env_config
from uamp.env import HighwayEnv
from uamp.experiments import intent as I
from uamp.models import intent as intent_model
from uamp.models import intent_rows as rows_module
from uamp.models.intent import IntentTracker, PredictorConfig
from uamp.scenarios import load_preset

# -- metrics -------------------------------------------------------------------------
PROBS = np.array([
    [0.70, 0.10, 0.10, 0.05, 0.05],  # label 0: hit, confidence 0.7
    [0.40, 0.30, 0.10, 0.10, 0.10],  # label 1: miss, confidence 0.4
    [0.10, 0.80, 0.05, 0.05, 0.00],  # label 1: hit, confidence 0.8
    [0.25, 0.25, 0.30, 0.10, 0.10],  # label 4: miss, confidence 0.3
])
LABELS = np.array([0, 1, 1, 4])


def test_metrics_on_four_hand_computed_predictions():
    assert I.accuracy(PROBS, LABELS) == 0.5
    assert I.negative_log_likelihood(PROBS, LABELS) == pytest.approx(
        -(math.log(0.7) + math.log(0.3) + math.log(0.8) + math.log(0.1)) / 4)
    # sum_c (p_c - y_c)^2 per sample: 0.115, 0.68, 0.055, 1.035
    assert I.brier_score(PROBS, LABELS) == pytest.approx((0.115 + 0.68 + 0.055 + 1.035) / 4)
    # one sample per bin: |1 - 0.7|, |0 - 0.4|, |1 - 0.8|, |0 - 0.3|
    assert I.expected_calibration_error(PROBS, LABELS) == pytest.approx((0.3 + 0.4 + 0.2 + 0.3) / 4)
    assert I.majority_class(LABELS) == 1 and I.constant_accuracy(LABELS, 1) == 0.5
    assert I.constant_accuracy(LABELS, 0) == 0.25  # keep is action 0
    m = I.classification_metrics(PROBS, LABELS)
    assert m["majority_class"] == "accelerate" and m["majority_accuracy"] == 0.5 and m["keep_accuracy"] == 0.25
    assert m["label_shares"] == [0.25, 0.5, 0.0, 0.0, 0.25] and m["samples"] == 4


def test_lane_change_detection_on_hand_computed_scores():
    # Scores P(left) + P(right) of six HDVs; labels: lane changes at rows 0, 2 and 5.
    probs = np.array([[0.2, 0.0, 0.0, 0.5, 0.3],   # 0.8, changes left
                      [0.3, 0.0, 0.0, 0.3, 0.4],   # 0.7, keeps
                      [0.6, 0.0, 0.0, 0.2, 0.2],   # 0.4, changes right
                      [0.7, 0.0, 0.0, 0.15, 0.15],  # 0.3, keeps
                      [0.9, 0.0, 0.0, 0.1, 0.0],   # 0.1, keeps
                      [0.95, 0.0, 0.0, 0.0, 0.05]])  # 0.05, changes left
    labels = np.array([3, 0, 4, 1, 0, 3])
    m = I.lane_change_metrics(probs, labels)
    assert m["lane_change_share"] == 0.5
    # at 0.5: rows 0 and 1 called, one of them right; one of the three changes found
    assert m["lane_change_recall"] == pytest.approx(1 / 3) and m["lane_change_precision"] == 0.5
    # thresholds: top 1 (1/1), top 2 (1/2), top 3 (2/3), top 4 (2/4), top 5 (2/5), top 6 (3/6): the
    # best recall at precision >= 0.5 is 3/3, calling all six
    assert m["lane_change_recall_at_precision"] == 1.0
    # AUC: of the 9 (change, no change) pairs, 0.8 beats all 3, 0.4 beats 0.3 and 0.1, 0.05 none
    assert m["lane_change_auc"] == pytest.approx(5 / 9)
    labels[5] = 0  # now top 3 (2/3) is the best at precision >= 0.5: both changes
    assert I.lane_change_metrics(probs, labels)["lane_change_recall_at_precision"] == 1.0
    labels[2] = 0  # one change, scored highest
    only = I.lane_change_metrics(probs, labels)
    assert only["lane_change_recall_at_precision"] == 1.0 and only["lane_change_auc"] == 1.0
    # a tie is one threshold: three scores of 0.6 with one change give precision 1/3, never 1/1
    tie = np.array([[0.4, 0, 0, 0.6, 0], [0.4, 0, 0, 0, 0.6], [0.4, 0, 0, 0.3, 0.3], [1.0, 0, 0, 0, 0]])
    assert I.lane_change_metrics(tie, np.array([3, 0, 0, 0]))["lane_change_recall_at_precision"] == 0.0
    assert I.lane_change_metrics(tie, np.array([3, 4, 0, 0]))["lane_change_recall_at_precision"] == 1.0
    # the constant baselines never predict one
    keep = np.tile([1.0, 0, 0, 0, 0], (6, 1))
    k = I.lane_change_metrics(keep, np.array([3, 0, 4, 1, 0, 3]))
    assert k["lane_change_recall"] == 0.0 and math.isnan(k["lane_change_precision"])


def test_ece_pools_samples_of_a_bin_and_puts_confidence_one_in_the_last_bin():
    probs = np.array([[0.72, 0.28, 0, 0, 0], [0.78, 0.22, 0, 0, 0], [0.95, 0.05, 0, 0, 0], [1.0, 0, 0, 0, 0]])
    labels = np.array([0, 1, 0, 0])
    rb = I.reliability_bins(probs, labels)
    assert rb["count"].tolist() == [0] * 7 + [2, 0, 2]
    assert rb["accuracy"][7] == 0.5 and rb["confidence"][7] == pytest.approx(0.75)
    assert rb["confidence"][9] == pytest.approx(0.975) and np.isnan(rb["accuracy"][0])
    assert I.expected_calibration_error(probs, labels) == pytest.approx(2 / 4 * 0.25 + 2 / 4 * 0.025)
    assert I.brier_score(probs[3:], labels[3:]) == 0.0 and I.negative_log_likelihood(probs[3:], labels[3:]) == 0.0
    assert np.isnan(I.accuracy(np.zeros((0, 5)), np.zeros(0, int)))


def test_normalized_entropy_spans_zero_to_one():
    h = I.normalized_entropy(np.array([[0.2] * 5, [1, 0, 0, 0, 0], [0] * 5, [0.5, 0.5, 0, 0, 0]]))
    np.testing.assert_allclose(h, [1.0, 0.0, 0.0, math.log(2) / math.log(5)])


# -- lane changes by lead time ------------------------------------------------------------------
@dataclass(frozen=True)
class Track:
    """One ego's one HDV in a scripted dataset: the decisions it holds a slot at, and what happens there."""

    ego: int
    slot: int
    vehicle: int
    style: str
    steps: Sequence[int]
    """decisions at which it is in the slot, ascending"""
    moving: tuple[int, ...] = ()
    """decisions at which it moves sideways (right, 0.8 m/s)"""
    blinker: tuple[int, ...] = ()
    called: tuple[int, ...] = ()
    """decisions at which the predictor says lane change (P(left) + P(right) = 0.8)"""
    label: tuple[int, ...] = ()
    """decisions whose label is a lane change (right)"""


LATERAL_DIM = 10  # INTENT_FEATURES and the LATERAL_INTENT_FEATURES dlat, vlat, blinker
VLAT, BLINKER = 8, 9


def scripted(tracks: list[Track], decision_interval_s: float = 1.0) -> tuple[I.IntentDataset, np.ndarray]:
    """A dataset of one episode with ``tracks`` (two slots per ego; each ego decides at every step up to
    its tracks' last), and the predictions ``[N, K, A]`` that call lane changes where the tracks say."""
    last = {e: max(t.steps[-1] for t in tracks if t.ego == e) for e in {t.ego for t in tracks}}
    row_of = {(e, s): i for i, (e, s) in enumerate((e, s) for e in sorted(last) for s in range(last[e] + 1))}
    n, k = len(row_of), 2
    features = np.zeros((n, k, LATERAL_DIM), np.float32)
    tids, labels, styles = np.full((n, k), -1, np.int32), np.full((n, k), -1, np.int8), np.full((n, k), -1, np.int8)
    probs = np.zeros((n, k, 5), np.float32)
    probs[..., 0] = 1.0
    for t in tracks:
        for s in t.steps:
            r = row_of[(t.ego, s)]
            tids[r, t.slot], styles[r, t.slot] = t.vehicle, I.STYLE_CODE[t.style]
            labels[r, t.slot] = 4 if s in t.label else 0
            features[r, t.slot, VLAT] = -0.8 if s in t.moving else 0.0
            features[r, t.slot, BLINKER] = -1.0 if s in t.blinker else 0.0
            if s in t.called:
                probs[r, t.slot] = [0.2, 0.0, 0.0, 0.4, 0.4]
    hdv = tids >= 0
    keys = sorted(row_of, key=row_of.get)
    ds = I.IntentDataset(features=features, adjacency=np.zeros((n, k, k), bool), hdv_mask=hdv, track_ids=tids,
                         labels=labels, styles=styles, dist_m=np.where(hdv, 10.0, np.inf).astype(np.float32),
                         episode=np.zeros(n, np.int32), ego=np.array([e for e, _ in keys], np.int32),
                         step=np.array([s for _, s in keys], np.int32),
                         meta={"format": I.DATA_FORMAT, "version": I.DATA_VERSION, "style_mix": [0.2, 0.6, 0.2],
                               "env_config": {"decision_interval_s": decision_interval_s}})
    return ds, probs


# Motion starts (first decision moving sideways after a still one): A at 4, B at 2, C at 1; D is under
# way from its track's first decision (start unseen). Each label is one decision after the start.
MANOEUVRES = [
    Track(ego=0, slot=0, vehicle=5, style="normal", steps=range(0, 8), moving=(4, 5, 6, 7), blinker=(3, 4, 5, 6, 7),
          called=(0, 3, 5), label=(5,)),
    Track(ego=0, slot=1, vehicle=6, style="aggressive", steps=range(0, 10), moving=(2, 3, 4, 5),
          blinker=(2, 3, 4, 5), called=(0, 2, 6), label=(3,)),
    Track(ego=1, slot=1, vehicle=7, style="normal", steps=range(0, 4), moving=(1, 2, 3), blinker=(1, 2, 3),
          called=(0,), label=(2,)),
    Track(ego=1, slot=0, vehicle=8, style="cautious", steps=range(0, 4), moving=(0, 1, 2, 3), blinker=(0, 1, 2, 3),
          called=(1,), label=(1,)),
]


def by_lead(tracks: list[Track], style: int | None = None) -> dict:
    ds, probs = scripted(tracks)
    return I.lane_change_by_lead(I.lead_samples(ds, probs, I.lead_steps(ds.meta, "scripted")), style)


def test_lane_changes_by_lead_on_a_scripted_traffic():
    m = by_lead(MANOEUVRES)
    # three starts seen (A, B, C), D under way when tracked; quiet decisions (still, no start within
    # 2 decisions, the track 2 more decisions long): A at 0, 1 and B at 6, 7, false alarms at A 0 and B 6
    assert (m["manoeuvres"], m["start_unseen"], m["quiet_decisions"], m["false_alarms"]) == (3, 1, 4, 2)
    leads = m["leads"]
    assert list(leads) == ["0", "1", "2"]
    # lead 0 (A 4, B 2, C 1): B called; lead 1 (A 3, B 1, C 0): A and C; lead 2 (A 2, B 0; C's would
    # be step -1, before its track): B
    assert [leads[L]["manoeuvres"] for L in leads] == [3, 3, 2] and [leads[L]["left_out"] for L in leads] == [0, 0, 1]
    assert [leads[L]["recall"] for L in leads] == pytest.approx([1 / 3, 2 / 3, 1 / 2])
    assert [leads[L]["precision"] for L in leads] == pytest.approx([1 / 3, 2 / 4, 1 / 3])  # hits / (hits + 2)
    assert [leads[L]["blinker_share"] for L in leads] == pytest.approx([1.0, 1 / 3, 0.0])  # A blinks at 3
    normal = by_lead(MANOEUVRES, I.STYLE_CODE["normal"])  # A and C; quiet A 0 and 1, one false alarm
    assert (normal["manoeuvres"], normal["quiet_decisions"], normal["false_alarms"]) == (2, 2, 1)
    assert [normal["leads"][L]["recall"] for L in leads] == [0.0, 1.0, 0.0]
    assert [normal["leads"][L]["precision"] for L in leads] == pytest.approx([0.0, 2 / 3, 0.0])
    aggressive = by_lead(MANOEUVRES, I.STYLE_CODE["aggressive"])
    assert [aggressive["leads"][L]["recall"] for L in leads] == [1.0, 0.0, 1.0]
    assert [aggressive["leads"][L]["precision"] for L in leads] == pytest.approx([0.5, 0.0, 0.5])
    cautious = by_lead(MANOEUVRES, I.STYLE_CODE["cautious"])
    assert cautious["manoeuvres"] == 0 and cautious["start_unseen"] == 1
    assert all(math.isnan(f["recall"]) and math.isnan(f["precision"]) for f in cautious["leads"].values())


def test_the_lead_is_counted_from_the_lateral_motion_not_from_the_label():
    # Motion from decision 3; the label says lane change at 4. The one call is at 2: one decision before
    # the motion shows (and two before the label), so it is a hit at 1 s and a miss at 0 s and 2 s.
    track = Track(ego=0, slot=0, vehicle=1, style="normal", steps=range(0, 8), moving=(3, 4, 5, 6), called=(2,),
                  label=(4,))
    recall = {L: f["recall"] for L, f in by_lead([track])["leads"].items()}
    assert recall == {"0": 0.0, "1": 1.0, "2": 0.0}
    # the labels do not enter: none, or one at the motion's first decision, give the same figures
    for label in ((), (3,)):
        assert by_lead([dataclasses.replace(track, label=label)]) == by_lead([track])
    # an HDV out of the ego's slots at decision 4 is back at 5 on a new track: the manoeuvre under way
    # from 3 counts once, seen; one that began while it was out (at 4) counts as a start not seen
    gap = by_lead([dataclasses.replace(track, steps=(0, 1, 2, 3, 5, 6, 7))])
    assert (gap["manoeuvres"], gap["start_unseen"]) == (1, 1)
    late = by_lead([dataclasses.replace(track, steps=(0, 1, 2, 3, 5, 6, 7), moving=(4, 5, 6, 7))])
    assert (late["manoeuvres"], late["start_unseen"]) == (0, 1)


def test_lead_times_are_whole_decisions_of_the_recording():
    assert I.lead_steps({"env_config": {"decision_interval_s": 0.5}}, "x.npz") == [0, 2, 4]
    assert I.lead_steps({}, "old.npz") == [0, 1, 2]  # no env config: EnvConfig's 1 s
    with pytest.raises(I.IntentDataError, match=r"dataset x.npz decides every 0.8 s: .*\(decision_interval_s\)"):
        I.lead_steps({"env_config": {"decision_interval_s": 0.8}}, "x.npz")


def test_eval_reports_lane_changes_by_lead(tmp_path, monkeypatch):
    """``uamp intent eval`` on the scripted traffic, with its predictions: the JSON holds
    ``lane_change_by_lead_s`` overall and per style, and the text a row per group and lead."""
    ds, probs = scripted(MANOEUVRES)
    path = I.save_dataset(ds, tmp_path / "scripted.npz")
    # the command imports load_predictor from uamp.models.intent when it runs
    monkeypatch.setattr(intent_model, "load_predictor", lambda p: (types.SimpleNamespace(feature_dim=LATERAL_DIM),
                                                                   None, {}))
    monkeypatch.setattr(I, "predict_dataset", lambda model, d: probs)
    result = CliRunner().invoke(C.intent_app, ["eval", "p.pt", "--data", str(path), "--json", str(tmp_path / "e.json")],
                                env={"COLUMNS": "120"})
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "e.json").read_text())["lane_change_by_lead_s"]
    expected = json.loads(json.dumps(by_lead(MANOEUVRES)))
    assert data["overall"] == expected and data["lateral_motion_mps"] == I.LATERAL_MOTION_MPS
    assert data["per_style"]["aggressive"]["leads"]["0"]["recall"] == 1.0
    assert set(data["per_style"]) == set(I.STYLE_CODE)
    assert "lane changes by lead time before their lateral motion" in result.output
    lines = [line for line in result.output.splitlines() if " s │" in line]
    assert len(lines) == 4 * 3 and "0.667" in lines[1] and "all HDVs" in lines[0]


# -- dataset and sequences ----------------------------------------------------------------
def toy_dataset() -> I.IntentDataset:
    """Episode 0: ego 0 for three steps, ego 1 for one step; K = 3 slots.
    Ego 0 sees tracks 5, 7 / 7, 9 (5 left) / 5 (back), 7, 9 ; track 8 is an AV."""
    tracks = np.array([[5, 7, -1], [7, 9, 8], [5, 7, 9], [7, -1, -1]], dtype=np.int32)
    hdv = (tracks >= 0) & (tracks != 8)
    n, k = tracks.shape
    labels = np.where(hdv, np.array([[0, 1, -1], [2, 0, -1], [0, 0, -1], [3, -1, -1]]), -1).astype(np.int8)
    return I.IntentDataset(
        features=np.arange(n * k * 7, dtype=np.float32).reshape(n, k, 7) / 100, adjacency=np.zeros((n, k, k), bool),
        hdv_mask=hdv, track_ids=tracks, labels=labels, styles=np.where(hdv, 1, -1).astype(np.int8),
        dist_m=np.where(tracks >= 0, 10.0, np.inf).astype(np.float32), episode=np.zeros(n, np.int32),
        ego=np.array([0, 0, 0, 1], np.int32), step=np.array([0, 1, 2, 0], np.int32),
        meta={"format": I.DATA_FORMAT, "version": I.DATA_VERSION, "style_mix": [0.2, 0.6, 0.2]})


def test_previous_slots_follow_vehicles_and_restart_a_returning_one():
    ds = toy_dataset()
    seqs = I.ego_sequences(ds)
    assert [s.tolist() for s in seqs] == [[0, 1, 2], [3]]
    prev = I.previous_slots(ds, seqs)
    assert prev.tolist() == [[-1, -1, -1],   # first decision: all fresh
                             [1, -1, -1],    # 7 was in slot 1; 9 new; the AV gets no state
                             [-1, 0, 1],     # 5 came back: fresh; 7 was slot 0, 9 slot 1
                             [-1, -1, -1]]   # another ego: its own states


def test_dataset_round_trip_and_refusals(tmp_path):
    ds = toy_dataset()
    umask = os.umask(0o022)
    try:
        path = I.save_dataset(ds, tmp_path / "d.npz")
    finally:
        os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o644  # as open() would make it, not mkstemp's 0600
    back = I.load_dataset(path)
    for name in I.ARRAYS:
        assert np.array_equal(getattr(back, name), getattr(ds, name)) and getattr(back, name).dtype == I.ARRAYS[name][0]
    assert back.meta == ds.meta and not back.features.flags.writeable
    assert not list(tmp_path.glob(".d.npz.*"))

    pooled = I.concat_datasets([back, ds])
    assert pooled.rows == 8 and pooled.episode.tolist() == [0] * 4 + [1] * 4
    assert len(I.ego_sequences(pooled)) == 4 and pooled.meta["style_mix"] == [0.2, 0.6, 0.2]

    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(I.IntentDataError, match="cannot read dataset .*cut.npz: it is corrupted"):
        I.load_dataset(tmp_path / "cut.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(I.IntentDataError, match="is not a uamp intent dataset: no features"):
        I.load_dataset(tmp_path / "other.npz")
    arrays = {k: v for k, v in ds.arrays().items()}
    arrays["labels"] = arrays["labels"].astype(np.int64)
    np.savez(tmp_path / "dtype.npz", **arrays, meta_json=np.array(json.dumps(ds.meta)))
    with pytest.raises(I.IntentDataError, match="array labels has dtype int64"):
        I.load_dataset(tmp_path / "dtype.npz")
    with pytest.raises(I.IntentDataError, match="does not exist"):
        I.load_dataset(tmp_path / "missing.npz")


# -- recording, training, evaluation on a short scenario ---------------------------------------
SMALL = {"length_m": 300.0, "num_avs": 3, "warmup_s": 20.0, "max_episode_s": 60.0, "av_window_s": 30.0}


def small_config():
    return build_env_config(None, {**load_preset("3lane"), **SMALL})


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """10 training and 5 held-out episodes of the short scenario (different seeds)."""
    folder = tmp_path_factory.mktemp("intent")
    cfg = small_config()
    train = I.record_dataset(cfg, 10, 0, folder / "train.npz")
    test = I.record_dataset(cfg, 5, 1, folder / "test.npz")
    return {"train": train, "test": test, "folder": folder}


def test_recorded_rows_are_consistent(recordings):
    ds = I.load_dataset(recordings["train"])
    assert ds.meta["episodes"] == 10 and ds.meta["policy"] == "mvcm" and len(ds.meta["episode_seeds"]) == 10
    present = ds.track_ids >= 0
    assert np.all(ds.hdv_mask <= present) and np.all(np.isfinite(ds.dist_m) == present)
    assert np.all(ds.labels[~ds.hdv_mask] == -1) and np.all(ds.styles[~ds.hdv_mask] == -1)
    assert np.all(np.isin(ds.styles[ds.hdv_mask], [0, 1, 2]))
    assert np.all(ds.adjacency <= (ds.hdv_mask[:, :, None] & ds.hdv_mask[:, None, :]))
    assert np.all(ds.dist_m[present] <= 100.0 + 1e-3)
    for seq in I.ego_sequences(ds):  # every ego decides at every step from 0 until it leaves
        assert ds.step[seq].tolist() == list(range(len(seq)))
    assert len(I.ego_sequences(ds)) == 30
    shares = np.bincount(ds.labels[ds.labelled], minlength=5) / ds.labelled.sum()
    assert ds.labelled.sum() > 500 and 0.5 < shares[0] < 0.95  # keep dominates, but not everything


def test_the_rollout_records_the_rows_the_offline_recording_of_its_actions_gives(monkeypatch):
    """run_episode (UAMP, the predictor's own graph inputs) and record_episodes replaying its
    actions (inputs recomputed from the observations) write the same rows, bit for bit."""
    cfg = small_config()
    torch.manual_seed(0)
    learner = PPOLearner.for_env(VARIANTS["uamp"], cfg, PPOConfig(hidden=(32, 32)))
    env = HighwayEnv(cfg)
    played: list[dict[str, int]] = []
    step = env.step
    env.step = lambda actions: played.append(dict(actions)) or step(actions)
    try:
        rollout = run_episode(env, learner, seed=4, rng=np.random.default_rng(0))
    finally:
        env.close()

    class Replay:
        def __init__(self, config) -> None:
            self.t = 0

        def reset(self) -> None:
            self.t = 0

        def act(self, observations, infos) -> dict[str, int]:
            actions = played[self.t]
            assert set(actions) == set(observations), self.t  # the same AVs decide at the same step
            self.t += 1
            return actions

    monkeypatch.setitem(I.RULE_BASED, "replay", Replay)
    offline = I.record_episodes(cfg, 1, 4, policy="replay")
    online = rollout.intent_rows
    assert offline.rows == rollout.agent_steps == len(online["episode"]) > 15
    for name, (dtype, _) in I.ARRAYS.items():
        assert online[name].dtype == dtype and np.array_equal(getattr(offline, name), online[name]), name
    # the online pairs are those labelled slots, in row order, with the predictor's distributions
    probs, labels = rollout.predicted
    assert labels.tolist() == offline.labels[offline.labelled].tolist() and len(labels) > 50
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-5)


def test_the_dataset_layout_is_the_recorders():
    assert I.IntentDataset is rows_module.IntentDataset and I.ARRAYS is rows_module.ARRAYS
    assert I.STYLE_CODE is rows_module.STYLE_CODE and I.DATA_FORMAT == "uamp-intent-data"


def test_tracker_online_matches_the_training_unroll(recordings):
    """The tracker on a replayed episode gives the probabilities the training unroll gives."""
    cfg = small_config()
    ds = I.load_dataset(recordings["train"])
    torch.manual_seed(0)
    pcfg = PredictorConfig.for_env(cfg, hidden=16)
    model = pcfg.build().eval()
    offline = I.predict_dataset(model, ds)
    row_of = {(int(e), int(a), int(s)): i for i, (e, a, s) in enumerate(zip(ds.episode, ds.ego, ds.step))}
    tracker = IntentTracker(model, pcfg)
    policy = MVCMPolicy(cfg)
    env = HighwayEnv(cfg, seed=0)
    compared = 0
    try:
        obs, infos = env.reset(seed=0)
        decisions: dict[str, int] = {}
        while env.agents:
            agents = list(env.agents)
            online = tracker.step({a: obs[a] for a in agents}, {a: infos[a] for a in agents})
            for a in agents:
                t = decisions.get(a, 0)
                decisions[a] = t + 1
                np.testing.assert_allclose(online[a], offline[row_of[(0, int(a.split("_")[1]), t)]], atol=1e-5)
                compared += 1
            obs, _, _, _, infos = env.step(policy.act({a: obs[a] for a in agents}, {a: infos[a] for a in agents}))
    finally:
        env.close()
    assert compared == int((ds.episode == 0).sum()) and compared > 20


def test_training_is_deterministic(recordings):
    ds = I.load_dataset(recordings["test"])
    runs = [I.train_predictor(ds, epochs=2, seed=7, hidden=8, batch_sequences=4)[0] for _ in range(2)]
    other = I.train_predictor(ds, epochs=2, seed=8, hidden=8, batch_sequences=4)[0]
    for (name, p), q, r in zip(runs[0].state_dict().items(), runs[1].state_dict().values(),
                               other.state_dict().values()):
        assert torch.equal(p, q), name
    assert any(not torch.equal(p, r) for p, r in zip(runs[0].state_dict().values(), other.state_dict().values()))
    with pytest.raises(I.IntentDataError, match="invalid chunk_steps=0"):
        I.train_predictor(ds, chunk_steps=0)


def test_learns_above_the_majority_class_on_held_out_traffic(recordings):
    train, test = I.load_dataset(recordings["train"]), I.load_dataset(recordings["test"])
    model, _, summary = I.train_predictor(train, epochs=30, seed=0, batch_sequences=4, lr=1e-2)
    assert summary["loss_per_epoch"][-1] < 0.75 * summary["loss_per_epoch"][0]
    ev = I.evaluate_predictor(model, {"test": test}, label_prior=summary["label_prior"])
    overall = ev.summary["overall"]
    assert overall["accuracy"] >= overall["majority_accuracy"] + 0.03, overall
    assert overall["nll"] < ev.summary["train_prior"]["nll"]
    assert overall["ece"] < 0.1
    assert sum(ev.summary["per_style"][s]["samples"] for s in ("aggressive", "normal", "cautious")) == \
        overall["samples"] == int(test.labelled.sum())
    row = ev.summary["datasets"][0]
    assert 0.0 < row["mean_normalized_entropy"] < 1.0
    assert 0.0 < row["mean_epsilon"] <= 1.0


# -- command line ------------------------------------------------------------------------------
def test_intent_commands_record_train_eval(recordings, tmp_path):
    runner = CliRunner()
    out = tmp_path / "rec.npz"
    result = runner.invoke(C.intent_app, ["record", "--episodes", "1", "--seed", "3", "--out", str(out),
                                          "--length-m", "300", "--num-avs", "3", "--style-mix", "cautious"])
    assert result.exit_code == 0, result.output
    rec = I.load_dataset(out)
    assert rec.meta["style_mix"] == [0.1, 0.3, 0.6] and rec.meta["seed"] == 3 and f"{rec.rows} rows" in result.output

    pred = tmp_path / "p.pt"
    result = runner.invoke(C.intent_app, ["train", str(recordings["test"]), str(out), "--out", str(pred),
                                          "--epochs", "2", "--hidden", "8", "--json", str(tmp_path / "t.json")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "t.json").read_text())
    assert len(summary["loss_per_epoch"]) == 2 and summary["train"]["hidden"] == 8
    assert summary["train_rows"] == I.load_dataset(recordings["test"]).rows + rec.rows
    assert summary["dataset_meta"]["style_mix"] is None  # two mixes pooled
    assert [p["style_mix"] for p in summary["dataset_meta"]["pooled"]] == [[0.2, 0.6, 0.2], [0.1, 0.3, 0.6]]

    result = runner.invoke(C.intent_app, ["eval", str(pred), "--data", str(recordings["test"]), "--data", str(out),
                                          "--json", str(tmp_path / "e.json"), "--plot", str(tmp_path / "rel.png")])
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "e.json").read_text())
    assert {"overall", "per_style", "train_prior", "datasets", "reliability"} <= set(data)
    assert [d["style_mix"] for d in data["datasets"]] == [[0.2, 0.6, 0.2], [0.1, 0.3, 0.6]]
    assert f"{data['overall']['accuracy']:.3f}" in result.output and "cautious" in result.output
    # the lane-change figures, recomputed from the predictor's own distributions on the held-out slots
    from uamp.models.intent import load_predictor

    model, _, _ = load_predictor(tmp_path / "p.pt")
    probs, labels = [], []
    for path in (recordings["test"], out):
        ds = I.load_dataset(path)
        probs.append(I.predict_dataset(model, ds)[ds.labelled])
        labels.append(ds.labels[ds.labelled].astype(np.int64))
    p, y = np.concatenate(probs), np.concatenate(labels)
    event, called = np.isin(y, [3, 4]), p[:, 3:].sum(axis=1) >= 0.5
    assert data["overall"]["lane_change_share"] == pytest.approx(event.mean())
    assert 0 < event.sum() and "lane changes in the next interval" in result.output
    if called.any():
        assert data["overall"]["lane_change_precision"] == pytest.approx((event & called).sum() / called.sum())
    assert data["overall"]["lane_change_recall"] == pytest.approx((event & called).sum() / event.sum())
    assert 0.0 <= data["overall"]["lane_change_auc"] <= 1.0
    assert (tmp_path / "rel.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "rel.pdf").read_bytes()[:5] == b"%PDF-"


@pytest.mark.parametrize("args, message", [
    (["train", "missing.npz", "--out", "p.pt"], "dataset missing.npz does not exist"),
    (["train", "{test}", "--out", "p.pt", "--epochs", "0"], "invalid --epochs=0"),
    (["eval", "missing.pt", "--data", "{test}"], "intent predictor missing.pt does not exist"),
    (["eval", "{bad}", "--data", "{test}"], "corrupted or not a uamp intent predictor"),
    (["record", "--out", "x.npz", "--episodes", "0"], "invalid --episodes=0"),
    (["record", "--out", "x.npz", "--style-mix", "calm"], "--style-mix='calm'"),
    (["record", "--out", "x.npz", "--policy", "ppo"], "invalid --policy='ppo': a rule-based method"),
])
def test_bad_input_is_one_line_naming_the_argument(recordings, tmp_path, monkeypatch, args, message, sumo_children):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    args = [a.format(test=recordings["test"], bad=tmp_path / "bad.pt") for a in args]
    result = CliRunner().invoke(C.intent_app, args)
    assert result.exit_code == 2, result.output
    assert "error:" in result.output and message in result.output and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert sumo_children() == []


def test_intent_app_mounts_under_the_main_cli():
    from uamp.cli import app

    result = CliRunner().invoke(app, ["intent", "--help"])
    assert result.exit_code == 0
    assert all(cmd in result.output for cmd in ("record", "train", "eval"))
