"""The interface every method's policy implements, rule-based or learned."""

from __future__ import annotations

from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """Chooses a motion primitive (0 keep, 1 accelerate, 2 decelerate, 3 left,
    4 right) for every live AV from the env's observations and infos.

    ``env_overrides`` are env settings the method requires (for example the
    ``idm`` reference hands the AVs to SUMO: ``{"av_control": "sumo"}``); the
    evaluation harness applies them when it builds the env, so every method
    runs through the same env, metrics and exit classification.
    """

    name: str
    env_overrides: Mapping[str, Any]

    def reset(self) -> None:
        """Forget per-episode memory; called after every ``env.reset``."""
        ...

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]]) -> dict[str, int]:
        """One action per agent in ``observations``."""
        ...
