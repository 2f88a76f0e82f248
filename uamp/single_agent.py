"""The single-agent view of the highway env: one AV as a Gymnasium env, for Gymnasium and SB3 users.

``gymnasium.make("uamp/3lane-v0")`` (the ids are registered on ``import uamp``:
``uamp/2lane-v0``, ``uamp/3lane-v0``, ``uamp/4lane-v0``) builds a
:class:`SingleAgentEnv` (docs/design.md, "Gymnasium and SB3"):

* One AV is controlled, the *ego*: ``av_0`` unless ``ego=`` names another. AVs are
  numbered in the order of their scheduled departures, so ``av_0`` is the first AV to
  enter. The other AVs are driven by a policy named by ``others=`` (default ``mvcm``,
  any rule-based method but ``idm``, or a :class:`~uamp.algos.policy.Policy`); the
  HDVs by SUMO.
* Spaces are the ego's: ``Box(-10, 10, (D,), float32)`` observations (docs/design.md,
  "Observation") and ``Discrete(5)`` actions, the primitives of
  :class:`uamp.primitives.Primitive`; ``action_masks()`` gives the ego's mask (for
  sb3-contrib's MaskablePPO). The reward and the infos are the ego's.
* ``reset`` runs the traffic, with the other AVs acting, until the ego is on the
  road; an episode in which the ego never becomes an agent (its entry blocked up to
  the horizon, or it left within its first interval) is passed over for the next one
  of the sequence (``episodes_skipped`` counts them).
* The episode ends when the ego leaves: ``terminated`` on arrival, collision or
  teleport, ``truncated`` at the horizon (``timeout``); ``info["exit"]`` says which,
  ``info["trip"]`` holds the trip and a collision its ``collision_cause``. SUMO is
  closed then, and by ``close()``.
* Seeding is the parallel env's: ``reset(seed=s)`` restarts its episode sequence at
  ``s``, ``reset()`` moves to the next episode.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from uamp.algos.policy import Policy
from uamp.algos.rule_based import RULE_BASED
from uamp.config import ConfigError, EnvConfig, build_env_config, check_seed
from uamp.env import HighwayEnv
from uamp.scenarios import DEFAULT_PRESET, env_config_for

DEFAULT_EGO = "av_0"
"""the controlled AV: the first to enter the road"""
DEFAULT_OTHERS = "mvcm"
"""the rule-based method driving the other AVs"""
MAX_EPISODES_WITHOUT_EGO = 100
"""consecutive episodes without the ego on the road after which ``reset`` gives up"""


def others_policy(others: str | Policy, config: EnvConfig) -> Policy:
    """The policy of the AVs other than the ego: a rule-based method by name, or a policy as given.
    ``idm`` is refused: it hands every AV to SUMO (``av_control='sumo'``), the ego included."""
    if isinstance(others, str):
        if others not in RULE_BASED or others == "idm":
            allowed = ", ".join(m for m in RULE_BASED if m != "idm")
            raise ConfigError("others", others, f"a rule-based method other than idm ({allowed}) or a Policy")
        return RULE_BASED[others](config)
    if not isinstance(others, Policy):
        raise ConfigError("others", others, "a rule-based method's name or a uamp.algos.policy.Policy")
    return others


def config_for_policy(config: EnvConfig, policy: Policy) -> EnvConfig:
    """``config`` with the env settings ``policy`` requires (a learned policy's observation
    options), refusing one that would take the ego from the agent (``av_control``)."""
    needed = dict(policy.env_overrides)
    if needed.get("av_control", config.av_control) != config.av_control:
        raise ConfigError("others", policy.name, "a policy that leaves the AVs to the agents (not av_control)")
    return build_env_config(config, needed) if needed else config


class SingleAgentEnv(gymnasium.Env):
    """One AV of the highway (the ego) as a Gymnasium env; the others driven by a policy. See the module docstring."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, scenario: str = DEFAULT_PRESET, *, ego: str = DEFAULT_EGO,
                 others: str | Policy = DEFAULT_OTHERS, seed: int | None = None, render_mode: str | None = None,
                 **overrides: Any) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode is {render_mode!r}: None or 'rgb_array'")
        config = env_config_for(scenario, overrides)
        self.policy: Policy = others_policy(others, config)
        """the policy of the other AVs"""
        self.parallel_env = HighwayEnv(config_for_policy(config, self.policy), seed=seed, render_mode=render_mode)
        """the multi-agent env underneath"""
        if ego not in self.parallel_env.possible_agents:
            agents = self.parallel_env.possible_agents
            raise ConfigError("ego", ego, f"one of the AVs {agents[0]} .. {agents[-1]}")
        self.ego = ego
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.parallel_env.metadata["render_fps"]}
        self.observation_space: spaces.Box = self.parallel_env.observation_space(ego)
        self.action_space: spaces.Discrete = self.parallel_env.action_space(ego)
        self.episodes_skipped = 0
        """episodes of the sequence passed over since the last reset because the ego never drove in them"""
        self._obs: dict[str, np.ndarray] = {}
        self._infos: dict[str, dict] = {}
        self._live = False

    @property
    def config(self) -> EnvConfig:
        """the resolved env settings"""
        return self.parallel_env.config

    # -- episode ----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        if seed is not None:
            check_seed("seed", seed)
        super().reset(seed=seed)
        self.episodes_skipped = 0
        self._start(seed=seed, options=options)
        while not self._ego_drives():
            self.episodes_skipped += 1
            if self.episodes_skipped >= MAX_EPISODES_WITHOUT_EGO:
                self.parallel_env.close()
                raise RuntimeError(f"{self.ego} never drove in {MAX_EPISODES_WITHOUT_EGO} episodes in a row: its "
                                   f"entry stays blocked or it leaves at once (density_vph, max_depart_delay?)")
            self._start(seed=None, options=options)
        self._live = True
        return self._ego_view()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        if not self._live:
            raise RuntimeError(f"{self.ego}'s episode is over (or was never started): call reset()")
        if not self.action_space.contains(action):
            raise ValueError(f"action is {action!r}: an integer 0..{self.action_space.n - 1} (uamp.primitives)")
        actions = self._others_actions()
        actions[self.ego] = int(action)
        self._obs, rewards, terms, truncs, self._infos = self.parallel_env.step(actions)
        terminated, truncated = bool(terms[self.ego]), bool(truncs[self.ego])
        if terminated or truncated:
            self._live = False
            self.parallel_env.close()  # the ego's episode is over: no SUMO runs until the next reset
        obs, info = self._ego_view()
        return obs, float(rewards[self.ego]), terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """The ego's allowed primitives now (bool, 5): no left from the leftmost lane, no right from lane 0."""
        return np.asarray(self._infos[self.ego]["action_mask"], dtype=bool)

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the road at the latest decision point (:meth:`HighwayEnv.render`)."""
        return self.parallel_env.render()

    def close(self) -> None:
        """Stop SUMO; safe to call more than once."""
        self._live = False
        self.parallel_env.close()

    # -- internals --------------------------------------------------------------
    def _start(self, seed: int | None, options: dict | None) -> None:
        """Reset the parallel env and the others' policy, then drive until the ego is on the
        road or the episode is over without it."""
        self._obs, self._infos = self.parallel_env.reset(seed=seed, options=options)
        self.policy.reset()
        env = self.parallel_env
        while env.agents and self.ego not in env.agents and self.ego not in env.early_exits:
            self._obs, _, _, _, self._infos = env.step(self._others_actions())

    def _ego_drives(self) -> bool:
        return self.ego in self.parallel_env.agents

    def _others_actions(self) -> dict[str, int]:
        """The others' policy's actions for the AVs on the road other than the ego."""
        others = [a for a in self.parallel_env.agents if a != self.ego]
        return self.policy.act({a: self._obs[a] for a in others}, {a: self._infos[a] for a in others})

    def _ego_view(self) -> tuple[np.ndarray, dict]:
        """The ego's observation and infos, as fresh objects (a caller may keep or change them)."""
        return np.array(self._obs[self.ego], dtype=np.float32, copy=True), copy.deepcopy(self._infos[self.ego])
