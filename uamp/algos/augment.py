"""Observation augmentations: what a method adds to the shared observation base.

The paper's augmented observation (eq. 9) is ô = (o, {p_v}): the physical
observation and a distribution over the five primitives for each neighbour
slot. Methods differ in where p_v comes from; the observation base, the
actions and the budget stay the same for all (paper appendix B):

* ``none``: o only (IPPO, rMAPPO, UAMP without intent prediction);
* ``physics``: P-DRL's deterministic IDM/MOBIL prediction of each HDV
  neighbour's manoeuvre, one-hot (:mod:`uamp.algos.physics_prediction`);
* ``intent``: the learned intent predictor's distribution for each HDV
  neighbour (UAMP, eq. 9; :class:`uamp.models.intent.IntentTracker`);
* ``intent-hidden``: the predictor runs (UCVL needs its distributions) but
  nothing is appended (UAMP without intent prediction in the observation);
* ``pis``: MAPPO-PIS's intent sharing: an AV neighbour's slot holds the
  one-hot of the primitive that AV chose at the previous decision (the
  intention it broadcast; decisions are simultaneous, so the current one is
  not known yet), an HDV neighbour's slot the one-hot of the predictor's most
  probable intent (deterministic, as the paper describes the baseline).

The block appended is ``[K, 5]`` flattened, zeros for padding (and for AV
slots except under ``pis``). Augmenters that run the predictor keep the
latest distributions and graph inputs (``last_probs``, ``last_inputs``) for
UCVL, online predictor training and traces.
"""

from __future__ import annotations

from typing import Any, Mapping, Protocol

import numpy as np

from uamp.algos.physics_prediction import predicted_intents
from uamp.config import ACTIONS, EnvConfig
from uamp.env import features as F
from uamp.models.intent import IntentPredictor, IntentTracker, PredictorConfig


class ObservationAugmenter(Protocol):
    """Appends ``extra_dim`` features to each agent's observation; may keep per-episode state."""

    extra_dim: int

    def reset(self) -> None: ...

    def __call__(self, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]],
                 final: bool = False) -> np.ndarray:
        """``obs [N, D]`` of ``agents`` -> ``[N, D + extra_dim]`` float32. ``final``: the
        last observation of AVs that leave (no per-vehicle state may advance)."""
        ...

    def observe_actions(self, actions: Mapping[str, int]) -> None:
        """The primitives the AVs chose at this decision."""
        ...


class NoAugmentation:
    extra_dim = 0

    def reset(self) -> None:
        pass

    def __call__(self, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]],
                 final: bool = False) -> np.ndarray:
        return obs

    def observe_actions(self, actions: Mapping[str, int]) -> None:
        pass


class PhysicsIntents:
    """P-DRL: deterministic physics-based intents of the neighbours (IDM + MOBIL)."""

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.extra_dim = config.max_neighbors * len(ACTIONS)

    def reset(self) -> None:
        pass

    def observe_actions(self, actions: Mapping[str, int]) -> None:
        pass

    def __call__(self, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]],
                 final: bool = False) -> np.ndarray:
        cfg = self.config
        onehot = predicted_intents(obs, lanes=cfg.scenario.lanes, speed_limit_mps=cfg.scenario.speed_limit_mps,
                                   radius_m=cfg.perception_radius_m, intent_threshold_mps2=cfg.intent_threshold_mps2,
                                   interval_s=cfg.decision_interval_s)
        return np.concatenate([obs, onehot.reshape(len(obs), -1)], axis=1).astype(np.float32)


class PredictedIntents:
    """The learned intent predictor in the loop (kinds ``intent``, ``intent-hidden``, ``pis``)."""

    def __init__(self, kind: str, config: EnvConfig, predictor: IntentPredictor) -> None:
        self.kind = kind
        self.config = config
        self.predictor_config = PredictorConfig.for_env(config, hidden=predictor.hidden)
        self.tracker = IntentTracker(predictor, self.predictor_config)
        self.extra_dim = extra_dim(kind, config)
        self.last_probs = np.zeros((0, config.max_neighbors, len(ACTIONS)), dtype=np.float32)
        """[N, K, A] distributions of the latest non-final call (zeros outside HDV slots)"""
        self.last_inputs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        """(features, hdv mask, adjacency) of the latest non-final call"""
        self._shared: dict[str, int] = {}

    def reset(self) -> None:
        self.tracker.reset()
        self._shared = {}

    def observe_actions(self, actions: Mapping[str, int]) -> None:
        self._shared = {a: int(x) for a, x in actions.items()}

    def __call__(self, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]],
                 final: bool = False) -> np.ndarray:
        k, n_a = self.config.max_neighbors, len(ACTIONS)
        per_agent = self.tracker.step(dict(zip(agents, obs)), infos, commit=not final)
        probs = (np.stack([per_agent[a] for a in agents]) if agents
                 else np.zeros((0, k, n_a), dtype=np.float32))
        if not final:
            self.last_probs = probs
            self.last_inputs = self.tracker.last_inputs if agents else None
        if self.kind == "intent-hidden":
            return obs
        if self.kind == "intent":
            block = probs
        else:  # pis: one-hot of the HDV's most probable intent, the AV's shared primitive
            block = np.zeros_like(probs)
            hdv = probs.sum(axis=-1) > 0.5
            rows, slots = np.nonzero(hdv)
            block[rows, slots, probs[rows, slots].argmax(axis=-1)] = 1.0
            for i, a in enumerate(agents):
                for slot, vid in enumerate(infos[a]["neighbor_ids"]):
                    if vid in self._shared:
                        block[i, slot, self._shared[vid]] = 1.0
        return np.concatenate([obs, block.reshape(len(obs), k * n_a)], axis=1).astype(np.float32)


AUGMENTATIONS = ("none", "physics", "intent", "intent-hidden", "pis")
PREDICTOR_AUGMENTATIONS = ("intent", "intent-hidden", "pis")
"""kinds that run the learned intent predictor"""


def extra_dim(kind: str, config: EnvConfig) -> int:
    """Width appended to the observation by augmentation ``kind``."""
    if kind not in AUGMENTATIONS:
        raise ValueError(f"unknown augmentation {kind!r}: one of {', '.join(AUGMENTATIONS)}")
    return 0 if kind in ("none", "intent-hidden") else config.max_neighbors * len(ACTIONS)


def make_augmenter(kind: str, config: EnvConfig, predictor: IntentPredictor | None = None) -> ObservationAugmenter:
    extra_dim(kind, config)  # validates the kind
    if kind == "none":
        return NoAugmentation()
    if kind == "physics":
        return PhysicsIntents(config)
    if predictor is None:
        raise ValueError(f"augmentation {kind!r} needs the intent predictor")
    return PredictedIntents(kind, config, predictor)


def augmented_obs_dim(kind: str, config: EnvConfig) -> int:
    return F.obs_dim(config.max_neighbors) + extra_dim(kind, config)
