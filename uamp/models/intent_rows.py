"""The intent predictor's labelled data: the row layout, the dataset container, and
the one recorder that builds rows from env episodes -- online during RL rollouts
(:func:`uamp.algos.rollout.run_episode`) and offline from rule-based episodes
(:func:`uamp.experiments.intent.record_episodes`).

One row per (episode, ego AV, decision step), ``K`` neighbour slots per row::

    features   [N, K, F] float32  INTENT_FEATURES of each slot (uamp.models.intent)
    adjacency  [N, K, K] bool     interaction graph (present HDVs only)
    hdv_mask   [N, K]    bool     slot holds a present HDV
    track_ids  [N, K]    int32    the slot's vehicle as a per-episode integer id, -1 padding
    labels     [N, K]    int8     primitive the slot's HDV performed over the next
                                  interval (the next step's intent_labels), -1 none
    styles     [N, K]    int8     0 aggressive, 1 normal, 2 cautious, -1 AV / padding
    dist_m     [N, K]    float32  ego-to-slot Euclidean distance [m], inf padding
    episode, ego, step  [N] int32 episode index, AV index (av_3 -> 3), decision index

A row is written at the decision, from the ego's observation and the graph
inputs the predictor read; its labels arrive one step later: the env's
``infos[a]["intent_labels"]`` describe what each vehicle of the *previous*
step's ``neighbor_ids`` did over the interval just simulated (uamp.env), so the
labels of the row of decision t are the intents of the interval after t -- what
the predictor predicted at t.

The rows live here, below :mod:`uamp.algos` and :mod:`uamp.experiments`, because
both build them; they are what the predictor sees (:mod:`uamp.models.intent`)
plus its ground truth. Files (``.npz``) are written and read by
:mod:`uamp.experiments.intent`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from uamp.config import STYLES, EnvConfig, to_dict
from uamp.models.intent import PredictorConfig, slot_distances_m

DATA_FORMAT = "uamp-intent-data"
DATA_VERSION = 1
STYLE_CODE: dict[str, int] = {s: i for i, s in enumerate(STYLES)}
"""driving style -> code in ``styles`` (anything else, AVs and padding, is -1)"""
ARRAYS: dict[str, tuple[type, int]] = {
    "features": (np.float32, 3), "adjacency": (np.bool_, 3), "hdv_mask": (np.bool_, 2), "track_ids": (np.int32, 2),
    "labels": (np.int8, 2), "styles": (np.int8, 2), "dist_m": (np.float32, 2),
    "episode": (np.int32, 1), "ego": (np.int32, 1), "step": (np.int32, 1),
}
"""array name -> (dtype, number of dimensions) of a row column"""

GraphInputs = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(features [N, K, F], hdv mask [N, K], adjacency [N, K, K]), as :meth:`PredictorConfig.graph_inputs`"""


@dataclass(frozen=True)
class IntentDataset:
    """Recorded rows (module docstring) and the recording's metadata."""

    features: np.ndarray
    adjacency: np.ndarray
    hdv_mask: np.ndarray
    track_ids: np.ndarray
    labels: np.ndarray
    styles: np.ndarray
    dist_m: np.ndarray
    episode: np.ndarray
    ego: np.ndarray
    step: np.ndarray
    meta: dict[str, Any]

    @property
    def rows(self) -> int:
        return len(self.episode)

    @property
    def max_neighbors(self) -> int:
        return self.features.shape[1]

    @property
    def labelled(self) -> np.ndarray:
        """[N, K] bool: HDV slots with a ground-truth intent."""
        return self.hdv_mask & (self.labels >= 0)

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in ARRAYS}


def dataset_meta(env_config: EnvConfig, **extra: Any) -> dict[str, Any]:
    """The metadata every dataset carries (format, version, the env config it was recorded in), plus ``extra``."""
    return {"format": DATA_FORMAT, "version": DATA_VERSION, "env_config": to_dict(env_config), **extra}


def rows_dataset(rows: Mapping[str, np.ndarray], env_config: EnvConfig, *, episode: int) -> IntentDataset:
    """One rollout's rows (``EpisodeRollout.intent_rows``) as a dataset whose rows all belong to episode ``episode``."""
    arrays = dict(rows)
    arrays["episode"] = np.full_like(arrays["episode"], episode)
    return IntentDataset(**arrays, meta=dataset_meta(env_config))


class IntentRowRecorder:
    """Builds the rows of one or more episodes, one decision at a time.

    Per decision: :meth:`record` (before ``env.step``), then :meth:`label` with
    the infos ``env.step`` returned. Track ids and decision indices restart with
    each episode (:meth:`start_episode`; the first one, 0, starts at
    construction)::

        recorder = IntentRowRecorder(env.config)
        obs, infos = env.reset(seed=seed)
        while env.agents:
            agents = list(env.agents)
            recorder.record(agents, np.stack([obs[a] for a in agents]), infos)
            obs, _, _, _, infos = env.step(policy(...))
            recorder.label(infos)
        dataset = recorder.dataset(seed=seed)
    """

    def __init__(self, env_config: EnvConfig) -> None:
        self.env_config = env_config
        self.predictor_config = PredictorConfig.for_env(env_config)
        """the observation geometry (K, R, lanes) of the graph inputs and distances"""
        self._cols: dict[str, list[np.ndarray]] = {name: [] for name in ARRAYS}
        self._probs: list[np.ndarray] = []
        self._prob_labels: list[np.ndarray] = []
        self._pending: tuple[list[str], np.ndarray, np.ndarray | None] | None = None
        """(agents, hdv mask [N, K], probs [N, K, A] or None) of the decision awaiting its labels"""
        self.start_episode(0)

    @property
    def rows(self) -> int:
        """Rows recorded so far (labelled or not)."""
        return sum(len(part) for part in self._cols["episode"])

    def start_episode(self, episode: int) -> None:
        """Rows from now on belong to episode ``episode``: vehicle track ids and each ego's decision index restart."""
        if self._pending is not None:
            raise RuntimeError("the last decision of the previous episode has no labels: call label() first")
        self._episode = int(episode)
        self._track_of: dict[str, int] = {}
        self._decisions: dict[str, int] = {}

    def record(self, agents: Sequence[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]],
               inputs: GraphInputs | None = None, probs: np.ndarray | None = None) -> None:
        """One decision of ``agents``. ``obs [N, D]``: their physical observations (the env's,
        before any augmentation); ``infos``: this step's infos (``neighbor_ids``,
        ``neighbor_styles``). ``inputs``: the graph inputs the predictor read at this
        decision, if it ran (else computed here from ``obs``, by the same function);
        ``probs [N, K, A]``: what it predicted, kept for :meth:`predicted`."""
        if self._pending is not None:
            raise RuntimeError("the previous decision has no labels yet: call label() with the next step's infos")
        agents = list(agents)
        pcfg = self.predictor_config
        feats, mask, adj = pcfg.graph_inputs(obs) if inputs is None else inputs
        if not len(feats) == len(obs) == len(agents):
            raise ValueError(f"{len(agents)} agents, {len(obs)} observations and graph inputs of {len(feats)} rows")
        c = self._cols
        c["features"].append(feats)
        c["adjacency"].append(adj)
        c["hdv_mask"].append(mask)
        c["dist_m"].append(slot_distances_m(pcfg.blocks_part(obs), radius_m=pcfg.radius_m, lanes=pcfg.lanes,
                                            lateral=pcfg.lateral))
        track_of = self._track_of
        c["track_ids"].append(np.array([[track_of.setdefault(v, len(track_of)) if v else -1
                                         for v in infos[a]["neighbor_ids"]] for a in agents], dtype=np.int32))
        c["styles"].append(np.array([[STYLE_CODE.get(s, -1) for s in infos[a]["neighbor_styles"]] for a in agents],
                                    dtype=np.int8))
        c["episode"].append(np.full(len(agents), self._episode, dtype=np.int32))
        c["ego"].append(np.array([int(a.rsplit("_", 1)[1]) for a in agents], dtype=np.int32))
        c["step"].append(np.array([self._decisions.get(a, 0) for a in agents], dtype=np.int32))
        for a in agents:
            self._decisions[a] = self._decisions.get(a, 0) + 1
        self._pending = (agents, mask, probs)

    def label(self, infos: Mapping[str, Mapping[str, Any]]) -> None:
        """Labels of the pending decision from ``infos``, the infos of the step that followed it.

        Their ``intent_labels`` are aligned with that decision's ``neighbor_ids``, also for
        an AV that left at this step (the env gives its exit infos); only HDV slots keep one.
        """
        if self._pending is None:
            raise RuntimeError("no decision to label: call record() first")
        agents, mask, probs = self._pending
        labels = np.array([infos[a]["intent_labels"] for a in agents], dtype=np.int8)
        labels = np.where(mask, labels, -1).astype(np.int8)
        self._cols["labels"].append(labels)
        if probs is not None:
            sel = labels >= 0
            self._probs.append(probs[sel])
            self._prob_labels.append(labels[sel])
        self._pending = None

    def arrays(self) -> dict[str, np.ndarray]:
        """The columns of :data:`ARRAYS` of every labelled decision so far, in recording order."""
        if self._pending is not None:
            raise RuntimeError("the last decision has no labels yet: call label() with the next step's infos")
        pcfg = self.predictor_config
        k = pcfg.max_neighbors
        empty = {"features": (0, k, pcfg.feature_dim), "adjacency": (0, k, k)}
        return {name: (np.concatenate(parts).astype(ARRAYS[name][0]) if parts
                       else np.zeros(empty.get(name, (0, k) if ARRAYS[name][1] == 2 else (0,)), ARRAYS[name][0]))
                for name, parts in self._cols.items()}

    def predicted(self) -> tuple[np.ndarray, np.ndarray]:
        """(probs [M, A] float32, labels [M] int64) of every labelled HDV slot of the decisions
        recorded with ``probs``: the predictor's distributions before it trained on these labels."""
        if not self._probs:
            return np.zeros((0, self.predictor_config.n_intents), dtype=np.float32), np.zeros(0, dtype=np.int64)
        return np.concatenate(self._probs), np.concatenate(self._prob_labels).astype(np.int64)

    def dataset(self, **meta: Any) -> IntentDataset:
        """:meth:`arrays` as a dataset; its metadata is :func:`dataset_meta` with ``meta``."""
        return IntentDataset(**self.arrays(), meta=dataset_meta(self.env_config, **meta))
