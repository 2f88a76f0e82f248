"""The fixed-agent view of the highway env: every AV is an agent in every step.

:class:`~uamp.env.highway_env.HighwayEnv` lets AVs join as they enter the road and
leave as they exit (``reset()`` returns ``['av_0']`` of 10). Learners and
vectorisers that expect one fixed set of agents (SuperSuit's
``pettingzoo_env_to_vec_env_v1``, parameter-shared PPO over a batch of
``len(possible_agents)`` rows) cannot take that. :class:`FixedAgentsEnv` pads it
(SuperSuit's "black death", docs/design.md, "Gymnasium and SB3"):

* ``agents`` is ``possible_agents`` from ``reset`` to the end of the episode, then
  ``[]``; every dict a step returns has every AV.
* An AV is *active* while it is an agent of the wrapped env (``infos[a]["active"]``):
  its observation, reward and infos are the wrapped env's, and its action is applied.
* An inactive AV (not entered yet, or gone) has a zero observation, reward 0, an
  ``action_mask`` that allows keep alone (never an empty mask), ``active`` False,
  and its action is ignored, whatever it is.
* On the step an AV leaves it is still reported as the wrapped env reports it (its
  last observation, its reward, ``infos[a]["exit"]``), with ``active`` False: its
  next action is ignored.
* ``terminations`` and ``truncations`` stay False until the episode ends (the wrapped
  env has no agent left); then every AV gets its own: terminated if it arrived,
  collided or teleported, truncated if it timed out or never entered the road.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from uamp.env.highway_env import HighwayEnv
from uamp.primitives import N_PRIMITIVES, Primitive

TERMINAL_EXITS: frozenset[str] = frozenset({"arrived", "collided", "teleported"})
"""exits that terminate an AV's trip (``timeout`` truncates it)"""


class FixedAgentsEnv(ParallelEnv):
    """A :class:`HighwayEnv` whose agents are ``possible_agents`` in every step; see the module docstring."""

    def __init__(self, env: HighwayEnv) -> None:
        self.env = env
        self.possible_agents: list[str] = list(env.possible_agents)
        self.agents: list[str] = []
        self.metadata = env.metadata
        self.render_mode = env.render_mode
        self._zero_obs = {a: np.zeros(env.observation_space(a).shape, dtype=np.float32) for a in self.possible_agents}
        self._keep_only = np.zeros(N_PRIMITIVES, dtype=np.int8)
        self._keep_only[Primitive.KEEP] = 1
        self._exits: dict[str, str] = {}

    # -- what passes through --------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        return self.env.observation_space(agent)

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.env.action_space(agent)

    @property
    def state_space(self) -> spaces.Box:
        return self.env.state_space

    def state(self) -> np.ndarray:
        return self.env.state()

    def render(self) -> np.ndarray | None:
        return self.env.render()

    def close(self) -> None:
        """Stop SUMO; safe to call more than once."""
        self.env.close()

    @property
    def unwrapped(self) -> HighwayEnv:
        return self.env

    # -- episode ----------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        obs, infos = self.env.reset(seed=seed, options=options)
        self._exits = {}
        self.agents = list(self.possible_agents) if self.env.agents else []
        return self._pad(obs, infos)

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("the episode is over: call reset() before step()")
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions is {actions!r}: a dict from agent to action (inactive agents' are ignored)")
        acting = set(self.env.agents)
        # An inactive AV's action is dropped, whatever it is; a key that is no AV goes through, to be refused.
        applied = {a: act for a, act in actions.items() if a in acting or a not in self._zero_obs}
        obs, rewards, terms, truncs, infos = self.env.step(applied)
        for agent, info in infos.items():
            if "exit" in info:
                self._exits[agent] = info["exit"]
        obs, infos = self._pad(obs, infos)
        rewards = {a: float(rewards.get(a, 0.0)) for a in self.possible_agents}
        over = not self.env.agents
        terminations = {a: over and self._exit_of(a) in TERMINAL_EXITS for a in self.possible_agents}
        truncations = {a: over and not terminations[a] for a in self.possible_agents}
        if over:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    # -- internals --------------------------------------------------------------
    def _exit_of(self, agent: str) -> str | None:
        """How an AV's trip ended (an early exit included), None if it never entered or still drives."""
        return self._exits.get(agent, self.env.early_exits.get(agent))

    def _pad(self, obs: Mapping[str, np.ndarray], infos: Mapping[str, dict]) -> tuple[dict, dict]:
        """Every AV's observation and infos: the wrapped env's where it reports the AV, else the padding."""
        active = set(self.env.agents)
        out_obs: dict[str, np.ndarray] = {}
        out_infos: dict[str, dict] = {}
        for agent in self.possible_agents:
            if agent in obs:
                out_obs[agent] = np.array(obs[agent], dtype=np.float32, copy=True)
                out_infos[agent] = {**infos[agent], "active": agent in active}
            else:
                out_obs[agent] = self._zero_obs[agent].copy()
                out_infos[agent] = {"active": False, "action_mask": self._keep_only.copy()}
        return out_obs, out_infos
