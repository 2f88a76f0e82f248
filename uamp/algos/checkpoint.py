"""Checkpoints of learning methods, and the policy a checkpoint acts with.

A checkpoint holds the networks, the optimiser, the value normaliser, the RNG
state, the step and every setting needed to rebuild the learner, written
atomically (temporary file, then rename) and read with ``weights_only=True``
(no arbitrary code on load). A corrupted file or one made for another method
or observation layout is refused with a message saying what is wrong.
"""

from __future__ import annotations

from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np
import torch

from uamp.algos.ppo import PPOConfig, PPOLearner
from uamp.algos.variants import VARIANTS
from uamp.atomic import plain, read_torch_payload, write_torch_payload
from uamp.config import EnvConfig, build_env_config, field_default, from_dict, to_dict
from uamp.models.intent import FEATURE_DIM

FORMAT = "uamp-checkpoint"
VERSION = 1
OBSERVATION_OPTIONS: tuple[str, ...] = ("role_gap_features",)
"""env settings that change what an AV observes and nothing of the traffic: a learned policy is
evaluated with its checkpoint's (:func:`observing_as_trained`, ``LearnedPolicy.env_overrides``)"""


class CheckpointError(ValueError):
    """A checkpoint that cannot be used, and why."""


def save_checkpoint(path: Path, learner: PPOLearner, *, method: str, env_config: Mapping[str, Any],
                    iteration: int, agent_steps: int, extra: Mapping[str, Any] | None = None) -> Path:
    """Write a checkpoint atomically: readers see the old file or the new one, never half of one."""
    path = Path(path)
    payload = {
        "format": FORMAT, "version": VERSION, "method": method, "variant": learner.variant.name,
        "obs_dim": learner.obs_dim, "state_dim": learner.state_dim, "n_actions": learner.n_actions,
        "predictor_features": learner.predictor_features,
        "ppo": plain(to_dict(learner.config)), "env_config": plain(dict(env_config)),
        "learner": learner.state_dict(), "iteration": int(iteration), "agent_steps": int(agent_steps),
        "rng": {"torch": torch.get_rng_state()}, "extra": plain(dict(extra or {})),
    }
    return write_torch_payload(path, payload)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read and check a checkpoint file."""
    payload = read_torch_payload(path, file_format=FORMAT, version=VERSION, what="checkpoint",
                                 error=CheckpointError)
    if payload.get("variant") not in VARIANTS:
        raise CheckpointError(f"checkpoint {path} is for unknown variant {payload.get('variant')!r}")
    return payload


def learner_from_checkpoint(payload: Mapping[str, Any], *, method: str | None = None, obs_dim: int | None = None,
                            state_dim: int | None = None, neighbor_order: str | None = None) -> PPOLearner:
    """Rebuild the learner of a checkpoint, refusing one that does not fit."""
    # A checkpoint of wave 1 has no neighbor_order: its slots were nearest-first.
    trained_order = payload.get("env_config", {}).get("neighbor_order", "nearest")
    if neighbor_order is not None and trained_order != neighbor_order:
        raise CheckpointError(f"checkpoint was trained on observations with neighbor_order={trained_order!r}, but "
                              f"this scenario has {neighbor_order!r}: the same width, other vehicles in each slot")
    if method is not None and payload["method"] != method:
        raise CheckpointError(f"checkpoint was trained with method {payload['method']!r}, not {method!r}")
    if obs_dim is not None and payload["obs_dim"] != obs_dim:
        raise CheckpointError(f"checkpoint expects observations of size {payload['obs_dim']}, but this "
                              f"scenario gives {obs_dim} (max_neighbors, lateral_obs or role_gap_features "
                              f"differ?)")
    if state_dim is not None and VARIANTS[payload["variant"]].centralized_critic and payload["state_dim"] != state_dim:
        raise CheckpointError(f"checkpoint expects a global state of size {payload['state_dim']}, but this "
                              f"scenario gives {state_dim} (lanes, length or AV count differ?)")
    # A checkpoint from before lateral observations has no predictor_features: its predictor read 7.
    learner = PPOLearner(VARIANTS[payload["variant"]], payload["obs_dim"], payload["state_dim"],
                         payload["n_actions"], from_dict(PPOConfig, payload["ppo"]),
                         payload.get("predictor_features", FEATURE_DIM))
    try:
        learner.load_state_dict(payload["learner"])
    except (RuntimeError, KeyError) as exc:
        raise CheckpointError(f"checkpoint weights do not fit the network: {str(exc).splitlines()[0]}") from None
    return learner


def observing_as_trained(env_config: EnvConfig, payload: Mapping[str, Any]) -> EnvConfig:
    """``env_config`` with the :data:`OBSERVATION_OPTIONS` of the run a checkpoint was trained in
    (a checkpoint without one: its default), so that its policy sees what it learned from. Left as
    it is when the neighbour order differs: :func:`learner_from_checkpoint` refuses that, saying so."""
    trained = payload.get("env_config", {})
    if trained.get("neighbor_order", "nearest") != env_config.neighbor_order:
        return env_config
    return build_env_config(env_config, {name: trained.get(name, field_default(EnvConfig, name))
                                         for name in OBSERVATION_OPTIONS})


class LearnedPolicy:
    """A trained actor behind the :class:`~uamp.algos.policy.Policy` interface: greedy
    (most probable allowed primitive) unless ``deterministic=False``; one recurrent
    state per AV, reset every episode."""

    env_overrides: Mapping[str, Any] = {}

    def __init__(self, learner: PPOLearner, name: str, env_config: EnvConfig, deterministic: bool = True,
                 seed: int = 0) -> None:
        self.learner = learner
        self.name = name
        self.env_overrides = MappingProxyType({
            option: getattr(env_config, option) for option in OBSERVATION_OPTIONS
            if getattr(env_config, option) != field_default(EnvConfig, option)})
        """the observation options of ``env_config`` other than the defaults: the evaluation harness
        builds this policy's env with them, whatever the scenario it is given"""
        self.augmenter = learner.variant.augmentation.make(env_config, learner.predictor)
        torch.set_num_threads(1)  # tiny per-step batches: threads only add spin-wait overhead
        self.deterministic = deterministic
        self._rng = np.random.default_rng(seed)
        self._nets = learner.acting()
        self._h: dict[str, np.ndarray] = {}
        self.tracer = None
        """an :class:`uamp.experiments.trace.Tracer` recording every decision, or None"""

    def reset(self) -> None:
        self._h = {}
        self._nets = self.learner.acting()  # the learner may have been trained since
        self.augmenter.reset()
        if self.tracer is not None:
            self.tracer.begin_episode()

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]]) -> dict[str, int]:
        agents = [a for a in observations if a in infos and "action_mask" in infos[a]]
        if not agents:
            return {}
        for a in agents:
            if a not in self._h:
                self._h[a] = self._nets.actor.initial_state(1)[0]
        mask = np.stack([infos[a]["action_mask"] for a in agents])
        h = np.stack([self._h[a] for a in agents])
        obs = self.augmenter(agents, np.stack([observations[a] for a in agents]), infos,
                             intend=lambda aug: self._nets.act(aug, mask, h, None, deterministic=True)[0])
        actions, _, h_new = self._nets.act(obs, mask, h, self._rng, self.deterministic)
        for i, a in enumerate(agents):
            self._h[a] = h_new[i]
        chosen = {a: int(x) for a, x in zip(agents, actions)}
        if self.tracer is not None:
            self.tracer.record(self, agents, obs, infos, chosen)
        self.augmenter.observe_actions(chosen)
        return chosen
