"""Turns the env's per-step infos into :class:`uamp.metrics.Trip` records.

Evaluation and training rollouts both record trips through this one class, so
a metric means the same thing in a learning curve and in a results table. A
trip's return is the sum of the reward terms its decisions' infos reported
(``infos[agent]["rewards"]``), term by term: what the env paid, not a
recomputation.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

from uamp.metrics import Trip


class TripRecorder:
    """Feed it every reset and step of one episode; ask it for the trips at the end."""

    def __init__(self) -> None:
        self.reset({})

    def reset(self, infos: Mapping[str, Mapping[str, Any]]) -> None:
        self._speeds: dict[str, list[float]] = {}
        self._accels: dict[str, list[float]] = {}
        self._min_ttc: dict[str, float] = {}
        self._exits: dict[str, str] = {}
        self._causes: dict[str, str] = {}
        self._returns: dict[str, dict[str, float]] = {}
        self._see_ttc(infos)

    def step(self, acting: Iterable[str], infos: Mapping[str, Mapping[str, Any]]) -> None:
        """``acting``: the agents that were given an action this step. Each one's reward terms
        (``info["rewards"]``, which the env always reports) add to its trip's return; infos without
        them (written by hand) add nothing."""
        for agent in acting:
            info = infos[agent]
            self._speeds.setdefault(agent, []).append(info["speed_mps"])
            self._accels.setdefault(agent, []).append(info["accel_mps2"])
            sums = self._returns.setdefault(agent, {})
            for term, value in info.get("rewards", {}).items():
                sums[term] = sums.get(term, 0.0) + value
            if "exit" in info:
                self._exits[agent] = info["exit"]
            if "collision_cause" in info:
                self._causes[agent] = info["collision_cause"]
        self._see_ttc(infos)

    def _see_ttc(self, infos: Mapping[str, Mapping[str, Any]]) -> None:
        for agent, info in infos.items():
            if "ttc_s" in info:
                self._min_ttc[agent] = min(self._min_ttc.get(agent, math.inf), info["ttc_s"])

    def trips(self, early_exits: Mapping[str, str] | None = None,
              early_exit_causes: Mapping[str, str] | None = None) -> list[Trip]:
        """Trips of the finished episode, in AV order; ``early_exits`` (the env's AVs that
        entered and left without a decision, e.g. crashed on entry) count as trips too,
        with their collision causes from ``early_exit_causes`` (``env.early_exit_causes``) and a
        return of 0 in every term (they earned no reward)."""
        exits = dict(self._exits)
        causes = dict(self._causes)
        for agent, exit_ in (early_exits or {}).items():
            exits[agent] = exit_
            causes.pop(agent, None)
        causes.update(early_exit_causes or {})
        return [Trip(agent=a, exit=exits[a], speeds_mps=tuple(self._speeds.get(a, ())),
                     accels_mps2=tuple(self._accels.get(a, ())), min_ttc_s=self._min_ttc.get(a, math.inf),
                     collision_cause=causes.get(a) if exits[a] == "collided" else None,
                     return_terms=self._returns.get(a, {}))
                for a in sorted(exits, key=lambda a: int(a.rsplit("_", 1)[1]))]
