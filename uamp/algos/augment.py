"""Observation augmentations: what a method adds to the shared observation base.

The paper's augmented observation (eq. 9) is ô = (o, {p_v}): the physical
observation and a distribution over the five primitives for each neighbour
slot. Methods differ in where p_v comes from; the observation base, the
actions and the budget stay the same for all (paper appendix B):

* ``none``: o only (IPPO, rMAPPO, UAMP without intent prediction);
* ``physics``: P-DRL's deterministic physics-based prediction of each HDV
  neighbour's manoeuvre (the scenario's own human model), one-hot
  (:mod:`uamp.algos.physics_prediction`);
* ``intent``: the learned intent predictor's distribution for each HDV
  neighbour (UAMP, eq. 9; :class:`uamp.models.intent.IntentTracker`);
* ``intent-hidden``: the predictor runs (UCVL needs its distributions) but
  nothing is appended (UAMP without intent prediction in the observation);
* ``pis``: MAPPO-PIS's intent sharing: an AV neighbour's slot holds the
  one-hot of the primitive that AV intends for the coming interval, an HDV
  neighbour's slot the one-hot of the predictor's most probable intent
  (deterministic, as the paper describes the baseline). Decisions are
  simultaneous, so an AV's intention depends on its neighbours' and theirs
  on its own: each AV first intends its most probable primitive under the
  shared actor with every AV neighbour assumed to repeat its previous
  primitive, then again with the intentions just formed, until no AV
  changes its intention (a fixed point: every AV intends what its
  neighbours see it intend) or :data:`PIS_MAX_ROUNDS` rounds have passed
  (then the last round's intentions are shared; ``unsettled`` counts such
  decisions). The AV then acts on that observation, so under greedy acting
  it takes exactly the primitive its neighbours saw; under sampling (training)
  its neighbours saw its most probable one. Without the actor (a final
  observation, which no decision follows) the slots hold the previous
  primitives.

The block appended is ``[K, 5]`` flattened, zeros for padding (and for AV
slots except under ``pis``). Augmenters that run the predictor keep the
latest distributions and graph inputs (``last_probs``, ``last_inputs``) for
UCVL, online predictor training and traces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Protocol

import numpy as np

from uamp.algos.physics_prediction import PhysicsParams, predicted_intents
from uamp.config import EnvConfig
from uamp.env import features as F
from uamp.models.intent import IntentPredictor, IntentTracker, PredictorConfig
from uamp.primitives import N_PRIMITIVES


IntendFn = Callable[[np.ndarray], np.ndarray]
"""The shared actor's most probable allowed primitive ``[N]`` of each agent, given the augmented
observations ``[N, D + extra_dim]`` of the agents of the call (their masks and recurrent states
bound by the caller)."""

PIS_MAX_ROUNDS = 5
"""rounds of intention forming per decision under ``pis`` before the last one is shared"""


class ObservationAugmenter(Protocol):
    """Appends ``extra_dim`` features to each agent's observation; may keep per-episode state."""

    extra_dim: int

    def reset(self) -> None: ...

    def __call__(self, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]],
                 final: bool = False, intend: IntendFn | None = None) -> np.ndarray:
        """``obs [N, D]`` of ``agents`` -> ``[N, D + extra_dim]`` float32. ``final``: the
        last observation of AVs that leave (no per-vehicle state may advance). ``intend``:
        the shared actor, for augmentations whose block depends on what the AVs intend."""
        ...

    def observe_actions(self, actions: Mapping[str, int]) -> None:
        """The primitives the AVs chose at this decision."""
        ...


class NoAugmentation:
    extra_dim = 0

    def reset(self) -> None:
        pass

    def __call__(self, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]],
                 final: bool = False, intend: IntendFn | None = None) -> np.ndarray:
        return obs

    def observe_actions(self, actions: Mapping[str, int]) -> None:
        pass


class PhysicsIntents:
    """P-DRL: deterministic physics-based intents of the neighbours (the scenario's human model,
    IIDM + LC2013's speed-gain rule, with its parameters)."""

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.params = PhysicsParams.for_scenario(config.scenario)
        self.extra_dim = config.max_neighbors * N_PRIMITIVES

    def reset(self) -> None:
        pass

    def observe_actions(self, actions: Mapping[str, int]) -> None:
        pass

    def __call__(self, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]],
                 final: bool = False, intend: IntendFn | None = None) -> np.ndarray:
        onehot = predicted_intents(obs, self.config, self.params)
        return np.concatenate([obs, onehot.reshape(len(obs), -1)], axis=1).astype(np.float32)


BlockFn = Callable[[np.ndarray, list[str], Mapping[str, Mapping[str, Any]], Mapping[str, int]], "np.ndarray | None"]
"""What a predictor-driven augmentation appends: from the distributions ``[N, K, A]``, the
agents, their infos and the primitive each AV is taken to intend (by agent id), the block
``[N, K, A]`` (or None: nothing appended)."""


def distributions_block(probs: np.ndarray, agents: list[str], infos: Mapping[str, Mapping[str, Any]],
                        shared: Mapping[str, int]) -> np.ndarray:
    """UAMP (eq. 9): the predictor's distribution of each HDV neighbour."""
    return probs


def nothing_appended(probs: np.ndarray, agents: list[str], infos: Mapping[str, Mapping[str, Any]],
                     shared: Mapping[str, int]) -> None:
    """UAMP without intent prediction: the predictor runs for UCVL, the observation stays o."""
    return None


def shared_intents_block(probs: np.ndarray, agents: list[str], infos: Mapping[str, Mapping[str, Any]],
                         shared: Mapping[str, int]) -> np.ndarray:
    """MAPPO-PIS: one-hot of each HDV's most probable intent, and of the primitive each AV
    neighbour intends (``shared``; module docstring)."""
    block = np.zeros_like(probs)
    hdv = probs.sum(axis=-1) > 0.5
    rows, slots = np.nonzero(hdv)
    block[rows, slots, probs[rows, slots].argmax(axis=-1)] = 1.0
    for i, a in enumerate(agents):
        for slot, vid in enumerate(infos[a]["neighbor_ids"]):
            if vid in shared:
                block[i, slot, shared[vid]] = 1.0
    return block


class PredictedIntents:
    """The learned intent predictor in the loop; ``block`` says what reaches the observation, and
    ``shares_intentions`` whether it shows the AVs' intentions, formed with the actor (``pis``)."""

    def __init__(self, config: EnvConfig, predictor: IntentPredictor, block: BlockFn,
                 shares_intentions: bool = False) -> None:
        self.config = config
        self.block = block
        self.shares_intentions = shares_intentions
        self.predictor_config = PredictorConfig.for_env(config, hidden=predictor.hidden)
        self.tracker = IntentTracker(predictor, self.predictor_config)
        self.last_probs = np.zeros((0, config.max_neighbors, N_PRIMITIVES), dtype=np.float32)
        """[N, K, A] distributions of the latest non-final call (zeros outside HDV slots)"""
        self.last_inputs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        """(features, hdv mask, adjacency) of the latest non-final call"""
        self._previous: dict[str, int] = {}
        self.last_intentions: dict[str, int] = {}
        """the intention each agent of the latest decision was shown with (``shares_intentions``)"""
        self.unsettled = 0
        """decisions of the episode whose intentions reached no fixed point within PIS_MAX_ROUNDS"""
        self.extra_dim = 0 if block(self.last_probs, [], {}, {}) is None else config.max_neighbors * N_PRIMITIVES

    def reset(self) -> None:
        self.tracker.reset()
        self._previous = {}
        self.last_intentions = {}
        self.unsettled = 0

    def observe_actions(self, actions: Mapping[str, int]) -> None:
        self._previous = {a: int(x) for a, x in actions.items()}

    def __call__(self, agents: list[str], obs: np.ndarray, infos: Mapping[str, Mapping[str, Any]],
                 final: bool = False, intend: IntendFn | None = None) -> np.ndarray:
        k = self.config.max_neighbors
        per_agent = self.tracker.step(dict(zip(agents, obs)), infos, commit=not final)
        probs = (np.stack([per_agent[a] for a in agents]) if agents
                 else np.zeros((0, k, N_PRIMITIVES), dtype=np.float32))
        if not final:
            self.last_probs = probs
            self.last_inputs = self.tracker.last_inputs if agents else None

        def augmented(shared: Mapping[str, int]) -> np.ndarray | None:
            block = self.block(probs, agents, infos, shared)
            if block is None:
                return None
            return np.concatenate([obs, block.reshape(len(obs), k * N_PRIMITIVES)], axis=1).astype(np.float32)

        shared = dict(self._previous)  # first round: every AV repeats its previous primitive
        out = augmented(shared)
        if out is None:
            return obs
        if not self.shares_intentions or intend is None or final or not agents:
            return out
        for _ in range(PIS_MAX_ROUNDS):
            intended = dict(zip(agents, (int(x) for x in intend(out))))
            if all(shared.get(a) == x for a, x in intended.items()):
                break  # a fixed point: every AV intends what its neighbours see it intend
            shared.update(intended)
            out = augmented(shared)
        else:
            self.unsettled += 1
        self.last_intentions = {a: shared[a] for a in agents}
        return out


@dataclass(frozen=True)
class Augmentation:
    """The observation part of a method: what it appends, and whether it runs the intent predictor."""

    name: str
    uses_predictor: bool
    """the rollouts run (and train) the learned intent predictor"""
    appends: bool
    """a ``[K, A]`` block is appended to the observation"""
    carries_distributions: bool
    """the appended block is the predictor's distributions (UCVL's counterfactual observations
    then carry them too)"""
    build: Callable[[EnvConfig, "IntentPredictor | None"], ObservationAugmenter]
    """the augmenter of one env (and the predictor, when ``uses_predictor``)"""

    def extra_dim(self, config: EnvConfig) -> int:
        """Width appended to the observation."""
        return config.max_neighbors * N_PRIMITIVES if self.appends else 0

    def obs_dim(self, config: EnvConfig) -> int:
        """Width of the method's observation: the shared base plus :meth:`extra_dim`."""
        return F.obs_dim(config.max_neighbors, config.lateral_obs, config.role_gap_features) + self.extra_dim(config)

    def make(self, config: EnvConfig, predictor: IntentPredictor | None = None) -> ObservationAugmenter:
        if self.uses_predictor and predictor is None:
            raise ValueError(f"augmentation {self.name!r} needs the intent predictor")
        return self.build(config, predictor)


AUGMENTATIONS: dict[str, Augmentation] = {a.name: a for a in (
    Augmentation("none", uses_predictor=False, appends=False, carries_distributions=False,
                 build=lambda config, predictor: NoAugmentation()),
    Augmentation("physics", uses_predictor=False, appends=True, carries_distributions=False,
                 build=lambda config, predictor: PhysicsIntents(config)),
    Augmentation("intent", uses_predictor=True, appends=True, carries_distributions=True,
                 build=lambda config, predictor: PredictedIntents(config, predictor, distributions_block)),
    Augmentation("intent-hidden", uses_predictor=True, appends=False, carries_distributions=False,
                 build=lambda config, predictor: PredictedIntents(config, predictor, nothing_appended)),
    Augmentation("pis", uses_predictor=True, appends=True, carries_distributions=False,
                 build=lambda config, predictor: PredictedIntents(config, predictor, shared_intents_block,
                                                                  shares_intentions=True)),
)}
"""The augmentations by name (module docstring)."""


def augmentation(name: str) -> Augmentation:
    if name not in AUGMENTATIONS:
        raise ValueError(f"unknown augmentation {name!r}: one of {', '.join(AUGMENTATIONS)}")
    return AUGMENTATIONS[name]


def make_augmenter(name: str, config: EnvConfig, predictor: IntentPredictor | None = None) -> ObservationAugmenter:
    """The augmenter of augmentation ``name`` (a lookup; methods hold their :class:`Augmentation`)."""
    return augmentation(name).make(config, predictor)


def augmented_obs_dim(name: str, config: EnvConfig) -> int:
    return augmentation(name).obs_dim(config)
