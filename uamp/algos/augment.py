"""Observation augmentations: what a method adds to the shared observation base.

The paper's augmented observation (eq. 9) is ô = (o, {p_v}): the physical
observation and a distribution over the five primitives for each neighbour
slot. Methods differ in where p_v comes from; the observation base, the
actions and the budget stay the same for all (paper appendix B):

* ``none``: o only (IPPO, rMAPPO, UAMP without intent prediction);
* ``physics``: P-DRL's deterministic IDM/MOBIL prediction of each HDV
  neighbour's manoeuvre, one-hot (:mod:`uamp.algos.physics_prediction`).

The block appended is ``[K, 5]`` flattened, zeros for padding and AV slots.
"""

from __future__ import annotations

from typing import Any, Mapping, Protocol

import numpy as np

from uamp.algos.physics_prediction import predicted_intents
from uamp.config import ACTIONS, EnvConfig
from uamp.env import features as F


class ObservationAugmenter(Protocol):
    """Appends ``extra_dim`` features to each agent's observation; may keep per-episode state."""

    extra_dim: int

    def reset(self) -> None: ...

    def __call__(self, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]]) -> np.ndarray:
        """``obs [N, D]`` of ``agents`` -> ``[N, D + extra_dim]`` float32."""
        ...


class NoAugmentation:
    extra_dim = 0

    def reset(self) -> None:
        pass

    def __call__(self, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]]) -> np.ndarray:
        return obs


class PhysicsIntents:
    """P-DRL: deterministic physics-based intents of the neighbours (IDM + MOBIL)."""

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.extra_dim = config.max_neighbors * len(ACTIONS)

    def reset(self) -> None:
        pass

    def __call__(self, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]]) -> np.ndarray:
        cfg = self.config
        onehot = predicted_intents(obs, lanes=cfg.scenario.lanes, speed_limit_mps=cfg.scenario.speed_limit_mps,
                                   radius_m=cfg.perception_radius_m, intent_threshold_mps2=cfg.intent_threshold_mps2,
                                   interval_s=cfg.decision_interval_s)
        return np.concatenate([obs, onehot.reshape(len(obs), -1)], axis=1).astype(np.float32)


AUGMENTATIONS = ("none", "physics")


def make_augmenter(kind: str, config: EnvConfig) -> ObservationAugmenter:
    if kind == "none":
        return NoAugmentation()
    if kind == "physics":
        return PhysicsIntents(config)
    raise ValueError(f"unknown augmentation {kind!r}: one of {', '.join(AUGMENTATIONS)}")


def augmented_obs_dim(kind: str, config: EnvConfig) -> int:
    return F.obs_dim(config.max_neighbors) + make_augmenter(kind, config).extra_dim
